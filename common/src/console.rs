//! The processes' lines on stdout and stderr, written so that they never take a process down.
//!
//! The launcher reads every process's output through pipes. When it is killed, the pipes break,
//! and `println!` / `eprintln!` panic on the next line ("failed printing to stdout: Broken
//! pipe"), which aborts the process mid-run. A line nobody can read any more is dropped
//! instead: the run's outcome is in its files (the predictions log, the report), not in its
//! output, and the process ends the way its supervisor's death asks (see `transport`).

use std::fmt::Arguments;
use std::io::Write;

/// One line on stderr (what a person watching reads); dropped if stderr is closed.
pub fn status_line(line: Arguments<'_>) {
    let _unread = writeln!(std::io::stderr(), "{line}");
}

/// One line on stdout (what the launcher parses: `ready`, `summary ...`); dropped if stdout
/// is closed.
pub fn output_line(line: Arguments<'_>) {
    let _unread = writeln!(std::io::stdout(), "{line}");
}

/// `eprintln!` that survives a closed stderr.
#[macro_export]
macro_rules! status {
    ($($arg:tt)*) => {
        $crate::console::status_line(format_args!($($arg)*))
    };
}

/// `println!` that survives a closed stdout.
#[macro_export]
macro_rules! output {
    ($($arg:tt)*) => {
        $crate::console::output_line(format_args!($($arg)*))
    };
}
