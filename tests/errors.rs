//! Every failure a user can cause gets a clear message, never a panic: no adapter, an unknown
//! adapter or backend name, a tensor beyond the adapter's limits, misshapen operands.

mod common;

use common::ctx;
use mrgnet::kernels::conv::{self, TemporalPadding};
use mrgnet::kernels::lstm::{self, LstmWeights};
use mrgnet::kernels::matmul;
use mrgnet::{Context, ContextOptions, Error, Recorder};

fn opts(adapter: Option<&str>, backend: Option<&str>) -> ContextOptions {
    ContextOptions {
        adapter: adapter.map(Into::into),
        backend: backend.map(Into::into),
        max_storage_binding: None,
        kernels: None,
    }
}

#[test]
fn unknown_adapter_name_lists_the_adapters_found() {
    let err = Context::new(&opts(Some("no-such-gpu-9000"), None))
        .err()
        .expect("must fail");
    let msg = err.to_string();
    assert!(matches!(err, Error::AdapterNotFound { .. }), "{msg}");
    assert!(
        msg.contains("no adapter matches 'no-such-gpu-9000'"),
        "{msg}"
    );
    // The adapter this machine does have is listed, so the user can pick it.
    assert!(msg.contains(&ctx().adapter.info.name), "{msg}");
}

#[test]
fn adapter_name_match_is_a_case_insensitive_substring() {
    let name = &ctx().adapter.info.name;
    let part = name[..name.len().min(4)].to_uppercase();
    let c = Context::new(&opts(Some(&part), None)).unwrap();
    assert!(c.adapter.info.name.to_uppercase().contains(&part));
    assert!(c.selection.contains("matches the requested name"));
}

#[test]
fn no_adapter_says_how_to_install_one() {
    // This machine has no adapter on the backend of another platform.
    let other = if cfg!(target_os = "macos") {
        "dx12"
    } else {
        "metal"
    };
    let err = Context::new(&opts(None, Some(other)))
        .err()
        .expect("must fail");
    let msg = err.to_string();
    assert!(matches!(err, Error::NoAdapter { .. }), "{msg}");
    assert!(msg.contains("mesa-vulkan-drivers"), "{msg}");
}

#[test]
fn unknown_backend_is_named() {
    let msg = Context::new(&opts(None, Some("directx9")))
        .err()
        .unwrap()
        .to_string();
    assert!(
        msg.contains("unknown backend 'directx9'") && msg.contains("vulkan, gl, metal, dx12"),
        "{msg}"
    );
}

#[test]
fn tensor_over_the_storage_binding_limit_is_refused() {
    // Cap the binding at 1 MiB so the limit is reached without allocating hundreds of MiB.
    let small = Context::new(&ContextOptions {
        max_storage_binding: Some(1 << 20),
        ..ContextOptions::from_env()
    })
    .unwrap();
    let err = small
        .zeros("features", &[1000, 512])
        .expect_err("2 MB > 1 MiB");
    let msg = err.to_string();
    assert!(matches!(err, Error::TooLarge { .. }), "{msg}");
    assert!(
        msg.contains("tensor 'features' [1000, 512]")
            && msg.contains("max_storage_buffer_binding_size is 1048576"),
        "{msg}"
    );
    // Just under the limit is fine.
    small.zeros("features", &[512, 512]).unwrap();
}

#[test]
fn empty_and_mislengthed_tensors_are_refused() {
    let msg = ctx().zeros("x", &[0, 13]).err().unwrap().to_string();
    assert!(msg.contains("'x'") && msg.contains("empty"), "{msg}");
    let msg = ctx()
        .upload("x", &[2, 3], &[1.0; 5])
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("needs 6 values, got 5"), "{msg}");
}

#[test]
fn shape_mismatches_name_the_tensors() {
    let c = ctx();
    let (x, w, out) = (
        c.zeros("frames", &[4, 13]).unwrap(),
        c.zeros("fc.weight", &[8, 12]).unwrap(),
        c.zeros("y", &[4, 8]).unwrap(),
    );
    let mut rec = Recorder::new(c);
    let msg = matmul::linear(&mut rec, &x, &w, None, false, &out)
        .err()
        .unwrap()
        .to_string();
    assert!(
        msg.contains("'frames'") && msg.contains("'fc.weight'"),
        "{msg}"
    );

    let (x, w, out) = (
        c.zeros("kin", &[1, 13, 10]).unwrap(),
        c.zeros("tcn.weight", &[64, 12, 51]).unwrap(),
        c.zeros("y", &[1, 64, 10]).unwrap(),
    );
    let msg = conv::conv1d(&mut rec, TemporalPadding::Causal, &x, &w, None, false, &out)
        .err()
        .unwrap()
        .to_string();
    assert!(
        msg.contains("expects 12 input channels") && msg.contains("'kin' has 13"),
        "{msg}"
    );
}

#[test]
fn lstm_too_large_for_workgroup_memory_is_refused() {
    let c = ctx();
    let h = (c.limits.max_compute_workgroup_storage_size as usize / 24) + 1;
    let w = LstmWeights::upload(
        c,
        "big",
        1,
        h,
        &vec![0.0; 4 * h],
        &vec![0.0; 4 * h * h],
        &vec![0.0; 4 * h],
        &vec![0.0; 4 * h],
    )
    .unwrap();
    let z = |n: &str, s: &[usize]| c.zeros(n, s).unwrap();
    let mut rec = Recorder::new(c);
    let err = lstm::lstm(
        &mut rec,
        &w,
        &z("x", &[1, 1, 1]),
        &z("g", &[1, 1, 4 * h]),
        &z("y", &[1, 1, h]),
        &z("h", &[1, h]),
        &z("c", &[1, h]),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string()
            .contains("max_compute_workgroup_storage_size"),
        "{err}"
    );
}
