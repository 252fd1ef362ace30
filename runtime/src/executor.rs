//! The process executor: the one loop every process of the stack runs around its node. A
//! `*_proc` crate gives it a [`ProcessNode`] (its pure node behind the ports it reads and
//! writes) and a [`Clock`]; the executor does the rest the same way for all three: the
//! handshake with the launcher, real-time setup, the release of each cycle, deadline
//! accounting, the heartbeat, the stop, and the final statistics.
//!
//! The clock is a type, not a flag: [`Lockstep`] (simulated time; every input the schedule
//! names is waited for, so a run is deterministic) and [`Realtime`] (CLOCK_MONOTONIC; each node
//! takes the newest input that has come by its deadline, and fail-safes watch for stale ones).
//! Where the two differ, they differ inside a [`Clock`] method, which is where a node's adapter
//! asks for its inputs.
//!
//! In realtime the release policy is the executor's too. A loop whose release or input is due
//! at a known time ([`Wake::SleepThenPoll`]: the sim's releases, an autopilot's state) and that
//! polls under the run's [`WakeBy`] sleeps until a learnt lead before it ([`WakeLead`]) and polls
//! from there ([`crate::poll`]); a loop that does not poll sleeps until its release, or until its
//! input's event wakes it. Lockstep always waits on events.

use crate::clock::{now, sleep_until};
use crate::ipc::RunIpc;
use crate::poll::{poll_until, poll_until_ready, polling_ns, spin_until};
use crate::process::{
    ClockArg, LauncherLink, ProcessArgs, ProcessError, apply_realtime_setup, finish,
    heartbeat_every, publish_stats, wait_for, wait_until,
};
use crate::transport::Receive;
use shared::failsafe::StalenessWatch;
use shared::loop_stats::{CycleTimes, LoopAccount};
use shared::release::{LeadBounds, WakeLead};
use shared::samples::{LoopKind, STEADY_STATE_AFTER};
use shared::scenario::Scenario;
use shared::schedule::{RECORD_WINDOW, Schedule};
use shared::time::{MonoTime, SimTime};
use shared::topic::{Sample, Topic};
use std::time::Duration;

/// What releases a node's cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Release {
    /// The clock, every period from the run's start (the sim, the MPC). In lockstep the cycle
    /// is released at once, and `paces_recording` holds the clock master within
    /// [`RECORD_WINDOW`] ticks of the launcher's recording.
    Clocked {
        /// What a cycle that ends past the next release does.
        overrun: Overrun,
        /// Whether this node paces the run to the recording (the sim).
        paces_recording: bool,
    },
    /// The arrival of the node's input (an autopilot, released by its state): the node's cycle
    /// waits for it and says which cycle it ran.
    OnInput,
}

/// What a clocked cycle that overruns does in realtime.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overrun {
    /// The next cycle runs at once, late (the plant cannot skip time).
    RunLate,
    /// Skip to the next release still ahead, counting the ones skipped (the MPC).
    Skip,
}

/// How a realtime loop waits for its release, or for the input that releases it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// A timed sleep until the release, whatever its lateness (the MPC: tens of microseconds on
    /// a 100 ms period); an input-released node sleeps on its input.
    Sleep,
    /// When the node polls ([`WakeBy::polls`]): a timed sleep until a learnt lead before the
    /// release, then a poll: a clocked node spins to its release, an input-released node polls
    /// for its input, due at its cycle's release (the sim's release of that tick).
    SleepThenPoll,
}

/// What wakes the realtime loops of a run: the process argument `--wake`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum WakeBy {
    /// Every loop that knows when its release or input is due (the sim, the autopilots)
    /// sleeps until just before it, then polls: the 200 Hz path carries no event.
    Poll,
    /// The sim sleeps until just before its release and polls for the commands after
    /// publishing; each autopilot sleeps until its state's event wakes it (one event wake-up
    /// per tick, and one poller).
    SimPolls,
    /// The publisher's event wakes each subscriber on the 200 Hz path (states to the
    /// autopilots, commands to the sim): two event wake-ups per tick. The default: on 2 cores
    /// shared by the sim, three autopilot processes and the MPC it loses the fewest commands
    /// (docs/ARCHITECTURE.md, "The release policy").
    #[default]
    Event,
}

