#!/usr/bin/env bash
# Every test of the project, on a fresh Debian/Ubuntu machine or a developer's: installs what
# is missing (the software Vulkan adapter, the training tool's venv, the browser tooling), then
# runs the checks and tests. `.ci/run` calls it; the README's test command is this script.
#
# Needs root or sudo for apt when the system packages are missing; everything else goes into
# the checkout (.venv, web/node_modules) or cargo's own folders.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo -E"; fi
export DEBIAN_FRONTEND=noninteractive
apt_install() {
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq "$@"
}

# The software Vulkan adapter (lavapipe), so the kernels run without a GPU.
# (grep without -q reads all of ldconfig's output: under pipefail an early exit would fail it.)
if [ ! -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ] || ! ldconfig -p | grep 'libvulkan.so.1 ' > /dev/null; then
    apt_install mesa-vulkan-drivers libvulkan1
fi
# Debian's Chromium for the browser test (WebGPU on SwiftShader).
if ! command -v chromium > /dev/null; then apt_install chromium; fi

# Mesa warns on every start without a private runtime dir.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -w "${XDG_RUNTIME_DIR}" ]; then
    XDG_RUNTIME_DIR="$(mktemp -d)"
    chmod 700 "$XDG_RUNTIME_DIR"
    export XDG_RUNTIME_DIR
fi

# The training tool's environment (PyTorch from PyPI, about 90 s the first time).
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/pip install -q -r tools/requirements.txt

# The wasm target, the wasm-bindgen CLI of the version web/engine pins, playwright-core.
rustup target add wasm32-unknown-unknown
WB_VERSION=$(grep -o 'wasm-bindgen = "=[0-9.]*"' web/engine/Cargo.toml | grep -o '[0-9][0-9.]*')
if [ "$(wasm-bindgen --version 2>/dev/null | awk '{print $2}')" != "$WB_VERSION" ]; then
    cargo install wasm-bindgen-cli --version "$WB_VERSION"
fi
(cd web && npm install --no-audit --no-fund)

step() { echo; echo "== $*"; }
step "format and lints"
cargo fmt --check
cargo clippy --all-targets -- -D warnings
# The Metal and DX12 paths compile on every change, though no macOS or Windows machine runs
# them here (a check needs no linker).
step "cross-platform check (Windows, macOS)"
for target in x86_64-pc-windows-msvc aarch64-apple-darwin; do
    rustup target add "$target"
    cargo check --quiet --lib --target "$target"
done
# The library without the command line's dependencies, as web/engine and python/ take it.
step "the library alone (no default features: no clap), and its documentation without warnings"
cargo check --quiet --lib --no-default-features
RUSTDOCFLAGS="-D warnings" cargo doc --quiet --no-deps --lib
step "the adapters this machine offers"
cargo run --quiet -- info
step "engine tests"
cargo test
step "training tool tests"
.venv/bin/python -m pytest -q tools/tests
step "python package (python/): lints, build, install, tests"
(cd python && cargo fmt --check && cargo clippy -- -D warnings)
.venv/bin/pip install -q ./python -r python/requirements-examples.txt
.venv/bin/python -m pytest -q python/tests
step "browser demo"
web/build.sh
node web/test/e2e.mjs
