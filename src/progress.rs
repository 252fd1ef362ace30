//! Progress while a run goes on: simulated time, real-time factor and deadline misses so far.
//! On a terminal an indicatif bar (on stderr, cleared when the run ends); elsewhere (a pipe, a
//! CI log) a plain line at every tenth of the run; nothing with `--quiet`. The runs report
//! [`RunProgress`]; only this display reads the wall clock.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::time::Instant;

/// How far a run has got.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunProgress {
    /// Simulated time flown (s).
    pub sim_time_s: f64,
    /// Deadline misses so far, every loop's (in process: cycles slower than their period).
    pub deadline_misses: u64,
    /// Wall time since the run's first release (s), if the run keeps it (the process stack
    /// does); else the display counts from its own creation.
    pub wall_s: Option<f64>,
}

/// Where progress goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressMode {
    /// A bar redrawn in place.
    Bar,
    /// A line at every tenth of the run.
    Lines,
    /// Nothing.
    Quiet,
}

impl ProgressMode {
    /// A bar if stderr is a terminal, lines if not; nothing if `quiet`.
    pub fn detect(quiet: bool) -> Self {
        if quiet {
            ProgressMode::Quiet
        } else if std::io::stderr().is_terminal() {
            ProgressMode::Bar
        } else {
            ProgressMode::Lines
        }
    }
}

/// The display of one run.
#[derive(Debug)]
pub struct ProgressDisplay {
    mode: ProgressMode,
    duration_s: f64,
    bar: Option<ProgressBar>,
    /// When the display was made: the start of a run that keeps no wall time of its own.
    created: Instant,
    /// The tenths already printed as lines.
    tenths_printed: u32,
}

/// Tenths of a run: the plain lines.
const LINES: u32 = 10;

impl ProgressDisplay {
    /// A display for a run of `duration_s` simulated seconds.
    pub fn new(mode: ProgressMode, duration_s: f64) -> Self {
        let bar = (mode == ProgressMode::Bar).then(|| {
            let bar = ProgressBar::with_draw_target(
                Some((duration_s * 10.0).round() as u64),
                ProgressDrawTarget::stderr_with_hz(10),
            );
            let style = ProgressStyle::with_template("{bar:20} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style);
            bar
        });
        Self {
            mode,
            duration_s,
            bar,
            created: Instant::now(),
            tenths_printed: 0,
        }
    }

    /// Takes a report; draws it if it is time to.
    pub fn update(&mut self, p: &RunProgress) {
        if self.mode == ProgressMode::Quiet {
            return;
        }
        let wall_s = p
            .wall_s
            .unwrap_or_else(|| self.created.elapsed().as_secs_f64());
        let text = describe(p, self.duration_s, wall_s);
        match self.mode {
            ProgressMode::Bar => {
                if let Some(bar) = &self.bar {
                    bar.set_position((p.sim_time_s * 10.0).round() as u64);
                    bar.set_message(text);
                }
            }
            ProgressMode::Lines => {
                let tenth = ((p.sim_time_s / self.duration_s) * f64::from(LINES)).floor() as u32;
                if tenth > self.tenths_printed && tenth <= LINES {
                    self.tenths_printed = tenth;
                    let mut err = std::io::stderr().lock();
                    let _ = writeln!(err, "{text}");
                }
            }
            ProgressMode::Quiet => {}
        }
    }

    /// Removes the bar (the summary follows).
    pub fn finish(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}

impl Drop for ProgressDisplay {
    fn drop(&mut self) {
        self.finish();
    }
}

/// `sim 12.3/240 s  real-time x1.00  deadline misses 0`: under 60 characters, for the bar to
/// fit an 80-column terminal.
pub fn describe(p: &RunProgress, duration_s: f64, wall_s: f64) -> String {
    let factor = if wall_s > 0.0 {
        format!("x{:.2}", p.sim_time_s / wall_s)
    } else {
        "-".to_string()
    };
    format!(
        "sim {:.1}/{duration_s} s  real-time {factor}  deadline misses {}",
        p.sim_time_s, p.deadline_misses
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_tells_time_factor_and_misses() {
        let p = RunProgress {
            sim_time_s: 30.0,
            deadline_misses: 2,
            wall_s: None,
        };
        assert_eq!(
            describe(&p, 240.0, 15.0),
            "sim 30.0/240 s  real-time x2.00  deadline misses 2"
        );
        assert!(describe(&p, 240.0, 0.0).contains("real-time -"));
    }

    #[test]
    fn quiet_draws_nothing_and_lines_print_each_tenth_once() {
        let mut d = ProgressDisplay::new(ProgressMode::Lines, 100.0);
        for t in 0..=100 {
            d.update(&RunProgress {
                sim_time_s: t as f64,
                deadline_misses: 0,
                wall_s: Some(t as f64),
            });
        }
        assert_eq!(d.tenths_printed, 10);
        let mut q = ProgressDisplay::new(ProgressMode::Quiet, 100.0);
        q.update(&RunProgress {
            sim_time_s: 50.0,
            deadline_misses: 0,
            wall_s: None,
        });
        assert!(q.bar.is_none() && q.tenths_printed == 0);
    }
}