impl WakeBy {
    /// Whether a node of `spec` polls under this choice.
    pub fn polls(self, spec: &NodeSpec) -> bool {
        spec.wake == Wake::SleepThenPoll
            && match self {
                Self::Poll => true,
                Self::SimPolls => matches!(spec.release, Release::Clocked { .. }),
                Self::Event => false,
            }
    }

    /// Which subscribers on the 200 Hz path sleep on an event under this choice.
    pub fn waking(self) -> Waking {
        Waking {
            scheduled: Realtime::WAITS_FOR_SCHEDULED_INPUTS,
            states: self != Self::Poll,
            commands: self == Self::Event,
        }
    }
}

/// Which of a node's subscribers can sleep until a sample comes: what its ports are opened
/// with (and what their publishers then notify).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Waking {
    /// Subscribers of inputs the schedule names (guidance, the MPC's states): in lockstep.
    pub scheduled: bool,
    /// The autopilots' state subscribers: in lockstep, and in realtime unless they poll.
    pub states: bool,
    /// The sim's command subscribers: in lockstep, and in realtime with [`WakeBy::Event`].
    pub commands: bool,
}

/// A released cycle: when, and how its timed wake-up went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Released {
    /// The release: the clock's for a clocked node in realtime, the due time of its input for
    /// a polling input-released one, else when the executor handed the cycle over.
    pub at: MonoTime,
    /// How late the timed wake-up came after the time it asked for; `None` if it did not sleep.
    pub woke_late_ns: Option<u64>,
}

/// A node's place in the schedule, fixed for the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeSpec {
    /// The process's name in messages.
    pub process: &'static str,
    /// Its loop kind.
    pub kind: LoopKind,
    /// Its instance (aircraft, or 0).
    pub instance: u32,
    /// Its period on simulated time (s).
    pub period_s: f64,
    /// Its deadline after its release in realtime (ns); in lockstep it is the period.
    pub realtime_deadline_ns: u64,
    /// What releases it.
    pub release: Release,
    /// How it waits for that in realtime.
    pub wake: Wake,
    /// How many cycles the run has.
    pub cycles: u64,
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cycle {
    /// The node ran `cycle` with these times.
    Ran {
        /// The cycle it ran (an input-released node may have skipped ahead to it).
        cycle: u64,
        /// Its times, for the deadline account.
        times: CycleTimes,
    },
    /// Nothing to run from (a fail-safe): the cycle was left out.
    Skipped,
}

/// What a node's cycle is handed by the executor.
#[derive(Debug)]
pub struct CycleContext<'a, C: Clock> {
    /// The clock.
    pub clock: &'a C,
    /// The launcher (a wait for an input watches it for a stop).
    pub link: &'a mut LauncherLink,
    /// The node's deadline account (latencies, late inputs, fail-safes, solves).
    pub account: &'a mut LoopAccount,
    /// The cycle to run.
    pub cycle: u64,
    /// Its release on CLOCK_MONOTONIC ([`Released::at`]).
    pub release: MonoTime,
}

/// A node behind its ports: what a `*_proc` crate writes for the executor.
pub trait ProcessNode {
    /// Its place in the schedule.
    fn spec(&self) -> NodeSpec;

    /// Called once at the run's start (`start`, the first release): where a node sets up
    /// the staleness watches the clock gives it.
    fn started<C: Clock>(&mut self, clock: &C, start: MonoTime);

    /// The first cycle of a process joining a run already flying at `now` (a restart).
    fn join_cycle(&self, schedule: &Schedule, now: MonoTime) -> u64 {
        let _ = (schedule, now);
        0
    }

