//! The layout rules a maintainer relies on: no source file over 600 lines (the engine, the
//! Python crate, the browser crate), and the library free of the command line's dependencies.

use std::path::{Path, PathBuf};

const MAX_LINES: usize = 600;

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn no_source_file_is_over_600_lines() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["src", "python/src", "web/engine/src"] {
        rust_files(&root.join(dir), &mut files);
    }
    assert!(files.len() > 50, "found only {} files", files.len());
    let long: Vec<String> = files
        .iter()
        .filter_map(|p| {
            let n = std::fs::read_to_string(p).unwrap().lines().count();
            (n > MAX_LINES).then(|| format!("{} ({n} lines)", p.display()))
        })
        .collect();
    assert!(long.is_empty(), "over {MAX_LINES} lines: {long:?}");
}

#[test]
fn the_library_does_not_depend_on_the_command_lines_crates() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    for p in files
        .iter()
        .filter(|p| !p.starts_with(root.join("src/cli")))
    {
        let text = std::fs::read_to_string(p).unwrap();
        assert!(!text.contains("clap::"), "{} uses clap", p.display());
    }
    for lock in ["web/engine/Cargo.lock", "python/Cargo.lock"] {
        let text = std::fs::read_to_string(root.join(lock)).unwrap();
        assert!(!text.contains("name = \"clap\""), "{lock} pulls in clap");
    }
}
