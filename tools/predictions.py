"""A record's predictions, and scoring them again (`python -m tools rescore`).

Each scored trial's predicted labels are kept as its transcription would write them: runs of
one gesture, each with the 30 Hz frame numbers of its first and last scored row, inclusive, and
which frames were scored (`frames`: first, step and count where they are regular, as Lea's 10 Hz
features are, else the list). With the data's transcriptions, that is all a re-scorer needs:
the truth of a scored frame is the transcription's segment that contains it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import jigsaws
from .metrics import METRICS_VERSION, segments, trial_metrics


def encode(labels, frames, vocab: list[str]) -> dict:
    """`labels` (indices into `vocab`) at the scored rows whose frames are `frames`."""
    frames = np.asarray(frames, dtype=np.int64)
    labels = np.asarray(labels)
    if len(labels) != len(frames) or not len(frames):
        raise ValueError(f"predictions: {len(labels)} labels for {len(frames)} frames")
    step = int(frames[1] - frames[0]) if len(frames) > 1 else 1
    regular = step > 0 and bool((np.diff(frames) == step).all())
    scored = {"first": int(frames[0]), "step": step, "count": len(frames)} if regular else [int(f) for f in frames]
    return {"frames": scored, "segments": [[vocab[int(g)], int(frames[s]), int(frames[e - 1])] for g, s, e in segments(labels.tolist())]}


def frames_of(pred: dict, where: str) -> np.ndarray:
    f = pred.get("frames")
    if isinstance(f, dict):
        if not all(isinstance(f.get(k), int) for k in ("first", "step", "count")) or f["step"] <= 0 or f["count"] <= 0:
            raise ValueError(f"{where}: frames {f} is not first, step (> 0) and count (> 0)")
        return f["first"] + f["step"] * np.arange(f["count"], dtype=np.int64)
    if isinstance(f, list) and f and all(isinstance(x, int) for x in f):
        out = np.asarray(f, dtype=np.int64)
        if (np.diff(out) <= 0).any():
            raise ValueError(f"{where}: frames are not increasing")
        return out
    raise ValueError(f"{where}: no frames (first, step, count, or a list of frame numbers)")


def decode(pred: dict, where: str) -> tuple[np.ndarray, list[str]]:
    """The scored frames and the predicted gesture of each."""
    frames = frames_of(pred, where)
    segs = pred.get("segments")
    if not isinstance(segs, list) or not segs:
        raise ValueError(f"{where}: no segments")
    labels: list[str] = []
    i = 0
    for n, seg in enumerate(segs):
        if not (isinstance(seg, list) and len(seg) == 3 and isinstance(seg[0], str) and all(isinstance(x, int) for x in seg[1:])):
            raise ValueError(f"{where}: segment {n} is not [gesture, first frame, last frame]: {str(seg)[:80]}")
        g, a, b = seg
        if i >= len(frames) or frames[i] != a or b < a:
            raise ValueError(f"{where}: segment {n} ({g} {a}-{b}) does not begin at the next scored frame")
        while i < len(frames) and frames[i] <= b:
            labels.append(g)
            i += 1
        if frames[i - 1] != b:
            raise ValueError(f"{where}: segment {n} ({g} {a}-{b}) does not end at a scored frame")
    if i != len(frames):
        raise ValueError(f"{where}: the segments cover {i} of {len(frames)} scored frames")
    return frames, labels


def truth_at(root: Path, trial: str, frames: np.ndarray) -> list[str]:
    """The transcription's gesture at each frame."""
    path = jigsaws.transcription_path(root, trial)
    segs = jigsaws.read_transcription(path)
    names = sorted({g for _, _, g in segs}, key=jigsaws.gesture_key)
    return [names[i] for i in jigsaws.labels_at(segs, frames, names, str(path))]


def rescore(record: Path, root: Path) -> list[dict]:
    """Every trial of `record` scored again from its predictions and the transcriptions under
    `root`: one row per trial with the record's and the new value of each metric it has.
    Raises ValueError for a record without predictions."""
    rec = json.loads(Path(record).read_text())
    if "predictions" not in rec:
        raise ValueError(f"{record}: keeps no predictions (written before records kept them); train its fold again to score it")
    out = []
    for name, recorded in rec["trials"].items():
        where = f"{record}: predictions of {name}"
        if name not in rec["predictions"]:
            raise ValueError(f"{where}: missing")
        frames, pred = decode(rec["predictions"][name], where)
        fresh = trial_metrics(pred, truth_at(root, name, frames))
        out.append({"trial": name, "recorded": recorded, "fresh": fresh,
                    "same": all(abs(fresh[k] - v) < 1e-9 for k, v in recorded.items() if k in fresh)})
    return out


def main(records: list[Path], root: Path) -> int:
    """Print each record's trials scored again; 0 when every metric of every record comes out
    as recorded, 1 when one does not, 2 when a record cannot be scored."""
    status = 0
    for path in records:
        try:
            rows = rescore(path, root)
        except (ValueError, OSError, jigsaws.DataError) as err:
            print(f"error: {err}")
            status = 2
            continue
        rec = json.loads(Path(path).read_text())
        rule = rec.get("metrics", "f1-old (matched among unused true segments)")
        print(f"{path} (metrics: {rule})")
        print(f"  {'trial':<16} {'accuracy':>8} {'edit':>7} {'F1@10':>7} {'F1@25':>7} {'F1@50':>7}  as recorded")
        for r in rows:
            f = r["fresh"]
            print(f"  {r['trial']:<16} {f['accuracy']:8.2f} {f['edit']:7.2f} {f['f1_10']:7.2f} {f['f1_25']:7.2f} {f['f1_50']:7.2f}  {'yes' if r['same'] else 'NO'}")
            if not r["same"]:
                status = max(status, 1)
        if rule != METRICS_VERSION:
            print(f"  (the record's F1 follows another rule than {METRICS_VERSION}: its F1 columns differ where the rules do)")
    return status
