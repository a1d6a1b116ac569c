"""Weights as safetensors: PyTorch state_dict names, float32, and a versioned JSON config in
the `__metadata__` (specified in docs/weights.md)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from .delay import MAX_FILTER_SAMPLES, MAX_HOLD_MARGIN, NO_DELAY, delay_seconds
from .jigsaws import FEATURE_FRAMES
from .model import ModelConfig, MRGNet

SOURCE_RATE_HZ = 30

FORMAT = "mrgnet-weights"
# 2 added model.zero_delay; a version-1 file is read as zero_delay false (and refused if it
# holds one). 3 added
# model.arm_lstm "bottleneck"; a file without arm_lstm is read as "parallel". 4 added
# model.arm_inputs other than "euler" and `upsample` other than "hold" (files without them read
# as those). A file gets the lowest version that holds it, so engines that read only 2 still
# read the paper's graph, and one that reads only 3 refuses a file it would read wrong. 5 added
# `members`, an ensemble's: member i's tensors are named "member{i}." and the state_dict name.
# 6 added model.arm_inputs "matrix_centred", which the engine computes from the whole trial. 7
# added `min_segment` (recipe field of that name), the merge of short segments after inference.
# 8 added `speeds` (recipe field of that name), each member also run at other speeds. 9 added
# `delays`, a live model's delay filters (tools/delay.py), one per latency it offers. 10 added
# model.future, a zero-delay model's look-ahead (ModelConfig.future).
FORMAT_VERSION = 11
READS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11)
# What the engine does with the rows a model below its features' rate skips (tools/recipe.py).
ENGINE_UPSAMPLES = ("hold", "nearest")
# The most delay filters a file may hold (the engine's range, docs/weights.md).
MAX_DELAYS = 8
# The most members an ensemble's file may hold (the engine's range, docs/weights.md).
MAX_MEMBERS = 8
# The longest min_segment the engine takes, in samples (docs/weights.md; 30 s at 3.3 Hz, longer
# than almost every gesture).
MAX_MIN_SEGMENT = 100
# The most speeds a file may name, and their range (docs/weights.md, the engine's).
MAX_SPEEDS = 5
SPEED_RANGE = (0.5, 1.5)


def version_for(cfg: ModelConfig, upsample: str = "hold", members: int = 1, min_segment: int = 0, speeds: tuple[float, ...] = (1.0,), delays: tuple = ()) -> int:
    # 11 added a window that starts after the sample (negative), and zero-delay ensembles.
    if any(d[1] < 0 for d in delays) or (members > 1 and cfg.causal):
        return 11
    if cfg.future:
        return 10
    if delays:
        return 9
    if len(speeds) > 1:
        return 8
    if min_segment > 1:
        return 7
    if cfg.arm_inputs == "matrix_centred":
        return 6
    if members > 1:
        return 5
    if cfg.arm_inputs != "euler" or upsample != "hold":
        return 4
    return 3 if cfg.arm_lstm != "parallel" else 2


ARM_INPUTS_TEXT = {
    "euler": "position(3) euler_zyx_roll_pitch_yaw(3) linear_velocity(3) rotational_velocity(3) gripper(1)",
    "matrix": "position(3) rotation_matrix_row_major(9) linear_velocity(3) rotational_velocity(3) gripper(1)",
    "no_rotation": "position(3) linear_velocity(3) gripper(1)",
    "matrix_centred": "position(3) rotation_matrix_row_major(9) linear_velocity(3) rotational_velocity(3) gripper(1), position and rotation less their trial means",
}


def sample_rate_hz(sample_stride: int) -> float | int:
    """The rate of a model that takes every `sample_stride`-th 10 Hz sample; a whole rate is
    written as an integer, as files had it before the stride."""
    rate = SOURCE_RATE_HZ / (FEATURE_FRAMES * sample_stride)
    return int(rate) if rate.is_integer() else rate


def metadata(cfg: ModelConfig, gestures: list[str], norm: dict | None, extra: dict | None = None, sample_stride: int = 1, upsample: str = "hold", members: int = 1, min_segment: int = 0, speeds: tuple[float, ...] = (1.0,), delays: tuple = ()) -> dict:
    config = {
        "format": FORMAT,
        "version": version_for(cfg, upsample, members, min_segment, speeds, delays),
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
    if members > 1:
        config["members"] = members
    if min_segment > 1:
        # Segments shorter than this many samples merged into a neighbour (inference.merge_short).
        config["min_segment"] = min_segment
    if len(speeds) > 1:
        # Each member also run at these speeds, their probabilities averaged (inference.speed_probs).
        config["speeds"] = list(speeds)
    if delays:
        # A live model's delay filters (tools/delay.py), by increasing look-ahead: the engine's
        # `--delay SECONDS` takes the longest whose delay is within it, the first by default.
        # A filter's delay counts the model's own look-ahead, which comes first.
        config["delays"] = [{"seconds": delay_seconds(cfg.future + d[0], sample_stride), "lookahead": d[0], "window": d[1], "margin": d[2]} for d in delays]
    if extra:
        config.update(extra)
    return {"mrgnet": json.dumps(config)}


def save(model: MRGNet | list[MRGNet], path: Path, gestures: list[str], norm: dict | None, extra: dict | None = None, sample_stride: int = 1, upsample: str = "hold", min_segment: int = 0, speeds: tuple[float, ...] = (1.0,), delays: tuple = ()) -> None:
    """One model, or (a list of several) an ensemble of models of one config, whose prediction
    is the mean of their class probabilities (format 5); with `min_segment` above 1, whose
    labels merge shorter segments into a neighbour (format 7); with `speeds`, each also run at
    those speeds (format 8); with `delays` (look-ahead, window, margin each), a live model's
    delay filters (format 9)."""
    members = model if isinstance(model, list) else [model]
    cfg = members[0].cfg
    if len(gestures) != cfg.num_classes:
        raise ValueError(f"{len(gestures)} gesture names for {cfg.num_classes} classes")
    # The engine runs a model once per trial; "phases" (a run per phase) is the tool's only.
    if upsample not in ENGINE_UPSAMPLES:
        raise ValueError(f"upsample {upsample!r}: the engine labels skipped rows by 'hold' or 'nearest' only")
    if upsample != "hold" and cfg.causal:
        raise ValueError(f"upsample {upsample!r} waits for the next sample: offline models only")
    if type(min_segment) is not int or not 0 <= min_segment <= MAX_MIN_SEGMENT or (min_segment > 1 and cfg.causal):
        raise ValueError(f"min_segment {min_segment}: 0 to {MAX_MIN_SEGMENT} samples, and above 1 for offline models only")
    speeds = tuple(float(f) for f in speeds)
    if problem := speeds_problem(speeds, cfg.causal, cfg.input_mode, sample_stride):
        raise ValueError(problem)
    delays = tuple((int(d[0]), int(d[1]), float(d[2])) for d in delays)
    if problem := delays_problem([{"lookahead": d[0], "window": d[1], "margin": d[2]} for d in delays], cfg.causal and cfg.zero_delay, len(members), upsample):
        raise ValueError(problem)
    if len(members) > 1:
        if any(m.cfg != cfg for m in members):
            raise ValueError("an ensemble's members must share one config")
        if (cfg.causal and not cfg.zero_delay) or cfg.input_mode != "features":
            raise ValueError("an ensemble must be an offline or zero-delay model taking features")
        if not 2 <= len(members) <= MAX_MEMBERS:
            raise ValueError(f"an ensemble has 2 to {MAX_MEMBERS} members, not {len(members)}")
    tensors = {}
    for i, m in enumerate(members):
        prefix = f"member{i}." if len(members) > 1 else ""
        for k, v in m.state_dict().items():
            # BatchNorm's step counter is training state the engine does not need.
            if not k.endswith("num_batches_tracked"):
                tensors[prefix + k] = v.detach().to(torch.float32).contiguous().cpu()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path), metadata=metadata(cfg, gestures, norm, extra, sample_stride, upsample, len(members), min_segment, speeds, delays))
    # safetensors creates the file private (0600); a weights file is for sharing, so it gets
    # the mode any new file gets under the user's umask.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def speeds_problem(speeds, causal: bool, input_mode: str, sample_stride: int) -> str | None:
    """What the engine refuses in `speeds`, if anything (docs/weights.md)."""
    lo, hi = SPEED_RANGE
    numbers = isinstance(speeds, (list, tuple)) and all(type(f) in (int, float) for f in speeds)
    if not (numbers and 1 <= len(speeds) <= MAX_SPEEDS and 1.0 in speeds and list(speeds) == sorted(set(speeds)) and all(lo <= f <= hi for f in speeds)):
        return f"'speeds' {speeds!r}: 1 to {MAX_SPEEDS} increasing speeds from {lo} to {hi}, one of them 1"
    if len(speeds) > 1 and (causal or input_mode != "features" or sample_stride == 1):
        return f"'speeds' {list(speeds)}: other speeds are for offline models taking features at every k-th row, k above 1"
    return None


def delays_problem(delays, zero_delay: bool, members: int, upsample: str, stride: int | None = None, future: int = 0) -> str | None:
    """What the engine refuses in `delays` (docs/weights.md), if anything; with `stride`, each
    filter's `seconds` is checked against its look-ahead (after the model's `future`) at that
    sample stride too."""
    if not delays:
        return None
    if not zero_delay or upsample != "hold":
        return "'delays': a delay filter is for a live model (causal with zero delay, upsample hold)"
    if not isinstance(delays, list) or len(delays) > MAX_DELAYS:
        return f"'delays': a list of 1 to {MAX_DELAYS} filters"
    ok = lambda d: isinstance(d, dict) and all(type(d.get(k)) is int for k in ("lookahead", "window")) and 0 <= d["lookahead"] <= MAX_FILTER_SAMPLES \
        and -d["lookahead"] <= d["window"] <= MAX_FILTER_SAMPLES and type(d.get("margin")) in (int, float) and 0 <= d["margin"] <= MAX_HOLD_MARGIN
    if not all(ok(d) for d in delays):
        return f"'delays': each a lookahead of 0 to {MAX_FILTER_SAMPLES} samples, a window from minus the lookahead to {MAX_FILTER_SAMPLES} and a margin from 0 to {MAX_HOLD_MARGIN}"
    if [d["lookahead"] for d in delays] != sorted({d["lookahead"] for d in delays}):
        return "'delays': look-aheads increasing, each once"
    if stride is not None:
        for i, d in enumerate(delays):
            want = delay_seconds(future + d["lookahead"], stride)
            if type(d.get("seconds")) not in (int, float) or abs(d["seconds"] - want) > 1e-6 * max(want, 1.0):
                return f"'delays' {i}: seconds {d.get('seconds')!r}, but a look-ahead of {future + d['lookahead']} samples is {want} s"
    return None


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
    # As the engine reads them: zero delay came with version 2, the bottleneck with version 3.
    if "zero_delay" in cfg.get("model", {}) and cfg["version"] < 2:
        raise ValueError(f"{path}: 'zero_delay' needs format version 2; this file is version {cfg['version']}")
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
    if cfg.get("model", {}).get("arm_inputs") == "matrix_centred":
        if cfg["version"] < 6:
            raise ValueError(f"{path}: arm_inputs 'matrix_centred' needs format version 6; this file is version {cfg['version']}")
        if cfg["model"].get("causal"):
            raise ValueError(f"{path}: arm_inputs 'matrix_centred' takes the trial's mean pose: offline models only; this one is causal")
    if "members" in cfg and cfg["version"] < 5:
        raise ValueError(f"{path}: 'members' needs format version 5; this file is version {cfg['version']}")
    k = cfg.get("members", 1)
    if type(k) is not int or not 1 <= k <= MAX_MEMBERS:
        raise ValueError(f"{path}: 'members' must be an integer from 1 to {MAX_MEMBERS}, got {k!r}")
    model = cfg.get("model", {})
    if k > 1 and ((model.get("causal") and not model.get("zero_delay")) or model.get("input_mode") != "features"):
        raise ValueError(f"{path}: an ensemble ({k} members) must be an offline or zero-delay model taking features")
    if k > 1 and model.get("causal") and model.get("zero_delay") and cfg["version"] < 11:
        raise ValueError(f"{path}: 'members' {k} of a zero-delay model needs format version 11; this file is version {cfg['version']}")
    if "min_segment" in cfg:
        if cfg["version"] < 7:
            raise ValueError(f"{path}: 'min_segment' needs format version 7; this file is version {cfg['version']}")
        n = cfg["min_segment"]
        if type(n) is not int or not 0 <= n <= MAX_MIN_SEGMENT:
            raise ValueError(f"{path}: 'min_segment' must be an integer from 0 to {MAX_MIN_SEGMENT}, got {n!r}")
        if n > 1 and cfg.get("model", {}).get("causal"):
            raise ValueError(f"{path}: min_segment relabels a segment after later samples have come: offline models only; this one is causal")
    if "speeds" in cfg:
        if cfg["version"] < 8:
            raise ValueError(f"{path}: 'speeds' needs format version 8; this file is version {cfg['version']}")
        model = cfg.get("model", {})
        if problem := speeds_problem(cfg["speeds"], model.get("causal"), model.get("input_mode"), sample_stride(cfg)):
            raise ValueError(f"{path}: {problem}")
    if "future" in cfg.get("model", {}) and cfg["version"] < 10:
        raise ValueError(f"{path}: 'future' needs format version 10; this file is version {cfg['version']}")
    if any(isinstance(d, dict) and type(d.get("window")) is int and d["window"] < 0 for d in cfg.get("delays") or []) and cfg["version"] < 11:
        raise ValueError(f"{path}: a negative 'window' in 'delays' needs format version 11; this file is version {cfg['version']}")
    if "delays" in cfg:
        if cfg["version"] < 9:
            raise ValueError(f"{path}: 'delays' needs format version 9; this file is version {cfg['version']}")
        model = cfg.get("model", {})
        if problem := delays_problem(cfg["delays"], bool(model.get("causal") and model.get("zero_delay")), k, upsample(cfg), sample_stride(cfg), model.get("future", 0)):
            raise ValueError(f"{path}: {problem}")
    return cfg


def delay(config: dict) -> tuple[int, int, float]:
    """The first (the shortest) delay filter of a weights file's live model: look-ahead,
    window, margin (NO_DELAY where it has none)."""
    d = config.get("delays")
    return (d[0]["lookahead"], d[0]["window"], float(d[0]["margin"])) if d else NO_DELAY


def upsample(config: dict) -> str:
    """How a weights file's model labels the feature rows it skips (tools/recipe.py, UPSAMPLES)."""
    return config.get("upsample", "hold")


