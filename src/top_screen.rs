//! `formation top NAMESPACE`: attaches to a running stack by its iceoryx2 namespace, subscribes to
//! its loops' heartbeats (and to nothing else), and shows the [`crate::top`] model: live on a
//! terminal (ratatui), or one plain snapshot with `--once`. Without a namespace it lists this
//! user's runs. Leaving closes its one node; the run goes on as it was.

use crate::top::Top;
use runtime::ipc::{Checked, RunIpc, RunListing};
use shared::samples::{LoopKind, LoopStatsSample};
use shared::topic::Topic;
use std::time::Duration;
use thiserror::Error;

/// How long `--once` waits for a heartbeat of every process (a run that is starting).
pub const ONCE_WAIT: Duration = Duration::from_secs(10);

/// Between two looks at the heartbeats.
const POLL: Duration = Duration::from_millis(20);

/// Between two redraws of the screen.
const REDRAW: Duration = Duration::from_millis(250);

/// Why top could not show a run.
#[derive(Debug, Error)]
pub enum TopError {
    /// No run of that namespace is alive.
    #[error("no running run in namespace {namespace}; {running}")]
    NoSuchRun {
        /// The namespace asked for.
        namespace: String,
        /// The runs there are.
        running: String,
    },
    /// The run's heartbeats did not all come in time.
    #[error(
        "namespace {namespace}: no heartbeat of every process within {waited_s:.0} s ({seen} \
         seen): is the run still starting, or stopped?"
    )]
    NoHeartbeats {
        /// The namespace.
        namespace: String,
        /// Processes heard from.
        seen: usize,
        /// How long it waited (s).
        waited_s: f64,
    },
    /// The run's transport refused.
    #[error("namespace {namespace}: {source}")]
    Transport {
        /// The namespace.
        namespace: String,
        /// Why.
        source: runtime::transport::TransportError,
    },
    /// The terminal could not be drawn on.
    #[error("the terminal: {0}")]
    Terminal(#[source] std::io::Error),
}

/// This user's runs, one line each, for `formation top` without a namespace.
pub fn list_text(runs: &[RunListing]) -> String {
    let alive: Vec<&RunListing> = runs.iter().filter(|r| r.alive_nodes > 0).collect();
    if alive.is_empty() {
        return "no running run (start one with `formation run`, and give its namespace: \
                `formation top NAMESPACE`)\n"
            .to_string();
    }
    let mut out = String::from("namespace                       processes alive\n");
    for r in alive {
        out.push_str(&format!("{:<32} {:>15}\n", r.namespace, r.alive_nodes));
    }
    out.push_str("`formation top NAMESPACE` shows one (`--once` for a snapshot)\n");
    out
}

fn running(runs: &[RunListing]) -> String {
    let names: Vec<&str> = runs
        .iter()
        .filter(|r| r.alive_nodes > 0)
        .map(|r| r.namespace.as_str())
        .collect();
    if names.is_empty() {
        "no run is running".to_string()
    } else {
        format!("running: {}", names.join(", "))
    }
}

/// The heartbeat topic a service name is, if it is one.
fn heartbeat_topic(name: &str) -> Option<Topic<LoopStatsSample>> {
    [LoopKind::Sim, LoopKind::Autopilot, LoopKind::Mpc]
        .into_iter()
        .flat_map(|k| (0..shared::scenario::MAX_VEHICLES as u32).map(move |i| (k, i)))
        .map(|(k, i)| Topic::loop_stats(k, i))
        .find(|t| t.service_name() == name)
}

/// Attached to a run: its heartbeats' subscribers.
struct Attached {
    namespace: String,
    ipc: RunIpc,
    beats: Vec<Checked<LoopStatsSample>>,
    /// Subscribers that have delivered a heartbeat.
    heard: Vec<bool>,
    top: Top,
}

