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
use shared::samples::{
    ActuatorSample, GuidanceSample, LoopKind, LoopStatsSample, MpcCycleSample, PredictedPathSample,
    StatusSample,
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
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
}

/// The zenoh key of `topic` in run `run`.
pub fn key_of<T: Sample>(run: &str, topic: Topic<T>) -> String {
    format!("fm/{run}/{}", topic.service_name())
}

/// The key a host's bridge says hello on (and every bridge listens to, `*` for the host).
fn hello_key(run: &str, host: &str) -> String {
    format!("fm/{run}/hello/{host}")
}

/// One topic to carry out, before its local end is open: its zenoh publisher (which may move
/// to the outbound thread; the local subscriber may not, so it is opened there).
trait OutRoute: Send {
    /// Opens the local subscriber on the calling thread; a `hot` one can sleep on its event.
    fn open(self: Box<Self>, ipc: &RunIpc, hot: bool) -> Result<Box<dyn Out>, BridgeError>;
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
    remote: zenoh::pubsub::Publisher<'static>,
}

impl<T: Sample> OutRoute for OutRecipe<T> {
    fn open(self: Box<Self>, ipc: &RunIpc, hot: bool) -> Result<Box<dyn Out>, BridgeError> {
        Ok(Box::new(OutTopic {
            local: ipc.subscriber(self.topic, hot)?,
            remote: self.remote,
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
    /// Checks `bytes` and publishes the sample locally; false if it was dropped.
    fn deliver(&mut self, bytes: &[u8]) -> Result<bool, BridgeError>;
    /// Sequence numbers skipped.
    fn lost(&self) -> u64;
}

struct InTopic<T: Sample> {
    receipts: Receipts,
    local: Outbox<T>,
}

impl<T: Sample> In for InTopic<T> {
    fn deliver(&mut self, bytes: &[u8]) -> Result<bool, BridgeError> {
        let Some(sample) = T::from_bytes(bytes) else {
            return Ok(false);
        };
        match self.receipts.accept(sample) {
            Some(s) => {
                self.local.publish_as_given(s)?;
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn lost(&self) -> u64 {
        self.receipts.counts().lost
    }
}

/// A message from zenoh's threads: which inbound route (or a hello) and its bytes.
enum Arrived {
    Sample(usize, Vec<u8>),
    Hello(String),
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
    heard: Vec<bool>,
    last_hello: Instant,
    stats: BridgeStats,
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
            heard: vec![false; config.peers.len()],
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
                    let _ = hello_tx.send(Arrived::Hello(h));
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
                    self.aircraft_in(ipc, tx, j)?;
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
                for j in all {
                    self.inward(ipc, tx, Topic::state(j))?;
                    if !mine.contains(&j) {
                        self.inward(ipc, tx, Topic::path(j))?;
                    }
                }
                self.inward(ipc, tx, Topic::control())?;
            }
        }
        Ok(())
    }

    /// What the world takes from aircraft `j`'s host.
    fn aircraft_in(
        &mut self,
        ipc: &RunIpc,
        tx: &Sender<Arrived>,
        j: u32,
    ) -> Result<(), BridgeError> {
        self.inward(ipc, tx, Topic::<ActuatorSample>::actuator(j))?;
        self.inward(ipc, tx, Topic::<GuidanceSample>::guidance(j))?;
        self.inward(ipc, tx, Topic::<PredictedPathSample>::path(j))?;
        self.inward(ipc, tx, Topic::<MpcCycleSample>::mpc_cycles(j))?;
        for kind in [LoopKind::Autopilot, LoopKind::Mpc] {
            self.inward(ipc, tx, Topic::<StatusSample>::status(kind, j))?;
            self.inward(ipc, tx, Topic::<LoopStatsSample>::loop_stats(kind, j))?;
        }
        Ok(())
    }

    fn out<T: Sample>(&mut self, topic: Topic<T>) -> Result<(), BridgeError> {
        let remote = declare_publisher(
            &self.session,
            key_of(&self.config.run, topic),
            self.config.block,
        )?;
        self.outs.push(Box::new(OutRecipe { topic, remote }));
        Ok(())
    }

    fn inward<T: Sample>(
        &mut self,
        ipc: &RunIpc,
        tx: &Sender<Arrived>,
        topic: Topic<T>,
    ) -> Result<(), BridgeError> {
        let index = self.ins.len();
        // Local subscribers sleep on these (lockstep): every publish wakes them.
        self.ins.push(Box::new(InTopic {
            receipts: Receipts::new(topic, self.config.vehicles),
            local: ipc.publisher(topic, true)?,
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

    /// Says hello if it is time (every [`HELLO_EVERY`]).
    fn say_hello(&mut self) -> Result<(), BridgeError> {
        if self.last_hello.elapsed() >= HELLO_EVERY {
            self.hello
                .put(self.config.host.as_bytes().to_vec())
                .wait()
                .map_err(zerr("saying hello"))?;
            self.last_hello = Instant::now();
        }
        Ok(())
    }

    fn take(&mut self, arrived: Arrived) -> Result<(), BridgeError> {
        match arrived {
            Arrived::Sample(index, bytes) => {
                if self.ins[index].deliver(&bytes)? {
                    self.stats.received.samples += 1;
                    self.stats.received.bytes += bytes.len() as u64;
                } else {
                    self.stats.dropped_invalid += 1;
                }
            }
            Arrived::Hello(host) => {
                if let Some(k) = self.config.peers.iter().position(|p| *p == host) {
                    self.heard[k] = true;
                }
            }
        }
        Ok(())
    }

    /// Waits (saying hello) until every peer has said hello, or `timeout` passes.
    fn wait_for_peers(&mut self, timeout: Duration) -> Result<(), BridgeError> {
        let start = Instant::now();
        while !self.heard.iter().all(|&h| h) {
            if start.elapsed() > timeout {
                let missing: Vec<&str> = self
                    .config
                    .peers
                    .iter()
                    .zip(&self.heard)
                    .filter(|(_, h)| !**h)
                    .map(|(p, _)| p.as_str())
                    .collect();
                return Err(BridgeError::PeersSilent {
                    missing: missing.join(", "),
                    waited_s: timeout.as_secs_f64(),
                });
            }
            self.say_hello()?;
            if let Ok(a) = self.arrived.recv_timeout(Duration::from_millis(10)) {
                self.take(a)?;
            }
        }
        Ok(())
    }

    /// Runs the bridge: starts the outbound side on its own thread (its local ends opened on
    /// the host's run `namespace` there), waits until every peer has said hello (`timeout`),
    /// calls `ready`, then carries samples until `stop` is set. Returns what it carried.
    pub fn run(
        mut self,
        namespace: &str,
        timeout: Duration,
        ready: impl FnOnce(),
        stop: &AtomicBool,
    ) -> Result<BridgeStats, BridgeError> {
        let routes = std::mem::take(&mut self.outs);
        let (opened_tx, opened_rx) = channel::<Result<(), BridgeError>>();
        let out_stop = Arc::new(AtomicBool::new(false));
        let thread_stop = Arc::clone(&out_stop);
        let (ns, vehicles, host) = (
            namespace.to_string(),
            self.config.vehicles,
            self.config.host.clone(),
        );
        let outbound = std::thread::spawn(move || -> Result<Traffic, BridgeError> {
            let opened = (|| {
                let ipc = RunIpc::open(&ns, &format!("bridge_{host}_out"), vehicles)?;
                // The first route is the hottest: the states, or the actuator command.
                let outs = routes
                    .into_iter()
                    .enumerate()
                    .map(|(k, r)| r.open(&ipc, k == 0))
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
            opened_rx
                .recv()
                .unwrap_or(Ok(()))
                .and_then(|()| self.wait_for_peers(timeout))?;
            ready();
            while !stop.load(Ordering::Relaxed) {
                self.say_hello()?;
                if let Ok(a) = self.arrived.recv_timeout(HELLO_EVERY) {
                    self.take(a)?;
                    while let Ok(a) = self.arrived.try_recv() {
                        self.take(a)?;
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
            lost: self.ins.iter().map(|i| i.lost()).sum(),
            ..self.stats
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
