//! Ctrl-C and SIGTERM as a flag: a run polls it and ends itself cleanly (the stack stops its
//! processes, the in-process run stops between ticks, and either finishes its log) instead of
//! dying in the middle of a write.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};

/// Routes SIGINT and SIGTERM to the flag a run polls. Registered once per process, the first
/// time this is called; every run clears the flag when it starts.
pub fn interrupted() -> &'static Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&flag)) {
                eprintln!("formation: warning: cannot catch signal {signal}: {e}");
            }
        }
        flag
    })
}
