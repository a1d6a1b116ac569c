"""How fast each user performs the task: the length of each transcribed trial (first gesture's
start to last gesture's end, 30 Hz frames) and each user's mean, the figures stage 16's text
quotes (tools/recipe.py, `time_stretch`).

    python -m tools.experiments.user_speed [--data ../shared/jigsaws]

Reads only the transcriptions; instant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import jigsaws

FRAME_RATE = 30.0


def trial_seconds(root: Path, task: str = "Suturing") -> dict[str, dict[str, float]]:
    """Each user's trials and their transcribed length in seconds, users and trials in order."""
    out: dict[str, dict[str, float]] = {}
    for path in sorted((jigsaws.task_dir(root, task) / "transcriptions").glob(f"{task}_*.txt")):
        segs = jigsaws.read_transcription(path)
        out.setdefault(jigsaws.user_of(path.stem), {})[path.stem] = (segs[-1][1] - segs[0][0]) / FRAME_RATE
    if not out:
        raise jigsaws.DataError(f"{jigsaws.task_dir(root, task) / 'transcriptions'}: no {task} transcriptions")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=jigsaws.DEFAULT_ROOT)
    args = p.parse_args(argv)
    print("user  trials  mean s  each trial, s")
    for user, trials in trial_seconds(args.data).items():
        each = list(trials.values())
        print(f"{user:>4}  {len(each):6d}  {sum(each) / len(each):6.0f}  {' '.join(f'{s:.0f}' for s in each)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
