//! What every process of the stack does the same way: its command line, loading the scenario
//! with the launcher's overrides, the ready/start/done handshake with the launcher, waiting for an
//! input while watching for a stop, and reading CLOCK_MONOTONIC.

pub use crate::clock::{now, sleep_until};
use crate::ipc::{Checked, Outbox, RunIpc};
use crate::transport::{Receive, TransportError};
use nix::sys::mman::{MlockAllFlags, mlockall};
use shared::formation::Architecture;
use shared::loop_stats::LoopAccount;
use shared::samples::{
    ControlCode, ControlSample, LoopKind, LoopStatsSample, ProcessState, Stamp, StatusSample,
};
use shared::scenario::{MpcMode, RealtimeSpec, Scenario};
use shared::schedule::{ACTUATOR_WINDOW_DIVISOR, Timeline};
use shared::shipped::{self, LoadError};
use shared::time::{MonoTime, SimTime};
use shared::topic::{Sample, Topic};
use std::time::Duration;
use thiserror::Error;

/// The command line every process takes (the launcher passes the same to all).
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// A shipped scenario's name or a scenario file.
    #[arg(long)]
    pub scenario: String,
    /// The run's namespace (the launcher makes a unique one per run).
    #[arg(long)]
    pub namespace: String,
    /// Override the scenario's MPC mode.
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Override the scenario's formation architecture.
    #[arg(long, value_enum)]
    pub architecture: Option<ArchitectureArg>,
    /// Simulated seconds to fly (default: the scenario's duration).
    #[arg(long)]
    pub duration: Option<f64>,
    /// How time advances.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub clock: ClockArg,
    /// Seconds to wait for the launcher or an input before giving up.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// What wakes a realtime loop on the 200 Hz path: `poll`, a timed sleep until just before
    /// its release or input is due and a poll from there (the sim and the autopilots);
    /// `sim-polls`, the sim so and the autopilots on their state's event; `event`, both on
    /// events.
    #[arg(long, value_enum, default_value = "event")]
    pub wake: crate::executor::WakeBy,
    /// Real-time setup: SCHED_FIFO at `--priority`, mlockall, a pre-faulted stack. Without the
    /// privilege the process warns once and goes on.
    #[arg(long)]
    pub rt: bool,
    /// SCHED_FIFO priority with `--rt` (1..=99; default: the scenario's [realtime] priority for
    /// this kind of process).
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    pub priority: Option<i32>,
    /// Pin the process to this CPU (default: the scenario's [realtime] pin, if any).
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Without `--rt`: run in SCHED_IDLE, on a CPU only when it would otherwise idle (needs no
    /// privilege). The launcher runs the MPC so, so that its long solves never delay a 200 Hz
    /// loop's wake-up (`--rt` orders them with priorities instead).
    #[arg(long, conflicts_with = "rt")]
    pub sched_idle: bool,
    /// Rejoin a run already flying, whose first release was at this CLOCK_MONOTONIC time (ns):
    /// how the launcher restarts a process that died. The process announces Ready and goes on at
    /// the run's current release without waiting for a start.
    #[arg(long)]
    pub join_at_ns: Option<u64>,
    /// Realtime: how long after the states' publication an autopilot's command may reach the
    /// sim and still be flown over that period (us): the autopilot's deadline, and how long the
    /// sim waits for it. Default a fifth of the period (one host); a run over several hosts
    /// gives the network its time here.
    #[arg(long)]
    pub actuator_window_us: Option<u64>,
}

impl ProcessArgs {
    /// The actuator window of `timeline` (ns): `--actuator-window-us`, or a fifth of the period.
    pub fn actuator_window_ns(&self, timeline: &Timeline) -> Result<u64, ProcessError> {
        match self.actuator_window_us {
            None => Ok(timeline.period_ns() / ACTUATOR_WINDOW_DIVISOR),
            Some(us) if us > 0 && us.saturating_mul(1000) < timeline.period_ns() => Ok(us * 1000),
            Some(us) => Err(ProcessError::Argument(format!(
                "--actuator-window-us {us}: must be above 0 and below the period ({} us)",
                timeline.period_ns() / 1000
            ))),
        }
    }
}

/// How often every process publishes its loop statistics, which are also its heartbeat: the
/// launcher takes a process whose statistics stop for [`HANG_AFTER_S`] as hung.
pub const HEARTBEAT_PERIOD_S: f64 = 0.1;

