import pytest


@pytest.fixture(autouse=True)
def allow_a_dirty_tree(monkeypatch):
    """The tests train and score from the working tree, committed or not: the refusal to write
    a record from uncommitted code has its own test (test_predictions.py)."""
    import tools.fold_runs as fr

    monkeypatch.setattr(fr, "ALLOW_DIRTY", True)
