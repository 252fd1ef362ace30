//! `autopilot_proc`: one aircraft's autopilot process (normally started by `formation run`).

#[global_allocator]
static ALLOCATOR: runtime::alloc_count::CountingAllocator = runtime::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    autopilot_proc::process_loop::process_main()
}
