"""Weights as safetensors: PyTorch state_dict names, float32, and a versioned JSON config in
the `__metadata__` (specified in docs/weights.md)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from .jigsaws import FEATURE_FRAMES
from .model import ModelConfig, MRGNet

SOURCE_RATE_HZ = 30

FORMAT = "mrgnet-weights"
# 2 added model.zero_delay; a version-1 file is read as zero_delay false. 3 added
# model.arm_lstm "bottleneck"; a file without arm_lstm is read as "parallel". 4 added
# model.arm_inputs other than "euler" and `upsample` other than "hold" (files without them read
# as those). A file gets the lowest version that holds it, so engines that read only 2 still
# read the paper's graph, and one that reads only 3 refuses a file it would read wrong.
FORMAT_VERSION = 4
READS = (1, 2, 3, 4)
# What the engine does with the rows a model below its features' rate skips (tools/recipe.py).
ENGINE_UPSAMPLES = ("hold", "nearest")


def version_for(cfg: ModelConfig, upsample: str = "hold") -> int:
    if cfg.arm_inputs != "euler" or upsample != "hold":
        return 4
    return 3 if cfg.arm_lstm != "parallel" else 2


ARM_INPUTS_TEXT = {
    "euler": "position(3) euler_zyx_roll_pitch_yaw(3) linear_velocity(3) rotational_velocity(3) gripper(1)",
    "matrix": "position(3) rotation_matrix_row_major(9) linear_velocity(3) rotational_velocity(3) gripper(1)",
    "no_rotation": "position(3) linear_velocity(3) gripper(1)",
}


def sample_rate_hz(sample_stride: int) -> float | int:
    """The rate of a model that takes every `sample_stride`-th 10 Hz sample; a whole rate is
    written as an integer, as files had it before the stride."""
    rate = SOURCE_RATE_HZ / (FEATURE_FRAMES * sample_stride)
    return int(rate) if rate.is_integer() else rate


def metadata(cfg: ModelConfig, gestures: list[str], norm: dict | None, extra: dict | None = None, sample_stride: int = 1, upsample: str = "hold") -> dict:
    config = {
        "format": FORMAT,
        "version": version_for(cfg, upsample),
        "model": cfg.to_dict(),
        "gestures": gestures,
        # A model at 1/sample_stride of the features' 10 Hz takes every sample_stride-th.
        "sample_rate_hz": sample_rate_hz(sample_stride),
        "source_rate_hz": SOURCE_RATE_HZ,
        # The features' rate: the engine reads rows without frame numbers at it, and scores at it.
        "feature_rate_hz": sample_rate_hz(1),
        "kinematics": {
            "columns_total": 76,
            "left_first_column": 38,
            "right_first_column": 57,
            "layout": "position(3) rotation_matrix_row_major(9) linear_velocity(3) rotational_velocity(3) gripper(1)",
            "inputs": ARM_INPUTS_TEXT[cfg.arm_inputs],
        },
        "normalisation": norm,
        # The engine pads each trial to a multiple of 2^levels.
        "time_multiple": 2 ** len(cfg.encoder),
    }
    if upsample != "hold":
        # How the feature rows a model below their rate skips are labelled (tools/recipe.py).
        config["upsample"] = upsample
    if extra:
        config.update(extra)
    return {"mrgnet": json.dumps(config)}


def save(model: MRGNet, path: Path, gestures: list[str], norm: dict | None, extra: dict | None = None, sample_stride: int = 1, upsample: str = "hold") -> None:
    if len(gestures) != model.cfg.num_classes:
        raise ValueError(f"{len(gestures)} gesture names for {model.cfg.num_classes} classes")
    # The engine runs a model once per trial; "phases" (a run per phase) is the tool's only.
    if upsample not in ENGINE_UPSAMPLES:
        raise ValueError(f"upsample {upsample!r}: the engine labels skipped rows by 'hold' or 'nearest' only")
    if upsample != "hold" and model.cfg.causal:
        raise ValueError(f"upsample {upsample!r} waits for the next sample: offline models only")
    tensors = {k: v.detach().to(torch.float32).contiguous().cpu() for k, v in model.state_dict().items()}
    # BatchNorm's step counter is training state the engine does not need.
    tensors = {k: v for k, v in tensors.items() if not k.endswith("num_batches_tracked")}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path), metadata=metadata(model.cfg, gestures, norm, extra, sample_stride, upsample))
    # safetensors creates the file private (0600); a weights file is for sharing, so it gets
    # the mode any new file gets under the user's umask.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def read_config(path: Path) -> dict:
    from safetensors import safe_open

    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
    except Exception as err:  # safetensors' own error type: a torn or foreign file
        raise ValueError(f"{path}: not a readable safetensors file ({err})") from err
    if "mrgnet" not in meta:
        raise ValueError(f"{path}: no 'mrgnet' entry in the safetensors metadata")
    cfg = json.loads(meta["mrgnet"])
    # `type is int`: JSON's true or 1.0 equal 1 in Python, but the engine refuses them.
    if cfg.get("format") != FORMAT or type(cfg.get("version")) is not int or cfg["version"] not in READS:
        raise ValueError(f"{path}: format {cfg.get('format')} v{cfg.get('version')}, expected {FORMAT} v{' or v'.join(map(str, READS))}")
    # As the engine reads it: the bottleneck came with version 3.
    if cfg.get("model", {}).get("arm_lstm") == "bottleneck" and cfg["version"] < 3:
        raise ValueError(f"{path}: arm_lstm {cfg['model']['arm_lstm']!r} needs format version 3; this file is version {cfg['version']}")
    for what, value, default in (("arm_inputs", cfg.get("model", {}).get("arm_inputs", "euler"), "euler"), ("upsample", cfg.get("upsample", "hold"), "hold")):
        if value != default and cfg["version"] < 4:
            raise ValueError(f"{path}: {what} {value!r} needs format version 4; this file is version {cfg['version']}")
    # As the engine refuses them.
    if cfg.get("upsample", "hold") not in ENGINE_UPSAMPLES:
        raise ValueError(f"{path}: unknown upsample {cfg['upsample']!r} (expected 'hold' or 'nearest')")
    if cfg.get("upsample", "hold") != "hold" and cfg.get("model", {}).get("causal"):
        raise ValueError(f"{path}: upsample {cfg['upsample']!r} applies to offline models only; this one is causal")
    return cfg


def upsample(config: dict) -> str:
    """How a weights file's model labels the feature rows it skips (tools/recipe.py, UPSAMPLES)."""
    return config.get("upsample", "hold")


def load(path: Path) -> tuple[MRGNet, dict]:
    cfg = read_config(path)
    model = MRGNet(ModelConfig(**cfg["model"]))
    state = load_file(str(path))
    missing, unexpected = model.load_state_dict(state, strict=False)
    missing = [m for m in missing if not m.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise ValueError(f"{path}: missing tensors {missing}, unexpected {unexpected}")
    model.eval()
    return model, cfg


def sample_stride(config: dict) -> int:
    """How many of the features' 10 Hz samples a weights file's model steps per sample."""
    frames = config["source_rate_hz"] / config["sample_rate_hz"]
    stride = round(frames / FEATURE_FRAMES)
    if stride < 1 or abs(frames - stride * FEATURE_FRAMES) > 1e-6 * frames:
        raise ValueError(f"sample_rate_hz {config['sample_rate_hz']}: a model here takes every k-th sample of the {SOURCE_RATE_HZ / FEATURE_FRAMES:g} Hz features")
    return stride
