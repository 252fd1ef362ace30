//! Printing to standard output that a closed reader does not turn into a panic.
//!
//! `println!` panics when stdout is a pipe whose reader has gone (`formation check FILE | head
//! -1`). A command's output is for its reader: when the reader stops reading, what it did not
//! read is not needed, and the command goes on (a run still flies and writes its report file).
//! [`outln!`](crate::outln) and [`out!`](crate::out) print like `println!` and `print!` and
//! drop the text when stdout is closed.

use std::fmt;
use std::io::Write;

/// Writes `args` to stdout; a write that fails (the reader has gone) is dropped.
pub fn write_out(args: fmt::Arguments<'_>) {
    let mut out = std::io::stdout().lock();
    // A closed stdout has no one to tell; stderr stays for what matters.
    let _ = out.write_fmt(args).and_then(|()| out.flush());
}

/// `print!` that a closed stdout does not make panic (see [`crate::stdout`]).
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdout::write_out(format_args!($($arg)*))
    };
}

/// `println!` that a closed stdout does not make panic (see [`crate::stdout`]).
#[macro_export]
macro_rules! outln {
    () => {
        $crate::stdout::write_out(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdout::write_out(format_args!("{}\n", format_args!($($arg)*)))
    };
}
