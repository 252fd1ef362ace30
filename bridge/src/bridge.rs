//! The bridge: one per host, it carries the samples that cross hosts between the host's own
//! iceoryx2 run and zenoh. Out, it takes every sample of the topics this host is the source of
//! and puts its bytes on the topic's key; in, it takes every sample on the keys of the topics
//! this host needs, checks it as any subscriber checks one ([`Receipts`]: the sample's exact
//! size, finite, its topic's aircraft, the sequence moving forward within its epoch) and
//! publishes it locally with its stamp as sent. Whatever fails a check is dropped and counted,
//! never flown.
//!
//! Routes: the world host sends every aircraft's state and the launcher's control, and takes
//! what the aircraft hosts send; an aircraft host sends its aircraft's commands, guidance,
//! plans, MPC cycles, statuses and heartbeats, and takes every state, the control and the
//! other aircraft's plans.
//!
//! zenoh runs in peer mode with explicit endpoints and no scouting; every put is reliable, at
//! real-time priority and express (not batched); in lockstep a put waits while the link cannot
//! take it, in realtime the sample is dropped instead (a host cut off must not stall the rest).

use runtime::ipc::{Checked, Outbox, RunIpc};
use runtime::transport::{Receipts, TransportError};
use shared::MonoTime;
use shared::samples::{
    ActuatorSample, ControlCode, ControlSample, GuidanceSample, LoopKind, LoopStatsSample,
    MpcCycleSample, PredictedPathSample, StatusSample,
};
use shared::topic::{Sample, Topic};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

/// Why the bridge failed.
#[derive(Debug, Error)]
pub enum BridgeError {
    /// zenoh refused the configuration or the session.
    #[error("zenoh: {what}: {source}")]
    Zenoh {
        /// What was being done.
        what: String,
        /// zenoh's error.
        #[source]
        source: zenoh::Error,
    },
    /// The local transport failed.
    #[error(transparent)]
    Local(#[from] TransportError),
    /// The plan could not be read.
    #[error("{0}")]
    Plan(String),
    /// A bad command-line value.
    #[error("{0}")]
    Argument(String),
    /// Told to stop before every peer was there.
    #[error("stopped while waiting for the other hosts")]
    Stopped,
    /// Peers did not answer in time.
    #[error("no word from host(s) {missing} within {waited_s} s")]
    PeersSilent {
        /// The hosts not heard from.
        missing: String,
        /// How long the bridge waited (s).
        waited_s: f64,
    },
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> BridgeError {
    let what = what.into();
    move |source| BridgeError::Zenoh { what, source }
}

/// Which part of the run a host carries.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HostRole {
    /// The sim and the launcher.
    World,
    /// These aircraft's autopilots and MPCs.
    Aircraft(Vec<u32>),
}

/// What one host's bridge is.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The run's key prefix (a run's own, so that two runs never meet).
    pub run: String,
    /// This host's name.
    pub host: String,
    /// What it carries.
    pub role: HostRole,
    /// Aircraft in the run.
    pub vehicles: usize,
    /// The endpoints its zenoh listens on (`tcp/10.77.0.1:7447`).
    pub listen: Vec<String>,
    /// The other hosts' endpoints it connects to.
    pub connect: Vec<String>,
    /// The other hosts, by name: the bridge is ready once it has heard from each.
    pub peers: Vec<String>,
    /// A put waits while the link cannot take it (lockstep, where every sample is waited for);
    /// otherwise a sample that cannot go now is dropped (realtime: the next one is newer, and a
    /// blocked put would stall the bridge while a link is down).
    pub block: bool,
    /// The world host's: the run's plan (what each host starts, as JSON), handed to every
    /// peer in its hellos until the peer says it has it.
    pub plan: Option<String>,
    /// Whether the hosts share one CLOCK_MONOTONIC (namespaces of one machine) or each has its
    /// own (machines): then every monotonic time in a sample that comes in (its stamp's
    /// publish times, a start's release time, a heartbeat's fail-safe times) is moved onto this
    /// host's clock by the offset
    /// the hellos' round trips measure to its sender.
    pub clocks: Clocks,
    /// The world host's name: the sender of the states and the control.
    pub world: String,
    /// The host of each aircraft (index: aircraft): the sender of its samples.
    pub aircraft_hosts: Vec<String>,
    /// An aircraft host's: wait for the world's plan before saying ready
    /// ([`BridgeEvent::Plan`]), and take the world's `block` with it (lockstep or realtime is
    /// the world's choice).
    pub fetch_plan: bool,
}

/// Whether the hosts of a run share a clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clocks {
    /// One CLOCK_MONOTONIC for every host (namespaces of one machine).
    Shared,
    /// Each host its own (separate machines): times are moved across by measured offsets.
    #[default]
    Own,
}

