//! `mpc_proc`: the formation MPC process (normally started by `formation run`).

#[global_allocator]
static ALLOCATOR: shared::alloc_count::CountingAllocator = shared::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    mpc_proc::process_loop::process_main()
}
