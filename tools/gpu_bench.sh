#!/usr/bin/env bash
# The whole benchmark on an NVIDIA Linux machine: the engine through Vulkan on the GPU, PyTorch on
# CUDA, ONNX Runtime on the CPU. Run from the repository root; prints the table last and writes
# results/bench/gpu-<date>.json. Record the card and driver it prints with the numbers.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ldconfig -p | grep -q 'libvulkan.so.1 '; then
    apt-get update -qq && apt-get install -y -qq libvulkan1
fi
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader || true
cargo build --release
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/pip install -q -r tools/requirements.txt -r tools/requirements-bench.txt
./target/release/mrgnet info
MRGNET_BACKEND=vulkan .venv/bin/python -m tools --device cuda bench --rounds 7 \
    --json "results/bench/gpu-$(date +%F).json"
