//! Shared by the integration tests: one device per test binary, and the comparison every
//! kernel test uses.

#![allow(dead_code)] // each test binary uses a different part of this module

use std::path::PathBuf;
use std::sync::OnceLock;

use mrgnet::model::{Session, Weights};
use mrgnet::{Context, ContextOptions, Tensor};

/// A file under tests/fixtures (written by `python -m tools golden`).
pub fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// The JIGSAWS data folder beside the checkout, and whether it is there (under CI, with `CI`
/// set, it must be).
pub fn jigsaws() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/jigsaws");
    let ok = d.join("Suturing/transcriptions").is_dir();
    let ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false");
    assert!(ok || !ci, "CI is set but there is no JIGSAWS data");
    ok.then_some(d)
}

/// `mrgnet ARGS` run from the checkout's root with `input` on its standard input: whether it
/// succeeded, its standard output and its standard error. A run that stops reading early (a
/// stream at a bad line) closes its input: the rest may not go in.
pub fn mrgnet_with_input(args: &[&str], input: &[u8]) -> (bool, String, String) {
    mrgnet_with_env(args, input, &[])
}

/// `mrgnet_with_input` with environment variables set (`Some`) or removed (`None`) first.
pub fn mrgnet_with_env(
    args: &[&str],
    input: &[u8],
    env: &[(&str, Option<&str>)],
) -> (bool, String, String) {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_mrgnet"));
    for (k, v) in env {
        match v {
            Some(v) => cmd.env(k, v),
            None => cmd.env_remove(k),
        };
    }
    let mut child = cmd
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _ = child.stdin.take().unwrap().write_all(input);
    let o = child.wait_with_output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Every zero-delay variant of the fixtures, the bottleneck LSTMs' (which step once every
/// 2^levels samples) among them.
pub const ZERO_DELAY: &[&str] = &[
    "features_mrgnet_zero_delay",
    "features_gcn_kv_zero_delay",
    "features_tcn_kv_zero_delay",
    "features_tcn_kv_nosplit_zero_delay",
    "features_pure_kin_zero_delay",
    "features_pure_vis_zero_delay",
    "features_mrgnet_bottleneck_zero_delay",
    "features_tcn_kv_nosplit_bottleneck_zero_delay",
    "features_mrgnet_bottleneck_2levels_zero_delay",
];

/// A safetensors entry as `parts` gives it: name, dtype, shape, bytes.
pub type Entry = (String, safetensors::Dtype, Vec<usize>, Vec<u8>);

/// A safetensors file's entries and metadata.
pub fn parts(bytes: &[u8]) -> (Vec<Entry>, std::collections::HashMap<String, String>) {
    use safetensors::SafeTensors;
    let (_, meta) = SafeTensors::read_metadata(bytes).unwrap();
    let st = SafeTensors::deserialize(bytes).unwrap();
    let entries = st
        .iter()
        .map(|(n, v)| {
            (
                n.to_string(),
                v.dtype(),
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect();
    (entries, meta.metadata().clone().unwrap_or_default())
}

/// Entries and metadata as a safetensors file.
pub fn serialize(entries: &[Entry], meta: &std::collections::HashMap<String, String>) -> Vec<u8> {
    use safetensors::tensor::TensorView;
    let views: Vec<(String, TensorView)> = entries
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    safetensors::serialize(views, Some(meta.clone())).unwrap()
}

/// Golden case `case`'s weights, edited by `edit` (the tensors and the metadata), serialised
/// again.
pub fn edited_case(
    case: &str,
    edit: impl FnOnce(&mut Vec<Entry>, &mut std::collections::HashMap<String, String>),
) -> Vec<u8> {
    let bytes = std::fs::read(fixture(&format!("{case}.weights.safetensors"))).unwrap();
    let (mut entries, mut metadata) = parts(&bytes);
    edit(&mut entries, &mut metadata);
    serialize(&entries, &metadata)
}

/// Golden case `case`'s inputs (video features, or frames for a `frames_` case, and both
/// arms), and PyTorch's logits and labels for them.
pub fn golden(case: &str) -> (mrgnet::model::Inputs, Vec<f32>, Vec<usize>) {
    use mrgnet::model::{Inputs, Video};
    let g = mrgnet::io::tensors::TensorFile::open(&fixture(&format!("{case}.golden.safetensors")))
        .unwrap();
    let video = g.f32("input.video").unwrap();
    let inputs = Inputs {
        t: video.shape[0],
        video: Some(match case.starts_with("frames_") {
            true => Video::Frames(video.data),
            false => Video::Features(video.data),
        }),
        left: Some(g.f32("input.left").unwrap().data),
        right: Some(g.f32("input.right").unwrap().data),
        speeds: Vec::new(),
    };
    let labels = g.f32("out.labels").unwrap().data;
    let labels = labels.iter().map(|v| *v as usize).collect();
    (inputs, g.f32("out.logits").unwrap().data, labels)
}

/// A session, on a device of its own, over the fixture weights of golden case `case`.
pub fn session(case: &str) -> Session {
    let w = Weights::load(&fixture(&format!("{case}.weights.safetensors"))).unwrap();
    Session::new(Context::new(&ContextOptions::from_env()).unwrap(), &w).unwrap()
}

pub fn ctx() -> &'static Context {
    static CTX: OnceLock<Context> = OnceLock::new();
    CTX.get_or_init(|| {
        let ctx = Context::new(&ContextOptions::from_env())
            .expect("an adapter (install mesa-vulkan-drivers)");
        eprintln!("{}", ctx.describe());
        ctx
    })
}

/// A device of each kernel family (`KernelFamily`), on the adapter `ctx` takes: the families'
/// kernels are tested against the same references on the same shapes.
pub fn families() -> [&'static Context; 2] {
    static CTX: [OnceLock<Context>; 2] = [OnceLock::new(), OnceLock::new()];
    ["gpu", "cpu"].map(|f| {
        let i = usize::from(f == "cpu");
        CTX[i].get_or_init(|| {
            Context::new(&ContextOptions {
                kernels: Some(f.into()),
                ..ContextOptions::from_env()
            })
            .expect("an adapter (install mesa-vulkan-drivers)")
        })
    })
}

/// An output tensor filled with NaN, so any element the kernel does not write fails the test.
pub fn poisoned(name: &str, shape: &[usize]) -> Tensor {
    ctx().filled(name, shape, f32::NAN).unwrap()
}

pub fn poisoned_u32(name: &str, shape: &[usize]) -> Tensor {
    ctx().filled_u32(name, shape, u32::MAX).unwrap()
}

/// ||got - want|| / ||want|| <= tol, no NaN anywhere, same length.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    if let Some(i) = got.iter().position(|v| !v.is_finite()) {
        panic!(
            "{what}: element {i} is {} (unwritten or overflowed)",
            got[i]
        );
    }
    let diff: f64 = got
        .iter()
        .zip(want)
        .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm: f64 = want.iter().map(|b| (*b as f64).powi(2)).sum::<f64>().sqrt();
    let rel = if norm > 0.0 { diff / norm } else { diff };
    assert!(
        rel <= tol,
        "{what}: relative error {rel:.3e} > {tol:.0e} (|diff| {diff:.3e}, |ref| {norm:.3e})"
    );
}

/// The tolerance the kernel tests hold to (f32 against f64-accumulated references).
pub const TOL: f64 = 1e-5;
