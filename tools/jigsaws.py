"""Reading JIGSAWS in the official release's layout (see ../shared/jigsaws/README.md).

Every malformed file raises :class:`DataError` naming the file and, where it applies, the line.
"""

from __future__ import annotations

import gzip
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

KIN_COLUMNS = 76
# The features' samples are every 3rd 30 Hz frame (10 Hz).
FEATURE_FRAMES = 3
# 0-based first column of each arm's 19 patient-side (slave) variables.
SLAVE_LEFT = 38
SLAVE_RIGHT = 57
# Per arm: position (3), rotation matrix (9, row-major), linear velocity (3), rotational
# velocity (3), gripper angle (1). What a model takes of them, and how many values
# (`ModelConfig.arm_inputs`): "euler", the paper's 13, the matrix replaced by 3 Euler angles;
# "matrix", the 19 as recorded (the angles jump by 2 pi where yaw wraps, the matrix does not);
# "no_rotation", position, linear velocity and gripper angle (7); "matrix_centred", the 19 with
# the trial's mean pose (position and rotation matrix, over the samples read) subtracted, since
# users hold the instruments differently: the spread of the users' mean rotation elements is
# about that of the rotation within a user. Needing the whole trial, it serves offline models only.
ARM_INPUTS = {"euler": 13, "matrix": 19, "no_rotation": 7, "matrix_centred": 19}
# The pose variables "matrix_centred" centres: position (3) and rotation matrix (9).
POSE = slice(0, 12)
DEFAULT_ROOT = Path(__file__).resolve().parent.parent.parent / "shared" / "jigsaws"


def user_of(trial: str) -> str:
    """`Suturing_C003` -> `C`."""
    return trial.rsplit("_", 1)[-1][:1]


class DataError(ValueError):
    """A data file is missing or malformed; the message names it."""


def task_dir(root: Path, task: str = "Suturing") -> Path:
    d = Path(root) / task
    if not d.is_dir():
        raise DataError(
            f"{d}: no JIGSAWS {task} folder. Point --data at a JIGSAWS download (the official "
            f"release's layout: {task}/kinematics/AllGestures, {task}/transcriptions, ...)"
        )
    return d


def _open_text(path: Path):
    if path.suffix == ".gz":
        return gzip.open(path, "rt")
    return open(path, "rt")


def kinematics_path(root: Path, trial: str, task: str = "Suturing") -> Path:
    base = task_dir(root, task) / "kinematics" / "AllGestures" / f"{trial}.txt"
    for p in (base, base.with_name(base.name + ".gz")):
        if p.exists():
            return p
    raise DataError(f"{base}(.gz): no kinematics for trial {trial}")


def read_kinematics(path: Path) -> np.ndarray:
    """All rows of a 76-column kinematics file (plain or gzip) as float64 ``[frames, 76]``."""
    rows, blank = [], None
    with _open_text(Path(path)) as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                blank = blank or n
                continue
            if blank:
                # Row i is frame i: a gap would shift every row after it.
                raise DataError(f"{path}:{blank}: a blank line before more rows: each row is a 30 Hz frame, so the rows after it would be read a frame off")
            if len(parts) != KIN_COLUMNS:
                raise DataError(f"{path}:{n}: {len(parts)} columns, expected {KIN_COLUMNS}")
            try:
                vals = [float(v) for v in parts]
            except ValueError as e:
                raise DataError(f"{path}:{n}: not a number ({e})") from None
            if not all(math.isfinite(v) for v in vals):
                raise DataError(f"{path}:{n}: NaN or infinite value")
            rows.append(vals)
    if not rows:
        raise DataError(f"{path}: no kinematics rows")
    return np.asarray(rows, dtype=np.float64)


def rotation_to_euler(r: np.ndarray) -> np.ndarray:
    """Row-major rotation matrices ``[..., 9]`` (R11..R33) to ZYX Euler angles ``[..., 3]``
    (roll about x, pitch about y, yaw about z; R = Rz(yaw) Ry(pitch) Rx(roll))."""
    r11, r21, r31, r32, r33 = r[..., 0], r[..., 3], r[..., 6], r[..., 7], r[..., 8]
    roll = np.arctan2(r32, r33)
    pitch = np.arcsin(np.clip(-r31, -1.0, 1.0))
    yaw = np.arctan2(r21, r11)
    return np.stack([roll, pitch, yaw], axis=-1)


def arm_features(kin: np.ndarray, first_col: int, kind: str = "euler") -> np.ndarray:
    """One arm's model inputs (ARM_INPUTS[kind] of them) from 76-column rows (for
    "matrix_centred", every row the model takes of one trial)."""
    a = kin[:, first_col : first_col + 19]
    if kind == "euler":
        return np.concatenate([a[:, 0:3], rotation_to_euler(a[:, 3:12]), a[:, 12:15], a[:, 15:18], a[:, 18:19]], axis=1)
    if kind == "matrix":
        return a.copy()
    if kind == "matrix_centred":
        out = a.copy()
        out[:, POSE] -= a[:, POSE].mean(axis=0)
        return out
    if kind == "no_rotation":
        return np.concatenate([a[:, 0:3], a[:, 12:15], a[:, 18:19]], axis=1)
    raise ValueError(f"arm inputs must be one of {', '.join(ARM_INPUTS)}, got {kind!r}")


