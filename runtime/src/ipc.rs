//! The one place that opens iceoryx2 services: every process of a run calls [`RunIpc::open`] with
//! the run's namespace and gets publishers and subscribers with identical QoS, so that no process
//! can open a service with settings another refuses. No other module of the workspace
//! opens an iceoryx2 port.
//!
//! - Isolation: the namespace becomes iceoryx2's global prefix and its own root directory
//!   (`/tmp/formation-<uid>/<namespace>/`, under a directory of mode 0700), so two runs (or two
//!   tests) on one machine never see each other's services or shared memory, and other users
//!   cannot open them. iceoryx2 is built without its `dev_permissions` feature, so its
//!   shared-memory objects are the owner's alone (mode 0600), the narrowest it offers; the one
//!   exception, which iceoryx2 makes world-writable whatever its settings, is its 16-byte
//!   global management segment (a counter handing out node ids).
//! - QoS, the same for every service: sized for the largest run ([`MAX_VEHICLES`] aircraft, each
//!   with its own autopilot and MPC process, plus the sim and the launcher), safe overflow (a slow
//!   subscriber loses the oldest samples, a publisher never blocks), no history.
//! - Received samples are checked ([`Checked`]): finite values, aircraft index in range and the
//!   topic's own, sequence
//!   moving forward within the publisher's epoch (a restarted publisher starts a new one; a dead
//!   one's sample is refused). A bad sample is dropped and counted; gaps in the sequence are
//!   counted as lost.
//! - Signals: nodes do not install iceoryx2's SIGINT/SIGTERM handler; the processes handle
//!   signals themselves.

use crate::transport::{Counts, Publish, Receipts, Receive, Transport, TransportError};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared::scenario::MAX_VEHICLES;
use shared::time::MonoTime;
use shared::topic::{Sample, Topic};
use std::fmt::Debug;
use std::time::Duration;

/// Publishers per service: one, plus one for a restarted process while the dead one's port is
/// being cleaned up.
pub const MAX_PUBLISHERS: usize = 2;
/// Subscribers per service: every MPC (decentralized, one per aircraft), an autopilot, the sim
/// and the launcher, with room for restarts.
pub const MAX_SUBSCRIBERS: usize = MAX_VEHICLES + 8;
/// Nodes per service: every process of the largest run, with room for restarts.
pub const MAX_NODES: usize = 2 * MAX_VEHICLES + 8;
/// Samples a subscriber's queue holds before the oldest is overwritten: 1 s of states at 200 Hz
/// for a recorder that reads every sample.
pub const SUBSCRIBER_BUFFER: usize = 256;

/// How long [`Checked::wait`] sleeps on a subscriber that has no listener (one that polls
/// because waking it would cost its publisher a notification per sample).
pub const POLL_INTERVAL: Duration = Duration::from_micros(200);

/// A sample as iceoryx2 carries it: the same bytes (`repr(transparent)`), marked as safe to share
/// between processes. Every [`Sample`] is `#[repr(C)]` of plain numbers and fixed-size arrays,
/// which is what [`ZeroCopySend`] asks for, and keeps its wire name ([`Sample::TYPE_NAME`]), which
/// iceoryx2 checks when a port opens a service.
#[derive(Debug, Clone, Copy)]
#[repr(transparent)]
struct Shm<T>(T);

// SAFETY: `T: Sample` is `#[repr(C)]`, holds only numbers and fixed-size arrays of them (no
// pointer, reference or handle; `shared::samples` asserts each size at compile time), and
// `Shm<T>` is transparent over it, so the bytes mean the same in every process of the run.
unsafe impl<T: Sample> ZeroCopySend for Shm<T> {
    unsafe fn type_name() -> &'static str {
        T::TYPE_NAME
    }
}

fn iox<E: std::error::Error + Send + Sync + 'static>(
    what: impl Into<String>,
) -> impl FnOnce(E) -> TransportError {
    let what = format!("iceoryx2: {}", what.into());
    move |e| TransportError::Port {
        what,
        source: Box::new(e),
    }
}

