//! `autopilot_proc`: one aircraft's autopilot process (normally started by `formation run`).

#[global_allocator]
static ALLOCATOR: shared::alloc_count::CountingAllocator = shared::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    autopilot_proc::process_loop::process_main()
}