/// What a bridge tells whoever runs it.
#[derive(Debug, Clone, PartialEq)]
pub enum BridgeEvent {
    /// Every peer has said hello (with clocks of their own, and has an offset measured; and,
    /// fetching, the plan has come): samples flow.
    Ready,
    /// The world's plan, as it sent it (comes before `Ready`).
    Plan(String),
    /// A peer host has finished: its processes ended, with this exit code (0: all well), and
    /// its bridge's counts then.
    PeerFinished {
        /// The host.
        host: String,
        /// Its exit code.
        code: i32,
        /// What its bridge had carried.
        stats: Option<BridgeStats>,
    },
}

/// What whoever runs a bridge tells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BridgeCommand {
    /// This host's processes have ended with this exit code: say so to the peers for
    /// [`FINISHED_HELLOS`] hellos, then stop.
    Finished(i32),
}

/// How many hellos a finished host says before its bridge stops (a second at [`HELLO_EVERY`]).
pub const FINISHED_HELLOS: u32 = 10;

/// One peer's clock as the hellos' round trips measure it (each hello echoes the last one heard
/// from every peer, with how long it was held): the hosts need not share a clock.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PeerClock {
    /// The peer.
    pub host: String,
    /// Round trips measured.
    pub round_trips: u64,
    /// The shortest, mean and longest round trip (us).
    pub rtt_min_us: f64,
    /// See `rtt_min_us`.
    pub rtt_mean_us: f64,
    /// See `rtt_min_us`.
    pub rtt_max_us: f64,
    /// The peer's clock minus this host's (us), from the round trip with the shortest time
    /// (NTP's estimate: the error is at most half that round trip).
    pub offset_us: f64,
}

impl PeerClock {
    fn note(&mut self, rtt_ns: u64, offset_ns: i64) {
        let rtt_us = rtt_ns as f64 / 1e3;
        if self.round_trips == 0 || rtt_us < self.rtt_min_us {
            self.rtt_min_us = rtt_us;
            self.offset_us = offset_ns as f64 / 1e3;
        }
        self.rtt_max_us = self.rtt_max_us.max(rtt_us);
        self.rtt_mean_us =
            (self.rtt_mean_us * self.round_trips as f64 + rtt_us) / (self.round_trips + 1) as f64;
        self.round_trips += 1;
    }
}

/// A hello, as JSON: who says it and when (its monotonic clock), the last hello it heard from
/// each peer (for round trips), whether it has the plan, and once finished its exit code and
/// counts. What a peer sends is not trusted: a hello that does not read is a bare hello.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Hello {
    t_ns: u64,
    #[serde(default)]
    echoes: Vec<Echo>,
    #[serde(default)]
    has_plan: bool,
    #[serde(default)]
    plan: Option<String>,
    #[serde(default)]
    block: Option<bool>,
    #[serde(default)]
    finished: Option<i32>,
    #[serde(default)]
    stats: Option<BridgeStats>,
}

/// The last hello heard from `host`: its time on the peer's clock, and how long ago (ns).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Echo {
    host: String,
    t_ns: u64,
    hold_ns: u64,
}

/// What this bridge knows of one peer.
#[derive(Debug, Clone, Default)]
struct Peer {
    heard: bool,
    /// The peer's clock minus this host's (ns), once a round trip has measured it.
    offset_ns: Option<i64>,
    has_plan: bool,
    finished: bool,
    /// Its last hello: its time, and when it came (this host's clock).
    last: Option<(u64, u64)>,
    clock: PeerClock,
}

/// What one direction of a bridge carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Traffic {
    /// Samples.
    pub samples: u64,
    /// Their bytes (payload only).
    pub bytes: u64,
}

/// What a bridge did.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct BridgeStats {
    /// Put on zenoh.
    pub sent: Traffic,
    /// Taken from zenoh and published locally.
    pub received: Traffic,
    /// Taken from zenoh and dropped: not one sample's size, or failing the receipt checks
    /// (garbage or forged samples on the run's keys).
    pub dropped_invalid: u64,
    /// Sequence numbers skipped between two samples taken (lost on the way).
    pub lost: u64,
    /// Each peer's clock, from the hellos' round trips.
    #[serde(default)]
    pub peers: Vec<PeerClock>,
}

/// The zenoh key of `topic` in run `run`.
pub fn key_of<T: Sample>(run: &str, topic: Topic<T>) -> String {
    format!("fm/{run}/{}", topic.service_name())
}