/// The iceoryx2 configuration of a run: its prefix and root directory.
pub fn run_config(namespace: &str) -> Result<Config, TransportError> {
    let usable = !namespace.is_empty()
        && namespace.len() <= 64
        && namespace
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if !usable {
        return Err(TransportError::BadNamespace(namespace.to_string()));
    }
    let bad = |_: &dyn Debug| TransportError::BadNamespace(namespace.to_string());
    // Not Config::global_config(): that one reads config files from the working directory and
    // the user's home, which would make a run depend on where it was started.
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(format!("{namespace}_").as_bytes()).map_err(|e| bad(&e))?;
    let root = run_root(namespace);
    ensure_private_dir(&runs_dir()).map_err(|e| TransportError::Port {
        what: format!("creating {}", runs_dir()),
        source: Box::new(e),
    })?;
    config
        .global
        .set_root_path(&Path::new(format!("{root}/").as_bytes()).map_err(|e| bad(&e))?);
    // The processes of a run leave together: scanning for dead nodes while leaving would find
    // the others half-removed (iceoryx2 then warns that it fell back to its global config). The
    // launcher removes what a run leaves, and a node still cleans up dead ones on creation.
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    Ok(config)
}

/// The directory holding this user's runs: `/tmp/formation-<uid>`, readable by the user alone,
/// so that one user's runs (root's, say) never lock another out of `/tmp/iceoryx2`, and no other
/// user can open a run's files.
pub fn runs_dir() -> String {
    let uid = nix::unistd::getuid();
    format!("/tmp/formation-{uid}")
}

/// The directory holding a run's iceoryx2 files.
pub fn run_root(namespace: &str) -> String {
    format!("{}/{namespace}", runs_dir())
}

/// Creates `dir` with mode 0700 if it is missing, and refuses one that another user owns or that
/// others may enter.
fn ensure_private_dir(dir: &str) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e),
    }
    let meta = std::fs::symlink_metadata(dir)?;
    let uid = nix::unistd::getuid().as_raw();
    if !meta.is_dir() || meta.uid() != uid {
        return Err(std::io::Error::other(format!(
            "{dir} is not a directory of this user's"
        )));
    }
    if meta.permissions().mode() & 0o077 != 0 {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
    }
    Ok(())
}

/// One process's connection to a run.
pub struct RunIpc {
    node: Node<ipc::Service>,
    vehicle_count: usize,
    epoch: MonoTime,
}

impl Debug for RunIpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunIpc")
            .field("node", &self.node.name())
            .field("vehicle_count", &self.vehicle_count)
            .finish()
    }
}

impl RunIpc {
    /// Joins the run `namespace` as node `node_name`, for a run of `vehicle_count` aircraft
    /// (received samples naming another aircraft are refused).
    pub fn open(
        namespace: &str,
        node_name: &str,
        vehicle_count: usize,
    ) -> Result<Self, TransportError> {
        let config = run_config(namespace)?;
        let name = NodeName::new(node_name).map_err(|e| iox("node name")(e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| iox("creating the node")(e))?;
        Ok(Self {
            node,
            vehicle_count,
            epoch: crate::clock::now(),
        })
    }

    /// Removes what the run's dead nodes (processes killed, or gone without cleaning up) left:
    /// their ports on every service and their files. Returns how many nodes were cleaned up and
    /// how many could not be.
    pub fn cleanup_dead_nodes(&self) -> (u64, u64) {
        let state = self.node.try_cleanup_dead_nodes();
        (state.cleanups, state.failed_cleanups)
    }

    /// When this process joined the run: the epoch of its samples.
    pub fn epoch(&self) -> MonoTime {
        self.epoch
    }

    fn service<T: Sample>(
        &self,
        topic: Topic<T>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Shm<T>, ()>,
        TransportError,
    > {
        let name = topic.service_name();
        let service_name =
            ServiceName::new(&name).map_err(|e| iox(format!("service name {name}"))(e))?;
        self.node
            .service_builder(&service_name)
            .publish_subscribe::<Shm<T>>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|e| iox(format!("opening {name}"))(e))
    }

    fn event<T>(
        &self,
        topic: Topic<T>,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, TransportError>
    {
        let name = format!("{}/ready", topic.service_name());
        let service_name =
            ServiceName::new(&name).map_err(|e| iox(format!("service name {name}"))(e))?;
        self.node
            .service_builder(&service_name)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| iox(format!("opening {name}"))(e))
    }

    /// A publisher of `topic`. With `wake`, every publish also notifies the topic's event, for
    /// subscribers that sleep until a sample arrives ([`Checked::wait`]).
    pub fn publisher<T: Sample>(
        &self,
        topic: Topic<T>,
        wake: bool,
    ) -> Result<Outbox<T>, TransportError> {
        let publisher = self
            .service(topic)?
            .publisher_builder()
            .create()
            .map_err(|e| iox(format!("publisher of {}", topic.service_name()))(e))?;
        let notifier = if wake {
            Some(
                self.event(topic)?
                    .notifier_builder()
                    .create()
                    .map_err(|e| iox(format!("notifier of {}", topic.service_name()))(e))?,
            )
        } else {
            None
        };
        Ok(Outbox {
            publisher,
            notifier,
            topic,
            published: 0,
            epoch: self.epoch,
        })
    }

    /// A checked subscriber of `topic`. With `wake`, it can sleep until a sample arrives.
    pub fn subscriber<T: Sample>(
        &self,
        topic: Topic<T>,
        wake: bool,
    ) -> Result<Checked<T>, TransportError> {
        let subscriber = self
            .service(topic)?
            .subscriber_builder()
            .create()
            .map_err(|e| iox(format!("subscriber of {}", topic.service_name()))(e))?;
        let listener = if wake {
            Some(
                self.event(topic)?
                    .listener_builder()
                    .create()
                    .map_err(|e| iox(format!("listener of {}", topic.service_name()))(e))?,
            )
        } else {
            None
        };
        Ok(Checked {
            subscriber,
            listener,
            topic,
            receipts: Receipts::new(topic, self.vehicle_count),
        })
    }
}

impl RunIpc {
    /// The names of every service of the run (`formation/vehicle/0/state`, ...), sorted: what
    /// the run's processes have opened so far.
    pub fn service_names(&self) -> Result<Vec<String>, TransportError> {
        let mut names = Vec::new();
        ipc::Service::list(self.node.config(), |service| {
            names.push(service.static_details.name().to_string());
            CallbackProgression::Continue
        })
        .map_err(|e| iox("listing the run's services")(e))?;
        names.sort();
        names.dedup();
        Ok(names)
    }
}

/// A run found in this user's runs directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunListing {
    /// Its namespace.
    pub namespace: String,
    /// Its nodes whose process is alive (the run's processes, its launcher and any watcher).
    pub alive_nodes: usize,
}