/// Seconds without a heartbeat after which the launcher treats a process as hung (ten
/// heartbeats missed: longer than any MPC cycle seen here, shorter than the 1.28 s of states a
/// subscriber's queue holds).
pub const HANG_AFTER_S: f64 = 1.0;

/// Cycles between two heartbeats of a loop with period `period_s`.
pub fn heartbeat_every(period_s: f64) -> u64 {
    (HEARTBEAT_PERIOD_S / period_s).round().max(1.0) as u64
}

/// `--mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// One QP for all aircraft.
    Centralized,
    /// One QP per aircraft.
    Decentralized,
}

/// `--architecture`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ArchitectureArg {
    /// Wingmen keep slots on the leader.
    LeaderFollower,
    /// Every aircraft keeps a slot on a virtual point.
    VirtualStructure,
}

/// `--clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// The sim is the clock master; the run goes as fast as the processes compute.
    Lockstep,
    /// Fixed-rate loops on CLOCK_MONOTONIC.
    Realtime,
}

impl ModeArg {
    /// The scenario's value.
    pub fn mode(self) -> MpcMode {
        match self {
            Self::Centralized => MpcMode::Centralized,
            Self::Decentralized => MpcMode::Decentralized,
        }
    }
}

impl ArchitectureArg {
    /// The scenario's value.
    pub fn architecture(self) -> Architecture {
        match self {
            Self::LeaderFollower => Architecture::LeaderFollower,
            Self::VirtualStructure => Architecture::VirtualStructure,
        }
    }
}

/// `--mode` and `--architecture` over the scenario's own (the launcher and every process apply
/// the same).
pub fn apply_overrides(
    scenario: &mut Scenario,
    mode: Option<ModeArg>,
    architecture: Option<ArchitectureArg>,
) {
    if let Some(m) = mode {
        scenario.mpc.mode = m.mode();
    }
    if let Some(a) = architecture {
        scenario.formation.architecture = a.architecture();
    }
}

/// The command-line spelling of a value of `--clock`, `--mode` or `--architecture`.
pub fn arg_name(value: impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .map_or_else(String::new, |v| v.get_name().to_string())
}

/// Why a process could not run.
#[derive(Debug, Error)]
pub enum ProcessError {
    /// The scenario did not load.
    #[error(transparent)]
    Scenario(#[from] LoadError),
    /// A bad argument.
    #[error("{0}")]
    Argument(String),
    /// The transport failed.
    #[error(transparent)]
    Ipc(#[from] TransportError),
    /// The launcher or an input did not come in time.
    #[error("timed out after {seconds} s waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// How long.
        seconds: f64,
    },
    /// The launcher asked to stop.
    #[error("stopped by the launcher")]
    Stopped,
    /// The law itself (plant, autopilot or MPC) failed.
    #[error("{what}: {source}")]
    Failed {
        /// What was being done.
        what: String,
        /// The law's error.
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

impl ProcessError {
    /// A map from a law's error to [`ProcessError::Failed`], saying what was being done.
    pub fn failed<E: std::error::Error + Send + Sync + 'static>(
        what: impl Into<String>,
    ) -> impl FnOnce(E) -> ProcessError {
        let what = what.into();
        move |e| ProcessError::Failed {
            what,
            source: Box::new(e),
        }
    }
}

impl ProcessArgs {
    /// The first release of the run this process rejoins (`--join-at-ns`), if it does.
    pub fn join_at(&self) -> Option<MonoTime> {
        self.join_at_ns.map(MonoTime::from_nanos)
    }

    /// The scenario with the overrides applied.
    pub fn load_scenario(&self) -> Result<Scenario, ProcessError> {
        let mut scenario = shipped::load(&self.scenario)?;
        apply_overrides(&mut scenario, self.mode, self.architecture);
        Ok(scenario)
    }

    /// The simulated seconds to fly.
    pub fn duration_s(&self, scenario: &Scenario) -> Result<f64, ProcessError> {
        let d = self.duration.unwrap_or(scenario.duration_s);
        if d.is_finite() && d > 0.0 {
            Ok(d)
        } else {
            Err(ProcessError::Argument(format!(
                "--duration must be a positive number of seconds, got {d}"
            )))
        }
    }

    /// `--timeout` as a duration.
    pub fn timeout(&self) -> Result<Duration, ProcessError> {
        if self.timeout.is_finite() && self.timeout > 0.0 {
            Ok(Duration::from_secs_f64(self.timeout))
        } else {
            Err(ProcessError::Argument(format!(
                "--timeout must be a positive number of seconds, got {}",
                self.timeout
            )))
        }
    }
}

/// A process's link to the launcher: its status outbox and the control inbox.
pub struct LauncherLink {
    status: Outbox<StatusSample>,
    control: Checked<ControlSample>,
    kind: LoopKind,
    instance: u32,
    stop: bool,
    recorded: Option<u64>,
    timeout: Duration,
}

impl std::fmt::Debug for LauncherLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LauncherLink")
            .field("kind", &self.kind)
            .field("instance", &self.instance)
            .finish()
    }
}

