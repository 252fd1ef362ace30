//! `mpc_proc`: the formation MPC process (normally started by `formation run`).

fn main() -> std::process::ExitCode {
    mpc_proc::process_loop::process_main()
}