/// This user's runs: every namespace with a directory under [`runs_dir`], with its nodes alive.
/// A run with no node alive has ended (or was killed and not cleaned up).
pub fn list_runs() -> Vec<RunListing> {
    let mut runs: Vec<RunListing> = std::fs::read_dir(runs_dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .filter_map(|e| {
            let namespace = e.file_name().to_string_lossy().into_owned();
            let config = run_config(&namespace).ok()?;
            let mut alive_nodes = 0;
            // A run whose nodes cannot be read is listed with none.
            let _ = Node::<ipc::Service>::list(&config, |node| {
                if let NodeState::Alive(_) = node {
                    alive_nodes += 1;
                }
                CallbackProgression::Continue
            });
            Some(RunListing {
                namespace,
                alive_nodes,
            })
        })
        .collect();
    runs.sort_by(|a, b| a.namespace.cmp(&b.namespace));
    runs
}

/// A publisher of one topic, counting what it sends.
pub struct Outbox<T: Sample> {
    publisher: Publisher<ipc::Service, Shm<T>, ()>,
    notifier: Option<Notifier<ipc::Service>>,
    topic: Topic<T>,
    published: u64,
    epoch: MonoTime,
}

impl<T: Sample> Debug for Outbox<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Outbox")
            .field("topic", &self.topic)
            .field("published", &self.published)
            .finish()
    }
}

impl<T: Sample> Outbox<T> {
    /// Publishes `sample` (copied into shared memory; nothing is allocated) and wakes the
    /// sleeping subscribers if this outbox was opened with `wake`.
    pub fn publish(&mut self, mut sample: T) -> Result<(), TransportError> {
        sample.stamp_mut().epoch = self.epoch;
        self.send(sample)
    }

    /// Publishes `sample` with its stamp exactly as given, epoch included: how the
    /// fault-injection tests impersonate another publisher. The processes use [`Self::publish`].
    pub fn publish_as_given(&mut self, sample: T) -> Result<(), TransportError> {
        self.send(sample)
    }

    /// Takes a loan of a sample and gives it back unsent: the send path's memory touched.
    pub fn warm(&mut self) {
        // A loan refused (every chunk in use) warms nothing and is no error: the next publish
        // reports it if it lasts.
        let _ = self.publisher.loan_uninit();
    }