    /// Whether the input that releases its next cycle has come, without taking it: an
    /// input-released node that polls ([`Wake::SleepThenPoll`]) is polled here by the executor
    /// from its wake-up until the input comes (or its deadline passes), warming it between looks.
    fn input_queued(&self) -> Result<bool, ProcessError> {
        Ok(true)
    }

    /// Touches what the next cycle will touch, with no effect (a dry run of its law on a copy,
    /// a loan given back unsent), while the executor polls before a release or an input. On a
    /// virtual machine memory untouched for a few milliseconds costs microseconds a page to come
    /// back to; a cycle that starts warm does not pay it on its critical path.
    fn warm(&mut self) {}

    /// Runs one cycle: takes its inputs through the clock, steps the node, publishes.
    fn cycle<C: Clock>(&mut self, cx: CycleContext<'_, C>) -> Result<Cycle, ProcessError>;

    /// Puts the node's traffic so far into `account`.
    fn note_traffic(&self, account: &mut LoopAccount);

    /// Called after the final statistics went out.
    fn finished(&self) {}
}

/// Lockstep or realtime: how a cycle is released, which inputs it sees, and what it reports.
pub trait Clock {
    /// Whether a subscriber of an input the schedule names should sleep until it comes
    /// (lockstep), rather than poll for the newest (realtime, where waking it would cost its
    /// publisher a notification per sample).
    const WAITS_FOR_SCHEDULED_INPUTS: bool;

    /// How long a wait for the launcher or a peer may take before it is an error.
    fn timeout(&self) -> Duration;

    /// Whether this process's node polls for its release or its input on this clock.
    fn polls(&self) -> bool;

    /// Releases cycle `k` of `schedule` for a node released by `release`, `lead` learning how
    /// early its timed wake-ups must come when it polls.
    fn release(
        &self,
        schedule: &Schedule,
        k: u64,
        release: Release,
        lead: &mut WakeLead,
        link: &mut LauncherLink,
    ) -> Result<Released, ProcessError>;

    /// The cycle after `k`, which finished at `now`, and how many releases were skipped.
    fn next_cycle(
        &self,
        schedule: &Schedule,
        k: u64,
        now: MonoTime,
        overrun: Overrun,
    ) -> (u64, u64);

    /// The deadline of a loop of period `period_ns` whose realtime deadline is
    /// `realtime_deadline_ns`.
    fn deadline_ns(&self, period_ns: u64, realtime_deadline_ns: u64) -> u64;

    /// The release a cycle reports: in realtime `clocked` (the clock's release, or the
    /// publication of the input that released it), in lockstep `inputs_ready` (a cycle is
    /// released when its inputs are there).
    fn reported_release(&self, clocked: MonoTime, inputs_ready: MonoTime) -> MonoTime;

    /// The finish a cycle reports: in realtime now; in lockstep its start plus its own work
    /// `own_ns` (the waits for the other processes are their time, not its).
    fn reported_finish(&self, started: MonoTime, own_ns: u64) -> MonoTime;

    /// A staleness watch of `bound_ns` from `start_ns` in realtime; none in lockstep, where
    /// every input is waited for and nothing goes stale.
    fn staleness_watch(&self, bound_ns: u64, start: MonoTime) -> Option<StalenessWatch>;

    /// A time in the units a link model delays samples in on this clock, from a tick of the
    /// schedule and a monotonic time that stand for the same moment: lockstep counts ticks (so
    /// that runs stay deterministic), realtime nanoseconds of CLOCK_MONOTONIC.
    fn link_time(&self, tick: u64, at: MonoTime) -> u64;

    /// The length of one unit of [`Clock::link_time`] (s), on a schedule of `tick_s` ticks.
    fn link_unit_s(&self, tick_s: f64) -> f64;

