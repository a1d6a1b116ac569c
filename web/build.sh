#!/usr/bin/env bash
# Build the browser demo: the engine to wasm32 (web/engine), then the JS bindings into web/pkg.
# Needs: rustup target add wasm32-unknown-unknown; cargo install wasm-bindgen-cli --version 0.2.130
set -euo pipefail
cd "$(dirname "$0")"
want=$(grep -o 'wasm-bindgen = "=[0-9.]*"' engine/Cargo.toml | grep -o '[0-9][0-9.]*')
have=$(wasm-bindgen --version 2>/dev/null | awk '{print $2}')
if [ "$have" != "$want" ]; then
    echo "wasm-bindgen CLI $want needed (found '${have:-none}'): cargo install wasm-bindgen-cli --version $want" >&2
    exit 1
fi
(cd engine && cargo build --release --target wasm32-unknown-unknown)
# Where cargo put the wasm: CARGO_TARGET_DIR if set (a relative one is relative to engine/).
target=${CARGO_TARGET_DIR:-target}
case $target in /*) ;; *) target=engine/$target ;; esac
wasm-bindgen --target web --no-typescript --out-dir pkg "$target/wasm32-unknown-unknown/release/mrgnet_web.wasm"
echo "built web/pkg ($(du -h pkg/mrgnet_web_bg.wasm | cut -f1) of wasm)"
