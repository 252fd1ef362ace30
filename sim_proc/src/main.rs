//! `sim_proc`: the plant process of the formation stack (normally started by `formation run`).

fn main() -> std::process::ExitCode {
    sim_proc::process_loop::process_main()
}