    /// The input `wanted` accepts: lockstep waits for it (up to the timeout, then an error
    /// naming `what`); realtime waits until `deadline` and returns `None` past it.
    fn input_by<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        deadline: MonoTime,
        what: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, ProcessError>;

    /// The next input `wanted` accepts, waited for in both (up to the timeout); realtime then
    /// answers the newest that has come, dropping the older ones (a node behind catches up).
    /// A polling realtime clock polls for it until `by` (when it should have come), and sleeps
    /// between looks from there.
    fn next_input<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        by: MonoTime,
        what: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<T, ProcessError>;

    /// An input the schedule makes due at some cycles: lockstep waits for the one `wanted`
    /// accepts when `due`, and takes nothing otherwise; realtime takes the newest that has
    /// come, due or not.
    fn scheduled_input<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        due: bool,
        what: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, ProcessError>;

    /// Every inbox's sample of one tick into `newest` (one slot per inbox), returning the
    /// tick. Lockstep waits for each one's sample of `tick`; realtime takes each one's newest
    /// and waits until `deadline` for those behind the newest tick, returning `None` when
    /// some inbox has nothing at all.
    fn gather<T: Sample, R: Receive<T>>(
        &self,
        inboxes: &mut [R],
        newest: &mut [Option<T>],
        link: &mut LauncherLink,
        tick: u64,
        deadline: MonoTime,
        what: impl Fn(usize) -> String,
    ) -> Result<Option<u64>, ProcessError>;
}

/// Simulated time: every input the schedule names is waited for, so the run is deterministic
/// and bit-identical to the in-process run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lockstep {
    /// How long any wait may take.
    pub timeout: Duration,
}

/// CLOCK_MONOTONIC: clocked cycles are released at t_0 + k T, and each node takes the newest
/// input that has come by its deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Realtime {
    /// How long a wait for the launcher or a peer may take.
    pub timeout: Duration,
    /// Whether this process's node polls ([`WakeBy::polls`]) for its release and its inputs on
    /// the 200 Hz path, rather than sleeping on them.
    pub polls: bool,
}

impl Clock for Lockstep {
    const WAITS_FOR_SCHEDULED_INPUTS: bool = true;

    fn timeout(&self) -> Duration {
        self.timeout
    }

    fn polls(&self) -> bool {
        false
    }

    fn release(
        &self,
        _: &Schedule,
        k: u64,
        release: Release,
        _: &mut WakeLead,
        link: &mut LauncherLink,
    ) -> Result<Released, ProcessError> {
        if let Release::Clocked {
            paces_recording: true,
            ..
        } = release
        {
            wait_for_recorder(link, k, self.timeout)?;
        }
        Ok(Released {
            at: now(),
            woke_late_ns: None,
        })
    }

    fn next_cycle(&self, _: &Schedule, k: u64, _: MonoTime, _: Overrun) -> (u64, u64) {
        (k + 1, 0)
    }

    fn deadline_ns(&self, period_ns: u64, _: u64) -> u64 {
        period_ns
    }

    fn reported_release(&self, _: MonoTime, inputs_ready: MonoTime) -> MonoTime {
        inputs_ready
    }

    fn reported_finish(&self, started: MonoTime, own_ns: u64) -> MonoTime {
        started.plus(own_ns)
    }

    fn link_time(&self, tick: u64, _: MonoTime) -> u64 {
        tick
    }

    fn link_unit_s(&self, tick_s: f64) -> f64 {
        tick_s
    }

    fn staleness_watch(&self, _: u64, _: MonoTime) -> Option<StalenessWatch> {
        None
    }

    fn input_by<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        _: MonoTime,
        what: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, ProcessError> {
        wait_for(inbox, link, self.timeout, what, wanted).map(Some)
    }

    fn next_input<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        _: MonoTime,
        what: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<T, ProcessError> {
        wait_for(inbox, link, self.timeout, what, wanted)
    }

