//! One error type for the whole library. Every variant carries enough context (file, tensor,
//! adapter, limit) for the message alone to tell a user what to fix.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// No adapter could be found at all (or none on the requested backend).
    NoAdapter { backends: String },
    /// `--adapter NAME` / `MRGNET_ADAPTER` matched none of the adapters found.
    AdapterNotFound { wanted: String, found: Vec<String> },
    /// A backend name that is not one of vulkan, gl, metal, dx12.
    UnknownBackend(String),
    /// The adapter refused to create a device.
    RequestDevice(String),
    /// A tensor or dispatch larger than the adapter allows.
    TooLarge {
        what: String,
        size: u64,
        limit: u64,
        limit_name: &'static str,
    },
    /// Tensor shapes that do not fit together for an operation.
    Shape { op: &'static str, message: String },
    /// A validation or out-of-memory error reported by wgpu.
    Gpu(String),
    /// An input or weights file that is malformed. `path` may carry a `:line` or a tensor name.
    File { path: String, message: String },
    /// A file or folder the system could not read, write or create: `action` says which,
    /// `kind` what the system reported (callers match on it, never on the message).
    Io {
        path: String,
        action: &'static str,
        kind: std::io::ErrorKind,
        message: String,
    },
    /// A request that cannot be served as asked (missing input, conflicting options).
    Usage(String),
}

pub type Result<T> = std::result::Result<T, Error>;

/// A list as an error message quotes it: whole when short, else its first values and its length,
/// so that a file with a million entries does not give a megabyte of message.
pub fn brief<T: std::fmt::Debug>(list: &[T]) -> String {
    const SHOWN: usize = 5;
    if list.len() <= SHOWN {
        return format!("{list:?}");
    }
    let head: Vec<String> = list[..SHOWN].iter().map(|x| format!("{x:?}")).collect();
    format!("[{}, ...] ({} values)", head.join(", "), list.len())
}

/// `s` as it can be shown in a message: control and invisible characters escaped, long text cut.
pub fn shown(s: &str) -> String {
    const MAX: usize = 60;
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i == MAX {
            out.push('…');
            break;
        }
        let invisible = c.is_control()
            || matches!(
                c,
                '\u{feff}' | '\u{200b}'..='\u{200f}' | '\u{2028}' | '\u{2029}'
            );
        if invisible {
            out.extend(c.escape_unicode());
        } else {
            out.push(c);
        }
    }
    out
}

impl Error {
    pub fn file(path: impl std::fmt::Display, message: impl Into<String>) -> Self {
        Error::File {
            path: path.to_string(),
            message: message.into(),
        }
    }

    /// `path: cannot {action}: {err}`.
    pub fn io(path: impl std::fmt::Display, action: &'static str, err: &std::io::Error) -> Self {
        Error::Io {
            path: path.to_string(),
            action,
            kind: err.kind(),
            message: err.to_string(),
        }
    }

    pub fn usage(message: impl Into<String>) -> Self {
        Error::Usage(message.into())
    }

    pub(crate) fn shape(op: &'static str, message: impl Into<String>) -> Self {
        Error::Shape {
            op,
            message: message.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NoAdapter { backends } => write!(
                f,
                "no GPU or software adapter found (backends tried: {backends}). Install a Vulkan \
                 driver: on Debian/Ubuntu `apt-get install mesa-vulkan-drivers libvulkan1` gives \
                 the lavapipe software adapter; on Windows WARP (DX12) is built in"
            ),
            Error::AdapterNotFound { wanted, found } => {
                write!(f, "no adapter matches '{wanted}'; adapters found:")?;
                if found.is_empty() {
                    write!(f, " none")?;
                }
                for name in found {
                    write!(f, "\n  - {name}")?;
                }
                Ok(())
            }
            Error::UnknownBackend(name) => write!(
                f,
                "unknown backend '{name}': expected one of vulkan, gl, metal, dx12"
            ),
            Error::RequestDevice(msg) => write!(f, "the adapter refused to create a device: {msg}"),
            Error::TooLarge {
                what,
                size,
                limit,
                limit_name,
            } => write!(
                f,
                "{what} needs {size} but the adapter's {limit_name} is {limit}; use smaller inputs \
                 (fewer frames or a smaller batch) or an adapter with larger limits"
            ),
            Error::Shape { op, message } => write!(f, "{op}: {message}"),
            Error::Gpu(msg) => write!(f, "GPU error: {msg}"),
            Error::File { path, message } => write!(f, "{path}: {message}"),
            Error::Io {
                path,
                action,
                message,
                ..
            } => write!(f, "{path}: cannot {action}: {message}"),
            Error::Usage(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for Error {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invisible_characters_are_escaped() {
        assert_eq!(shown("G1\u{feff}"), "G1\\u{feff}");
        assert_eq!(shown("a\tb"), "a\\u{9}b");
        assert_eq!(shown(&"x".repeat(100)).chars().count(), 61);
    }
}
