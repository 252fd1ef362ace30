//! The launcher's run, once its processes are started: it waits until each reports ready,
//! releases them together, records what they publish until every loop has finished, supervises
//! them (a death fails the run, or under a restart policy is restarted into the flight), and
//! puts the recording and the processes' accounting together.

use super::fault_book::{FaultBook, Restarter, RunClock};
use super::procs::{Exited, Proc, poll_processes};
use super::recording::{Collector, Inboxes};
use super::{StackError, StackSpec, StackStats, send_control};
use crate::formation_run::Recording;
use crate::progress::RunProgress;
use crate::recorder::Recorder;
use crate::soak::ResourceTrack;
use runtime::ipc::Outbox;
use runtime::process::{ClockArg, now};
use shared::MonoTime;
use shared::samples::{ControlCode, ControlSample};
use shared::scenario::Scenario;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// How long an attaching launcher waits for processes started by hand to report ready.
const ATTACH_READY_TIMEOUT_S: f64 = 600.0;

/// Recorded ticks between two progress reports (0.1 s at 200 Hz).
const PROGRESS_EVERY_TICKS: usize = 20;

/// How often the lockstep recorder takes what came (its pace: the sim waits for it only when
/// [`shared::schedule::RECORD_WINDOW`] ticks ahead).
const LOCKSTEP_PASS: Duration = Duration::from_millis(1);

/// How far after the start command the first realtime release is (ns).
const START_MARGIN_NS: u64 = 200_000_000;

/// Everything a run's supervision works with: the run's settings, its started processes and
/// the launcher's ports, and where progress and samples go.
pub(super) struct Supervisor<'a> {
    pub(super) scenario: &'a Scenario,
    pub(super) spec: &'a StackSpec,
    pub(super) procs: &'a mut [Proc],
    pub(super) control: &'a mut Outbox<ControlSample>,
    pub(super) inboxes: &'a mut Inboxes,
    /// Restarts and faults, for the realtime stack the launcher started itself.
    pub(super) restarter: Option<Restarter<'a>>,
    /// Over hosts on this machine in realtime: the aircraft hosts' links a fault plan may cut.
    pub(super) links: Vec<bridge::netns::NetHost>,
    pub(super) on_progress: &'a mut dyn FnMut(&RunProgress),
    pub(super) recorder: &'a mut dyn Recorder,
    /// Told the run's start time once every process is released.
    pub(super) on_start: &'a mut dyn FnMut(MonoTime),
}

/// The state of a run while it is recorded.
struct Flight {
    book: FaultBook,
    collector: Collector,
    clock: RunClock,
    launcher_resources: ResourceTrack,
    last_sample: MonoTime,
    last_progress: MonoTime,
    recorded_sent: Option<u64>,
    stop_sent: bool,
    /// The stop after every process was done is a release, not an interruption.
    released: bool,
}