    fn scheduled_input<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        due: bool,
        what: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, ProcessError> {
        if !due {
            return Ok(None);
        }
        wait_for(inbox, link, self.timeout, what, wanted).map(Some)
    }

    fn gather<T: Sample, R: Receive<T>>(
        &self,
        inboxes: &mut [R],
        newest: &mut [Option<T>],
        link: &mut LauncherLink,
        tick: u64,
        _: MonoTime,
        what: impl Fn(usize) -> String,
    ) -> Result<Option<u64>, ProcessError> {
        for (j, (inbox, slot)) in inboxes.iter_mut().zip(newest.iter_mut()).enumerate() {
            *slot = Some(wait_for(
                inbox,
                link,
                self.timeout,
                || what(j),
                |s| s.stamp().seq == tick,
            )?);
        }
        Ok(Some(tick))
    }
}

impl Clock for Realtime {
    const WAITS_FOR_SCHEDULED_INPUTS: bool = false;

    fn timeout(&self) -> Duration {
        self.timeout
    }

    fn polls(&self) -> bool {
        self.polls
    }

    fn release(
        &self,
        schedule: &Schedule,
        k: u64,
        release: Release,
        lead: &mut WakeLead,
        _: &mut LauncherLink,
    ) -> Result<Released, ProcessError> {
        let due = schedule.release(k);
        let polls = self.polls;
        if release == Release::OnInput && !polls {
            // It sleeps on its input's event instead.
            return Ok(Released {
                at: now(),
                woke_late_ns: None,
            });
        }
        let asked = if polls { lead.wake_at(due) } else { due };
        let mut woke_late_ns = None;
        if now() < asked {
            sleep_until(asked);
            let woke = now();
            woke_late_ns = Some(woke.since(asked));
            if polls {
                lead.woke(asked, woke);
            }
        }
        Ok(Released {
            at: due,
            woke_late_ns,
        })
    }

    fn next_cycle(
        &self,
        schedule: &Schedule,
        k: u64,
        now: MonoTime,
        overrun: Overrun,
    ) -> (u64, u64) {
        match overrun {
            // A late cycle still runs, at once, and counts as a miss when it ends past its
            // deadline.
            Overrun::RunLate => (k + 1, 0),
            Overrun::Skip => schedule.next_after(k, now),
        }
    }

    fn deadline_ns(&self, _: u64, realtime_deadline_ns: u64) -> u64 {
        realtime_deadline_ns
    }

    fn reported_release(&self, clocked: MonoTime, _: MonoTime) -> MonoTime {
        clocked
    }

    fn reported_finish(&self, _: MonoTime, _: u64) -> MonoTime {
        now()
    }

    fn link_time(&self, _: u64, at: MonoTime) -> u64 {
        at.nanos()
    }

    fn link_unit_s(&self, _: f64) -> f64 {
        1e-9
    }

    fn staleness_watch(&self, bound_ns: u64, start: MonoTime) -> Option<StalenessWatch> {
        Some(StalenessWatch::new(bound_ns, start))
    }

    fn input_by<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        deadline: MonoTime,
        _: impl Fn() -> String,
        wanted: impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, ProcessError> {
        if self.polls {
            poll_until(inbox, link, deadline, wanted)
        } else {
            wait_until(inbox, link, deadline, wanted)
        }
    }