def min_segment(config: dict) -> int:
    """The shortest segment a weights file's model keeps, in samples (0: no merge)."""
    return config.get("min_segment", 0)


def speeds(config: dict) -> tuple[float, ...]:
    """The speeds a weights file's models run at ((1,): their own samples only)."""
    return tuple(float(f) for f in config.get("speeds", (1.0,)))


def load(path: Path) -> tuple[MRGNet, dict]:
    """A file's one model (an ensemble's file: `load_members`)."""
    models, cfg = load_members(path)
    if len(models) > 1:
        raise ValueError(f"{path}: an ensemble of {len(models)} models; load it with load_members")
    return models[0], cfg


def load_members(path: Path) -> tuple[list[MRGNet], dict]:
    """A file's models: one, or an ensemble's members in order."""
    cfg = read_config(path)
    state = load_file(str(path))
    k = cfg.get("members", 1)
    models = []
    for i in range(k):
        prefix = f"member{i}." if k > 1 else ""
        model = MRGNet(ModelConfig(**cfg["model"]))
        own = {n[len(prefix):]: v for n, v in state.items() if n.startswith(prefix)}
        missing, unexpected = model.load_state_dict(own, strict=False)
        missing = [m for m in missing if not m.endswith("num_batches_tracked")]
        if missing or unexpected:
            raise ValueError(f"{path}: {f'member {i}: ' if k > 1 else ''}missing tensors {missing}, unexpected {unexpected}")
        model.eval()
        models.append(model)
    if k > 1:
        foreign = [n for n in state if not any(n.startswith(f"member{i}.") for i in range(k))]
        if foreign:
            raise ValueError(f"{path}: tensors of no member: {foreign}")
    return models, cfg


def sample_stride(config: dict) -> int:
    """How many of the features' 10 Hz samples a weights file's model steps per sample."""
    frames = config["source_rate_hz"] / config["sample_rate_hz"]
    stride = round(frames / FEATURE_FRAMES)
    if stride < 1 or abs(frames - stride * FEATURE_FRAMES) > 1e-6 * frames:
        raise ValueError(f"sample_rate_hz {config['sample_rate_hz']}: a model here takes every k-th sample of the {SOURCE_RATE_HZ / FEATURE_FRAMES:g} Hz features")
    return stride