impl Attached {
    fn open(namespace: &str) -> Result<Self, TopError> {
        let runs = runtime::ipc::list_runs();
        if !runs
            .iter()
            .any(|r| r.namespace == namespace && r.alive_nodes > 0)
        {
            return Err(TopError::NoSuchRun {
                namespace: namespace.to_string(),
                running: running(&runs),
            });
        }
        let transport = |source| TopError::Transport {
            namespace: namespace.to_string(),
            source,
        };
        let node = format!("formation_top_{}", std::process::id());
        let ipc =
            RunIpc::open(namespace, &node, shared::scenario::MAX_VEHICLES).map_err(transport)?;
        Ok(Self {
            namespace: namespace.to_string(),
            ipc,
            beats: Vec::new(),
            heard: Vec::new(),
            top: Top::new(),
        })
    }

    fn transport(&self, source: runtime::transport::TransportError) -> TopError {
        TopError::Transport {
            namespace: self.namespace.clone(),
            source,
        }
    }

    /// Subscribes to the heartbeats of processes that have appeared since the last look.
    fn find_processes(&mut self) -> Result<(), TopError> {
        let names = self.ipc.service_names().map_err(|e| self.transport(e))?;
        for topic in names.iter().filter_map(|n| heartbeat_topic(n)) {
            if self.beats.iter().any(|b| b.topic() == topic) {
                continue;
            }
            let sub = self
                .ipc
                .subscriber(topic, false)
                .map_err(|e| self.transport(e))?;
            self.beats.push(sub);
            self.heard.push(false);
        }
        Ok(())
    }

    /// Takes every heartbeat queued.
    fn drain(&mut self) -> Result<(), TopError> {
        for (k, b) in self.beats.iter_mut().enumerate() {
            while let Some(s) = b.take().map_err(|source| TopError::Transport {
                namespace: self.namespace.clone(),
                source,
            })? {
                self.top.take(&s);
                self.heard[k] = true;
            }
        }
        Ok(())
    }

    /// Every process found has been heard, and the flight is under way (the sim has run
    /// cycles, so every process has opened its heartbeat).
    fn complete(&self) -> bool {
        !self.beats.is_empty()
            && self.heard.iter().all(|&h| h)
            && self
                .top
                .rows(shared::MonoTime::ZERO)
                .iter()
                .any(|r| r.name.starts_with("sim_proc") && r.cycles > 0)
    }
}

/// One snapshot of the run in `namespace`, once every process has sent a heartbeat (waiting up
/// to `wait` for a run that is starting).
pub fn once(namespace: &str, wait: Duration) -> Result<String, TopError> {
    let mut a = Attached::open(namespace)?;
    let start = runtime::clock::now();
    loop {
        a.find_processes()?;
        a.drain()?;
        if a.complete() {
            // The processes found after the flight began are all of them.
            a.find_processes()?;
            a.drain()?;
            if a.complete() {
                return Ok(a.top.text(namespace, runtime::clock::now()));
            }
        }
        if runtime::clock::now().secs_since(start) > wait.as_secs_f64() {
            return Err(TopError::NoHeartbeats {
                namespace: namespace.to_string(),
                seen: a.top.len(),
                waited_s: wait.as_secs_f64(),
            });
        }
        std::thread::sleep(POLL);
    }
}

/// Shows the run in `namespace` on the terminal until the user leaves (q, Esc or Ctrl-C).
pub fn live(namespace: &str) -> Result<(), TopError> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    let mut a = Attached::open(namespace)?;
    let mut terminal = ratatui::try_init().map_err(TopError::Terminal)?;
    let outcome = (|| -> Result<(), TopError> {
        let mut last_scan = None;
        loop {
            let now = runtime::clock::now();
            if last_scan.is_none_or(|t: shared::MonoTime| now.secs_since(t) > 1.0) {
                a.find_processes()?;
                last_scan = Some(now);
            }
            a.drain()?;
            let ended = a.top.all_exited();
            terminal
                .draw(|frame| draw(frame, &a.top, namespace, ended))
                .map_err(TopError::Terminal)?;
            if event::poll(REDRAW).map_err(TopError::Terminal)?
                && let Event::Key(key) = event::read().map_err(TopError::Terminal)?
            {
                let ctrl_c =
                    key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL);
                if ctrl_c || matches!(key.code, KeyCode::Char('q') | KeyCode::Esc) {
                    return Ok(());
                }
            }
        }
    })();
    ratatui::restore();
    outcome
}

