//! A seeded mutation harness over every input parser: the weights (safetensors header and the
//! `mrgnet` metadata, then the session that takes the tensors), features (safetensors and npy),
//! kinematics (text and gzip) and transcriptions. Valid files are truncated at every structural
//! boundary, bit-flipped, given numbers at and around integer limits, huge, negative and
//! non-finite values, and odd encodings. Every case must end in a value or an error that names
//! the file, never a panic, and no case may allocate far past the input cap.
//!
//! One test runs every target in turn, so the allocation peak it measures is its own.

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

#[test]
fn every_parser_survives_mutated_inputs() {
    mrgnet::io::read::set_max_input_mib(CAP_MIB);
    let start = Instant::now();
    let mut rng = Rng::new(20261216);
    let mut t = Tally::default();
    let mut per_target: Vec<(&str, usize)> = Vec::new();

    // Weights: the safetensors layer, then the metadata's JSON, then (a sample) the session.
    let name = "fuzz.weights.safetensors";
    let valid = fixture("features_mrgnet_seed0.weights.safetensors");
    let valid_weights = valid.clone();
    let mut parsed_ok = Vec::new();
    let before = t.cases;
    for (what, b) in safetensors_mutations(&mut rng, &valid, 900) {
        let mut ok = false;
        t.case("weights", name, &what, || {
            Weights::from_bytes(name, &b).map_err(|e| e.to_string())?;
            ok = true;
            Ok(())
        });
        if ok && what == "bits flipped" {
            parsed_ok.push(b);
        }
    }
    let (entries, meta) = parts(&valid);
    let json = meta["mrgnet"].clone();
    for i in 0..900 {
        let mut m = meta.clone();
        let what = match i % 3 {
            0 => {
                m.insert("mrgnet".into(), extreme_number(&mut rng, &json));
                "metadata number"
            }
            1 => {
                // A value of the wrong type for a random key.
                let keys = [
                    "\"hidden\": ",
                    "\"kernel\": ",
                    "\"encoder\": ",
                    "\"gestures\": ",
                    "\"causal\": ",
                    "\"left_first_column\": ",
                    "\"sample_rate_hz\": ",
                    "\"normalisation\": ",
                ];
                let k = pick(&mut rng, &keys);
                let v = pick(
                    &mut rng,
                    &["\"x\", ", "[], ", "{}, ", "true, ", "null, ", "[1e999], "],
                );
                m.insert(
                    "mrgnet".into(),
                    json.replacen(k, &format!("{k}{v}\"was\": "), 1),
                );
                "metadata type"
            }
            _ => {
                let b = flip_bits(&mut rng, json.clone().into_bytes(), json.len());
                m.insert("mrgnet".into(), String::from_utf8_lossy(&b).into_owned());
                "metadata bits"
            }
        };
        let b = serialize(&entries, &m);
        let mut ok = false;
        t.case("weights", name, what, || {
            Weights::from_bytes(name, &b).map_err(|e| e.to_string())?;
            ok = true;
            Ok(())
        });
        if ok && what == "metadata number" {
            parsed_ok.push(b);
        }
    }
    // Every numeric field of the metadata at every extreme value, systematically.
    let doc: serde_json::Value = serde_json::from_str(&json).unwrap();
    let mut fields = Vec::new();
    for (section, obj) in [
        ("", &doc),
        ("model", &doc["model"]),
        ("kinematics", &doc["kinematics"]),
    ] {
        for (k, v) in obj.as_object().unwrap() {
            if v.is_number() || (v.is_array() && k != "gestures") {
                fields.push((section, k.clone()));
            }
        }
    }
    for (section, key) in &fields {
        for x in EXTREMES {
            let mut d = doc.clone();
            let slot = if section.is_empty() {
                &mut d
            } else {
                &mut d[*section]
            };
            // Not JSON (NaN, inf): the writer would put it there as a bare word.
            let v: serde_json::Value =
                serde_json::from_str(x).unwrap_or(serde_json::Value::String(x.to_string()));
            slot[key.as_str()] = if slot[key.as_str()].is_array() {
                serde_json::json!([v.clone(), v])
            } else {
                v
            };
            let mut m = meta.clone();
            m.insert("mrgnet".into(), d.to_string());
            let b = serialize(&entries, &m);
            t.case("weights", name, &format!("{section}.{key} = {x}"), || {
                Weights::from_bytes(name, &b)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            });
        }
    }
    // Every list of the metadata at lengths from none to a million, in a file of the newest
    // format (so that every list is read): an error names the file and quotes a few values.
    let mut lists = vec![("", "speeds".to_string()), ("", "gestures".to_string())];
    lists.extend(
        fields
            .iter()
            .filter(|(s, k)| doc[*s].get(k).or(doc.get(k)).is_some_and(|v| v.is_array()))
            .map(|(s, k)| (*s, k.clone())),
    );
    for n in ["left_mean", "left_std", "right_mean", "right_std"] {
        lists.push(("normalisation", n.to_string()));
    }
    for (section, key) in &lists {
        for len in [0usize, 1, 9, 1000, 1_000_000] {
            let mut d = doc.clone();
            d["version"] = serde_json::json!(8);
            d["model"]["zero_delay"] = serde_json::json!(false);
            let slot = if section.is_empty() {
                &mut d
            } else {
                &mut d[*section]
            };
            let one = if key == "gestures" {
                serde_json::json!("G1")
            } else {
                serde_json::json!(1.0)
            };
            slot[key.as_str()] = serde_json::Value::Array(vec![one; len]);
            let mut m = meta.clone();
            m.insert("mrgnet".into(), d.to_string());
            let b = serialize(&entries, &m);
            t.case(
                "weights",
                name,
                &format!("{section}.{key}: a list of {len}"),
                || {
                    Weights::from_bytes(name, &b)
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                },
            );
        }
    }
    // A live model's delay filters (version 9, a zero-delay model): lists from none to a
    // million, and each field of a filter at every extreme value.
    let live = |delays: serde_json::Value| {
        let mut d = doc.clone();
        d["version"] = serde_json::json!(9);
        d["model"]["causal"] = serde_json::json!(true);
        d["model"]["zero_delay"] = serde_json::json!(true);
        d["delays"] = delays;
        let mut m = meta.clone();
        m.insert("mrgnet".into(), d.to_string());
        serialize(&entries, &m)
    };
    let filter = serde_json::json!({"seconds": 0.0, "lookahead": 0, "window": 0, "margin": 0.0});
    for len in [0usize, 1, 9, 1000, 1_000_000] {
        let b = live(serde_json::Value::Array(vec![filter.clone(); len]));
        t.case("weights", name, &format!("delays: a list of {len}"), || {
            Weights::from_bytes(name, &b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
    for key in ["seconds", "lookahead", "window", "margin"] {
        for x in EXTREMES {
            let mut f = filter.clone();
            f[key] = serde_json::from_str(x).unwrap_or(serde_json::Value::String(x.to_string()));
            let b = live(serde_json::json!([f]));
            t.case("weights", name, &format!("delays[0].{key} = {x}"), || {
                Weights::from_bytes(name, &b)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            });
        }
    }
    // Normalisation far from anything trained, though each value is within f32 and every std
    // above the smallest: refused at load, naming the file and the field.
    for (mean, std) in [(1e30, 1e-9), (1e7, 1.0), (-2e6, 1.0), (1.0, 1e-9)] {
        let mut d = doc.clone();
        let arm = d["model"]["arm_dim"].as_u64().unwrap() as usize;
        d["normalisation"]["right_mean"] = serde_json::json!(vec![mean; arm]);
        d["normalisation"]["right_std"] = serde_json::json!(vec![std; arm]);
        let mut m = meta.clone();
        m.insert("mrgnet".into(), d.to_string());
        let b = serialize(&entries, &m);
        let e = Weights::from_bytes(name, &b).err().map(|e| e.to_string());
        assert!(
            e.as_ref()
                .is_some_and(|e| e.contains(name) && e.contains("right_mean[0]")),
            "normalisation mean {mean:e}, std {std:e}: {e:?}"
        );
        t.cases += 1;
    }
    // Files that parse go on to a session (which takes and checks every tensor); sessions
    // are costly on a software adapter, so a sample of them.
    for b in parsed_ok.iter().take(30) {
        t.case("weights session", name, "parsed, then loaded", || {
            let w = Weights::from_bytes(name, b).map_err(|e| e.to_string())?;
            let ctx = Context::new(&ContextOptions::from_env()).map_err(|e| e.to_string())?;
            Session::new(ctx, &w).map(|_| ()).map_err(|e| e.to_string())
        });
    }
    per_target.push(("weights", t.cases - before));

    // Features in the split layout: a trial's [T, D] float16 and its int32 frame numbers.
    let name = "fuzz.features.safetensors";
    let (tt, d) = (20usize, 8usize);
    let feats: Vec<u8> = (0..tt * d)
        .flat_map(|i| half_bits(i as f32 / 7.0).to_le_bytes())
        .collect();
    let frames: Vec<u8> = (0..tt as i32)
        .flat_map(|i| (3 * i + 4).to_le_bytes())
        .collect();
    let valid = serialize(
        &[
            ("Suturing_B001".into(), Dtype::F16, vec![tt, d], feats),
            ("Suturing_B001.frames".into(), Dtype::I32, vec![tt], frames),
        ],
        &HashMap::new(),
    );
    let before = t.cases;
    for (what, b) in safetensors_mutations(&mut rng, &valid, 1000) {
        t.case("features", name, &what, || {
            let f =
                features_from_bytes(name, &b, Some("Suturing_B001")).map_err(|e| e.to_string())?;
            f.expect_dim(d).map_err(|e| e.to_string())
        });
    }
    per_target.push(("features (safetensors)", t.cases - before));

    // Features as .npy.
    let name = "fuzz.features.npy";
    let valid = npy(&[tt, d], &(0..tt * d).map(|i| i as f32).collect::<Vec<_>>());
    let before = t.cases;
    let head_end = valid.len() - tt * d * 4;
    for cut in [0, 6, 8, 9, 10, 11, head_end - 1, head_end, valid.len() - 1] {
        let b = valid[..cut].to_vec();
        t.case("npy", name, "truncated", || {
            npy_from_bytes(name, &b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
    let head = String::from_utf8_lossy(&valid[10..head_end]).into_owned();
    for i in 0..800 {
        let b = match i % 3 {
            0 => flip_bits(&mut rng, valid.clone(), head_end),
            1 => {
                let h = extreme_number(&mut rng, &head);
                npy_with_header(&h, &valid[head_end..])
            }
            _ => {
                let mut b = valid.clone();
                let at = head_end + 4 * below(&mut rng, tt * d);
                b[at..at + 4].copy_from_slice(
                    &pick(&mut rng, &[f32::NAN, f32::INFINITY, f32::MAX]).to_le_bytes(),
                );
                b
            }
        };
        t.case("npy", name, "mutated", || {
            npy_from_bytes(name, &b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
    per_target.push(("features (npy)", t.cases - before));

    // Kinematics: 40 rows of 76 columns, as text and gzip.
    let name = "fuzz.kinematics.txt";
    let text: String = (0..40)
        .map(|r| {
            (0..76)
                .map(|c| format!("{:.6}", (r * 76 + c) as f64 / 100.0 - 3.0))
                .collect::<Vec<_>>()
                .join("   ")
                + "\n"
        })
        .collect();
    let before = t.cases;
    let kin_case = |t: &mut Tally, what: &str, b: Vec<u8>| {
        t.case("kinematics", name, what, || {
            let text = decode_text(name, b).map_err(|e| e.to_string())?;
            parse_kinematics(name, &text, 76)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    };
    for cut in line_cuts(&mut rng, text.as_bytes()) {
        kin_case(&mut t, "truncated", text.as_bytes()[..cut].to_vec());
    }
    for i in 0..1000 {
        let b = match i % 3 {
            0 => extreme_number(&mut rng, &text).into_bytes(),
            1 => odd_encoding(&mut rng, &text),
            _ => flip_bits(&mut rng, text.clone().into_bytes(), text.len()),
        };
        kin_case(&mut t, "mutated text", b);
    }
    let gz = gzip(text.as_bytes());
    for i in 0..300 {
        let b = if i % 2 == 0 {
            flip_bits(&mut rng, gz.clone(), 20)
        } else {
            gz[..below(&mut rng, gz.len())].to_vec()
        };
        kin_case(&mut t, "mutated gzip", b);
    }
    // A gzip bomb: a few hundred KB that inflate past the cap.
    let bomb = gzip(&vec![b'7'; ((CAP_MIB as usize) << 20) * 3]);
    let mut refused = String::new();
    t.case("kinematics", name, "gzip bomb", || {
        let e = decode_text(name, bomb.clone())
            .err()
            .ok_or("a bomb was accepted")?
            .to_string();
        refused = e.clone();
        Err(e)
    });
    assert!(
        refused.contains("larger than the input cap of 16 MiB"),
        "{refused}"
    );
    per_target.push(("kinematics (text, gzip)", t.cases - before));

    // Live lines (`stream --stdin`), cut anywhere: a frame cut off by the end of input is an
    // error naming its line, never a frame.
    let w = Weights::from_bytes("fuzz.weights.safetensors", &valid_weights).unwrap();
    let cols = mrgnet::io::live::columns(&w.meta);
    let line = (0..cols)
        .map(|i| format!("{}.25", i % 7))
        .collect::<Vec<_>>()
        .join(" ");
    let text = format!("{line}\n{line}\n\n{line}\n");
    let before = t.cases;
    for cut_at in line_cuts(&mut rng, text.as_bytes())
        .into_iter()
        .chain(0..text.len())
    {
        let b = &text.as_bytes()[..cut_at];
        let whole = b.is_empty()
            || b.ends_with(b"\n")
            || b.rsplit(|&c| c == b'\n')
                .next()
                .unwrap()
                .iter()
                .all(u8::is_ascii_whitespace);
        let mut frames = 0;
        let mut failed = false;
        t.case("live lines", "stdin", "cut", || {
            let mut r = std::io::Cursor::new(b);
            let (mut n, mut buf) = (0, String::new());
            let result = (|| -> mrgnet::Result<()> {
                while mrgnet::io::live::read_line(&mut r, "stdin", n + 1, &mut buf)? {
                    n += 1;
                    if !buf.trim().is_empty() {
                        mrgnet::io::live::parse_line("stdin", n, &buf, &w.meta)?;
                        frames += 1;
                    }
                }
                Ok(())
            })();
            failed = result.is_err();
            result.map_err(|e| e.to_string())
        });
        assert_eq!(failed, !whole, "cut at {cut_at} ({frames} frames read)");
    }
    per_target.push(("live lines", t.cases - before));

    // Transcriptions, then the labels at sample frames.
    let name = "fuzz.transcription.txt";
    let text = "4 20 G1\n21 40 G2\n41 60 G3\n61 90 G1\n";
    let gestures: Vec<String> = ["G1", "G2", "G3"].iter().map(|s| s.to_string()).collect();
    let before = t.cases;
    let tr_case = |t: &mut Tally, what: &str, b: Vec<u8>| {
        t.case("transcription", name, what, || {
            let text = decode_text(name, b).map_err(|e| e.to_string())?;
            let segs = parse_transcription(name, &text).map_err(|e| e.to_string())?;
            let frames: Vec<usize> = (4..=90).step_by(3).collect();
            labels_at(name, &segs, &frames, &gestures)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    };
    for cut in line_cuts(&mut rng, text.as_bytes()) {
        tr_case(&mut t, "truncated", text.as_bytes()[..cut].to_vec());
    }
    for i in 0..900 {
        let b = match i % 3 {
            0 => extreme_number(&mut rng, text).into_bytes(),
            1 => odd_encoding(&mut rng, text),
            _ => flip_bits(&mut rng, text.as_bytes().to_vec(), text.len()),
        };
        tr_case(&mut t, "mutated", b);
    }
    per_target.push(("transcriptions", t.cases - before));

    // An endless stream is refused at the cap, not read to the end.
    #[cfg(unix)]
    {
        let e = mrgnet::io::read::read_file(std::path::Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("/dev/zero: the file is larger than the input cap"),
            "{e}"
        );
    }

    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "fuzz: {} cases ({} errors) in {secs:.1} s",
        t.cases, t.errors
    );
    for (target, n) in &per_target {
        eprintln!("  {target}: {n}");
    }
    assert!(
        t.defects.is_empty(),
        "{} defects:\n{}",
        t.defects.len(),
        t.defects.join("\n")
    );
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
