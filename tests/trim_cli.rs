//! `formation trim`: the trim as a user asks for it on the command line.

use std::process::Command;

fn formation(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .output()
        .expect("run formation")
}

const KEYS: [&str; 18] = [
    "airspeed_mps",
    "gamma_rad",
    "turn_radius_m",
    "alpha_rad",
    "beta_rad",
    "phi_rad",
    "theta_rad",
    "u_mps",
    "v_mps",
    "w_mps",
    "p_rps",
    "q_rps",
    "r_rps",
    "delta_e_rad",
    "delta_a_rad",
    "delta_r_rad",
    "delta_t",
    "residual",
];

#[test]
fn json_trim_at_25_mps_has_every_key_and_balances() {
    let out = formation(&["trim", "--airspeed", "25", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    for key in KEYS {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert!(v["turn_radius_m"].is_null());
    assert_eq!(v["airspeed_mps"], 25.0);
    assert!(v["residual"].as_f64().unwrap() < 1e-10);
    let alpha = v["alpha_rad"].as_f64().unwrap();
    let (u, w) = (v["u_mps"].as_f64().unwrap(), v["w_mps"].as_f64().unwrap());
    assert!((w.atan2(u) - alpha).abs() < 1e-12);
    assert!((u.hypot(w) - 25.0).abs() < 1e-9);
    let throttle = v["delta_t"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&throttle));
}

#[test]
fn json_turning_climb_reports_radius_and_bank() {
    let out = formation(&[
        "trim",
        "--airspeed",
        "25",
        "--gamma",
        "3",
        "--radius",
        "-200",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["turn_radius_m"], -200.0);
    assert!((v["gamma_rad"].as_f64().unwrap() - 3f64.to_radians()).abs() < 1e-15);
    // A left turn banks left.
    assert!(v["phi_rad"].as_f64().unwrap() < -0.2);
}

#[test]
fn text_trim_prints_a_table() {
    let out = formation(&["trim", "--airspeed", "25"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("throttle") && text.contains("alpha") && text.contains("residual"));
}

#[test]
fn bad_arguments_exit_2_with_one_line() {
    for args in [
        &["trim", "--airspeed", "0"][..],
        &["trim", "--airspeed", "-5"],
        &["trim", "--airspeed", "NaN"],
        &["trim", "--airspeed", "abc"],
        &["trim", "--airspeed", "25", "--radius", "10"],
        &["trim", "--airspeed", "25", "--radius", "0"],
        &["trim", "--airspeed", "25", "--gamma", "95"],
        &["trim"],
        &["fly-to-the-moon"],
    ] {
        let out = formation(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("formation: "), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}