    fn send(&mut self, sample: T) -> Result<(), TransportError> {
        let loan = self
            .publisher
            .loan_uninit()
            .map_err(|e| iox(format!("loan on {}", self.topic.service_name()))(e))?;
        loan.write_payload(Shm(sample))
            .send()
            .map_err(|e| iox(format!("send on {}", self.topic.service_name()))(e))?;
        self.published += 1;
        if let Some(n) = &self.notifier {
            n.notify()
                .map_err(|e| iox(format!("notify on {}", self.topic.service_name()))(e))?;
        }
        Ok(())
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// The topic.
    pub fn topic(&self) -> Topic<T> {
        self.topic
    }
}

/// A subscriber that checks every sample before handing it on.
pub struct Checked<T: Sample> {
    subscriber: Subscriber<ipc::Service, Shm<T>, ()>,
    listener: Option<Listener<ipc::Service>>,
    topic: Topic<T>,
    receipts: Receipts,
}

impl<T: Sample> Debug for Checked<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Checked")
            .field("topic", &self.topic)
            .field("counts", &self.receipts.counts())
            .finish()
    }
}

impl<T: Sample> Checked<T> {
    /// The next valid sample in arrival order, or `None` when the queue is empty. Invalid ones
    /// on the way are dropped and counted.
    pub fn take(&mut self) -> Result<Option<T>, TransportError> {
        loop {
            let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| iox(format!("receive on {}", self.topic.service_name()))(e))?
            else {
                return Ok(None);
            };
            let value: T = sample.payload().0;
            drop(sample);
            if let Some(v) = self.receipts.accept(value) {
                return Ok(Some(v));
            }
        }
    }

    /// Sleeps until the topic's publisher signals a new sample or `timeout` passes (needs `wake`
    /// on both ends). True if woken by a sample. A subscriber made without `wake` polls: it
    /// sleeps at most [`POLL_INTERVAL`] and returns false, for the caller to look again.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let Some(listener) = &self.listener else {
            std::thread::sleep(timeout.min(POLL_INTERVAL));
            return Ok(false);
        };
        // Not iceoryx2's `timed_wait`: it waits in a socket receive with SO_RCVTIMEO, whose
        // timeout the kernel counts in jiffies (4 ms at this kernel's HZ 250), so a 0.4 ms wait
        // for a command that never comes took 4-8 ms, and the sim missed its deadline every
        // tick an autopilot was dead or hung (docs/ARCHITECTURE.md, "Why faults cost
        // misses"). `ppoll` on the listener's descriptor sleeps on a high-resolution timer
        // instead; what woke it is then taken without waiting.
        // SAFETY: the descriptor is the listener's own, open for as long as the listener, which
        // outlives this call; it is only polled here, never closed.
        let fd = unsafe {
            std::os::fd::BorrowedFd::borrow_raw(listener.file_descriptor().native_handle())
        };
        let mut fds = [nix::poll::PollFd::new(fd, nix::poll::PollFlags::POLLIN)];
        let timeout = nix::sys::time::TimeSpec::from_duration(timeout);
        match nix::poll::ppoll(&mut fds, Some(timeout), None) {
            Ok(0) => return Ok(false),
            Ok(_) => {}
            // A signal (the launcher's Ctrl-C handler, say) cut the wait short: not an error; the
            // caller looks at its inputs and its stop flag again.
            Err(nix::errno::Errno::EINTR) => return Ok(false),
            Err(e) => return Err(iox(format!("wait on {}", self.topic.service_name()))(e)),
        }
        match listener.try_wait(|_| {}) {
            Ok(woken) => Ok(woken > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(iox(format!("wait on {}", self.topic.service_name()))(e)),
        }
    }

    /// What this subscriber has seen.
    pub fn counts(&self) -> Counts {
        self.receipts.counts()
    }

    /// The topic.
    pub fn topic(&self) -> Topic<T> {
        self.topic
    }
}

impl Transport for RunIpc {
    type Publisher<T: Sample> = Outbox<T>;
    type Subscriber<T: Sample> = Checked<T>;

    fn publisher<T: Sample>(
        &self,
        topic: Topic<T>,
        wake: bool,
    ) -> Result<Outbox<T>, TransportError> {
        RunIpc::publisher(self, topic, wake)
    }

    fn subscriber<T: Sample>(
        &self,
        topic: Topic<T>,
        wake: bool,
    ) -> Result<Checked<T>, TransportError> {
        RunIpc::subscriber(self, topic, wake)
    }
}

impl<T: Sample> Publish<T> for Outbox<T> {
    fn publish(&mut self, sample: T) -> Result<(), TransportError> {
        Outbox::publish(self, sample)
    }

