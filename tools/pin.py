"""The CPU kernel path and thread count that training runs on. PyTorch picks its vector kernels
(ATen's and oneDNN's) from the CPU when it loads: an AVX-512 machine takes other kernels than an
AVX2 one, whose sums round differently, and a record trained again there gives other scores.
Pinned to AVX2, a record trained again gives the same scores on any x86-64 CPU with AVX2, with
the same torch and thread count. `tools/__init__.py` applies the pin before any module imports
torch; a variable the user has set is left as it is, and the record says what ran."""

from __future__ import annotations

import os

PIN = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2"}
# Training's thread count (`--threads`): another count sums in another order.
THREADS = 1


def apply() -> None:
    for k, v in PIN.items():
        os.environ.setdefault(k, v)


def settings() -> dict:
    """What a record says of the kernel path it ran on: the variables, the capability torch
    took and its thread count."""
    import torch

    return {k: os.environ.get(k) for k in PIN} | {"capability": torch.backends.cpu.get_cpu_capability(), "threads": torch.get_num_threads()}


def pinned(s: dict | None) -> bool:
    """Whether a record's `cpu_pin` is the pin: the variables set, and torch on AVX2 kernels (a
    CPU without AVX2 takes other kernels, which round differently)."""
    return bool(s) and all(s.get(k) == v for k, v in PIN.items()) and s.get("capability") == "AVX2"
