//! `mpc_proc`: the formation MPC process (normally started by `formation run`).

#[global_allocator]
static ALLOCATOR: runtime::alloc_count::CountingAllocator = runtime::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    mpc_proc::process_loop::process_main()
}