impl LauncherLink {
    /// Opens the status and control ports of process `kind` number `instance`.
    pub fn open(ipc: &RunIpc, kind: LoopKind, instance: u32) -> Result<Self, ProcessError> {
        Ok(Self {
            status: ipc.publisher(Topic::status(kind, instance), true)?,
            control: ipc.subscriber(Topic::control(), true)?,
            kind,
            instance,
            stop: false,
            recorded: None,
            timeout: Duration::from_secs(30),
        })
    }

    /// Tells the launcher `state`.
    pub fn announce(&mut self, state: ProcessState) -> Result<(), ProcessError> {
        let sample = StatusSample {
            stamp: untraced_stamp(self.status.published(), SimTime::ZERO),
            kind: self.kind as u32,
            instance: self.instance,
            state: state as u32,
            pid: std::process::id(),
        };
        self.status.publish(sample)?;
        Ok(())
    }

    /// Reads the launcher's commands so far; returns the start time if a start came.
    fn poll(&mut self) -> Result<Option<u64>, ProcessError> {
        let mut start = None;
        while let Some(c) = self.control.take()? {
            match c.code() {
                Ok(ControlCode::Start) => start = Some(c.value),
                Ok(ControlCode::Stop) => self.stop = true,
                Ok(ControlCode::Recorded) => {
                    self.recorded = Some(self.recorded.map_or(c.value, |r| r.max(c.value)));
                }
                Err(_) => {}
            }
        }
        Ok(start)
    }

    /// Announces Ready, then waits for the launcher's Start; returns its first release time.
    /// With `join_at` (a restart into a run already flying) it returns that at once.
    pub fn ready_and_wait_for_start(
        &mut self,
        timeout: Duration,
        join_at: Option<MonoTime>,
    ) -> Result<MonoTime, ProcessError> {
        self.timeout = timeout;
        self.announce(ProcessState::Ready)?;
        if let Some(start) = join_at {
            return Ok(start);
        }
        let began = now();
        loop {
            if let Some(start) = self.poll()? {
                return Ok(MonoTime::from_nanos(start));
            }
            if self.stop {
                return Err(ProcessError::Stopped);
            }
            if now().since(began) > timeout.as_nanos() as u64 {
                return Err(ProcessError::Timeout {
                    what: "the launcher's start (for processes started by hand, run \
                           `formation run SCENARIO --attach NAMESPACE` with this namespace)"
                        .into(),
                    seconds: timeout.as_secs_f64(),
                });
            }
            self.control.wait(Duration::from_millis(20))?;
        }
    }

    /// After Done: keeps this process's ports open until the launcher's stop (sent once every
    /// process is done), so that no process leaves while another's loop still runs (a leaving
    /// port makes its peers' iceoryx2 ports reconnect, which allocates). Gives up after the
    /// process's timeout, when the launcher is gone.
    fn wait_for_release(&mut self) -> Result<(), ProcessError> {
        let began = now();
        while !self.stop_requested()? && now().since(began) < self.timeout.as_nanos() as u64 {
            self.control.wait(Duration::from_millis(20))?;
        }
        Ok(())
    }

    /// True once the launcher has asked to stop.
    pub fn stop_requested(&mut self) -> Result<bool, ProcessError> {
        self.poll()?;
        Ok(self.stop)
    }

    /// The last tick the launcher says it has recorded (lockstep flow control).
    pub fn recorded(&mut self) -> Result<Option<u64>, ProcessError> {
        self.poll()?;
        Ok(self.recorded)
    }

    /// Sleeps until the launcher sends something or `timeout` passes.
    pub fn wait(&mut self, timeout: Duration) -> Result<(), ProcessError> {
        self.control.wait(timeout)?;
        Ok(())
    }
}

