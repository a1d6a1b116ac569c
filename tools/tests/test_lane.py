"""tools/lane.sh, the training lane: a line is claimed before it runs and released only after,
comments are skipped, failures are kept, and each finished row commits results/ alone."""

import shutil
import subprocess
from pathlib import Path

import pytest

LANE = Path(__file__).resolve().parents[1] / "lane.sh"

# Stands in for the venv's python: answers the lane's start-up check (`-c`), records its
# arguments, fails on `fail`, and writes a record the way a fold does.
FAKE_PYTHON = """#!/usr/bin/env bash
[ "$1" = -c ] && exit 0
echo "$*" >> calls.txt
case "$*" in *fail*) exit 3 ;; esac
mkdir -p results/rows && echo "{}" > "results/rows/$(echo "$*" | tr -c 'a-z0-9\\n' _).json"
"""


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True, text=True).stdout


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    if shutil.which("flock") is None or shutil.which("git") is None:
        pytest.skip("needs flock and git")
    (tmp_path / "tools").mkdir()
    shutil.copy(LANE, tmp_path / "tools" / "lane.sh")
    venv = tmp_path / ".venv" / "bin"
    venv.mkdir(parents=True)
    (venv / "python").write_text(FAKE_PYTHON)
    (venv / "python").chmod(0o755)
    git(tmp_path, "init", "-q")
    git(tmp_path, "config", "user.email", "lane@test")
    git(tmp_path, "config", "user.name", "lane test")
    (tmp_path / "notes.txt").write_text("work in progress\n")
    git(tmp_path, "add", "notes.txt")
    git(tmp_path, "commit", "-qm", "start")
    return tmp_path


def run_lane(repo: Path, name: str = "A") -> None:
    subprocess.run(["bash", str(repo / "tools" / "lane.sh"), name], cwd=repo, check=True, timeout=60)


def test_lane_runs_the_queue_in_order_and_commits_only_results(repo: Path):
    queue = repo / "results" / "queue"
    queue.mkdir(parents=True)
    (queue / "pending.txt").write_text("# a comment\ntrain --splits 1\n\ntune fail --splits 4\ntrain --splits 2 --seeds 0\n")
    # A claim left by a lane cut off: its line runs before the queue's.
    (queue / "running-A.txt").write_text("train --splits 9\n")
    # The user's own change, staged: a lane's commit must leave it out.
    (repo / "notes.txt").write_text("edited, not to be committed by the lane\n")
    git(repo, "add", "notes.txt")
    run_lane(repo)

    calls = (repo / "calls.txt").read_text().splitlines()
    assert calls == ["-m tools train --splits 9", "-m tools train --splits 1", "-m tools tune fail --splits 4", "-m tools train --splits 2 --seeds 0"]
    assert not (queue / "running-A.txt").exists()
    assert (queue / "pending.txt").read_text() == "# a comment\n\n"
    failed = (queue / "failed.txt").read_text()
    assert "exit 3: tune fail --splits 4" in failed and "splits 2" not in failed
    # One commit per finished row (the lines less their folds), holding results/ only: a
    # failed line's row commits the queue alone. The user's edit stays uncommitted.
    log = git(repo, "log", "--format=%s").splitlines()
    assert log == ["results: train --seeds 0 finished (lane A)", "queue: tune fail finished (lane A)", "results: train finished (lane A)", "start"]
    assert git(repo, "show", "--stat", "--format=", "HEAD").count("rows/") == 1
    assert git(repo, "status", "--porcelain", "--", "notes.txt").startswith("M ")
    assert "notes.txt" not in git(repo, "log", "--name-only", "--format=", "-3")
    assert git(repo, "status", "--porcelain", "--", "results") == ""


def test_a_killed_line_keeps_its_claim(repo: Path):
    queue = repo / "results" / "queue"
    queue.mkdir(parents=True)
    (queue / "pending.txt").write_text("train --splits 1\ntrain --splits 2\n")
    # The python the lane runs dies of a signal, as at a session's end.
    (repo / ".venv" / "bin" / "python").write_text('#!/usr/bin/env bash\n[ "$1" = -c ] && exit 0\nkill -KILL $$\n')
    result = subprocess.run(["bash", str(repo / "tools" / "lane.sh"), "B"], cwd=repo, timeout=60)
    assert result.returncode >= 128
    assert (queue / "running-B.txt").read_text() == "train --splits 1\n"
    assert (queue / "pending.txt").read_text() == "train --splits 2\n"
    assert not (queue / "failed.txt").exists()


def test_two_lanes_run_each_queued_line_once_as_written(repo: Path):
    queue = repo / "results" / "queue"
    queue.mkdir(parents=True)
    # A repeated line runs as often as it is queued; backslashes and glob characters reach the
    # tool as written.
    lines = [f"train --splits {k}" for k in range(1, 7)] + ["train --splits 1", "tune --recipes a\\b", "tune --recipes *"]
    (queue / "pending.txt").write_text("\n".join(lines) + "\n")
    (repo / "tools" / "lane.sh").touch()  # a file for the glob to match, were it expanded
    python = repo / ".venv" / "bin" / "python"
    python.write_text(FAKE_PYTHON.replace('echo "$*" >> calls.txt', 'sleep 0.2; echo "$*" >> calls.txt'))
    lanes = [subprocess.Popen(["bash", str(repo / "tools" / "lane.sh"), name], cwd=repo) for name in "AB"]
    try:
        assert [p.wait(timeout=60) for p in lanes] == [0, 0]
    finally:
        for p in lanes:
            p.kill()
    calls = sorted((repo / "calls.txt").read_text().splitlines())
    assert calls == sorted(f"-m tools {line}" for line in lines)
    assert (queue / "pending.txt").read_text() == ""
    assert not (queue / "failed.txt").exists()


def test_a_lane_without_its_venv_leaves_the_queue_alone(repo: Path):
    queue = repo / "results" / "queue"
    queue.mkdir(parents=True)
    (queue / "pending.txt").write_text("train --splits 1\ntrain --splits 2\n")
    # A fresh checkout: the venv is not set up yet.
    shutil.rmtree(repo / ".venv")
    result = subprocess.run(["bash", str(repo / "tools" / "lane.sh"), "A"], cwd=repo, timeout=60, capture_output=True, text=True)
    assert result.returncode == 1 and "set up the venv" in result.stderr
    assert (queue / "pending.txt").read_text() == "train --splits 1\ntrain --splits 2\n"
    assert not (queue / "running-A.txt").exists() and not (queue / "failed.txt").exists()
    assert git(repo, "log", "--format=%s").splitlines() == ["start"]
