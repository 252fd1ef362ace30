//! A peer that sends garbage or foreign samples on the run's keys: every one dropped and
//! counted by the bridge, never published on the host; a good sample goes through as sent.
//! Real zenoh sessions over TCP on the loopback interface (no root needed).

use bridge::bridge::{Bridge, BridgeConfig, HostRole, key_of};
use nalgebra::Vector3;
use runtime::process::untraced_stamp;
use shared::samples::VehicleStateSample;
use shared::topic::{Sample, Topic};
use shared::{SimTime, VehicleState};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn level(time_s: f64) -> VehicleState {
    VehicleState {
        time_s,
        position_ned_m: Vector3::new(0.0, 0.0, -100.0),
        velocity_ned_mps: Vector3::new(25.0, 0.0, 0.0),
        roll_rad: 0.0,
        pitch_rad: 0.05,
        yaw_rad: 0.0,
        omega_body_rps: Vector3::zeros(),
        airspeed_mps: 25.0,
        alpha_rad: 0.05,
        beta_rad: 0.0,
        course_rad: 0.0,
        flight_path_rad: 0.0,
        ground_speed_mps: 25.0,
    }
}

#[test]
fn garbage_and_foreign_samples_are_dropped_and_counted_and_good_ones_go_through() {
    let run = format!("rcpt{}", std::process::id());
    let namespace = format!("bridgetest_{}", std::process::id());
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel();
    // The aircraft host's bridge, on its own thread (its iceoryx2 ports stay on it).
    let bridge = {
        let (run, namespace, endpoint, stop) = (
            run.clone(),
            namespace.clone(),
            endpoint.clone(),
            Arc::clone(&stop),
        );
        std::thread::spawn(move || {
            let ipc = runtime::ipc::RunIpc::open(&namespace, "bridge_a0", 3).unwrap();
            let config = BridgeConfig {
                run,
                host: "a0".into(),
                role: HostRole::Aircraft(vec![0]),
                vehicles: 3,
                listen: vec![endpoint],
                connect: vec![],
                peers: vec!["world".into()],
                block: true,
                plan: None,
                fetch_plan: false,
                clocks: bridge::bridge::Clocks::Shared,
                world: "world".into(),
                aircraft_hosts: vec!["a0".into(), "x1".into(), "x2".into()],
            };
            let b = Bridge::open(config, &ipc).unwrap();
            let (_commands_tx, commands) = mpsc::channel();
            b.run(
                &namespace,
                Duration::from_secs(20),
                &mut |event| {
                    if event == bridge::bridge::BridgeEvent::Ready {
                        ready_tx.send(()).unwrap();
                    }
                },
                &commands,
                &stop,
            )
        })
    };
    // A local subscriber on the host, as its autopilot would be.
    let ipc = runtime::ipc::RunIpc::open(&namespace, "autopilot", 3).unwrap();
    let mut state_in = ipc.subscriber(Topic::state(0), false).unwrap();
    // The peer: says hello as the world, and waits for the bridge's hello (so it knows the
    // bridge's subscriptions).
    let c = bridge::bridge::peer_config(&[], std::slice::from_ref(&endpoint)).unwrap();
    let peer = zenoh::open(c).wait().unwrap();
    let heard = peer
        .declare_subscriber(format!("fm/{run}/hello/a0"))
        .wait()
        .unwrap();
    let hello = format!("fm/{run}/hello/world");
    let began = Instant::now();
    let mut bridge_ready = false;
    let mut peer_knows = false;
    while !(bridge_ready && peer_knows) {
        assert!(began.elapsed() < Duration::from_secs(20), "no handshake");
        peer.put(&hello, "world").wait().unwrap();
        bridge_ready |= ready_rx.try_recv().is_ok();
        peer_knows |= heard
            .recv_timeout(Duration::from_millis(50))
            .ok()
            .flatten()
            .is_some();
    }
    let key = key_of(&run, Topic::state(0));
    let good = VehicleStateSample::new(
        untraced_stamp(7, SimTime::from_secs(0.035)),
        0,
        &level(0.035),
    );
    let forged =
        VehicleStateSample::new(untraced_stamp(8, SimTime::from_secs(0.04)), 2, &level(0.04));
    let mut nan = level(0.045);
    nan.airspeed_mps = f64::NAN;
    let not_finite = VehicleStateSample::new(untraced_stamp(9, SimTime::from_secs(0.045)), 0, &nan);
    let puts: Vec<Vec<u8>> = vec![
        b"not a sample at all".to_vec(),
        good.as_bytes()[..100].to_vec(),
        forged.as_bytes().to_vec(),
        not_finite.as_bytes().to_vec(),
        good.as_bytes().to_vec(),
        // The same sample again: its sequence number does not move forward.
        good.as_bytes().to_vec(),
    ];
    for p in &puts {
        peer.put(&key, p.clone()).wait().unwrap();
    }
    // What reached the host: exactly the good sample, as sent.
    let began = Instant::now();
    let mut got = Vec::new();
    while began.elapsed() < Duration::from_secs(3) && got.is_empty() {
        if let Some(s) = state_in.take().unwrap() {
            got.push(s);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(300));
    while let Some(s) = state_in.take().unwrap() {
        got.push(s);
    }
    stop.store(true, Ordering::Relaxed);
    let stats = bridge.join().unwrap().unwrap();
    assert_eq!(got.len(), 1, "{got:?}");
    assert_eq!(got[0].as_bytes(), good.as_bytes());
    assert_eq!(stats.received.samples, 1, "{stats:?}");
    assert_eq!(stats.dropped_invalid, 5, "{stats:?}");
    drop(state_in);
    drop(ipc);
    let _ = runtime::ipc::remove_run_files(&namespace);
}