impl Supervisor<'_> {
    /// Runs the flight to its end and returns what it recorded.
    pub(super) fn run(mut self) -> Result<(Recording, StackStats), StackError> {
        let faults = self
            .spec
            .faults
            .clone()
            .filter(|_| self.restarter.is_some() || !self.links.is_empty());
        let links = std::mem::take(&mut self.links);
        let mut book = FaultBook::new(faults, self.procs, self.restarter.is_some(), links);
        self.wait_until_ready()?;
        let clock = self.start()?;
        book.start();
        let ticks = self.ticks();
        let mut flight = Flight {
            book,
            collector: Collector::new(self.scenario, ticks, self.scenario.rates.autopilot_period_s),
            clock,
            launcher_resources: ResourceTrack::default(),
            last_sample: MonoTime::ZERO,
            last_progress: now(),
            recorded_sent: None,
            stop_sent: false,
            released: false,
        };
        while !self.pass(&mut flight)? {}
        self.finish(flight)
    }

    fn ticks(&self) -> usize {
        shared::schedule::Timeline::new(self.scenario, self.spec.duration_s).ticks() as usize
    }

    fn timeout_ns(&self) -> u64 {
        (self.spec.timeout_s * 1e9) as u64
    }

    /// Waits until every process has reported ready (processes started by hand get longer:
    /// someone is typing their command lines).
    fn wait_until_ready(&mut self) -> Result<(), StackError> {
        let ready_timeout_ns = match self.spec.attach {
            Some(_) => (ATTACH_READY_TIMEOUT_S * 1e9) as u64,
            None => self.timeout_ns(),
        };
        let began = now();
        while self.procs.iter().any(|p| !p.ready) {
            if let Some(i) = poll_processes(self.procs, self.recorder)?.first() {
                let p = &self.procs[*i];
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: format!(
                        "{} before the run started",
                        p.exit.map_or_else(String::new, |e| e.to_string())
                    ),
                });
            }
            if super::interrupted().load(Ordering::SeqCst) {
                return Err(StackError::Interrupted);
            }
            if now().since(began) > ready_timeout_ns {
                let waiting: Vec<&str> = self
                    .procs
                    .iter()
                    .filter(|p| !p.ready)
                    .map(|p| p.name.as_str())
                    .collect();
                return Err(StackError::Timeout(format!(
                    "{} to report ready",
                    waiting.join(", ")
                )));
            }
            self.procs[0].status.wait(Duration::from_millis(10))?;
        }
        Ok(())
    }

    /// Releases every process. Realtime: the first release a little ahead, so that every
    /// process is asleep waiting for it rather than still reading the start.
    fn start(&mut self) -> Result<RunClock, StackError> {
        let t0 = now().plus(match self.spec.clock {
            ClockArg::Realtime => START_MARGIN_NS,
            ClockArg::Lockstep => 0,
        });
        let clock = RunClock {
            t0,
            end: t0.plus((self.spec.duration_s * 1e9) as u64),
        };
        send_control(self.control, ControlCode::Start, t0.nanos())?;
        (self.on_start)(t0);
        use std::io::Write;
        let names: Vec<&str> = self.procs.iter().map(|p| p.name.as_str()).collect();
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "started: {}", names.join(", "));
        let _ = out.flush();
        Ok(clock)
    }

    /// One pass of the recording loop; true once every process has exited and what was still
    /// queued has been taken.
    fn pass(&mut self, flight: &mut Flight) -> Result<bool, StackError> {
        // Once every process has exited, one more pass takes what is still queued.
        let finishing = self
            .procs
            .iter()
            .all(|p| p.exit.is_some() && p.restart_at.is_none());
        // Ctrl-C or SIGTERM: ask every process to stop, and go on recording until they have.
        if super::interrupted().load(Ordering::SeqCst) && !flight.stop_sent {
            send_control(self.control, ControlCode::Stop, 0)?;
            flight.stop_sent = true;
        }
        let progressed = self.collect(flight)?;
        let died = poll_processes(self.procs, self.recorder)?;
        let now = now();
        if let (None, Some(&i)) = (&self.restarter, died.first()) {
            return Err(died_error(&self.procs[i]));
        }
        if flight.book.plans() {
            flight
                .book
                .inject(self.procs, flight.clock, (now, flight.stop_sent))?;
        }
        if self.restarter.is_some() || flight.book.plans() {
            if let Some(restarter) = &self.restarter {
                let collector = &flight.collector;
                flight.book.supervise(
                    self.procs,
                    restarter,
                    flight.clock,
                    &died,
                    (now, flight.stop_sent),
                    || collector.resume_point(),
                )?;
            }
            flight.book.note_recovery(
                self.scenario,
                self.procs,
                flight.collector.recording.last_row(),
                flight.collector.recorded(),
                flight.clock,
                now,
            );
        }
        // Every run counts what it lost, inside and outside fault windows (none: all outside).
        flight.book.note_lost(self.lost(), now);
        self.sample_resources(flight, now);
        if finishing {
            return Ok(true);
        }
        // Every loop has finished: release the processes together (each waits for this with
        // its ports open, so none leaves while another's loop still runs).
        if !flight.stop_sent && self.procs.iter().all(|p| p.done) {
            send_control(self.control, ControlCode::Stop, 0)?;
            flight.stop_sent = true;
            flight.released = true;
        }
        if progressed {
            flight.last_progress = runtime::clock::now();
        } else if runtime::clock::now().since(flight.last_progress) > self.timeout_ns() {
            return Err(StackError::Timeout("the processes to make progress".into()));
        }
        match self.spec.clock {
            // A pass every millisecond, whatever it took: at 25x real time five ticks, well
            // inside the RECORD_WINDOW ticks the sim may run ahead of the recording. A pass per
            // tick (woken by aircraft 0's state) spent the 2 CPUs' time on passes, child
            // polls and the sim's notifications that the 200 Hz path was waiting for: a 60 s
            // triangle took 8-10 % longer (docs/ARCHITECTURE.md, "The transport").
            ClockArg::Lockstep => std::thread::sleep(LOCKSTEP_PASS),
            // Nothing on the 200 Hz path wakes the recorder: it looks every 5 ms (its queues
            // hold SUBSCRIBER_BUFFER samples, 1.28 s of states).
            ClockArg::Realtime if !progressed => std::thread::sleep(Duration::from_millis(5)),
            ClockArg::Realtime => {}
        }
        Ok(false)
    }

    /// Takes everything the processes published, reports progress, and in lockstep tells the
    /// sim how far the recording has got; true if anything came.
    fn collect(&mut self, flight: &mut Flight) -> Result<bool, StackError> {
        let period_s = self.scenario.rates.autopilot_period_s;
        let wall_s = flight.clock.run_s(now());
        let procs: &[Proc] = self.procs;
        let on_progress = &mut *self.on_progress;
        let progressed = flight
            .collector
            .take(self.inboxes, self.recorder, |recorded| {
                if recorded.is_multiple_of(PROGRESS_EVERY_TICKS) {
                    on_progress(&RunProgress {
                        sim_time_s: recorded as f64 * period_s,
                        deadline_misses: procs
                            .iter()
                            .flat_map(Proc::all_stats)
                            .map(|s| s.deadline_misses)
                            .sum(),
                        wall_s: Some(wall_s),
                    });
                }
            })?;
        // Lockstep flow control only: in realtime nothing waits for the recording, and a
        // notification no one sleeps on would only fill the processes' event queues.
        if self.spec.clock == ClockArg::Lockstep
            && let Some(last) = (flight.collector.recorded() as u64).checked_sub(1)
            && flight.recorded_sent.is_none_or(|r| last >= r + 16)
        {
            send_control(self.control, ControlCode::Recorded, last)?;
            flight.recorded_sent = Some(last);
        }
        Ok(progressed)
    }

    /// Samples lost so far: every subscriber's count, the launcher's and each incarnation's.
    fn lost(&self) -> u64 {
        self.inboxes.traffic().iter().map(|c| c.lost).sum::<u64>()
            + self
                .procs
                .iter()
                .flat_map(Proc::all_stats)
                .flat_map(|s| s.ipc.iter())
                .map(|c| c.lost)
                .sum::<u64>()
    }

    /// Memory and descriptors, once a second, outside fault windows only.
    fn sample_resources(&mut self, flight: &mut Flight, now: MonoTime) {
        if !flight.book.outside_windows(now) || now.since(flight.last_sample) < 1_000_000_000 {
            return;
        }
        flight.last_sample = now;
        let warmup_s = self.spec.warmup_s;
        for p in self.procs.iter_mut().filter(|p| p.exit.is_none()) {
            if let Some((rss, fds)) = p.pid.and_then(crate::soak::sample_process) {
                let age = now.secs_since(p.started);
                p.resources.note(age, warmup_s, rss, fds);
            }
        }
        // The launcher's age is the flight it has recorded: in lockstep its memory is watched
        // over the simulated run, however fast that goes.
        if let Some((rss, fds)) = crate::soak::sample_process(std::process::id()) {
            let recorded_s =
                flight.collector.recorded() as f64 * self.scenario.rates.autopilot_period_s;
            flight
                .launcher_resources
                .note(recorded_s, warmup_s, rss, fds);
        }
    }

    /// Checks that the run is whole (every loop finished, every tick recorded, no state lost)
    /// unless it was interrupted, and puts the recording and the accounting together.
    fn finish(self, flight: Flight) -> Result<(Recording, StackStats), StackError> {
        poll_processes(self.procs, self.recorder)?;
        let interrupted = flight.stop_sent && !flight.released;
        for p in self.procs.iter().filter(|_| !interrupted) {
            if !p.done {
                return Err(StackError::Process {
                    name: p.name.clone(),
                    detail: match p.exit {
                        Some(s) => format!("{s} before finishing"),
                        None => "did not finish".into(),
                    },
                });
            }
        }
        let ticks = self.ticks();
        let recorded = flight.collector.recorded();
        if recorded == 0 || (!interrupted && recorded != ticks) {
            return Err(StackError::Lost(format!(
                "states: {recorded} of {ticks} ticks recorded"
            )));
        }
        // A state lost on the way is a hole in the recording; an invalid one (refused and
        // counted) is not, since the valid state of its tick arrived too.
        for inbox in self.inboxes.states.iter() {
            let c = inbox.counts();
            if c.lost > 0 {
                return Err(StackError::Lost(format!(
                    "{:?}: {} lost",
                    inbox.topic(),
                    c.lost
                )));
            }
        }
        let mut loops = Vec::new();
        let mut resources = Vec::new();
        for p in self.procs.iter() {
            loops.extend(p.retired.rows(&p.name));
            if let Some(s) = p.final_stats {
                loops.push((p.incarnation_name(), s));
            }
            resources.extend(p.retired.resources(&p.name));
            resources.push(p.resources.report(&p.incarnation_name()));
        }
        resources.push(flight.launcher_resources.report("launcher"));
        let mut book = flight.book;
        Ok((
            flight
                .collector
                .into_recording(self.inboxes.cycles.len(), self.recorder),
            StackStats {
                loops,
                interrupted,
                launcher_ipc: self.inboxes.traffic(),
                faults: std::mem::take(&mut book.records).into_log(),
                restarts: book.restarts,
                lost_outside_faults: book.lost_outside,
                lost_inside_faults: book.lost_inside,
                resources,
                files_left: Vec::new(),
                hosts: Vec::new(),
                cuts: Vec::new(),
                started: flight.clock.t0,
            },
        ))
    }
}

/// The error of a process that died when no restart policy brings it back.
fn died_error(p: &Proc) -> StackError {
    StackError::Process {
        name: p.name.clone(),
        detail: match p.exit {
            Some(Exited::Gone) => "ended before finishing its loop".into(),
            Some(e) => e.to_string(),
            None => "died".into(),
        },
    }
}