def read_transcription(path: Path) -> list[tuple[int, int, str]]:
    """``start end G#`` lines (30 Hz frame numbers, inclusive)."""
    segs = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 3:
                raise DataError(f"{path}:{n}: expected 'start end gesture', got {line.strip()!r}")
            try:
                s, e = int(parts[0]), int(parts[1])
            except ValueError:
                raise DataError(f"{path}:{n}: frame numbers must be integers, got {line.strip()!r}") from None
            if e < s:
                raise DataError(f"{path}:{n}: segment ends ({e}) before it starts ({s})")
            if segs and s <= segs[-1][1]:
                raise DataError(f"{path}:{n}: segment starting at {s} overlaps the previous one")
            segs.append((s, e, parts[2]))
    if not segs:
        raise DataError(f"{path}: no segments")
    return segs


def transcription_path(root: Path, trial: str, task: str = "Suturing") -> Path:
    p = task_dir(root, task) / "transcriptions" / f"{trial}.txt"
    if not p.exists():
        raise DataError(f"{p}: no transcription for trial {trial}")
    return p


def read_split(root: Path, k: int, task: str = "Suturing") -> tuple[list[str], list[str]]:
    d = task_dir(root, task) / "splits" / f"split_{k}"
    out = []
    for name in ("train.txt", "test.txt"):
        p = d / name
        if not p.exists():
            raise DataError(f"{p}: missing LOUO fold file")
        names = [l.strip() for l in open(p) if l.strip()]
        # Listed twice, a trial would count twice in a fold's mean (the engine refuses it too).
        if len(set(names)) != len(names):
            twice = next(n for n in names if names.count(n) > 1)
            raise DataError(f"{p}: trial {twice!r} is listed twice")
        out.append(names)
    return out[0], out[1]


def num_splits(root: Path, task: str = "Suturing") -> int:
    d = task_dir(root, task) / "splits"
    return len([p for p in d.iterdir() if re.fullmatch(r"split_\d+", p.name)])


def gesture_key(g: str):
    m = re.fullmatch(r"([A-Za-z]*)(\d+)", g)
    return (m.group(1), int(m.group(2))) if m else (g, 0)


def vocabulary(root: Path, task: str = "Suturing") -> list[str]:
    """Every gesture label in the task's transcriptions, in natural order (G1, G2, ..., G11)."""
    labels = set()
    for p in sorted((task_dir(root, task) / "transcriptions").glob("*.txt")):
        labels.update(g for _, _, g in read_transcription(p))
    return sorted(labels, key=gesture_key)


def load_features(root: Path, k: int, task: str = "Suturing") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Fold k's features: trial -> (float32 ``[T, 128]``, int64 30 Hz frame numbers ``[T]``)."""
    from safetensors.numpy import load_file

    p = task_dir(root, task) / "features" / f"split_{k}.safetensors"
    if not p.exists():
        raise DataError(f"{p}: missing features of fold {k}")
    try:
        t = load_file(str(p))
    except Exception as e:  # safetensors raises several types for corrupt files
        raise DataError(f"{p}: not a readable safetensors file ({e})") from None
    out = {}
    for name, v in t.items():
        if name.endswith(".frames"):
            continue
        if f"{name}.frames" not in t:
            raise DataError(f"{p}: tensor {name} has no {name}.frames")
        fr = t[f"{name}.frames"].astype(np.int64)
        if v.ndim != 2 or v.shape[0] != fr.shape[0]:
            raise DataError(f"{p}: {name} has shape {v.shape}, frames {fr.shape}")
        feat = v.astype(np.float32)
        if not np.isfinite(feat).all():
            raise DataError(f"{p}: {name} has NaN or infinite values")
        out[name] = (feat, fr)
    return out


def labels_at(segs: list[tuple[int, int, str]], frames: np.ndarray, vocab: list[str], where: str) -> np.ndarray:
    """The gesture index of each frame; a frame outside every segment is an error."""
    idx = {g: i for i, g in enumerate(vocab)}
    starts = np.array([s for s, _, _ in segs])
    ends = np.array([e for _, e, _ in segs])
    pos = np.searchsorted(starts, frames, side="right") - 1
    bad = (pos < 0) | (frames > ends[np.clip(pos, 0, None)])
    if bad.any():
        raise DataError(f"{where}: frame {int(frames[bad][0])} lies in no transcribed segment")
    return np.array([idx[segs[p][2]] for p in pos], dtype=np.int64)