    fn next_input<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        link: &mut LauncherLink,
        by: MonoTime,
        what: impl Fn() -> String,
        mut wanted: impl FnMut(&T) -> bool,
    ) -> Result<T, ProcessError> {
        let polled = if self.polls {
            poll_until(inbox, link, by, &mut wanted)?
        } else {
            None
        };
        let first = match polled {
            Some(s) => s,
            // Not there by the time it was due: a wait, looking every poll interval.
            None => wait_for(inbox, link, self.timeout, what, wanted)?,
        };
        // Behind: answer the newest (the older ones are taken and dropped).
        Ok(inbox.latest()?.unwrap_or(first))
    }

    fn scheduled_input<T: Sample>(
        &self,
        inbox: &mut impl Receive<T>,
        _: &mut LauncherLink,
        _: bool,
        _: impl Fn() -> String,
        _: impl FnMut(&T) -> bool,
    ) -> Result<Option<T>, ProcessError> {
        Ok(inbox.latest()?)
    }

    fn gather<T: Sample, R: Receive<T>>(
        &self,
        inboxes: &mut [R],
        newest: &mut [Option<T>],
        link: &mut LauncherLink,
        _: u64,
        deadline: MonoTime,
        _: impl Fn(usize) -> String,
    ) -> Result<Option<u64>, ProcessError> {
        for (inbox, slot) in inboxes.iter_mut().zip(newest.iter_mut()) {
            if let Some(s) = inbox.latest()? {
                *slot = Some(s);
            }
            if slot.is_none() {
                *slot = wait_until(inbox, link, deadline, |_| true)?;
            }
        }
        let Some(target) = newest.iter().flatten().map(|s| s.stamp().seq).max() else {
            return Ok(None);
        };
        for (inbox, slot) in inboxes.iter_mut().zip(newest.iter_mut()) {
            if slot.is_none_or(|s| s.stamp().seq < target)
                && let Some(s) = wait_until(inbox, link, deadline, |s| s.stamp().seq >= target)?
            {
                *slot = Some(s);
            }
        }
        if newest.iter().any(Option::is_none) {
            return Ok(None);
        }
        Ok(Some(target))
    }
}

/// Holds tick `k` until the launcher has recorded up to `k - RECORD_WINDOW`.
fn wait_for_recorder(
    link: &mut LauncherLink,
    k: u64,
    timeout: Duration,
) -> Result<(), ProcessError> {
    if k < RECORD_WINDOW {
        return Ok(());
    }
    let began = now();
    loop {
        if link.recorded()?.is_some_and(|r| r + RECORD_WINDOW >= k) {
            return Ok(());
        }
        if link.stop_requested()? {
            return Err(ProcessError::Stopped);
        }
        if now().since(began) > timeout.as_nanos() as u64 {
            return Err(ProcessError::Timeout {
                what: format!("the launcher's recording of tick {}", k - RECORD_WINDOW),
                seconds: timeout.as_secs_f64(),
            });
        }
        link.wait(Duration::from_millis(10))?;
    }
}

/// Builds a node with `open` and runs it on the clock `args` name: the one place a process
/// turns `--clock` and `--wake` into a [`Clock`]. `open` is told which subscribers can sleep
/// until a sample comes ([`Waking`]).
pub fn launch<N: ProcessNode>(
    args: &ProcessArgs,
    scenario: &Scenario,
    ipc: &RunIpc,
    open: impl FnOnce(&RunIpc, Waking) -> Result<N, ProcessError>,
) -> Result<(), ProcessError> {
    let timeout = args.timeout()?;
    match args.clock {
        ClockArg::Lockstep => {
            let mut node = open(
                ipc,
                Waking {
                    scheduled: Lockstep::WAITS_FOR_SCHEDULED_INPUTS,
                    states: true,
                    commands: true,
                },
            )?;
            run(args, scenario, ipc, &mut node, Lockstep { timeout })
        }
        ClockArg::Realtime => {
            let mut node = open(ipc, args.wake.waking())?;
            let clock = Realtime {
                timeout,
                polls: args.wake.polls(&node.spec()),
            };
            run(args, scenario, ipc, &mut node, clock)
        }
    }
}