/// Waits until `inbox` yields a sample that `wanted` accepts, taking (and dropping) the samples
/// before it; gives up on a stop from the launcher or after `timeout`.
pub fn wait_for<T: Sample>(
    inbox: &mut impl Receive<T>,
    link: &mut LauncherLink,
    timeout: Duration,
    what: impl Fn() -> String,
    wanted: impl FnMut(&T) -> bool,
) -> Result<T, ProcessError> {
    let deadline = now().plus(timeout.as_nanos() as u64);
    wait_until(inbox, link, deadline, wanted)?.ok_or_else(|| ProcessError::Timeout {
        what: what(),
        seconds: timeout.as_secs_f64(),
    })
}

/// `error` and its sources in one line, each told once: `error: its source: that one's source`.
/// A source whose text the line already holds (an error whose message prints its source) is not
/// repeated.
///
/// ```
/// #[derive(Debug, thiserror::Error)]
/// #[error("reading the scenario")]
/// struct Outer(#[source] std::io::Error);
/// let e = Outer(std::io::Error::other("disk on fire"));
/// assert_eq!(runtime::process::error_line(&e), "reading the scenario: disk on fire");
/// ```
pub fn error_line(error: &(dyn std::error::Error + 'static)) -> String {
    let mut line = error.to_string();
    let mut source = error.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        source = s.source();
    }
    line
}

