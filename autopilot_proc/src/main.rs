//! `autopilot_proc`: one aircraft's autopilot process (normally started by `formation run`).

fn main() -> std::process::ExitCode {
    autopilot_proc::process_loop::process_main()
}
