//! Standard output that a closed pipe ends quietly (`mrgnet eval | head -1`), and standard error
//! that never panics. Rust's `println!` panics when the reader has gone; a command here stops
//! printing instead, still writes its files, and ends as it would have.

use std::fmt::Arguments;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

/// Set once a write to standard output failed: nothing more is printed there.
static CLOSED: AtomicBool = AtomicBool::new(false);
/// The first failure other than a closed pipe (a full disk behind a redirect): reported at exit.
static FAILED: Mutex<Option<std::io::Error>> = Mutex::new(None);

pub fn stdout(args: Arguments, newline: bool) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    if let Err(e) = write(&mut std::io::stdout().lock(), args, newline) {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            FAILED
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .get_or_insert(e);
        }
    }
}

pub fn stderr(args: Arguments, newline: bool) {
    let _ = write(&mut std::io::stderr().lock(), args, newline);
}

fn write(w: &mut impl Write, args: Arguments, newline: bool) -> std::io::Result<()> {
    w.write_fmt(args)?;
    if newline {
        w.write_all(b"\n")?;
    }
    w.flush()
}

/// A write to standard output that failed for another reason than its reader leaving.
pub fn failure() -> Option<std::io::Error> {
    FAILED.lock().unwrap_or_else(|p| p.into_inner()).take()
}

/// A line on standard output.
macro_rules! say {
    ($($t:tt)*) => { $crate::out::stdout(format_args!($($t)*), true) };
}
/// Text on standard output, no newline.
macro_rules! say_part {
    ($($t:tt)*) => { $crate::out::stdout(format_args!($($t)*), false) };
}
/// A line on standard error.
macro_rules! note {
    ($($t:tt)*) => { $crate::out::stderr(format_args!($($t)*), true) };
}
/// Text on standard error, no newline (a progress bar).
macro_rules! note_part {
    ($($t:tt)*) => { $crate::out::stderr(format_args!($($t)*), false) };
}
