//! Cross-process ping-pong of the real [`VehicleStateSample`] over iceoryx2 (polled and
//! event-driven, through the stack's own `runtime::ipc` ports), a Unix domain socket and a pipe
//! carrying the same bytes, zenoh between two network namespaces joined by veth links (as the
//! stack's hosts are; root only), and a hardware floor: two threads bouncing one cache line.
//!
//! The parent (this process) times each round trip; one-way latency is half of it. The peer is
//! this same executable started again as `bench ipc-peer`, which echoes every sample back.

use crate::stats::{Percentiles, histogram_ns, percentiles};
use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::unistd::Pid;
use runtime::ipc::{Checked, Outbox, RunIpc, remove_run_files};
use serde::Serialize;
use shared::samples::VehicleStateSample;
use shared::topic::{Sample, Topic};
use shared::vehicle::VehicleState;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use thiserror::Error;

/// How the sample travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// iceoryx2 publish-subscribe, the receiver spinning on `receive`.
    #[value(name = "iceoryx2-polled")]
    IceoryxPolled,
    /// iceoryx2 publish-subscribe plus an event notification, the receiver asleep on a listener.
    #[value(name = "iceoryx2-event")]
    IceoryxEvent,
    /// A blocking Unix domain stream socket.
    UnixSocket,
    /// A pair of blocking anonymous pipes (the peer's stdin and stdout).
    Pipe,
    /// zenoh (peer mode, TCP, the bridge's settings) between two network namespaces over veth
    /// links on a Linux bridge: the stack's path between two hosts, without its bridges.
    #[value(name = "zenoh-netns")]
    ZenohNetns,
}

impl Transport {
    /// Every cross-process transport, in report order.
    pub const ALL: [Transport; 5] = [
        Transport::IceoryxPolled,
        Transport::IceoryxEvent,
        Transport::UnixSocket,
        Transport::Pipe,
        Transport::ZenohNetns,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Transport::IceoryxPolled => "iceoryx2-polled",
            Transport::IceoryxEvent => "iceoryx2-event",
            Transport::UnixSocket => "unix-socket",
            Transport::Pipe => "pipe",
            Transport::ZenohNetns => "zenoh-netns",
        }
    }
}