/// The key a host's bridge says hello on (and every bridge listens to, `*` for the host).
fn hello_key(run: &str, host: &str) -> String {
    format!("fm/{run}/hello/{host}")
}

/// One topic to carry out, before its ends are open: its zenoh key (its publisher is declared
/// once the bridge knows whether puts block, and moves to the outbound thread; the local
/// subscriber may not move, so it is opened there).
trait OutRoute: Send {
    /// The zenoh key.
    fn key(&self) -> &str;
    /// Opens the local subscriber on the calling thread; a `hot` one can sleep on its event.
    fn open(
        self: Box<Self>,
        ipc: &RunIpc,
        hot: bool,
        remote: zenoh::pubsub::Publisher<'static>,
    ) -> Result<Box<dyn Out>, BridgeError>;
}

/// One topic carried out: the local subscriber and its zenoh publisher.
trait Out {
    /// Puts every sample queued locally on zenoh; returns how many.
    fn pump(&mut self, stats: &mut Traffic) -> Result<usize, BridgeError>;
    /// Sleeps until a sample may have come, at most `timeout`.
    fn wait(&mut self, timeout: Duration) -> Result<(), BridgeError>;
}

struct OutRecipe<T: Sample> {
    topic: Topic<T>,
    key: String,
}

impl<T: Sample> OutRoute for OutRecipe<T> {
    fn key(&self) -> &str {
        &self.key
    }

    fn open(
        self: Box<Self>,
        ipc: &RunIpc,
        hot: bool,
        remote: zenoh::pubsub::Publisher<'static>,
    ) -> Result<Box<dyn Out>, BridgeError> {
        Ok(Box::new(OutTopic {
            local: ipc.subscriber(self.topic, hot)?,
            remote,
        }))
    }
}

struct OutTopic<T: Sample> {
    local: Checked<T>,
    remote: zenoh::pubsub::Publisher<'static>,
}

impl<T: Sample> Out for OutTopic<T> {
    fn pump(&mut self, stats: &mut Traffic) -> Result<usize, BridgeError> {
        let mut n = 0;
        while let Some(s) = self.local.take()? {
            let bytes = s.as_bytes();
            self.remote
                .put(bytes.to_vec())
                .wait()
                .map_err(zerr(format!("put on {}", self.remote.key_expr())))?;
            stats.samples += 1;
            stats.bytes += bytes.len() as u64;
            n += 1;
        }
        Ok(n)
    }

    fn wait(&mut self, timeout: Duration) -> Result<(), BridgeError> {
        self.local
            .wait(timeout)
            .map(|_| ())
            .map_err(BridgeError::from)
    }
}

/// One topic carried in: the checks and the local publisher.
trait In {
    /// Checks `bytes` and publishes the sample locally, its times moved by `-offset_ns` onto
    /// this host's clock; false if it was dropped.
    fn deliver(&mut self, bytes: &[u8], offset_ns: i64) -> Result<bool, BridgeError>;
    /// Sequence numbers skipped.
    fn lost(&self) -> u64;
    /// The peer that sends it (index into the peers), if known.
    fn from(&self) -> Option<usize>;
}

struct InTopic<T: Sample> {
    receipts: Receipts,
    local: Outbox<T>,
    from: Option<usize>,
    shift: fn(&mut T, i64),
}

/// `t` on a clock `by` ns behind (a zero time stays zero: it means none).
fn shifted(t: MonoTime, by: i64) -> MonoTime {
    if t == MonoTime::ZERO || by == 0 {
        t
    } else {
        // The time comes from a peer: any value, never a panic.
        let moved = (i128::from(t.nanos()) - i128::from(by)).clamp(1, i128::from(u64::MAX));
        MonoTime::from_nanos(moved as u64)
    }
}

/// The longest round trip taken for a clock estimate: anything longer is a peer's nonsense or a
/// link so slow that its offset would mean nothing.
pub const ROUND_TRIP_MAX_NS: u64 = 10_000_000_000;

/// A round trip from an echo: this host sent at `t1` (its clock), the peer held it `hold_ns`
/// and sent its hello at `t3` (its clock), which came here at `t4`. Returns the round trip and
/// NTP's estimate of the peer's clock minus this one's (ns), or `None` for times that cannot
/// be (they come from a peer: checked, never trusted).
pub fn round_trip(t1: u64, hold_ns: u64, t3: u64, t4: u64) -> Option<(u64, i64)> {
    let (t1, hold, t3, t4) = (
        i128::from(t1),
        i128::from(hold_ns),
        i128::from(t3),
        i128::from(t4),
    );
    let t2 = t3 - hold;
    let rtt = (t4 - t1) - hold;
    let offset = ((t2 - t1) + (t3 - t4)) / 2;
    (t1 > 0 && t1 <= t4 && (0..=i128::from(ROUND_TRIP_MAX_NS)).contains(&rtt))
        .then(|| i64::try_from(offset).ok().map(|o| (rtt as u64, o)))
        .flatten()
}