/// The exit status of a process that ended with `result`, printing one line for an error:
/// 2 for a user's mistake (bad argument or scenario), 1 for a failure, 0 for a clean end or a
/// stop the launcher asked for.
pub fn exit_code(process: &str, result: Result<(), ProcessError>) -> std::process::ExitCode {
    match result {
        Ok(()) | Err(ProcessError::Stopped) => std::process::ExitCode::SUCCESS,
        Err(e @ (ProcessError::Argument(_) | ProcessError::Scenario(_))) => {
            eprintln!("{process}: {}", error_line(&e));
            std::process::ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("{process}: {}", error_line(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Sets the name `ps` and `top` show for this process (Linux's 15-character comm).
pub fn set_process_name(name: &str) {
    let bytes: Vec<u8> = name.bytes().filter(|&b| b != 0).take(15).collect();
    if let Ok(name) = std::ffi::CString::new(bytes) {
        // A name the kernel refuses leaves the executable's own: nothing to report.
        let _ = nix::sys::prctl::set_name(&name);
    }
}

/// Waits until `inbox` yields a sample that `wanted` accepts or CLOCK_MONOTONIC reaches
/// `deadline`; `None` at the deadline. A stop from the launcher ends the wait with
/// [`ProcessError::Stopped`].
pub fn wait_until<T: Sample>(
    inbox: &mut impl Receive<T>,
    link: &mut LauncherLink,
    deadline: MonoTime,
    mut wanted: impl FnMut(&T) -> bool,
) -> Result<Option<T>, ProcessError> {
    loop {
        if let Some(s) = inbox.take_wanted(&mut wanted)? {
            return Ok(Some(s));
        }
        if link.stop_requested()? {
            return Err(ProcessError::Stopped);
        }
        let now = now();
        if now >= deadline {
            return Ok(None);
        }
        inbox.wait(Duration::from_nanos(deadline.since(now).min(10_000_000)))?;
    }
}

/// Bytes of stack touched up front with `--rt`, so that the loop never page-faults on it.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

#[inline(never)]
fn prefault_stack() {
    let mut block = [0u8; PREFAULT_STACK_BYTES];
    // Touch every page; black_box keeps the writes.
    for i in (0..PREFAULT_STACK_BYTES).step_by(4096) {
        block[i] = 1;
    }
    std::hint::black_box(&block);
}

/// Applies `--rt`, `--sched-idle` and `--cpu` to this process: SCHED_FIFO, mlockall and a
/// pre-faulted stack, or SCHED_IDLE; CPU pinning; and always a 1 ns timer slack (Linux lets a normal
/// thread's sleep overshoot by 50 us by default). What the process may not do it warns about,
/// once, on stderr, and goes on.
pub fn apply_realtime_setup(
    args: &ProcessArgs,
    process: &str,
    kind: LoopKind,
    defaults: &RealtimeSpec,
) {
    let priority = args.priority.unwrap_or(defaults.priorities.of(kind));
    let cpu = args.cpu.or(defaults.pin.map(|p| p.of(kind)));
    let mut refused: Vec<String> = Vec::new();
    if let Err(e) = nix::sys::prctl::set_timerslack(1) {
        refused.push(format!("timer slack ({e})"));
    }
    if args.sched_idle
        && let Err(e) = set_scheduler(Policy::Idle)
    {
        refused.push(format!("SCHED_IDLE ({e})"));
    }
    if args.rt {
        if let Err(e) = set_scheduler(Policy::Fifo(priority)) {
            refused.push(format!("SCHED_FIFO {priority} ({e})"));
        }
        if let Err(e) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            refused.push(format!("mlockall ({e})"));
        }
        prefault_stack();
    }
    if let Some(cpu) = cpu
        && !core_affinity::set_for_current(core_affinity::CoreId { id: cpu })
    {
        refused.push(format!("pinning to CPU {cpu}"));
    }
    if !refused.is_empty() {
        eprintln!(
            "{process}: warning: real-time setup refused, running without: {}",
            refused.join(", ")
        );
    }
}

/// A scheduling policy (Linux applies it to the calling thread).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    /// SCHED_IDLE: runs only when nothing else wants the CPU.
    Idle,
    /// SCHED_FIFO at this priority (1 to 99).
    Fifo(i32),
}

/// Sets the calling thread's scheduling policy (a single-threaded process's). nix has no
/// `sched_setscheduler`, so this is the runtime's one direct libc call.
pub fn set_scheduler(policy: Policy) -> std::io::Result<()> {
    let (class, priority) = match policy {
        Policy::Idle => (libc::SCHED_IDLE, 0),
        Policy::Fifo(p) => (libc::SCHED_FIFO, p),
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads the sched_param we own; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, class, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// How many CPUs this process may be pinned to (numbered from 0).
pub fn pinnable_cpus() -> usize {
    core_affinity::get_core_ids().map_or(0, |ids| ids.len())
}

/// Asks the kernel to keep every CPU out of deep idle states while the returned file is open
/// (`/dev/cpu_dma_latency` set to 0 us, as cyclictest does): on this kind of virtual machine a
/// wake-up from idle costs about 100 us. Needs root.
pub fn hold_cpus_awake() -> std::io::Result<std::fs::File> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    f.write_all(&0i32.to_ne_bytes())?;
    Ok(f)
}

/// Publishes `account`'s statistics, about simulated time `sim_time` (`is_final` at exit).
pub fn publish_stats(
    stats: &mut Outbox<LoopStatsSample>,
    account: &mut LoopAccount,
    sim_time: SimTime,
    is_final: bool,
) -> Result<(), ProcessError> {
    let stamp = untraced_stamp(stats.published(), sim_time);
    stats.publish(account.sample(stamp, is_final))?;
    Ok(())
}

/// A stamp published now, about `sim_time`, computed from no input (control, status and
/// statistics samples).
pub fn untraced_stamp(seq: u64, sim_time: SimTime) -> Stamp {
    traced_stamp(seq, sim_time, Stamp::NO_SOURCE, MonoTime::ZERO)
}

/// A stamp for a sample published now about `sim_time`, numbered `seq`, computed from the
/// input numbered `source_seq` that was published at `source_published`.
pub fn traced_stamp(
    seq: u64,
    sim_time: SimTime,
    source_seq: u64,
    source_published: MonoTime,
) -> Stamp {
    Stamp {
        seq,
        sim_time,
        published: now(),
        source_seq,
        source_published,
        // Set by the transport.
        epoch: MonoTime::ZERO,
    }
}

/// Ends a process loop that finished with `outcome`: after a clean end or a stop, `publish_final`
/// sends the final statistics, the launcher hears Done, and the process stays until the launcher
/// releases it; after an error it hears Failed. The outcome is passed on.
pub fn finish(
    outcome: Result<(), ProcessError>,
    link: &mut LauncherLink,
    publish_final: impl FnOnce() -> Result<(), ProcessError>,
) -> Result<(), ProcessError> {
    match outcome {
        Ok(()) | Err(ProcessError::Stopped) => {
            publish_final()?;
            link.announce(ProcessState::Done)?;
            link.wait_for_release()?;
            outcome
        }
        Err(e) => {
            let _ = link.announce(ProcessState::Failed);
            Err(e)
        }
    }
}
