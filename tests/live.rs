//! `--live`: a run served to Foxglove as it flies. A client of Foxglove's WebSocket protocol
//! (the `foxglove` crate's own message types over `tungstenite`) subscribes to a run in process
//! and to a lockstep stack run, and what it decodes equals what the run's log recorded; a
//! client that stops reading changes nothing the run computes or exchanges.

use foxglove::Decode;
use foxglove::ws_protocol::JsonMessage;
use foxglove::ws_protocol::client::{Subscribe, Subscription};
use foxglove::ws_protocol::server::ServerMessage;
use std::collections::{BTreeMap, HashMap};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, ChildStdout, Command, Stdio};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket, stream::MaybeTlsStream};

mod common;

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("live");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A run started with a live view on a port of its own, waiting for its first client.
struct LiveRun {
    child: Child,
    url: String,
    stdout: BufReader<ChildStdout>,
}

fn start(args: &[&str]) -> LiveRun {
    let mut child = Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .args(["--live", "127.0.0.1:0", "--live-wait"])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    // The run says where it serves before it waits.
    let url = loop {
        line.clear();
        assert!(
            stdout.read_line(&mut line).unwrap() > 0,
            "{args:?}: the run ended before it served"
        );
        if let Some(rest) = line.strip_prefix("live: ws://") {
            break format!("ws://{}", rest.split_whitespace().next().unwrap());
        }
    };
    LiveRun { child, url, stdout }
}

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;

/// The advertised channels by topic: id, schema name, schema.
type Advertised = HashMap<String, (u64, String, Vec<u8>)>;

/// What a client's socket may buffer: the default, or a few kB (a client that stops reading is
/// then felt at once by the server, whose queue for it fills).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Buffer {
    Default,
    Small,
}

/// A TCP connection to `url`'s host and port.
fn tcp(url: &str, buffer: Buffer) -> TcpStream {
    use nix::sys::socket::{AddressFamily, SockFlag, SockType, SockaddrIn, sockopt};
    let addr: std::net::SocketAddrV4 = url.trim_start_matches("ws://").parse().unwrap();
    let fd = nix::sys::socket::socket(
        AddressFamily::Inet,
        SockType::Stream,
        SockFlag::empty(),
        None,
    )
    .unwrap();
    if buffer == Buffer::Small {
        // Before connecting: the window the connection opens with.
        nix::sys::socket::setsockopt(&fd, sockopt::RcvBuf, &4096).unwrap();
    }
    nix::sys::socket::connect(
        std::os::fd::AsRawFd::as_raw_fd(&fd),
        &SockaddrIn::from(addr),
    )
    .unwrap();
    TcpStream::from(fd)
}

/// Connects to `url` as Foxglove does, and reads the server's advertisements until every topic
/// of `topics` is advertised: returns each one's channel id, schema name and schema.
fn connect(url: &str, topics: &[&str], buffer: Buffer) -> (Socket, Advertised) {
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) =
        tungstenite::client(request, MaybeTlsStream::Plain(tcp(url, buffer))).unwrap();
    let mut channels = HashMap::new();
    while !topics.iter().all(|t| channels.contains_key(*t)) {
        if let Message::Text(text) = ws.read().unwrap()
            && let ServerMessage::Advertise(a) = ServerMessage::parse_json(&text).unwrap()
        {
            for c in &a.channels {
                let schema = c.decode_schema().unwrap();
                channels.insert(
                    c.topic.to_string(),
                    (c.id, c.schema_name.to_string(), schema),
                );
            }
        }
    }
    (ws, channels)
}

/// Subscribes to `topics`, subscription k to topics[k].
fn subscribe(ws: &mut Socket, channels: &Advertised, topics: &[&str]) {
    let subscriptions = topics
        .iter()
        .enumerate()
        .map(|(k, t)| Subscription::new(k as u32, channels[*t].0));
    ws.send(Message::text(Subscribe::new(subscriptions).to_string()))
        .unwrap();
}

/// Every message of each topic in the log at `path`: (log time, bytes).
fn logged(path: &std::path::Path, topics: &[&str]) -> BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    let bytes = std::fs::read(path).unwrap();
    let mut out: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if topics.contains(&m.channel.topic.as_str()) {
            out.entry(m.channel.topic.clone())
                .or_default()
                .push((m.log_time, m.data.to_vec()));
        }
    }
    out
}

