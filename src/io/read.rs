//! Reading input files under a size cap, so an endless stream or a small gzip that inflates to
//! gigabytes fails with a clear error instead of taking the machine's memory. The cap applies
//! to each file's bytes and to each decompressed text; `--max-input-mib` or
//! `MRGNET_MAX_INPUT_MIB` raises it.

use std::io::Read;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// The cap when nothing sets one: far above any JIGSAWS file (the default weights ~54 MB, a
/// fold's features ~11 MB, a trial's kinematics ~3 MB of text). A browser's is lower: a wasm32
/// module has 4 GiB in all, and parsed kinematics take about four times their text, so a small
/// gzip inflating to the native cap would take the page down rather than fail.
#[cfg(not(target_arch = "wasm32"))]
pub const DEFAULT_MAX_INPUT_MIB: u64 = 1024;
#[cfg(target_arch = "wasm32")]
pub const DEFAULT_MAX_INPUT_MIB: u64 = 256;
pub const MAX_INPUT_ENV: &str = "MRGNET_MAX_INPUT_MIB";

/// How a user past the cap goes on: a flag or variable in the CLI; a page cannot raise it.
#[cfg(not(target_arch = "wasm32"))]
const RAISE: &str = "raise it with --max-input-mib N or MRGNET_MAX_INPUT_MIB=N";
#[cfg(target_arch = "wasm32")]
const RAISE: &str = "the page cannot raise it: run the mrgnet CLI on inputs this large";

/// 0: not set here, so the environment or the default decides.
static MAX_INPUT_BYTES: AtomicU64 = AtomicU64::new(0);

/// Set the cap for this process (the CLI's `--max-input-mib`).
pub fn set_max_input_mib(mib: u64) {
    MAX_INPUT_BYTES.store(mib.saturating_mul(1 << 20).max(1), Ordering::Relaxed);
}

/// The cap in bytes: as set, else `MRGNET_MAX_INPUT_MIB`, else the default.
pub fn max_input_bytes() -> u64 {
    match MAX_INPUT_BYTES.load(Ordering::Relaxed) {
        0 => {
            let env = std::env::var(MAX_INPUT_ENV).ok();
            let mib = env
                .and_then(|v| v.trim().parse::<u64>().ok())
                .filter(|&m| m > 0);
            mib.unwrap_or(DEFAULT_MAX_INPUT_MIB).saturating_mul(1 << 20)
        }
        set => set,
    }
}

/// Where `bytes` of input are about to be made (sized before anything is allocated): past the
/// cap, why, saying how `what` compares with it and how to raise it.
pub fn over_cap(what: &str, bytes: u64) -> Option<String> {
    let cap = max_input_bytes();
    (bytes > cap).then(|| {
        format!(
            "{what} take {} MiB, more than the input cap of {} MiB; {RAISE}",
            bytes >> 20,
            cap >> 20
        )
    })
}

fn too_large(shown: &str, what: &str) -> Error {
    Error::file(
        shown,
        format!(
            "{what} is larger than the input cap of {} MiB; {RAISE}",
            max_input_bytes() >> 20
        ),
    )
}

/// Refuse `len` bytes already in memory past the cap, as [`read_file`] would have (a browser
/// is handed a file's bytes whole).
pub fn check_len(shown: &str, len: usize) -> Result<()> {
    if len as u64 > max_input_bytes() {
        return Err(too_large(shown, "the file"));
    }
    Ok(())
}

/// Everything `r` yields, up to the cap.
fn read_capped(shown: &str, what: &str, r: impl Read, action: &'static str) -> Result<Vec<u8>> {
    let cap = max_input_bytes();
    let mut out = Vec::new();
    r.take(cap.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|e| Error::io(shown, action, &e))?;
    if out.len() as u64 > cap {
        return Err(too_large(shown, what));
    }
    Ok(out)
}

/// A file's bytes, refused past the cap (checked while reading: a pipe or device has no size).
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    let shown = path.display().to_string();
    let f = std::fs::File::open(path).map_err(|e| Error::io(&shown, "read", &e))?;
    read_capped(&shown, "the file", f, "read")
}

/// A file's text (gunzipped when it starts with the gzip magic), refused past the cap.
pub fn read_text(path: &Path) -> Result<String> {
    let shown = path.display().to_string();
    decode_text(&shown, read_file(path)?)
}

/// Bytes as text: gunzipped (incrementally, up to the cap) when they start with the gzip
/// magic; a UTF-8 byte-order mark is dropped. `shown` names the file in errors.
pub fn decode_text(shown: &str, bytes: Vec<u8>) -> Result<String> {
    let bytes = if bytes.starts_with(&[0x1f, 0x8b]) {
        let gz = flate2::read::MultiGzDecoder::new(&bytes[..]);
        read_capped(shown, "the decompressed text", gz, "decompress").map_err(|e| match e {
            Error::Io { message, .. } => {
                Error::file(shown, format!("not a valid gzip file: {message}"))
            }
            other => other,
        })?
    } else {
        bytes
    };
    let text = String::from_utf8(bytes).map_err(|e| {
        Error::file(
            shown,
            format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })?;
    Ok(match text.strip_prefix('\u{feff}') {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn text_drops_a_bom_and_gunzips() {
        assert_eq!(
            decode_text("f", b"\xef\xbb\xbf1 2 G1\n".to_vec()).unwrap(),
            "1 2 G1\n"
        );
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(b"hello").unwrap();
        assert_eq!(decode_text("f", gz.finish().unwrap()).unwrap(), "hello");
        let e = decode_text("f.txt", vec![b'a', 0xff, b'b'])
            .unwrap_err()
            .to_string();
        assert_eq!(e, "f.txt: not UTF-8 text (invalid byte at offset 1)");
        let e = decode_text("f.gz", vec![0x1f, 0x8b, 1, 2, 3])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.gz: not a valid gzip file"), "{e}");
    }

    #[test]
    fn bytes_in_memory_past_the_cap_are_refused_naming_the_file() {
        let cap = max_input_bytes() as usize;
        assert!(check_len("w.safetensors", cap).is_ok());
        let e = check_len("w.safetensors", cap + 1).unwrap_err().to_string();
        assert!(
            e.starts_with("w.safetensors: the file is larger than the input cap of")
                && e.ends_with("raise it with --max-input-mib N or MRGNET_MAX_INPUT_MIB=N"),
            "{e}"
        );
    }
}
