"""MRG-Net surgical gesture recognition from NumPy arrays, on any GPU (WebGPU compute shaders).

    engine = mrgnet.Engine()                      # one device, shared by the models on it
    model = engine.load("weights/mrgnet_suturing_features.safetensors")
    trial = mrgnet.jigsaws.load_trial("../shared/jigsaws", "Suturing_B001")
    p = model.predict(trial)                      # or model.predict(kinematics=..., features=...)
    p.labels, p.probabilities, p.gestures, p.segments, p.rows, p.metrics

The engine is the Rust library `mrgnet` (the CLI's): a prediction here is `mrgnet predict`'s.
Arrays are checked and converted once here (any float or integer dtype, any memory layout);
the GPU work runs with the interpreter released, so threads can run several models.
"""

from __future__ import annotations

import json

import numpy as np

from . import _mrgnet, jigsaws
from .jigsaws import Trial

__all__ = ["Engine", "Model", "Prediction", "Stream", "Streams", "Trial", "jigsaws", "metrics"]

Prediction = _mrgnet.Prediction


def _as_matrix(name: str, a, dtype, columns: int) -> np.ndarray:
    """`a` as a C-contiguous [N, columns] array of `dtype`, or a ValueError naming `name`."""
    try:
        arr = np.asarray(a)
    except Exception as e:  # noqa: BLE001 (whatever NumPy raises, say which argument)
        raise ValueError(f"{name}: not an array ({e})") from e
    if arr.dtype.kind not in "fiub":
        raise ValueError(f"{name}: dtype {arr.dtype} is not a real number type (float32 or float64 expected)")
    if arr.ndim != 2 or arr.shape[1] != columns:
        raise ValueError(f"{name}: shape {arr.shape}, expected [N, {columns}]")
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: no rows")
    out = np.ascontiguousarray(arr, dtype=dtype)
    bad = ~np.isfinite(out)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"{name}: row {r}, column {c} is {out[r, c]} (every value must be finite)")
    return out


def _as_frames(a) -> np.ndarray:
    """`a` as C-contiguous [N, height, width, 3] uint8 RGB frames, or a ValueError."""
    try:
        arr = np.asarray(a)
    except Exception as e:  # noqa: BLE001 (whatever NumPy raises, say which argument)
        raise ValueError(f"frames: not an array ({e})") from e
    if arr.dtype != np.uint8:
        raise ValueError(f"frames: dtype {arr.dtype}, expected uint8 RGB (as a video decoder gives)")
    if arr.ndim != 4 or arr.shape[3] != 3 or 0 in arr.shape:
        raise ValueError(f"frames: shape {arr.shape}, expected [N, height, width, 3] with N, height, width > 0")
    return np.ascontiguousarray(arr)


def _as_row(name: str, a, dtype, columns: int) -> np.ndarray:
    arr = _as_matrix(name, np.asarray(a).reshape(1, -1) if np.ndim(a) == 1 else a, dtype, columns)
    if arr.shape[0] != 1:
        raise ValueError(f"{name}: {arr.shape[0]} rows, a push takes one")
    return arr[0]


class Engine:
    """One device (`adapter`: a substring of the adapter's name, as `mrgnet --adapter`;
    `backend`: vulkan, gl, metal or dx12), shared by every model loaded on it."""

    def __init__(self, adapter: str | None = None, backend: str | None = None):
        self._engine = _mrgnet.Engine(adapter, backend)

    @property
    def adapter(self) -> str:
        """The adapter picked, and why."""
        return self._engine.adapter

    @property
    def kernels(self) -> str:
        """The kernel family in use: "gpu", or "cpu" on a software adapter."""
        return self._engine.kernels

    def load(self, path, delay: float | None = None) -> "Model":
        """A weights file on this engine's device. For a live model, `delay` is the latency
        budget in seconds its predictions and streams take (the longest delay filter within
        it; `info["delays"]` lists them); default: its first."""
        return Model(self._engine.load(str(path), None if delay is None else float(delay)))

    def __repr__(self) -> str:
        return f"mrgnet.Engine({self.adapter!r})"