/// Why a ping-pong could not run.
#[derive(Debug, Error)]
pub enum IpcBenchError {
    /// The peer process could not be started or talked to.
    #[error("{transport}: {what}: {source}")]
    Io {
        /// Which transport.
        transport: &'static str,
        /// What was being done.
        what: &'static str,
        /// Why.
        source: std::io::Error,
    },
    /// iceoryx2 refused a port.
    #[error("{0}")]
    Iceoryx(#[from] runtime::transport::TransportError),
    /// The peer did not answer in time.
    #[error("{transport}: the peer did not answer within {seconds} s")]
    Timeout {
        /// Which transport.
        transport: &'static str,
        /// How long was waited.
        seconds: u64,
    },
    /// Pinning was asked for on a machine with fewer than two CPUs.
    #[error("pinning needs two CPUs; this machine has {0}")]
    NotEnoughCpus(usize),
    /// The namespaces could not be made (root is needed).
    #[error("zenoh-netns: NOT RUN: {0}")]
    Namespaces(#[from] bridge::netns::NetError),
    /// zenoh refused its configuration or session.
    #[error("zenoh-netns: {0}")]
    Zenoh(String),
}

/// One ping-pong's result.
#[derive(Debug, Clone, Serialize)]
pub struct PingPong {
    /// The transport (or `cache-line` for the floor).
    pub transport: String,
    /// Whether the two ends were pinned to CPUs 0 and 1.
    pub pinned: bool,
    /// Whether /dev/cpu_dma_latency was held at 0 (CPUs kept out of deep idle states), as the
    /// stack's `--rt` runs do.
    pub cpus_held_awake: bool,
    /// Round trips measured (after the warm-up).
    pub round_trips: u64,
    /// One-way latency: half of each round trip (us).
    pub one_way_us: Percentiles,
}

/// Bytes of one sample on a socket or pipe.
pub const SAMPLE_BYTES: usize = std::mem::size_of::<VehicleStateSample>();

/// Round trips run before measuring.
pub fn warm_up_round_trips(round_trips: u64) -> u64 {
    (round_trips / 10).max(1000)
}

/// How long either end waits for the other before giving up.
const PEER_TIMEOUT: Duration = Duration::from_secs(20);

/// The sample bounced: a real aircraft state, vehicle `vehicle`, sequence `seq`.
fn sample(state: &VehicleState, vehicle: u32, seq: u64) -> VehicleStateSample {
    VehicleStateSample::new(
        runtime::process::untraced_stamp(seq, shared::SimTime::from_nanos(seq)),
        vehicle,
        state,
    )
}

/// Pins the calling thread to CPU `cpu` (by its number, whatever the current mask is).
fn pin(cpu: usize) {
    core_affinity::set_for_current(core_affinity::CoreId { id: cpu });
}

/// Runs `round_trips` (after a warm-up) of `transport` between this process and a peer started
/// from `exe`; pinned puts this end on CPU 0 and the peer on CPU 1.
pub fn ping_pong(
    exe: &std::path::Path,
    transport: Transport,
    pinned: bool,
    round_trips: u64,
    state: &VehicleState,
) -> Result<PingPong, IpcBenchError> {
    let name = transport.name();
    let io = |what: &'static str| {
        move |source: std::io::Error| IpcBenchError::Io {
            transport: name,
            what,
            source,
        }
    };
    let cpus = runtime::process::pinnable_cpus();
    if pinned && cpus < 2 {
        return Err(IpcBenchError::NotEnoughCpus(cpus));
    }
    let namespace = format!("bench_{}_{}", std::process::id(), name.replace('-', "_"));
    if transport == Transport::ZenohNetns {
        return zenoh_ping_pong(exe, pinned, round_trips, state);
    }
    let socket_path = std::env::temp_dir().join(format!("{namespace}.sock"));
    let mut cmd = Command::new(exe);
    cmd.arg("ipc-peer")
        .arg("--transport")
        .arg(name)
        .arg("--namespace")
        .arg(&namespace)
        .arg("--socket")
        .arg(&socket_path);
    if pinned {
        cmd.arg("--cpu").arg("1");
    }
    let listener = if transport == Transport::UnixSocket {
        let _ = std::fs::remove_file(&socket_path);
        Some(UnixListener::bind(&socket_path).map_err(io("binding the socket"))?)
    } else {
        None
    };
    cmd.stdin(Stdio::piped()).stdout(Stdio::piped());
    let saved = SavedAffinity::save();
    if pinned {
        pin(0);
    }
    let mut child = cmd.spawn().map_err(io("starting the peer"))?;
    let result = (|| {
        let mut end = match transport {
            Transport::IceoryxPolled | Transport::IceoryxEvent => {
                End::iceoryx(&namespace, transport, "bench_ping", 1, 0)?
            }
            Transport::UnixSocket => {
                let l = listener.as_ref().expect("bound above");
                let (stream, _) = l.accept().map_err(io("accepting the peer"))?;
                End::Stream(
                    Box::new(stream.try_clone().map_err(io("socket"))?),
                    Box::new(stream),
                )
            }
            Transport::Pipe => {
                let stdin: ChildStdin = child.stdin.take().expect("piped above");
                let stdout: ChildStdout = child.stdout.take().expect("piped above");
                End::Stream(Box::new(stdout), Box::new(stdin))
            }
            Transport::ZenohNetns => unreachable!("measured by zenoh_ping_pong"),
        };
        measure(&mut end, state, round_trips, name, pinned)
    })();
    finish_child(&mut child);
    saved.restore();
    let _ = std::fs::remove_file(&socket_path);
    let _ = remove_run_files(&namespace);
    result
}

/// The round trips of one ping-pong over `end`, after a warm-up; then tells the peer to leave.
fn measure(
    end: &mut End,
    state: &VehicleState,
    round_trips: u64,
    name: &'static str,
    pinned: bool,
) -> Result<PingPong, IpcBenchError> {
    let warm = warm_up_round_trips(round_trips);
    let mut h = histogram_ns();
    let mut seq = 0u64;
    end.connect(state, &mut seq, name)?;
    for i in 0..warm + round_trips {
        seq += 1;
        let ping = sample(state, 0, seq);
        let started = Instant::now();
        end.send(&ping, name)?;
        end.receive_echo(seq, name)?;
        let rtt = started.elapsed().as_nanos() as u64;
        if i >= warm {
            h.saturating_record((rtt / 2).max(1));
        }
    }
    // Tell the peer to leave: a sample with seq u64::MAX - 1, or end of stream.
    end.send(&sample(state, 0, u64::MAX - 1), name)?;
    Ok(PingPong {
        transport: name.to_string(),
        pinned,
        cpus_held_awake: false,
        round_trips,
        one_way_us: percentiles(&h),
    })
}

/// The zenoh port of the ping-pong's peer.
const ZENOH_PORT: u16 = 7448;

/// zenoh between two namespaces: this end on a thread moved into the first (so that zenoh's
/// threads, started from it, live there too), the peer started in the second.
fn zenoh_ping_pong(
    exe: &std::path::Path,
    pinned: bool,
    round_trips: u64,
    state: &VehicleState,
) -> Result<PingPong, IpcBenchError> {
    use std::os::unix::process::CommandExt;
    let name = Transport::ZenohNetns.name();
    let namespaces =
        bridge::netns::Namespaces::create(std::process::id(), &["zpa".into(), "zpb".into()])?;
    let hosts = namespaces.hosts();
    let (here, there) = (hosts[0].clone(), hosts[1].clone());
    let peer_endpoint = format!("tcp/{}:{ZENOH_PORT}", there.address);
    let key = format!("bench/{}", std::process::id());
    let there_ns = bridge::netns::open(&there.ns)?;
    let mut cmd = Command::new(exe);
    cmd.args([
        "ipc-peer",
        "--transport",
        name,
        "--namespace",
        &key,
        "--socket",
    ])
    .arg(&peer_endpoint)
    .stdin(Stdio::null())
    .stdout(Stdio::null());
    if pinned {
        cmd.arg("--cpu").arg("1");
    }
    // SAFETY: between fork and exec the child only makes the setns system call.
    unsafe {
        cmd.pre_exec(move || bridge::netns::enter(&there_ns));
    }
    let mut child = cmd.spawn().map_err(|source| IpcBenchError::Io {
        transport: name,
        what: "starting the peer",
        source,
    })?;
    let here_ns = bridge::netns::open(&here.ns)?;
    let result = std::thread::scope(|scope| {
        scope
            .spawn(|| {
                bridge::netns::enter(&here_ns).map_err(|source| IpcBenchError::Io {
                    transport: name,
                    what: "entering the namespace",
                    source,
                })?;
                if pinned {
                    pin(0);
                }
                let mut end = End::zenoh(
                    &key,
                    &[],
                    std::slice::from_ref(&peer_endpoint),
                    "ping",
                    "pong",
                )?;
                measure(&mut end, state, round_trips, name, pinned)
            })
            .join()
            .unwrap_or_else(|_| Err(IpcBenchError::Zenoh("the measuring thread panicked".into())))
    });
    finish_child(&mut child);
    drop(namespaces);
    result
}

/// The calling thread's CPU affinity, to put back after pinning.
struct SavedAffinity(Option<CpuSet>);

impl SavedAffinity {
    fn save() -> Self {
        Self(sched_getaffinity(Pid::from_raw(0)).ok())
    }

