//! `sim_proc`: the plant process of the formation stack (normally started by `formation run`).

#[global_allocator]
static ALLOCATOR: runtime::alloc_count::CountingAllocator = runtime::alloc_count::CountingAllocator;

fn main() -> std::process::ExitCode {
    sim_proc::process_loop::process_main()
}