/// Runs `node` to the end of the run on `clock`: opens its statistics and its link to the
/// launcher on `ipc`, applies the real-time setup, waits for the start, then runs its cycles,
/// accounting for each; a stop from the launcher ends the loop early, and either way the final
/// statistics go out.
pub fn run<N: ProcessNode, C: Clock>(
    args: &ProcessArgs,
    scenario: &Scenario,
    ipc: &RunIpc,
    node: &mut N,
    clock: C,
) -> Result<(), ProcessError> {
    let spec = node.spec();
    let mut stats = ipc.publisher(Topic::loop_stats(spec.kind, spec.instance), false)?;
    let mut link = LauncherLink::open(ipc, spec.kind, spec.instance)?;
    apply_realtime_setup(args, spec.process, spec.kind, &scenario.realtime);
    let start = link.ready_and_wait_for_start(clock.timeout(), args.join_at())?;
    let period_ns = SimTime::from_secs(spec.period_s).nanos();
    let schedule = Schedule { start, period_ns };
    node.started(&clock, start);
    let deadline_ns = clock.deadline_ns(period_ns, spec.realtime_deadline_ns);
    let mut account = LoopAccount::new(spec.kind, spec.instance, period_ns, deadline_ns);
    let mut lead = WakeLead::new(LeadBounds::for_period(period_ns));
    let stats_every = heartbeat_every(spec.period_s);
    let outcome = (|| -> Result<(), ProcessError> {
        let mut k = match args.join_at_ns {
            Some(_) => node.join_cycle(&schedule, now()),
            None => 0,
        };
        let mut sim_time = SimTime::ZERO;
        while k < spec.cycles {
            let polled_before = polling_ns();
            let released = clock.release(&schedule, k, spec.release, &mut lead, &mut link)?;
            if clock.polls() {
                match spec.release {
                    // A clocked node meets its release to the microsecond.
                    Release::Clocked { .. } => spin_until(released.at, || node.warm()),
                    // An input-released one is handed its cycle once its input is there, or
                    // at its deadline, when the cycle's own wait takes over. An input already
                    // overdue (its producer is catching up after a stall) is polled for a
                    // deadline from now: it is coming within microseconds.
                    Release::OnInput => {
                        let until = released.at.max(now()).plus(deadline_ns);
                        poll_until_ready(&mut link, until, || {
                            let there = node.input_queued()?;
                            if !there {
                                node.warm();
                            }
                            Ok(there)
                        })?
                    }
                }
            }
            let cycle = node.cycle(CycleContext {
                clock: &clock,
                link: &mut link,
                account: &mut account,
                cycle: k,
                release: released.at,
            })?;
            let ran = match cycle {
                Cycle::Ran { cycle, times } => {
                    account.record(&times);
                    account.record_wait(released.woke_late_ns, polling_ns() - polled_before);
                    account.note_allocations(crate::alloc_count::counts());
                    // From its steady state on, iceoryx2's per-sample control block (and any
                    // other small block) comes from the fixed pool, not the system heap. Not
                    // before: what the first cycles build and keep (the MPC's QP, about 3300
                    // small blocks for nine aircraft) stays on the heap, and the pool's blocks
                    // go round.
                    if account.cycles() == STEADY_STATE_AFTER {
                        crate::alloc_count::serve_small_blocks_from_pool();
                    }
                    sim_time = times.sim_time;
                    cycle
                }
                // Nothing on a skipped cycle's path may have looked at the launcher.
                Cycle::Skipped if link.stop_requested()? => return Err(ProcessError::Stopped),
                Cycle::Skipped => k,
            };
            if (ran + 1).is_multiple_of(stats_every) {
                node.note_traffic(&mut account);
                publish_stats(&mut stats, &mut account, sim_time, false)?;
            }
            k = match spec.release {
                Release::OnInput => ran + 1,
                Release::Clocked { overrun, .. } => {
                    let (next, skipped) = clock.next_cycle(&schedule, ran, now(), overrun);
                    account.skipped(skipped);
                    next
                }
            };
        }
        Ok(())
    })();
    let end = SimTime::from_secs(account.cycles() as f64 * spec.period_s);
    finish(outcome, &mut link, || {
        node.note_traffic(&mut account);
        publish_stats(&mut stats, &mut account, end, true)?;
        node.finished();
        Ok(())
    })
}
