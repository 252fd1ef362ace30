//! What the integration tests of the figures and the log share.

/// Runs `formation` with `args` and insists that it succeeds (its stderr in the message if not).
pub fn formation_ok(args: &[&str]) -> std::process::Output {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_formation"))
        .args(args)
        .output()
        .expect("run formation");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}
