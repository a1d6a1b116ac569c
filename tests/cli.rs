//! The `mrgnet` binary as a user runs it.

use std::process::Command;

fn mrgnet(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .args(args)
        .env_remove("MRGNET_ADAPTER")
        .env_remove("MRGNET_BACKEND")
        .output()
        .expect("run mrgnet");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn info_lists_adapters_and_limits() {
    let (ok, stdout, stderr) = mrgnet(&["info"]);
    assert!(ok, "{stderr}");
    for needle in [
        "backend",
        "max storage binding",
        "workgroup",
        "mrgnet would be using adapter",
    ] {
        assert!(stdout.contains(needle), "missing '{needle}' in:\n{stdout}");
    }
}

#[test]
fn unknown_adapter_fails_with_the_list() {
    let (ok, _, stderr) = mrgnet(&["info", "--adapter", "nonexistent-adapter"]);
    assert!(!ok);
    assert!(
        stderr.contains("no adapter matches 'nonexistent-adapter'")
            && stderr.contains("adapters found"),
        "{stderr}"
    );
}

#[test]
fn backend_from_the_environment() {
    let out = Command::new(env!("CARGO_BIN_EXE_mrgnet"))
        .arg("info")
        .env("MRGNET_BACKEND", "metal-ish")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("unknown backend 'metal-ish'"),
        "{stderr}"
    );
}
