"""Trials of a JIGSAWS data folder (the official release's layout, with the features and
folds of `../shared/jigsaws`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _mrgnet


@dataclass(frozen=True)
class Trial:
    """A trial as read from the folder: `kinematics` [N, 76] (one row per 30 Hz frame),
    `features` [rows, dim] with their 30 Hz frames `feature_frames`, and `truth`, the
    transcription's (start frame, end frame, gesture) segments, or None."""

    data_dir: Path
    task: str
    name: str
    split: int
    kinematics: np.ndarray | None = field(repr=False)
    features: np.ndarray = field(repr=False)
    feature_frames: np.ndarray | None = field(repr=False)
    truth: list[tuple[int, int, str]] | None = field(repr=False)


def load_trial(data_dir, name: str, split: int | None = None, task: str = "Suturing") -> Trial:
    """Trial `name` (for example "Suturing_B001") with the features of fold `split` (default:
    the fold that tests it), as `mrgnet predict --trial` reads it."""
    if not Path(data_dir).is_dir():
        raise FileNotFoundError(f"{data_dir}: no such folder (a JIGSAWS data folder, holding {task}/)")
    d = _mrgnet.read_trial(str(data_dir), task, name, split)
    return Trial(Path(data_dir), task, name, d["split"], d["kinematics"], d["features"], d["feature_frames"], d["truth"])