    fn published(&self) -> u64 {
        self.published
    }

    fn topic(&self) -> Topic<T> {
        self.topic
    }

    fn warm(&mut self) {
        Outbox::warm(self)
    }
}

impl<T: Sample> Receive<T> for Checked<T> {
    fn take(&mut self) -> Result<Option<T>, TransportError> {
        Checked::take(self)
    }

    fn wait(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        Checked::wait(self, timeout)
    }

    fn queued(&self) -> Result<bool, TransportError> {
        self.subscriber
            .has_samples()
            .map_err(|e| iox(format!("look at {}", self.topic.service_name()))(e))
    }

    fn counts(&self) -> Counts {
        Checked::counts(self)
    }

    fn topic(&self) -> Topic<T> {
        self.topic
    }
}

/// Removes what a run may leave behind once none of its processes is alive: the shared-memory
/// objects of its prefix (iceoryx2 keeps one per prefix on purpose, and a killed process leaves
/// its own) and its root directory. Returns how many entries were removed.
pub fn remove_run_files(namespace: &str) -> Result<usize, TransportError> {
    run_config(namespace)?;
    let io = |what: &str, e: std::io::Error| TransportError::Port {
        what: what.to_string(),
        source: Box::new(e),
    };
    let prefix = format!("{namespace}_");
    let mut removed = 0;
    match std::fs::read_dir("/dev/shm") {
        Ok(entries) => {
            for entry in entries.flatten() {
                if entry.file_name().to_string_lossy().starts_with(&prefix) {
                    std::fs::remove_file(entry.path()).map_err(|e| io("removing shm", e))?;
                    removed += 1;
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io("listing /dev/shm", e)),
    }
    let root = run_root(namespace);
    match std::fs::remove_dir_all(&root) {
        Ok(()) => removed += 1,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io("removing the run directory", e)),
    }
    Ok(removed)
}

/// Every file of a run still present: shared-memory objects of its prefix and files under its
/// root directory (for tests that prove a clean exit leaves nothing).
pub fn run_files(namespace: &str) -> Vec<String> {
    let prefix = format!("{namespace}_");
    let mut found: Vec<String> = std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path().display().to_string())
        .collect();
    let mut stack = vec![std::path::PathBuf::from(run_root(namespace))];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                found.push(path.display().to_string());
            }
        }
    }
    found.sort();
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::ActuatorCommand;
    use shared::samples::{ActuatorSample, Stamp};

    fn namespace(test: &str) -> String {
        format!("t{}_{test}", std::process::id())
    }

    fn command(seq: u64, throttle: f64) -> ActuatorSample {
        ActuatorSample::new(
            Stamp {
                seq,
                ..Stamp::default()
            },
            1,
            &ActuatorCommand {
                elevator_rad: 0.0,
                aileron_rad: 0.0,
                rudder_rad: 0.0,
                throttle,
            },
        )
    }

    #[test]
    fn samples_arrive_checked_and_counted() {
        let ns = namespace("arrive");
        {
            let sender = RunIpc::open(&ns, "sender", 3).unwrap();
            let receiver = RunIpc::open(&ns, "receiver", 3).unwrap();
            let mut inbox = receiver.subscriber(Topic::actuator(1), true).unwrap();
            let mut outbox = sender.publisher(Topic::actuator(1), true).unwrap();
            outbox.publish(command(0, 0.5)).unwrap();
            outbox.publish(command(1, f64::NAN)).unwrap(); // invalid: dropped
            outbox.publish(command(3, 0.6)).unwrap(); // seq 2 lost
            outbox.publish(command(3, 0.7)).unwrap(); // seq not moving forward: dropped
            outbox.publish(command(4, 0.8)).unwrap();
            assert_eq!(outbox.published(), 5);
            assert!(inbox.wait(Duration::from_secs(5)).unwrap());
            let got: Vec<f64> = std::iter::from_fn(|| inbox.take().unwrap())
                .map(|s| s.command().throttle)
                .collect();
            assert_eq!(got, vec![0.5, 0.6, 0.8]);
            assert_eq!(
                inbox.counts(),
                Counts {
                    received: 3,
                    dropped_invalid: 2,
                    lost: 2,
                    publisher_restarts: 0,
                }
            );
            outbox.publish(command(5, 0.1)).unwrap();
            outbox.publish(command(6, 0.2)).unwrap();
            assert_eq!(inbox.latest().unwrap().map(|s| s.stamp.seq), Some(6));
            assert_eq!(inbox.latest().unwrap(), None);
        }
        remove_run_files(&ns).unwrap();
        assert_eq!(run_files(&ns), Vec::<String>::new());
    }

    #[test]
    fn a_restarted_publisher_starts_afresh_and_a_dead_ones_samples_are_refused() {
        let ns = namespace("epoch");
        {
            let receiver = RunIpc::open(&ns, "receiver", 3).unwrap();
            let mut inbox = receiver.subscriber(Topic::actuator(1), false).unwrap();
            let old = RunIpc::open(&ns, "old", 3).unwrap();
            let mut first = old.publisher(Topic::actuator(1), false).unwrap();
            for seq in 0..5 {
                first.publish(command(seq, 0.5)).unwrap();
            }
            // (iceoryx2 drops what a publisher sent and nobody took once it is gone.)
            let mut got: Vec<f64> = std::iter::from_fn(|| inbox.take().unwrap())
                .map(|s| s.command().throttle)
                .collect();
            let epoch = old.epoch();
            drop(first);
            drop(old);
            // The restarted process joins later, so its epoch is later; it counts from 0 again.
            let new = RunIpc::open(&ns, "new", 3).unwrap();
            assert!(new.epoch() > epoch);
            let mut second = new.publisher(Topic::actuator(1), false).unwrap();
            second.publish(command(0, 0.6)).unwrap();
            second.publish(command(1, 0.7)).unwrap();
            // A sample of the dead incarnation still on its way (its epoch, a later seq).
            let mut stale = command(9, 0.9);
            stale.stamp.epoch = epoch;
            second.publish_as_given(stale).unwrap();
            second.publish(command(2, 0.8)).unwrap();
            got.extend(std::iter::from_fn(|| inbox.take().unwrap()).map(|s| s.command().throttle));
            assert_eq!(got, vec![0.5, 0.5, 0.5, 0.5, 0.5, 0.6, 0.7, 0.8]);
            assert_eq!(
                inbox.counts(),
                Counts {
                    received: 8,
                    dropped_invalid: 1,
                    lost: 0,
                    publisher_restarts: 1,
                }
            );
        }
        remove_run_files(&ns).unwrap();
    }

    #[test]
    fn a_runs_files_are_the_users_alone() {
        use std::os::unix::fs::PermissionsExt;
        let ns = namespace("perm");
        {
            let run = RunIpc::open(&ns, "owner", 3).unwrap();
            let _outbox = run.publisher(Topic::actuator(0), true).unwrap();
            let _inbox = run.subscriber(Topic::actuator(0), true).unwrap();
            let mode = |p: &str| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode(&runs_dir()), 0o700, "{}", runs_dir());
            let shm: Vec<String> = run_files(&ns)
                .into_iter()
                .filter(|f| f.starts_with("/dev/shm/"))
                .collect();
            assert!(!shm.is_empty());
            // iceoryx2 makes one object world-writable whatever its settings: the global
            // management segment, a 16-byte counter that hands out node ids. Every other
            // object is the owner's alone.
            let (global, own): (Vec<&String>, Vec<&String>) =
                shm.iter().partition(|f| f.ends_with(".global_mgmt"));
            assert_eq!(global.len(), 1, "{shm:?}");
            assert!(own.len() >= 2, "{shm:?}");
            for f in own {
                assert_eq!(mode(f) & 0o077, 0, "{f} is open to others");
            }
        }
        remove_run_files(&ns).unwrap();
    }

    #[test]
    fn two_namespaces_do_not_see_each_other() {
        let (a, b) = (namespace("iso_a"), namespace("iso_b"));
        {
            let run_a = RunIpc::open(&a, "a", 3).unwrap();
            let run_b = RunIpc::open(&b, "b", 3).unwrap();
            let mut inbox_b = run_b.subscriber(Topic::actuator(1), false).unwrap();
            let mut outbox_a = run_a.publisher(Topic::actuator(1), false).unwrap();
            outbox_a.publish(command(0, 0.5)).unwrap();
            assert_eq!(inbox_b.take().unwrap(), None);
        }
        for ns in [a, b] {
            remove_run_files(&ns).unwrap();
            assert!(run_files(&ns).is_empty());
        }
    }

    #[test]
    fn a_bad_namespace_is_refused() {
        for bad in ["", "has/slash", "space here", &"x".repeat(65)] {
            assert!(matches!(
                RunIpc::open(bad, "n", 3),
                Err(TransportError::BadNamespace(_))
            ));
        }
    }
}
