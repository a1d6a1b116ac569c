"""tools/experiments/user_speed.py: trial lengths from the transcriptions, grouped by user, over
the trials with kinematics."""

import pytest

from tools import jigsaws
from tools.experiments.user_speed import gesture_seconds, trial_seconds


def test_trial_lengths_run_from_the_first_gesture_to_the_last_per_user(tmp_path):
    d = tmp_path / "Suturing" / "transcriptions"
    d.mkdir(parents=True)
    kin = tmp_path / "Suturing" / "kinematics" / "AllGestures"
    kin.mkdir(parents=True)
    for name, text in (("B001", "30 89 G1\n90 329 G2\n"), ("B002", "0 59 G1\n"), ("D001", "60 959 G3\n"), ("D002", "0 29 G1\n")):
        (d / f"Suturing_{name}.txt").write_text(text)
        if name != "D002":
            (kin / f"Suturing_{name}.txt").write_text("")
    used, skipped = trial_seconds(tmp_path)
    assert list(used) == ["B", "D"] and list(used["B"]) == ["Suturing_B001", "Suturing_B002"]
    # Frames are inclusive: 30 to 329 is 300 frames, 10 s.
    assert used["B"] == pytest.approx({"Suturing_B001": 10.0, "Suturing_B002": 2.0}) and used["D"] == pytest.approx({"Suturing_D001": 30.0})
    # A trial without kinematics is in no run: it is reported apart and not in its user's mean.
    assert skipped == pytest.approx({"Suturing_D002": 1.0})
    # Every gesture of every transcription, inclusive frames.
    assert gesture_seconds(tmp_path) == pytest.approx([2.0, 8.0, 2.0, 30.0, 1.0])


def test_no_transcriptions_is_an_error_naming_the_folder(tmp_path):
    (tmp_path / "Suturing" / "transcriptions").mkdir(parents=True)
    with pytest.raises(jigsaws.DataError, match="transcriptions: no Suturing transcriptions"):
        trial_seconds(tmp_path)
