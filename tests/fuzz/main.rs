//! A seeded mutation harness over every input parser: the weights (safetensors header and the
//! `mrgnet` metadata, then the session that takes the tensors), features (safetensors and npy),
//! kinematics (text and gzip) and transcriptions. Valid files are truncated at every structural
//! boundary, bit-flipped, given numbers at and around integer limits, huge, negative and
//! non-finite values, and odd encodings. Every case must end in a value or an error that names
//! the file, never a panic, and no case may allocate far past the input cap.
//!
//! One test runs every target in turn, so the allocation peak it measures is its own.

#[path = "../common/mod.rs"]
mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::HashMap;
use std::io::Write;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use common::{parts, serialize};
use mrgnet::io::features::features_from_bytes;
use mrgnet::io::kinematics::{decode_text, parse_kinematics};
use mrgnet::io::tensors::npy_from_bytes;
use mrgnet::io::transcription::{labels_at, parse_transcription};
use mrgnet::model::{Session, Weights};
use mrgnet::rng::Rng;
use mrgnet::{Context, ContextOptions};
use safetensors::Dtype;

/// Counts live heap bytes and their peak, so each case's allocation can be bounded.
struct Counting;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// The cap the harness runs under, and what one case may allocate beyond what is live before
/// it: the capped input, its decoded copy and what parsing builds from it.
const CAP_MIB: u64 = 16;
const CASE_BUDGET: usize = (6 * CAP_MIB as usize) << 20;

/// Integers and floats at and around the limits a parser might trip on.
const EXTREMES: &[&str] = &[
    "0",
    "-1",
    "1",
    "2147483647",
    "2147483648",
    "4294967295",
    "4294967296",
    "9007199254740993",
    "9223372036854775807",
    "18446744073709551615",
    "18446744073709551616",
    "-9223372036854775808",
    "1e308",
    "1e309",
    "-1e309",
    "NaN",
    "inf",
    "-inf",
    "1.5",
    "-0",
    "\"7\"",
    "null",
];

/// The longest error message a case may give: it quotes at most a few values of its input.
const MAX_ERROR_BYTES: usize = 2000;

fn cut(e: &str) -> String {
    e.chars().take(300).collect()
}

#[derive(Default)]
struct Tally {
    cases: usize,
    errors: usize,
    defects: Vec<String>,
}

impl Tally {
    /// Run one case: it must return (Ok or an error naming `name`), not panic, and stay in the
    /// allocation budget.
    fn case(
        &mut self,
        target: &str,
        name: &str,
        what: &str,
        f: impl FnOnce() -> Result<(), String>,
    ) {
        self.cases += 1;
        let before = LIVE.load(Ordering::Relaxed);
        PEAK.store(before, Ordering::Relaxed);
        let r = catch_unwind(AssertUnwindSafe(f));
        let grew = PEAK.load(Ordering::Relaxed).saturating_sub(before);
        let mut defect = |m: String| {
            if self.defects.len() < 40 {
                self.defects.push(format!("{target} ({what}): {m}"));
            }
        };
        match r {
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                defect(format!("panicked: {msg}"));
            }
            Ok(Err(e)) => {
                self.errors += 1;
                if !e.contains(name) {
                    defect(format!("error does not name {name}: {}", cut(&e)));
                }
                if e.len() > MAX_ERROR_BYTES {
                    defect(format!("an error of {} bytes: {}", e.len(), cut(&e)));
                }
            }
            Ok(Ok(())) => {}
        }
        if grew > CASE_BUDGET {
            defect(format!("allocated {} MiB", grew >> 20));
        }
    }
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name),
    )
    .unwrap()
}

fn pick<'a, T>(rng: &mut Rng, v: &'a [T]) -> &'a T {
    &v[(rng.next_u64() % v.len() as u64) as usize]
}

fn below(rng: &mut Rng, n: usize) -> usize {
    (rng.next_u64() % n.max(1) as u64) as usize
}

/// Flip 1 to 8 random bits, biased to the first `hot` bytes (a header) half the time.
fn flip_bits(rng: &mut Rng, mut b: Vec<u8>, hot: usize) -> Vec<u8> {
    for _ in 0..1 + below(rng, 8) {
        let range = if rng.next_u64().is_multiple_of(2) {
            hot.min(b.len())
        } else {
            b.len()
        };
        if range > 0 {
            let i = below(rng, range);
            b[i] ^= 1 << below(rng, 8);
        }
    }
    b
}