class Model:
    """A weights file loaded on an engine's device."""

    def __init__(self, inner):
        self._m = inner
        self.info: dict = json.loads(inner.info_json)

    def predict(self, trial: Trial | None = None, *, kinematics=None, features=None, frames=None) -> Prediction:
        """Labels for a whole trial: a `Trial` of a data folder, or arrays (kinematics [N, 76]
        at 30 Hz, the file's columns; features [T', feature_dim] at the features' rate; for a
        frames-mode model, frames [N, height, width, 3] uint8 RGB at 30 Hz, as a video decoder
        gives them, resized and normalised as `mrgnet predict --frames` does its files)."""
        if trial is not None:
            if kinematics is not None or features is not None or frames is not None:
                raise ValueError("give a trial or arrays, not both")
            if not isinstance(trial, Trial):
                raise ValueError(f"trial: a mrgnet.jigsaws.Trial, not {type(trial).__name__}")
            return self._m.predict_trial(str(trial.data_dir), trial.task, trial.name, trial.split)
        info = self.info
        kin = None if kinematics is None else _as_matrix("kinematics", kinematics, np.float64, info["kinematics_columns"])
        if frames is not None:
            if features is not None:
                raise ValueError("give features or frames, not both")
            return self._m.predict_frames(_as_frames(frames), kin)
        feat = None if features is None else _as_matrix("features", features, np.float32, info["feature_dim"])
        return self._m.predict_arrays(kin, feat)

    @property
    def delay(self) -> float | None:
        """The delay, in seconds, of the filter its predictions and streams take (None: none)."""
        return self._m.delay

    def stream(self, delay: float | None = None) -> "Stream":
        """A live stream: push one 30 Hz frame at a time (`mrgnet stream --stdin`). `delay`: a
        latency budget in seconds for this stream (default: the model's): each label is final
        at most that long after its frame."""
        return Stream(self, self._m.stream(None if delay is None else float(delay)))

    def streams(self, n: int, delay: float | None = None) -> "Streams":
        """`n` live streams in one batch (several robots, or an archive replayed at once): a
        push takes a frame for each and advances them all together, for about one stream's
        GPU work. Each stream gives exactly what `stream()` would. A zero-delay live model."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: a number of streams, 1 or more, got {n!r}")
        return Streams(self, self._m.streams(int(n), None if delay is None else float(delay)))

    def __repr__(self) -> str:
        i = self.info
        return f"mrgnet.Model({i['weights']!r}: {i['variant']}, {i['inputs']}, {i['sample_rate_hz']:g} Hz, {i['members']} member(s))"


class Stream:
    """Labels as they become final, from one frame at a time."""

    def __init__(self, model: Model, inner):
        self._model, self._s = model, inner

    def push(self, kinematics_row=None, features_row=None) -> list[dict]:
        """One 30 Hz frame: its kinematics row (the file's 76 columns) and, for a video model,
        its features. Returns the labels that became final (dicts with sample, frame, time_s,
        label, gesture and probs)."""
        info = self._model.info
        kin = None if kinematics_row is None else _as_row("kinematics_row", kinematics_row, np.float64, info["kinematics_columns"])
        feat = None if features_row is None else _as_row("features_row", features_row, np.float32, info["feature_dim"])
        return self._s.push(kin, feat)

    def finish(self) -> list[dict]:
        """The end of input: the labels a delayed model still holds."""
        return self._s.finish()

    @property
    def samples(self) -> int:
        return self._s.samples


class Streams:
    """Live streams in one batch: each push takes a frame for every stream (None for one that
    has none this time); each stream has its own end (`finish(i)`) and restart (`reset(i)`)."""

    def __init__(self, model: Model, inner):
        self._model, self._s = model, inner

    def __len__(self) -> int:
        return len(self._s)

    def _rows(self, name: str, rows, dtype, columns: int) -> list:
        if rows is None:
            return [None] * len(self)
        if isinstance(rows, np.ndarray) and rows.ndim == 2:
            rows = list(rows)
        rows = list(rows)
        if len(rows) != len(self):
            raise ValueError(f"{name}: {len(rows)} rows for {len(self)} streams (None for a stream without a frame)")
        return [None if r is None else _as_row(f"{name}[{i}]", r, dtype, columns) for i, r in enumerate(rows)]

    def push(self, kinematics_rows=None, features_rows=None) -> list[list[dict]]:
        """One 30 Hz frame for each stream: `kinematics_rows[i]` (the file's 76 columns) and,
        for a video model, `features_rows[i]`; an [n, 76] array or a list, None for a stream
        without a frame. Returns, for each stream, the labels that became final. A frame for a
        finished stream is refused (ValueError) before any stream advances; a stream whose
        model outputs overflow raises ValueError naming it, and has then ended (reset it)."""
        info = self._model.info
        kin = self._rows("kinematics_rows", kinematics_rows, np.float64, info["kinematics_columns"])
        feat = None if features_rows is None else self._rows("features_rows", features_rows, np.float32, info["feature_dim"])
        return self._s.push(kin, feat)

    def finish(self, i: int) -> list[dict]:
        """Stream `i`'s input has ended: the labels its delay filter still holds."""
        return self._s.finish(int(i))

    def reset(self, i: int) -> None:
        """Stream `i` starts again, as a new stream (another trial or robot in its place)."""
        self._s.reset(int(i))

    @property
    def samples(self) -> list[int]:
        """Samples each stream has had (at the model's rate)."""
        return self._s.samples


def metrics(labels, truth) -> dict:
    """Accuracy, edit and F1@{10,25,50} (the field's definitions, as `mrgnet eval`)."""
    lab = np.asarray(labels)
    tru = np.asarray(truth)
    for name, a in (("labels", lab), ("truth", tru)):
        if a.ndim != 1 or a.dtype.kind not in "iu" or (a < 0).any():
            raise ValueError(f"{name}: a 1-D array of non-negative integer labels expected, got {a.dtype} {a.shape}")
    return _mrgnet.metrics(lab.astype(np.int64).tolist(), tru.astype(np.int64).tolist())