/// Runs `args` live, subscribed to `/tf` and aircraft 0's states, reading everything until the
/// run closes the connection; checks that every message received is the log's, decoded
/// field for field, and returns how many of each were received.
fn live_equals_log(args: &[&str], log: &std::path::Path) -> (usize, usize) {
    let mut run = start(args);
    let topics = ["/tf", "/aircraft/0/state"];
    let (mut ws, channels) = connect(&run.url, &topics, Buffer::Default);
    subscribe(&mut ws, &channels, &topics);
    let mut received: Vec<Vec<(u64, Vec<u8>)>> = vec![Vec::new(); topics.len()];
    loop {
        match ws.read() {
            Ok(Message::Binary(data)) => {
                if let Ok(ServerMessage::MessageData(m)) = ServerMessage::parse_binary(&data) {
                    received[m.subscription_id as usize].push((m.log_time, m.data.to_vec()));
                }
            }
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
    assert!(run.child.wait().unwrap().success(), "{args:?}");
    let recorded = logged(log, &topics);
    // The state channel's schema, as the live view advertised it, decodes the states.
    let (_, schema_name, schema) = &channels["/aircraft/0/state"];
    assert_eq!(schema_name, "formation.VehicleState");
    let states = formation::log_codec::ProtoSchema::from_descriptors(schema_name, schema).unwrap();
    assert_eq!(channels["/tf"].1, "foxglove.FrameTransform");
    for (k, topic) in topics.iter().enumerate() {
        let by_time: HashMap<u64, Vec<&Vec<u8>>> =
            recorded[*topic]
                .iter()
                .fold(HashMap::new(), |mut m, (t, b)| {
                    m.entry(*t).or_default().push(b);
                    m
                });
        assert!(!received[k].is_empty(), "{topic}: nothing received");
        for (t, bytes) in &received[k] {
            let same_time = by_time
                .get(t)
                .unwrap_or_else(|| panic!("{topic} at {t} ns"));
            if *topic == "/tf" {
                let live = foxglove::messages::FrameTransform::decode(&bytes[..]).unwrap();
                let found = same_time
                    .iter()
                    .any(|b| foxglove::messages::FrameTransform::decode(&b[..]).unwrap() == live);
                assert!(found, "/tf at {t} ns: {live:?} is not in the log");
            } else {
                let live = states.decode(bytes).unwrap();
                let logged = states.decode(same_time[0]).unwrap();
                assert_eq!(live, logged, "state at {t} ns");
                assert_eq!(live["stamp"]["sim_time_ns"], *t);
            }
        }
    }
    (received[0].len(), received[1].len())
}

#[test]
fn a_live_client_decodes_the_states_the_in_process_run_logged() {
    let log = scratch("inprocess.mcap");
    let (tf, states) = live_equals_log(
        &[
            "run",
            "obstacles",
            "--inprocess",
            "--duration",
            "5",
            "--quiet",
            "--log",
            log.to_str().unwrap(),
        ],
        &log,
    );
    println!("in process: {tf} transforms and {states} states received, each the log's");
}

#[test]
fn a_live_client_decodes_the_states_the_lockstep_stack_logged() {
    let log = scratch("lockstep.mcap");
    let ns = format!("live-lockstep-{}", std::process::id());
    let (tf, states) = live_equals_log(
        &[
            "run",
            "triangle",
            "--clock",
            "lockstep",
            "--duration",
            "5",
            "--quiet",
            "--namespace",
            &ns,
            "--log",
            log.to_str().unwrap(),
        ],
        &log,
    );
    println!("lockstep: {tf} transforms and {states} states received, each the log's");
}

fn report(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Each loop's deadline misses, by process.
fn misses(r: &serde_json::Value) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    for kind in ["sim", "autopilot", "mpc"] {
        for l in r["loops"][kind].as_array().unwrap() {
            out.insert(
                l["process"].as_str().unwrap().to_string(),
                l["deadline_misses"].as_u64().unwrap(),
            );
        }
    }
    out
}

#[test]
fn a_client_that_stops_reading_costs_the_run_nothing() {
    let args = |ns: &str, report: &str| -> Vec<String> {
        [
            "run",
            "triangle",
            "--clock",
            "lockstep",
            // Long enough to fill the server's socket and its queue for the client: about
            // 15 MB of messages, against a send buffer of at most 4 MB.
            "--duration",
            "60",
            "--quiet",
            "--namespace",
            ns,
            "--report",
            report,
        ]
        .map(String::from)
        .to_vec()
    };
    let pid = std::process::id();
    let without = scratch("without-client.json");
    common::formation_ok(
        &args(&format!("live-none-{pid}"), without.to_str().unwrap())
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let with = scratch("stalled-client.json");
    let with_args = args(&format!("live-stalled-{pid}"), with.to_str().unwrap());
    let with_args: Vec<&str> = with_args.iter().map(String::as_str).collect();
    let mut run = start(&with_args);
    // Subscribes to every channel, then reads nothing more while the run flies.
    let (mut ws, channels) = connect(
        &run.url,
        &["/tf", "/scene", "/aircraft/2/plan"],
        Buffer::Small,
    );
    let topics: Vec<&str> = channels.keys().map(String::as_str).collect();
    subscribe(&mut ws, &channels, &topics);
    assert!(run.child.wait().unwrap().success());
    // What the run served, by its own count.
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut run.stdout, &mut rest).unwrap();
    let served: u64 = rest
        .lines()
        .find_map(|l| l.split_once(" closed (")?.1.split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no count of messages served in {rest}"));
    // What reached the client: what its socket held when the server let it go.
    let mut received = 0u64;
    while let Ok(m) = ws.read() {
        received += u64::from(m.is_binary());
    }
    assert!(
        received < served / 2,
        "the stalled client got {received} of {served} messages: it was not stalled"
    );
    let (a, b) = (report(&without), report(&with));
    assert_eq!(a["trajectory_digest"], b["trajectory_digest"]);
    assert_eq!(a["ipc"], b["ipc"], "every sample published, none lost");
    // Deadline misses are wall-clock events even in lockstep (a cycle's own work against its
    // period), so they are shown side by side, not compared: a test asserts no wall-clock time.
    let (ma, mb) = (misses(&a), misses(&b));
    println!(
        "a stalled client: {received} of {served} messages reached it; the trajectory and the \
         sample counts as without it; misses without a client {ma:?}, with it {mb:?}"
    );
}
