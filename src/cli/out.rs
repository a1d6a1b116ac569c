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
    let mut out = std::io::stdout().lock();
    let r = out
        .write_fmt(args)
        .and_then(|_| {
            if newline {
                out.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|_| out.flush());
    if let Err(e) = r {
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
    let mut err = std::io::stderr().lock();
    let _ = err
        .write_fmt(args)
        .and_then(|_| {
            if newline {
                err.write_all(b"\n")
            } else {
                Ok(())
            }
        })
        .and_then(|_| err.flush());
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
