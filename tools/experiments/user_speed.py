"""How fast each user performs the task: the length of each transcribed trial (first gesture's
first frame to last gesture's last frame, 30 Hz) and each user's mean over the trials the
models use (those with kinematics), the figures the texts of stages 16 and 17 quote
(tools/recipe.py, `time_stretch`); and how many transcribed gestures are shorter than 1 s and
1.5 s, the figures stage 18 quotes (`min_segment`).

    python -m tools.experiments.user_speed [--data ../shared/jigsaws]

Reads only the transcriptions and which kinematics files exist; instant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import jigsaws

FRAME_RATE = 30.0


def trial_seconds(root: Path, task: str = "Suturing") -> tuple[dict[str, dict[str, float]], dict[str, float]]:
    """Each user's trials with kinematics and their transcribed length in seconds (users and
    trials in order), and the trials without kinematics, which no run trains or tests on."""
    used: dict[str, dict[str, float]] = {}
    skipped: dict[str, float] = {}
    for path in sorted((jigsaws.task_dir(root, task) / "transcriptions").glob(f"{task}_*.txt")):
        segs = jigsaws.read_transcription(path)
        seconds = (segs[-1][1] - segs[0][0] + 1) / FRAME_RATE
        try:
            jigsaws.kinematics_path(root, path.stem, task)
        except jigsaws.DataError:
            skipped[path.stem] = seconds
            continue
        used.setdefault(jigsaws.user_of(path.stem), {})[path.stem] = seconds
    if not used:
        raise jigsaws.DataError(f"{jigsaws.task_dir(root, task) / 'transcriptions'}: no {task} transcriptions of trials with kinematics")
    return used, skipped


def gesture_seconds(root: Path, task: str = "Suturing") -> list[float]:
    """The length in seconds of every transcribed gesture, over all the task's transcriptions."""
    return [(end - start + 1) / FRAME_RATE for path in sorted((jigsaws.task_dir(root, task) / "transcriptions").glob(f"{task}_*.txt"))
            for start, end, _ in jigsaws.read_transcription(path)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=jigsaws.DEFAULT_ROOT)
    args = p.parse_args(argv)
    used, skipped = trial_seconds(args.data)
    print("user  trials  mean s  each trial, s")
    for user, trials in used.items():
        each = list(trials.values())
        print(f"{user:>4}  {len(each):6d}  {sum(each) / len(each):6.0f}  {' '.join(f'{s:.0f}' for s in each)}")
    if skipped:
        print("left out (no kinematics): " + ", ".join(f"{n} ({s:.0f} s)" for n, s in skipped.items()))
    lengths = gesture_seconds(args.data)
    print(f"gestures transcribed (all trials): {len(lengths)}; " + ", ".join(f"{sum(s < limit for s in lengths)} shorter than {limit} s" for limit in (1.0, 1.5)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