/// Replace one number token of `text` with an extreme value (digits runs, signs, exponents).
fn extreme_number(rng: &mut Rng, text: &str) -> String {
    let bytes = text.as_bytes();
    let starts: Vec<usize> = (0..bytes.len())
        .filter(|&i| {
            (bytes[i].is_ascii_digit() || bytes[i] == b'-')
                && (i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'.'))
        })
        .collect();
    if starts.is_empty() {
        return text.to_string();
    }
    let s = *pick(rng, &starts);
    let mut e = s + 1;
    while e < bytes.len() && (bytes[e].is_ascii_digit() || b".eE+-".contains(&bytes[e])) {
        e += 1;
    }
    format!("{}{}{}", &text[..s], pick(rng, EXTREMES), &text[e..])
}

/// Odd encodings and bytes: a BOM, CRLF, NUL, invalid UTF-8, UTF-16, tabs, a huge line.
fn odd_encoding(rng: &mut Rng, text: &str) -> Vec<u8> {
    match below(rng, 8) {
        0 => [b"\xef\xbb\xbf".as_slice(), text.as_bytes()].concat(),
        1 => text.replace('\n', "\r\n").into_bytes(),
        2 => {
            let mut b = text.as_bytes().to_vec();
            let i = below(rng, b.len());
            b.insert(i, 0);
            b
        }
        3 => {
            let mut b = text.as_bytes().to_vec();
            let i = below(rng, b.len());
            b.insert(i, 0xff);
            b
        }
        4 => text.encode_utf16().flat_map(|u| u.to_le_bytes()).collect(),
        5 => text.replace(' ', "\t").into_bytes(),
        6 => format!("{}\n{text}", "9".repeat(100_000)).into_bytes(),
        _ => text.replace('\n', "\n\u{feff}").into_bytes(),
    }
}

/// Cut at every line start and at a few random points.
fn line_cuts(rng: &mut Rng, b: &[u8]) -> Vec<usize> {
    let mut cuts: Vec<usize> = (0..b.len())
        .filter(|&i| b[i] == b'\n')
        .map(|i| i + 1)
        .collect();
    cuts.extend((0..8).map(|_| below(rng, b.len())));
    cuts.push(0);
    cuts
}

fn gzip(b: &[u8]) -> Vec<u8> {
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(b).unwrap();
    gz.finish().unwrap()
}

/// The header of a safetensors file as text, and where its data starts.
fn header(bytes: &[u8]) -> (String, usize) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    (String::from_utf8(bytes[8..8 + n].to_vec()).unwrap(), 8 + n)
}

/// `bytes` with its header replaced by `h` (the length prefix updated, the data kept).
fn with_header(bytes: &[u8], h: &str) -> Vec<u8> {
    let (_, data_start) = header(bytes);
    [
        &(h.len() as u64).to_le_bytes()[..],
        h.as_bytes(),
        &bytes[data_start..],
    ]
    .concat()
}

/// Binary mutations of a safetensors file: truncations at its structural boundaries, bit flips,
/// extreme numbers in its header (shapes, offsets, the metadata's JSON).
fn safetensors_mutations(rng: &mut Rng, valid: &[u8], n: usize) -> Vec<(String, Vec<u8>)> {
    let (h, data_start) = header(valid);
    let mut out = Vec::new();
    for cut in [
        0,
        1,
        7,
        8,
        9,
        data_start - 1,
        data_start,
        data_start + 1,
        valid.len() - 1,
    ] {
        out.push((format!("truncated at {cut}"), valid[..cut].to_vec()));
    }
    for _ in 0..n {
        let m = match below(rng, 4) {
            0 => (
                "bits flipped".into(),
                flip_bits(rng, valid.to_vec(), data_start),
            ),
            1 => {
                let cut = below(rng, valid.len());
                (format!("truncated at {cut}"), valid[..cut].to_vec())
            }
            2 => (
                "header number".into(),
                with_header(valid, &extreme_number(rng, &h)),
            ),
            _ => {
                // The header claims a length past the file, or a huge one.
                let mut b = valid.to_vec();
                let claim = *pick(rng, &[u64::MAX, 1 << 40, valid.len() as u64, 0]);
                b[..8].copy_from_slice(&claim.to_le_bytes());
                ("header length".into(), b)
            }
        };
        out.push(m);
    }
    out
}

/// IEEE half bits of `x` (normal range only, enough for test data).
fn half_bits(x: f32) -> u16 {
    let b = x.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    let exp = ((b >> 23) & 0xff) as i32 - 127 + 15;
    if x == 0.0 || exp <= 0 {
        return sign;
    }
    sign | ((exp as u16) << 10) | ((b >> 13) & 0x3ff) as u16
}

fn npy_with_header(dict: &str, body: &[u8]) -> Vec<u8> {
    let mut h = dict.trim_end().to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    [
        b"\x93NUMPY\x01\x00".as_slice(),
        &(h.len() as u16).to_le_bytes(),
        h.as_bytes(),
        body,
    ]
    .concat()
}

fn npy(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}), }}",
        dims.join(", ")
    );
    let body: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    npy_with_header(&dict, &body)
}

mod parsers;