    fn restore(&self) {
        if let Some(set) = &self.0 {
            // Refused, the thread keeps the pinning of the measurement: nothing to put back.
            let _ = sched_setaffinity(Pid::from_raw(0), set);
        }
    }
}

fn finish_child(child: &mut Child) {
    drop(child.stdin.take());
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// One end of a ping-pong. There is one per process and it never moves, so the iceoryx2
/// variant stays inline (no pointer to follow on the measured path).
#[allow(clippy::large_enum_variant)]
enum End {
    Iceoryx {
        outbox: Outbox<VehicleStateSample>,
        inbox: Checked<VehicleStateSample>,
        wake: bool,
        _ipc: RunIpc,
    },
    Stream(Box<dyn Read>, Box<dyn Write>),
    Zenoh {
        publisher: zenoh::pubsub::Publisher<'static>,
        arrived: std::sync::mpsc::Receiver<Vec<u8>>,
        _subscriber: zenoh::pubsub::Subscriber<()>,
        _session: zenoh::Session,
    },
}

impl End {
    /// An iceoryx2 end in `namespace` as node `node`: receiving the states of aircraft `from`,
    /// sending as aircraft `to`, with a listener and notifier if the transport is event-driven.
    fn iceoryx(
        namespace: &str,
        transport: Transport,
        node: &str,
        from: u32,
        to: u32,
    ) -> Result<Self, IpcBenchError> {
        let wake = transport == Transport::IceoryxEvent;
        let ipc = RunIpc::open(namespace, node, 2)?;
        Ok(End::Iceoryx {
            inbox: ipc.subscriber(Topic::state(from), wake)?,
            outbox: ipc.publisher(Topic::state(to), wake)?,
            wake,
            _ipc: ipc,
        })
    }

    /// A zenoh end listening on `listen`, connecting to `connect`, putting on `<key>/<out>`
    /// and taking `<key>/<inward>` (the bridge's settings: peer mode, no scouting, real-time
    /// priority, express, reliable).
    fn zenoh(
        key: &str,
        listen: &[String],
        connect: &[String],
        out: &str,
        inward: &str,
    ) -> Result<Self, IpcBenchError> {
        use zenoh::Wait;
        let z = |e: zenoh::Error| IpcBenchError::Zenoh(e.to_string());
        let c = bridge::bridge::peer_config(listen, connect)
            .map_err(|e| IpcBenchError::Zenoh(e.to_string()))?;
        let session = zenoh::open(c).wait().map_err(z)?;
        let publisher = session
            .declare_publisher(format!("{key}/{out}"))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .priority(zenoh::qos::Priority::RealTime)
            .express(true)
            .wait()
            .map_err(z)?;
        let (tx, rx) = std::sync::mpsc::channel();
        let subscriber = session
            .declare_subscriber(format!("{key}/{inward}"))
            .callback(move |s: zenoh::sample::Sample| {
                let _ = tx.send(s.payload().to_bytes().into_owned());
            })
            .wait()
            .map_err(z)?;
        Ok(End::Zenoh {
            publisher,
            arrived: rx,
            _subscriber: subscriber,
            _session: session,
        })
    }

    fn send(&mut self, s: &VehicleStateSample, name: &'static str) -> Result<(), IpcBenchError> {
        match self {
            End::Zenoh { publisher, .. } => {
                use zenoh::Wait;
                publisher
                    .put(s.as_bytes().to_vec())
                    .wait()
                    .map_err(|e| IpcBenchError::Zenoh(e.to_string()))
            }
            End::Iceoryx { outbox, .. } => Ok(outbox.publish(*s)?),
            End::Stream(_, w) => w
                .write_all(s.as_bytes())
                .map_err(|source| IpcBenchError::Io {
                    transport: name,
                    what: "writing",
                    source,
                }),
        }
    }

    /// The next sample, waiting for it (spinning, or asleep on the listener) up to `timeout`.
    fn receive(
        &mut self,
        timeout: Duration,
        name: &'static str,
    ) -> Result<Option<VehicleStateSample>, IpcBenchError> {
        match self {
            End::Iceoryx { inbox, wake, .. } => {
                let deadline = Instant::now() + timeout;
                loop {
                    if let Some(s) = inbox.take()? {
                        return Ok(Some(s));
                    }
                    let now = Instant::now();
                    if now >= deadline {
                        return Ok(None);
                    }
                    if *wake {
                        inbox.wait(deadline - now)?;
                    } else {
                        std::hint::spin_loop();
                    }
                }
            }
            End::Zenoh { arrived, .. } => match arrived.recv_timeout(timeout) {
                Ok(bytes) => Ok(VehicleStateSample::from_bytes(&bytes)),
                Err(_) => Ok(None),
            },
            End::Stream(r, _) => {
                let mut buf = [0u8; SAMPLE_BYTES];
                match r.read_exact(&mut buf) {
                    Ok(()) => Ok(VehicleStateSample::from_bytes(&buf)),
                    Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Ok(None),
                    Err(source) => Err(IpcBenchError::Io {
                        transport: name,
                        what: "reading",
                        source,
                    }),
                }
            }
        }
    }

    /// Waits for the echo of ping `seq` (the peer puts the ping's seq in `time_s`).
    fn receive_echo(&mut self, seq: u64, name: &'static str) -> Result<(), IpcBenchError> {
        loop {
            match self.receive(PEER_TIMEOUT, name)? {
                Some(s) if s.time_s as u64 == seq => return Ok(()),
                Some(_) => continue,
                None => {
                    return Err(IpcBenchError::Timeout {
                        transport: name,
                        seconds: PEER_TIMEOUT.as_secs(),
                    });
                }
            }
        }
    }

    /// Until the peer answers: iceoryx2 delivers only to subscribers that exist when a sample is
    /// sent, so pings are repeated every 10 ms until one comes back. Echoes of earlier pings
    /// that arrive within a ping's 10 ms are passed over, not answered with a new ping: a new
    /// ping for each stale echo would keep the exchange one echo behind for ever.
    fn connect(
        &mut self,
        state: &VehicleState,
        seq: &mut u64,
        name: &'static str,
    ) -> Result<(), IpcBenchError> {
        let deadline = Instant::now() + PEER_TIMEOUT;
        while Instant::now() < deadline {
            *seq += 1;
            self.send(&sample(state, 0, *seq), name)?;
            let window_end = Instant::now() + Duration::from_millis(10);
            loop {
                let left = window_end.saturating_duration_since(Instant::now());
                match self.receive(left, name)? {
                    Some(s) if s.time_s as u64 == *seq => return Ok(()),
                    Some(_) if !left.is_zero() => continue,
                    _ => break,
                }
            }
        }
        Err(IpcBenchError::Timeout {
            transport: name,
            seconds: PEER_TIMEOUT.as_secs(),
        })
    }
}

/// The peer's side (`bench ipc-peer`): echoes every sample until told to stop or the stream
/// ends. Its answer carries the ping's sequence number in `time_s`, with a sequence of its own.
pub fn peer(
    transport: Transport,
    namespace: &str,
    socket: &std::path::Path,
    cpu: Option<usize>,
) -> Result<(), IpcBenchError> {
    let name = transport.name();
    if let Some(cpu) = cpu {
        pin(cpu);
    }
    let mut end = match transport {
        Transport::IceoryxPolled | Transport::IceoryxEvent => {
            End::iceoryx(namespace, transport, "bench_pong", 0, 1)?
        }
        Transport::UnixSocket => {
            let stream = UnixStream::connect(socket).map_err(|source| IpcBenchError::Io {
                transport: name,
                what: "connecting",
                source,
            })?;
            let read = stream.try_clone().map_err(|source| IpcBenchError::Io {
                transport: name,
                what: "socket",
                source,
            })?;
            End::Stream(Box::new(read), Box::new(stream))
        }
        Transport::Pipe => End::Stream(
            Box::new(std::io::stdin().lock()),
            Box::new(std::io::stdout().lock()),
        ),
        // The namespace names the key, the socket the endpoint to listen on.
        Transport::ZenohNetns => End::zenoh(
            namespace,
            &[socket.display().to_string()],
            &[],
            "pong",
            "ping",
        )?,
    };
    let mut seq = 0u64;
    while let Some(ping) = end.receive(PEER_TIMEOUT, name)? {
        if ping.stamp.seq == u64::MAX - 1 {
            break;
        }
        seq += 1;
        let mut pong = ping;
        pong.vehicle = 1;
        pong.stamp.seq = seq;
        pong.time_s = ping.stamp.seq as f64;
        end.send(&pong, name)?;
        if let End::Stream(_, w) = &mut end {
            w.flush().map_err(|source| IpcBenchError::Io {
                transport: name,
                what: "flushing",
                source,
            })?;
        }
    }
    Ok(())
}

/// The floor: two threads of this process bouncing one 64-byte-aligned cache line, each
/// spinning until the other's write shows.
pub fn cache_line_floor(pinned: bool, round_trips: u64) -> Result<PingPong, IpcBenchError> {
    #[repr(align(64))]
    struct Line(AtomicU64);
    let cpus = runtime::process::pinnable_cpus();
    if pinned && cpus < 2 {
        return Err(IpcBenchError::NotEnoughCpus(cpus));
    }
    let line = Line(AtomicU64::new(0));
    let warm = warm_up_round_trips(round_trips);
    let total = warm + round_trips;
    let mut h = histogram_ns();
    let saved = SavedAffinity::save();
    std::thread::scope(|scope| {
        scope.spawn(|| {
            if pinned {
                pin(1);
            }
            for i in 0..total {
                let ping = 2 * i + 1;
                while line.0.load(Ordering::Acquire) != ping {
                    std::hint::spin_loop();
                }
                line.0.store(ping + 1, Ordering::Release);
            }
        });
        if pinned {
            pin(0);
        }
        for i in 0..total {
            let ping = 2 * i + 1;
            let started = Instant::now();
            line.0.store(ping, Ordering::Release);
            while line.0.load(Ordering::Acquire) != ping + 1 {
                std::hint::spin_loop();
            }
            if i >= warm {
                h.saturating_record((started.elapsed().as_nanos() as u64 / 2).max(1));
            }
        }
    });
    saved.restore();
    Ok(PingPong {
        transport: "cache-line".into(),
        pinned,
        cpus_held_awake: false,
        round_trips,
        one_way_us: percentiles(&h),
    })
}