@dataclass
class Trial:
    name: str
    frames: np.ndarray  # [T] 30 Hz frame numbers of the samples
    video: np.ndarray  # [T, 128] features
    left: np.ndarray | None  # [T, ARM_INPUTS[kind]] raw (not normalised) arm inputs
    right: np.ndarray | None
    labels: np.ndarray  # [T] indices into the vocabulary
    # [T, classes] an offline teacher's logits at every sample, for a distilled recipe's
    # training (tools/distill.py); None otherwise.
    teacher: np.ndarray | None = None

    @property
    def has_kinematics(self) -> bool:
        return self.left is not None

    def every(self, stride: int, offset: int = 0) -> "Trial":
        """Every `stride`-th sample from sample `offset`: from the first, the trial as a model
        at 1/stride of the rate takes it (what the engine reads from the same features)."""
        if stride == 1:
            return self
        return self.take(slice(offset, None, stride))

    def take(self, rows: np.ndarray | slice) -> "Trial":
        """The samples at `rows` (indices in order, a row may repeat; or a slice)."""
        part = (lambda a: None if a is None else a[rows])
        return Trial(self.name, self.frames[rows], self.video[rows], part(self.left), part(self.right), self.labels[rows], part(self.teacher))


def load_trial(root: Path, name: str, feats: dict, vocab: list[str], task: str = "Suturing", arm_inputs: str = "euler") -> Trial:
    if name not in feats:
        raise DataError(f"trial {name}: not in this fold's features file")
    video, frames = feats[name]
    segs = read_transcription(transcription_path(root, name, task))
    # As the engine reads them: rows outside the transcription (a whole video's, of which part is
    # transcribed) are dropped; the release's rows all lie within it.
    inside = (frames >= segs[0][0]) & (frames <= segs[-1][1])
    if not inside.any():
        raise DataError(f"trial {name}: none of its {len(frames)} feature rows (frames {int(frames[0])} to {int(frames[-1])}) lies within the transcription's frames {segs[0][0]} to {segs[-1][1]}")
    if not inside.all():
        video, frames = video[inside], frames[inside]
    labels = labels_at(segs, frames, vocab, str(transcription_path(root, name, task)))
    left = right = None
    try:
        kp = kinematics_path(root, name, task)
    except DataError:
        kp = None
    if kp is not None:
        kin = read_kinematics(kp)
        if frames.max() >= kin.shape[0]:
            raise DataError(f"{kp}: {kin.shape[0]} rows, but sample frame {int(frames.max())} is needed")
        kin = kin[frames]
        left, right = arm_features(kin, SLAVE_LEFT, arm_inputs), arm_features(kin, SLAVE_RIGHT, arm_inputs)
    return Trial(name, frames, video, left, right, labels)


def load_fold(root: Path, k: int, vocab: list[str], task: str = "Suturing", need_kinematics: bool = True, features_split: int | None = None, arm_inputs: str = "euler"):
    """(train trials, test trials, skipped names) of fold k, all from fold k's features (or those
    of `features_split`, for a model trained with another fold's features), with the arm inputs
    `arm_inputs` (ARM_INPUTS)."""
    train_names, test_names = read_split(root, k, task)
    feats = load_features(root, features_split or k, task)
    skipped = []

    def load(names):
        out = []
        for n in names:
            t = load_trial(root, n, feats, vocab, task, arm_inputs)
            if need_kinematics and not t.has_kinematics:
                skipped.append(n)
                continue
            out.append(t)
        return out

    return load(train_names), load(test_names), skipped


def normalisation(trials: list[Trial]) -> dict[str, list[float]]:
    """Per-feature mean and std of the arm inputs over the given (training) trials."""
    stats = {}
    for arm in ("left", "right"):
        x = np.concatenate([getattr(t, arm) for t in trials], axis=0)
        std = x.std(axis=0)
        stats[f"{arm}_mean"] = x.mean(axis=0).tolist()
        stats[f"{arm}_std"] = np.where(std > 1e-8, std, 1.0).tolist()
    return stats


def pose_spread(trials: list[Trial]) -> dict[str, np.ndarray]:
    """Per arm, for each of the 19 recorded variables, the std over users of each user's mean
    over the given (training) trials, divided by the mean over users of the std within a user:
    near or above 1 where a user's offset is as large as what changes within a user's trials."""
    out = {}
    for arm in ("left", "right"):
        by_user: dict[str, list[np.ndarray]] = {}
        for t in trials:
            by_user.setdefault(user_of(t.name), []).append(getattr(t, arm))
        rows = [np.concatenate(v) for v in by_user.values()]
        between = np.std([r.mean(axis=0) for r in rows], axis=0)
        within = np.mean([r.std(axis=0) for r in rows], axis=0)
        out[arm] = between / np.where(within > 1e-12, within, 1.0)
    return out


def features_split_of(config: dict) -> int | None:
    """The fold whose features a weights file was trained with (its `"features": "split_k"`)."""
    f = config.get("features")
    return int(f.split("_")[1]) if isinstance(f, str) and f.startswith("split_") else None