fn draw(frame: &mut ratatui::Frame, top: &Top, namespace: &str, ended: bool) {
    use ratatui::layout::{Constraint, Layout};
    use ratatui::style::{Color, Modifier, Style};
    use ratatui::widgets::{Block, Paragraph, Row, Table};
    let now = runtime::clock::now();
    let rows = top.rows(now);
    let services = top.services();
    let [head, procs, samples, foot] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(rows.len() as u16 + 3),
        Constraint::Length(services.len() as u16 + 3),
        Constraint::Min(1),
    ])
    .areas(frame.area());
    let sim_s = rows.iter().map(|r| r.sim_time_s).fold(0.0f64, f64::max);
    let state = if ended { "ended" } else { "flying" };
    frame.render_widget(
        Paragraph::new(format!(
            "formation top: run {namespace}, {state}, simulated time {sim_s:.1} s, {} processes",
            rows.len()
        ))
        .style(Style::new().add_modifier(Modifier::BOLD)),
        head,
    );
    let bold = Style::new().add_modifier(Modifier::BOLD);
    let table = Table::new(
        rows.iter().map(|r| {
            let latency = r
                .latency_us
                .map_or_else(|| "-".to_string(), |(a, b)| format!("{a:.0}/{b:.0}"));
            let style = if matches!(r.failsafe, crate::top::FailSafe::In { .. }) || r.age_s > 1.0 {
                Style::new().fg(Color::Red)
            } else if r.misses > 0 {
                Style::new().fg(Color::Yellow)
            } else {
                Style::new()
            };
            Row::new(vec![
                r.name.clone(),
                r.cycles.to_string(),
                r.misses.to_string(),
                r.skipped.to_string(),
                r.late.to_string(),
                format!("{:.0}/{:.0}/{:.0}", r.exec_us.0, r.exec_us.1, r.exec_us.2),
                latency,
                r.failsafe.to_string(),
                if r.exited {
                    "exited".to_string()
                } else {
                    format!("{:.1}", r.age_s)
                },
            ])
            .style(style)
        }),
        [
            Constraint::Length(22),
            Constraint::Length(10),
            Constraint::Length(7),
            Constraint::Length(7),
            Constraint::Length(7),
            Constraint::Length(18),
            Constraint::Length(14),
            Constraint::Length(14),
            Constraint::Length(7),
        ],
    )
    .header(
        Row::new(vec![
            "process",
            "cycles",
            "misses",
            "skipped",
            "late",
            "exec us p50/99/max",
            "latency us",
            "fail-safe",
            "beat s",
        ])
        .style(bold),
    )
    .block(Block::bordered().title(" loops (deadline accounting, from each heartbeat) "));
    frame.render_widget(table, procs);
    let rate = |r: Option<f64>| r.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
    let table = Table::new(
        services.iter().map(|s| {
            Row::new(vec![
                s.kind.to_string(),
                s.publisher.clone(),
                s.published.to_string(),
                s.lost.to_string(),
                rate(s.per_wall_s),
                rate(s.per_sim_s),
            ])
        }),
        [
            Constraint::Length(18),
            Constraint::Length(22),
            Constraint::Length(11),
            Constraint::Length(8),
            Constraint::Length(12),
            Constraint::Length(12),
        ],
    )
    .header(
        Row::new(vec![
            "samples",
            "publisher",
            "published",
            "lost",
            "per s wall",
            "per s sim",
        ])
        .style(bold),
    )
    .block(Block::bordered().title(" samples published (the publishers' own counts) "));
    frame.render_widget(table, samples);
    frame.render_widget(
        Paragraph::new("q, Esc or Ctrl-C: leave (the run goes on)"),
        foot,
    );
}