/// Moves a sample's publish times by `-by` ns (its epoch is an identity, kept as sent).
fn shift_stamp<T: Sample>(s: &mut T, by: i64) {
    let stamp = s.stamp_mut();
    stamp.published = shifted(stamp.published, by);
    stamp.source_published = shifted(stamp.source_published, by);
}

/// As [`shift_stamp`], and the fail-safe spell's times too.
fn shift_loop_stats(s: &mut LoopStatsSample, by: i64) {
    shift_stamp(s, by);
    s.failsafe_entered = shifted(s.failsafe_entered, by);
    s.failsafe_left = shifted(s.failsafe_left, by);
}

/// As [`shift_stamp`], and a start's release time too.
fn shift_control(s: &mut ControlSample, by: i64) {
    shift_stamp(s, by);
    if s.code() == Ok(ControlCode::Start) {
        s.value = shifted(MonoTime::from_nanos(s.value), by).nanos();
    }
}

impl<T: Sample> In for InTopic<T> {
    fn deliver(&mut self, bytes: &[u8], offset_ns: i64) -> Result<bool, BridgeError> {
        let Some(sample) = T::from_bytes(bytes) else {
            return Ok(false);
        };
        match self.receipts.accept(sample) {
            Some(mut s) => {
                (self.shift)(&mut s, offset_ns);
                self.local.publish_as_given(s)?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn lost(&self) -> u64 {
        self.receipts.counts().lost
    }

    fn from(&self) -> Option<usize> {
        self.from
    }
}

/// A message from zenoh's threads: which inbound route (or a hello: its host, its bytes and
/// when it came) and its bytes.
enum Arrived {
    Sample(usize, Vec<u8>),
    Hello(String, Vec<u8>, u64),
}

/// How often a bridge says hello: the peers' readiness, and a sign of life for the run.
pub const HELLO_EVERY: Duration = Duration::from_millis(100);

/// The longest the outbound side sleeps between two looks at its topics (the hot topic's event
/// wakes it sooner).
pub const OUT_LOOK_EVERY: Duration = Duration::from_millis(1);

/// One host's bridge. The inbound side runs on the caller's thread: zenoh's callbacks hand it
/// every sample that comes, which it checks and publishes locally at once. The outbound side
/// runs on a thread of its own, asleep on the event of the host's hottest topic (the states out
/// of the world, the actuator command out of an aircraft host) and taking every topic on each
/// wake, at least every [`OUT_LOOK_EVERY`].
pub struct Bridge {
    config: BridgeConfig,
    session: zenoh::Session,
    outs: Vec<Box<dyn OutRoute>>,
    ins: Vec<Box<dyn In>>,
    arrived: Receiver<Arrived>,
    /// Kept so that the subscriptions live as long as the bridge.
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    hello: zenoh::pubsub::Publisher<'static>,
    peers: Vec<Peer>,
    last_hello: Instant,
    stats: BridgeStats,
    /// The plan, once it has come (or, on the world, from the start).
    plan: Option<String>,
    /// This host's exit code once its processes have ended, and hellos said since.
    finished: Option<(i32, u32)>,
    /// What the outbound side has sent so far (samples, bytes).
    sent: Arc<[std::sync::atomic::AtomicU64; 2]>,
}

impl Bridge {
    /// Opens the host's zenoh session (peer mode, `listen` and `connect` endpoints, no
    /// scouting) and its inbound routes into `ipc`, the host's own run; the outbound routes
    /// open their local ends in [`Bridge::run`].
    pub fn open(config: BridgeConfig, ipc: &RunIpc) -> Result<Self, BridgeError> {
        let session = open_session(&config)?;
        let (tx, rx) = channel();
        let mut bridge = Self {
            hello: declare_publisher(&session, hello_key(&config.run, &config.host), false)?,
            peers: config
                .peers
                .iter()
                .map(|h| Peer {
                    clock: PeerClock {
                        host: h.clone(),
                        ..PeerClock::default()
                    },
                    ..Peer::default()
                })
                .collect(),
            plan: config.plan.clone(),
            finished: None,
            sent: Arc::default(),
            config,
            session,
            outs: Vec::new(),
            ins: Vec::new(),
            arrived: rx,
            _subscribers: Vec::new(),
            last_hello: Instant::now() - HELLO_EVERY,
            stats: BridgeStats::default(),
        };
        bridge.routes(ipc, &tx)?;
        // Hellos: declared after every route, so a peer that hears this host's hello knows
        // its subscriptions too (they travel on the same link, in order).
        let hello_tx = tx.clone();
        let prefix = hello_key(&bridge.config.run, "");
        let sub = bridge
            .session
            .declare_subscriber(hello_key(&bridge.config.run, "*"))
            .callback(move |s: zenoh::sample::Sample| {
                let host = s
                    .key_expr()
                    .as_str()
                    .strip_prefix(&prefix)
                    .map(str::to_string);
                if let Some(h) = host {
                    let bytes = s.payload().to_bytes().into_owned();
                    let _ = hello_tx.send(Arrived::Hello(h, bytes, runtime::clock::now().nanos()));
                }
            })
            .wait()
            .map_err(zerr("subscribing to the hellos"))?;
        bridge._subscribers.push(sub);
        Ok(bridge)
    }

    fn routes(&mut self, ipc: &RunIpc, tx: &Sender<Arrived>) -> Result<(), BridgeError> {
        let n = self.config.vehicles as u32;
        let all = 0..n;
        match self.config.role.clone() {
            HostRole::World => {
                // The sim publishes the states in aircraft order: the last one first, so that
                // the outbound side wakes when all of the tick's are there.
                for j in all.clone().rev() {
                    self.out(Topic::state(j))?;
                }
                self.out(Topic::control())?;
                for j in all {
                    let from = self.host_of_aircraft(j);
                    self.aircraft_in(ipc, tx, j, &from)?;
                }
            }
            HostRole::Aircraft(mine) => {
                for &i in &mine {
                    self.out(Topic::actuator(i))?;
                    self.out(Topic::guidance(i))?;
                    self.out(Topic::path(i))?;
                    self.out(Topic::mpc_cycles(i))?;
                    for kind in [LoopKind::Autopilot, LoopKind::Mpc] {
                        self.out(Topic::status(kind, i))?;
                        self.out(Topic::loop_stats(kind, i))?;
                    }
                }
                let world = self.config.world.clone();
                for j in all {
                    self.stamped_in(ipc, tx, Topic::state(j), &world)?;
                    if !mine.contains(&j) {
                        let from = self.host_of_aircraft(j);
                        self.stamped_in(ipc, tx, Topic::path(j), &from)?;
                    }
                }
                self.inward(ipc, tx, Topic::control(), &world, shift_control)?;
            }
        }
        Ok(())
    }

    /// The host of aircraft `j` (empty if the configuration does not say).
    fn host_of_aircraft(&self, j: u32) -> String {
        self.config
            .aircraft_hosts
            .get(j as usize)
            .cloned()
            .unwrap_or_default()
    }

    /// What the world takes from aircraft `j`'s host, `from`.
    fn aircraft_in(
        &mut self,
        ipc: &RunIpc,
        tx: &Sender<Arrived>,
        j: u32,
        from: &str,
    ) -> Result<(), BridgeError> {
        self.stamped_in(ipc, tx, Topic::<ActuatorSample>::actuator(j), from)?;
        self.stamped_in(ipc, tx, Topic::<GuidanceSample>::guidance(j), from)?;
        self.stamped_in(ipc, tx, Topic::<PredictedPathSample>::path(j), from)?;
        self.stamped_in(ipc, tx, Topic::<MpcCycleSample>::mpc_cycles(j), from)?;
        for kind in [LoopKind::Autopilot, LoopKind::Mpc] {
            self.stamped_in(ipc, tx, Topic::<StatusSample>::status(kind, j), from)?;
            let stats = Topic::<LoopStatsSample>::loop_stats(kind, j);
            self.inward(ipc, tx, stats, from, shift_loop_stats)?;
        }
        Ok(())
    }

    fn out<T: Sample>(&mut self, topic: Topic<T>) -> Result<(), BridgeError> {
        self.outs.push(Box::new(OutRecipe {
            topic,
            key: key_of(&self.config.run, topic),
        }));
        Ok(())
    }

    /// Carries `topic` in from host `from`, its stamp's times moved onto this host's clock.
    fn stamped_in<T: Sample>(
        &mut self,
        ipc: &RunIpc,
        tx: &Sender<Arrived>,
        topic: Topic<T>,
        from: &str,
    ) -> Result<(), BridgeError> {
        self.inward(ipc, tx, topic, from, shift_stamp)
    }

    /// Carries `topic` in from host `from`, its times moved onto this host's clock by `shift`.
    fn inward<T: Sample>(
        &mut self,
        ipc: &RunIpc,
        tx: &Sender<Arrived>,
        topic: Topic<T>,
        from: &str,
        shift: fn(&mut T, i64),
    ) -> Result<(), BridgeError> {
        let index = self.ins.len();
        // Local subscribers sleep on these (lockstep): every publish wakes them.
        self.ins.push(Box::new(InTopic {
            receipts: Receipts::new(topic, self.config.vehicles),
            local: ipc.publisher(topic, true)?,
            from: self.config.peers.iter().position(|p| p == from),
            shift,
        }));
        let tx = tx.clone();
        let key = key_of(&self.config.run, topic);
        let sub = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |s: zenoh::sample::Sample| {
                let _ = tx.send(Arrived::Sample(index, s.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(zerr(format!("subscribing to {key}")))?;
        self._subscribers.push(sub);
        Ok(())
    }

    /// Says hello if it is time (every [`HELLO_EVERY`]): the echoes of the peers' last hellos,
    /// the plan while a peer lacks it, and once finished the exit code and counts.
    fn say_hello(&mut self) -> Result<(), BridgeError> {
        if self.last_hello.elapsed() < HELLO_EVERY {
            return Ok(());
        }
        let now = runtime::clock::now().nanos();
        let hello = Hello {
            t_ns: now,
            echoes: self
                .peers
                .iter()
                .filter_map(|p| {
                    p.last.map(|(t_ns, at)| Echo {
                        host: p.clock.host.clone(),
                        t_ns,
                        hold_ns: now.saturating_sub(at),
                    })
                })
                .collect(),
            has_plan: self.plan.is_some(),
            plan: self
                .config
                .plan
                .clone()
                .filter(|_| self.peers.iter().any(|p| !p.has_plan)),
            block: self.config.plan.as_ref().map(|_| self.config.block),
            finished: self.finished.map(|(code, _)| code),
            stats: self.finished.map(|_| self.stats_now()),
        };
        let bytes = serde_json::to_vec(&hello).unwrap_or_default();
        self.hello.put(bytes).wait().map_err(zerr("saying hello"))?;
        self.last_hello = Instant::now();
        if let Some((_, said)) = &mut self.finished {
            *said += 1;
        }
        Ok(())
    }

    /// The counts so far.
    fn stats_now(&self) -> BridgeStats {
        BridgeStats {
            sent: Traffic {
                samples: self.sent[0].load(Ordering::Relaxed),
                bytes: self.sent[1].load(Ordering::Relaxed),
            },
            lost: self.ins.iter().map(|i| i.lost()).sum(),
            peers: self.peers.iter().map(|p| p.clock.clone()).collect(),
            ..self.stats.clone()
        }
    }

    /// Takes a peer's hello: it has been heard; its echo of this host's hello is a round trip.
    fn hear(&mut self, host: &str, bytes: &[u8], at: u64, events: &mut dyn FnMut(BridgeEvent)) {
        let Some(k) = self.config.peers.iter().position(|p| p == host) else {
            return;
        };
        // A hello that does not read (an older or foreign peer) still says the peer is there.
        let hello: Hello = serde_json::from_slice(bytes).unwrap_or_default();
        let me = self.config.host.clone();
        let peer = &mut self.peers[k];
        peer.heard = true;
        peer.has_plan |= hello.has_plan;
        if hello.t_ns != 0 {
            peer.last = Some((hello.t_ns, at));
        }
        if let Some(echo) = hello.echoes.iter().find(|e| e.host == me)
            && let Some((rtt_ns, offset_ns)) = round_trip(echo.t_ns, echo.hold_ns, hello.t_ns, at)
        {
            peer.clock.note(rtt_ns, offset_ns);
            peer.offset_ns = Some((peer.clock.offset_us * 1e3).round() as i64);
        }
        if let (Some(code), false) = (hello.finished, peer.finished) {
            peer.finished = true;
            events(BridgeEvent::PeerFinished {
                host: host.to_string(),
                code,
                stats: hello.stats,
            });
        }
        // The plan is the world's alone to give, and it is one line of JSON.
        if self.config.fetch_plan
            && self.plan.is_none()
            && host == self.config.world
            && let Some(plan) = hello.plan.filter(|p| !p.contains(['\n', '\r']))
        {
            events(BridgeEvent::Plan(plan.clone()));
            self.plan = Some(plan);
            self.config.block = hello.block.unwrap_or(self.config.block);
        }
    }

    fn take(
        &mut self,
        arrived: Arrived,
        events: &mut dyn FnMut(BridgeEvent),
    ) -> Result<(), BridgeError> {
        match arrived {
            Arrived::Sample(index, bytes) => {
                let offset_ns = match (self.config.clocks, self.ins[index].from()) {
                    (Clocks::Own, Some(k)) => self.peers[k].offset_ns.unwrap_or(0),
                    _ => 0,
                };
                if self.ins[index].deliver(&bytes, offset_ns)? {
                    self.stats.received.samples += 1;
                    self.stats.received.bytes += bytes.len() as u64;
                } else {
                    self.stats.dropped_invalid += 1;
                }
            }
            Arrived::Hello(host, bytes, at) => self.hear(&host, &bytes, at, events),
        }
        Ok(())
    }

    /// Waits (saying hello) until every peer has said hello (with clocks of their own, and a
    /// round trip has measured its offset) and, fetching, the plan has come; or until
    /// `timeout` passes or `stop` is set.
    fn wait_for_peers(
        &mut self,
        timeout: Duration,
        events: &mut dyn FnMut(BridgeEvent),
        stop: &AtomicBool,
    ) -> Result<(), BridgeError> {
        let start = Instant::now();
        // With clocks of their own, every peer's offset is measured before samples flow.
        let own = self.config.clocks == Clocks::Own;
        while !self
            .peers
            .iter()
            .all(|p| p.heard && (!own || p.offset_ns.is_some()))
            || (self.config.fetch_plan && self.plan.is_none())
        {
            if stop.load(Ordering::Relaxed) {
                return Err(BridgeError::Stopped);
            }
            if start.elapsed() > timeout {
                let mut missing: Vec<String> = self
                    .peers
                    .iter()
                    .filter(|p| !p.heard)
                    .map(|p| p.clock.host.clone())
                    .collect();
                missing.extend(
                    self.peers
                        .iter()
                        .filter(|p| p.heard && own && p.offset_ns.is_none())
                        .map(|p| format!("{} (heard, but no round trip)", p.clock.host)),
                );
                if missing.is_empty() {
                    missing.push(format!("{} (its plan)", self.config.world));
                }
                return Err(BridgeError::PeersSilent {
                    missing: missing.join(", "),
                    waited_s: timeout.as_secs_f64(),
                });
            }
            self.say_hello()?;
            if let Ok(a) = self.arrived.recv_timeout(Duration::from_millis(10)) {
                self.take(a, events)?;
            }
        }
        Ok(())
    }

    /// Runs the bridge: starts the outbound side on its own thread (its local ends opened on
    /// the host's run `namespace` there), waits until every peer has said hello (`timeout`),
    /// tells `events` it is ready, then carries samples until `stop` is set or, told by
    /// `commands` that the host has finished, it has said so [`FINISHED_HELLOS`] times.
    /// Returns what it carried.
    pub fn run(
        mut self,
        namespace: &str,
        timeout: Duration,
        events: &mut dyn FnMut(BridgeEvent),
        commands: &Receiver<BridgeCommand>,
        stop: &AtomicBool,
    ) -> Result<BridgeStats, BridgeError> {
        self.wait_for_peers(timeout, events, stop)?;
        // Now that it is known whether puts block: the outbound topics' publishers.
        let routes = std::mem::take(&mut self.outs)
            .into_iter()
            .map(|r| {
                let key = r.key().to_string();
                declare_publisher(&self.session, key, self.config.block).map(|p| (r, p))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let (opened_tx, opened_rx) = channel::<Result<(), BridgeError>>();
        let out_stop = Arc::new(AtomicBool::new(false));
        let thread_stop = Arc::clone(&out_stop);
        let (ns, vehicles, host) = (
            namespace.to_string(),
            self.config.vehicles,
            self.config.host.clone(),
        );
        let counted = Arc::clone(&self.sent);
        let outbound = std::thread::spawn(move || -> Result<Traffic, BridgeError> {
            let opened = (|| {
                let ipc = RunIpc::open(&ns, &format!("bridge_{host}_out"), vehicles)?;
                // The first route is the hottest: the states, or the actuator command.
                let outs = routes
                    .into_iter()
                    .enumerate()
                    .map(|(k, (r, p))| r.open(&ipc, k == 0, p))
                    .collect::<Result<Vec<_>, _>>()?;
                Ok((ipc, outs))
            })();
            let (ipc, mut outs) = match opened {
                Ok(opened) => {
                    let _ = opened_tx.send(Ok(()));
                    opened
                }
                Err(e) => {
                    let _ = opened_tx.send(Err(e));
                    return Ok(Traffic::default());
                }
            };
            let mut sent = Traffic::default();
            while !thread_stop.load(Ordering::Relaxed) {
                let mut moved = 0;
                for out in &mut outs {
                    moved += out.pump(&mut sent)?;
                }
                if moved > 0 {
                    counted[0].store(sent.samples, Ordering::Relaxed);
                    counted[1].store(sent.bytes, Ordering::Relaxed);
                }
                if moved == 0
                    && let Some(hot) = outs.first_mut()
                {
                    hot.wait(OUT_LOOK_EVERY)?;
                }
            }
            drop(ipc);
            Ok(sent)
        });
        let result: Result<(), BridgeError> = (|| {
            opened_rx.recv().unwrap_or(Ok(()))?;
            events(BridgeEvent::Ready);
            while !stop.load(Ordering::Relaxed)
                && self.finished.is_none_or(|(_, said)| said < FINISHED_HELLOS)
            {
                if let Ok(BridgeCommand::Finished(code)) = commands.try_recv() {
                    self.finished.get_or_insert((code, 0));
                }
                self.say_hello()?;
                let left = HELLO_EVERY.saturating_sub(self.last_hello.elapsed());
                if let Ok(a) = self.arrived.recv_timeout(left) {
                    self.take(a, events)?;
                    while let Ok(a) = self.arrived.try_recv() {
                        self.take(a, events)?;
                    }
                }
            }
            Ok(())
        })();
        out_stop.store(true, Ordering::Relaxed);
        let sent = outbound.join().unwrap_or(Ok(Traffic::default()));
        result?;
        Ok(BridgeStats {
            sent: sent?,
            ..self.stats_now()
        })
    }
}

fn declare_publisher(
    session: &zenoh::Session,
    key: String,
    block: bool,
) -> Result<zenoh::pubsub::Publisher<'static>, BridgeError> {
    session
        .declare_publisher(key.clone())
        .congestion_control(if block {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        })
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zerr(format!("declaring a publisher on {key}")))
}

/// A zenoh configuration in peer mode that listens on `listen` and connects to `connect`
/// (explicit endpoints such as `tcp/10.77.0.1:7447`), with multicast and gossip scouting off:
/// the stack's settings between hosts (the bench's zenoh ping-pong uses them too).
pub fn peer_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, BridgeError> {
    let mut c = zenoh::Config::default();
    let json = |v: &[String]| {
        format!(
            "[{}]",
            v.iter()
                .map(|e| format!("\"{e}\""))
                .collect::<Vec<_>>()
                .join(",")
        )
    };
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        // Room for a burst (a tick's states to every host) at the real-time priority: with the
        // default two batches a put behind a slow send waited 1 ms and was dropped (one state
        // in 30 s).
        ("transport/link/tx/queue/size/real_time", "16".into()),
    ] {
        c.insert_json5(key, &value)
            .map_err(zerr(format!("configuration {key} = {value}")))?;
    }
    Ok(c)
}

/// The host's zenoh session: peer mode, its endpoints, no scouting.
fn open_session(config: &BridgeConfig) -> Result<zenoh::Session, BridgeError> {
    zenoh::open(peer_config(&config.listen, &config.connect)?)
        .wait()
        .map_err(zerr("opening the session"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_round_trip_gives_its_length_and_the_offset_within_half_of_it() {
        // The peer's clock is 1 s ahead; 30 us out, 50 us held, 70 us back.
        let off = 1_000_000_000i64;
        let t1 = 5_000_000u64;
        let t2 = t1 + 30_000 + off as u64;
        let t3 = t2 + 50_000;
        let t4 = t3 - off as u64 + 70_000;
        let (rtt, offset) = round_trip(t1, 50_000, t3, t4).unwrap();
        assert_eq!(rtt, 100_000);
        // NTP's estimate: the truth less half the asymmetry, (30 - 70) / 2 us.
        assert_eq!(offset, off - 20_000);
        assert!((offset - off).unsigned_abs() <= rtt / 2);
    }

    #[test]
    fn a_peer_s_nonsense_times_are_refused_and_never_panic() {
        assert_eq!(round_trip(0, 0, 10, 20), None, "no send time");
        assert_eq!(round_trip(30, 0, 10, 20), None, "sent after it came back");
        assert_eq!(
            round_trip(1, u64::MAX, 10, 20),
            None,
            "held longer than it took"
        );
        assert_eq!(round_trip(1, 0, u64::MAX, 20_000_000_000), None, "too long");
        assert_eq!(round_trip(1, 0, u64::MAX, 20), None, "an offset past i64");
        let t = MonoTime::from_nanos(u64::MAX);
        assert_eq!(shifted(t, -5), MonoTime::from_nanos(u64::MAX));
        assert_eq!(
            shifted(MonoTime::from_nanos(3), i64::MAX),
            MonoTime::from_nanos(1)
        );
        assert_eq!(shifted(MonoTime::ZERO, 7), MonoTime::ZERO);
        assert_eq!(
            shifted(MonoTime::from_nanos(100), 30),
            MonoTime::from_nanos(70)
        );
    }
}
