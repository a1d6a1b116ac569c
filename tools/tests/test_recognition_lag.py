import numpy as np

from tools.experiments.recognition_lag import change_lags, shifted_accuracy


def test_lags_of_late_early_and_missed_changes():
    true = np.array([0] * 10 + [1] * 10 + [2] * 5 + [3] * 10)
    # 0 -> 1 seen 3 samples late; 1 -> 2 never seen; 2 -> 3 predicted 2 samples early.
    pred = np.array([0] * 13 + [1] * 10 + [3] * 12)
    lags, missed = change_lags(pred, true)
    assert lags == [3, -2]
    assert missed == 1


def test_an_early_switch_is_bounded_by_the_previous_true_segment():
    true = np.array([0] * 4 + [1] * 4 + [2] * 4)
    pred = np.array([2] * 12)
    # The 1 -> 2 change is caught at once; its run of 2 goes back to the start, but the lag
    # stops at the previous true segment's start (sample 4).
    assert change_lags(pred, true) == ([-4], 1)


def test_labels_moved_earlier_by_their_lag_are_on_time():
    true = np.array([0] * 10 + [1] * 10)
    pred = np.array([0] * 13 + [1] * 7)
    assert shifted_accuracy(pred, true, 0) == 85.0
    assert shifted_accuracy(pred, true, 3) == 100.0
