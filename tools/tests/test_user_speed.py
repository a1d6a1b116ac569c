"""tools/experiments/user_speed.py: trial lengths from the transcriptions, grouped by user."""

import pytest

from tools import jigsaws
from tools.experiments.user_speed import trial_seconds


def test_trial_lengths_run_from_the_first_gesture_to_the_last_per_user(tmp_path):
    d = tmp_path / "Suturing" / "transcriptions"
    d.mkdir(parents=True)
    (d / "Suturing_B001.txt").write_text("30 89 G1\n90 329 G2\n")
    (d / "Suturing_B002.txt").write_text("0 59 G1\n")
    (d / "Suturing_D001.txt").write_text("60 959 G3\n")
    got = trial_seconds(tmp_path)
    assert list(got) == ["B", "D"] and list(got["B"]) == ["Suturing_B001", "Suturing_B002"]
    assert got["B"] == pytest.approx({"Suturing_B001": 299 / 30, "Suturing_B002": 59 / 30}) and got["D"] == pytest.approx({"Suturing_D001": 899 / 30})


def test_no_transcriptions_is_an_error_naming_the_folder(tmp_path):
    (tmp_path / "Suturing" / "transcriptions").mkdir(parents=True)
    with pytest.raises(jigsaws.DataError, match="transcriptions: no Suturing transcriptions"):
        trial_seconds(tmp_path)
