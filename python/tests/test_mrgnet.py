"""The package against the CLI on a real trial, streams against offline runs, and bad arrays.

Needs the package installed (`pip install ./python`), the CLI built (target/release or
target/debug, or MRGNET_CLI) and the JIGSAWS data beside the checkout (or MRGNET_DATA); with
CI=true a missing one fails instead of skipping."""

import json
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

import mrgnet

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("MRGNET_DATA", ROOT.parent / "shared" / "jigsaws"))
OFFLINE = ROOT / "weights" / "mrgnet_suturing_features.safetensors"
LIVE = ROOT / "weights" / "mrgnet_suturing_causal_features.safetensors"
KIN_LIVE = ROOT / "weights" / "pure_kin_suturing_live.safetensors"
TRIAL = "Suturing_B001"
FRAMES = ROOT / "tests" / "fixtures" / "frames_mrgnet.weights.safetensors"


def need(ok: bool, why: str):
    if not ok:
        if os.environ.get("CI") == "true":
            pytest.fail(why)
        pytest.skip(why)


def cli() -> Path:
    for p in [os.environ.get("MRGNET_CLI"), ROOT / "target/release/mrgnet", ROOT / "target/debug/mrgnet"]:
        if p and Path(p).is_file():
            return Path(p)
    need(False, "build the CLI first (cargo build)")


@pytest.fixture(scope="module")
def engine():
    return mrgnet.Engine()


@pytest.fixture(scope="module")
def offline(engine):
    return engine.load(OFFLINE)


@pytest.fixture(scope="module")
def live(engine):
    return engine.load(LIVE)


@pytest.fixture(scope="module")
def trial():
    need((DATA / "Suturing").is_dir(), f"no JIGSAWS data at {DATA}")
    return mrgnet.jigsaws.load_trial(DATA, TRIAL)


def test_the_engine_names_its_adapter_and_models_share_its_device(engine, offline, live):
    assert "using adapter" in engine.adapter and engine.kernels in ("gpu", "cpu")
    before = mrgnet._mrgnet.Engine.devices_created()
    engine.load(LIVE)
    assert mrgnet._mrgnet.Engine.devices_created() == before
    assert offline.info["members"] == 3 and offline.info["inputs"] == "features+kinematics" and not offline.info["live"]
    assert live.info["live"] and len(live.info["gestures"]) == live.info["classes"]


@pytest.mark.parametrize("which", ["offline", "live"])
def test_predict_on_a_real_trial_is_the_clis_predictions_json(which, request, trial, tmp_path):
    model = request.getfixturevalue(which)
    weights = OFFLINE if which == "offline" else LIVE
    out = tmp_path / "cli"
    subprocess.run([str(cli()), "predict", "--weights", str(weights), "--trial", TRIAL, "--data", str(DATA), "--out", str(out)],
                   check=True, capture_output=True, env=dict(os.environ))
    want = json.loads((out / "predictions.json").read_text())
    p = model.predict(trial)
    samples = want["samples"]
    assert p.labels.tolist() == [s["label"] for s in samples]
    assert p.rows.tolist() == [s["frame"] for s in samples]
    assert p.gestures == [s["gesture"] for s in samples]
    np.testing.assert_allclose(p.probabilities, np.array([s["probs"] for s in samples]), rtol=0, atol=1e-6)
    assert [list(s) for s in p.segments] == [[g["start"], g["end"], g["gesture"]] for g in want["segments"]]
    assert p.metrics == pytest.approx(want["metrics"], abs=1e-12)
    assert mrgnet.metrics(p.labels, p.labels)["accuracy"] == 100.0


def test_arrays_in_any_float_layout_give_the_trials_prediction(offline, trial):
    whole = offline.predict(trial)
    # The data folder's trial starts at its transcription; arrays are placed from frame 0.
    kin, feats = trial.kinematics, trial.features
    a = offline.predict(kinematics=kin, features=feats)
    b = offline.predict(kinematics=np.asfortranarray(kin.astype(np.float32)), features=feats.astype(np.float64)[:, :])
    c = offline.predict(kinematics=kin[::-1][::-1], features=np.ascontiguousarray(feats[::1]).tolist())
    for other in (b, c):
        assert other.labels.tolist() == a.labels.tolist()
        np.testing.assert_allclose(other.probabilities, a.probabilities, rtol=0, atol=1e-6)
    assert len(whole.labels) > 0 and a.metrics is None


def test_a_stream_gives_the_offline_run_of_the_live_model(live, trial):
    p = live.predict(kinematics=trial.kinematics, features=np.repeat(trial.features, 1, axis=0))
    st = live.stream()
    stride_f = live.info["feature_stride"]
    finals = []
    # One 30 Hz frame a push: its kinematics row and the features row that covers it.
    n = min(len(trial.kinematics), len(trial.features) * stride_f)
    for i in range(n):
        finals += st.push(trial.kinematics[i], trial.features[i // stride_f])
    finals += st.finish()
    labels = [f["label"] for f in sorted(finals, key=lambda f: f["sample"])]
    assert len(labels) == st.samples
    assert labels == p.labels[: len(labels)].tolist()


def test_a_stream_with_a_latency_budget_is_the_models_run_with_it(engine, trial):
    # The kinematics-only live model: its runs at a budget of 1 s, whether the model or the
    # stream is given it, and its labels each a look-ahead late.
    need(KIN_LIVE.is_file(), f"no {KIN_LIVE}")
    at_1 = engine.load(KIN_LIVE, delay=1)
    plain = engine.load(KIN_LIVE)
    delays = at_1.info["delays"]
    assert delays[0]["seconds"] == 0 and plain.delay == 0 and 0 < at_1.delay <= 1
    ahead = max(d["lookahead"] for d in delays if d["seconds"] <= 1)
    want = at_1.predict(kinematics=trial.kinematics).labels.tolist()
    assert want != plain.predict(kinematics=trial.kinematics).labels.tolist()
    for st in (at_1.stream(), plain.stream(delay=1)):
        finals = []
        for row in trial.kinematics:
            out = st.push(row)
            assert all(st.samples - 1 - f["sample"] == ahead for f in out)
            finals += out
        finals += st.finish()
        assert [f["label"] for f in finals] == want[: len(finals)] and len(finals) == st.samples
    with pytest.raises(ValueError, match="a delay must be a number of seconds"):
        plain.stream(delay=-1)
    with pytest.raises(ValueError, match="a latency budget is for a live model"):
        engine.load(OFFLINE, delay=1)


def test_streams_in_a_batch_each_give_what_a_stream_alone_gives(engine, trial):
    # Three robots on the kinematics-only live model at a budget of 1 s: the second joins 40
    # frames late and plays the trial backwards, the third leaves half way and starts again.
    need(KIN_LIVE.is_file(), f"no {KIN_LIVE}")
    model = engine.load(KIN_LIVE, delay=1)
    kin = trial.kinematics[:600]
    back = kin[::-1]
    batch = model.streams(3)
    assert len(batch) == 3
    got = [[], [], []]
    for i in range(len(kin) + 40):
        rows = [kin[i] if i < len(kin) else None, back[i - 40] if 40 <= i < len(kin) + 40 else None, None]
        if i < 300:
            rows[2] = kin[i]
        elif i == 300:
            got[2] += batch.finish(2)
            # A frame for a finished stream is refused, and no stream advances.
            with pytest.raises(ValueError, match="stream 2, push 301: the stream has finished"):
                batch.push([kin[i], None, kin[i]])
            batch.reset(2)
        out = batch.push(rows)
        assert len(out) == 3
        for s, finals in enumerate(out):
            got[s] += finals
    for s in range(3):
        got[s] += batch.finish(s)

    def alone(rows):
        st = model.stream()
        out = []
        for r in rows:
            out += st.push(r)
        return out + st.finish()

    def same(a, b):
        assert [f["sample"] for f in a] == [f["sample"] for f in b]
        assert [f["label"] for f in a] == [f["label"] for f in b]
        np.testing.assert_array_equal(np.array([f["probs"] for f in a]), np.array([f["probs"] for f in b]))

    same(got[0], alone(kin))
    same(got[1], alone(back))
    same(got[2], alone(kin[:300]))
    assert batch.samples == [len(got[0]), len(got[1]), 0]
    with pytest.raises(ValueError, match="2 rows for 3 streams"):
        batch.push([kin[0], kin[1]])
    with pytest.raises(ValueError, match=r"kinematics_rows\[1\]: shape"):
        batch.push([kin[0], kin[0][:5], None])
    with pytest.raises(IndexError, match="stream 3: the batch has 3 streams"):
        batch.reset(3)
    with pytest.raises(ValueError, match="n: a number of streams"):
        model.streams(0)



@pytest.mark.parametrize("bad, says", [
    (np.zeros((10, 76), dtype=np.complex64), "not a real number type"),
    (np.array([["a"] * 76] * 3), "not a real number type"),
    (np.zeros((10, 75)), "expected [N, 76]"),
    (np.zeros((0, 76)), "no rows"),
    (np.full((4, 76), np.nan), "row 0, column 0 is nan"),
    ("not an array", "not a real number type"),
])
def test_bad_arrays_raise_a_clear_value_error(offline, trial, bad, says):
    with pytest.raises(ValueError, match=None) as e:
        offline.predict(kinematics=bad, features=trial.features)
    assert says in str(e.value) and "kinematics" in str(e.value)


def test_engine_errors_are_python_exceptions_naming_what_is_wrong(engine, offline, trial):
    with pytest.raises(FileNotFoundError, match="no_such.safetensors"):
        engine.load("no_such.safetensors")
    with pytest.raises(ValueError, match="video features"):
        offline.predict(kinematics=trial.kinematics)
    with pytest.raises(ValueError, match=r"features: shape \(50, 12\), expected \[N, 128\]"):
        offline.predict(kinematics=trial.kinematics, features=np.zeros((50, 12), np.float32))
    with pytest.raises(ValueError, match="same length|equally long"):
        mrgnet.metrics([0, 1], [0])
    with pytest.raises(ValueError, match="non-negative integer"):
        mrgnet.metrics([0.5], [0])
    with pytest.raises(ValueError, match="Suturing_Z999"):
        mrgnet.jigsaws.load_trial(DATA, "Suturing_Z999")
    with pytest.raises(FileNotFoundError, match="split_99"):
        mrgnet.jigsaws.load_trial(DATA, TRIAL, split=99)
    with pytest.raises(FileNotFoundError, match="no such folder"):
        mrgnet.jigsaws.load_trial(DATA / "nowhere", TRIAL)


def test_threads_run_models_at_once_and_agree(offline, live, trial):
    want = {"offline": offline.predict(trial).labels.tolist(), "live": live.predict(trial).labels.tolist()}
    got = {}
    ts = [threading.Thread(target=lambda k=k, m=m: got.__setitem__(k, m.predict(trial).labels.tolist())) for k, m in (("offline", offline), ("live", live))]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got == want


def test_the_example_runs_as_a_script(tmp_path, trial):
    if os.environ.get("CI") != "true":
        pytest.importorskip("matplotlib")
    script = ROOT / "python" / "examples" / "recognise_a_trial.py"
    out = subprocess.run([os.sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, env=dict(os.environ, MRGNET_DATA=str(DATA)))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "ribbon.png").stat().st_size > 10_000 and "labels streamed" in out.stdout


def test_the_readmes_example_runs(tmp_path, trial):
    # The package README's example, as a reader would paste it, run from the checkout's root.
    text = (ROOT / "python" / "README.md").read_text()
    block = text[text.index("    import mrgnet\n"):text.index("A longer, notebook-style")]
    code = "\n".join(line[4:] for line in block.splitlines())
    script = tmp_path / "readme_example.py"
    script.write_text(code)
    out = subprocess.run([os.sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "robot 1" in out.stdout


def test_frames_in_memory_give_the_clis_prediction_from_a_folder_of_them(engine, tmp_path):
    # A frames-mode model (the fixture's small ResNet-18 MRG-Net): 24 random 30 Hz frames of
    # 40 x 52 pixels as PNG files for `mrgnet predict --frames`, the same as a uint8 array.
    import matplotlib.pyplot as plt

    model = engine.load(FRAMES)
    assert model.info["input_mode"] == "frames"
    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, size=(24, 40, 52, 3), dtype=np.uint8)
    kin = rng.normal(size=(24, model.info["kinematics_columns"]))
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, f in enumerate(rgb):
        plt.imsave(frames / f"frame_{i:03d}.png", f)
    np.savetxt(tmp_path / "k.txt", kin, fmt="%.17g")
    out = tmp_path / "out"
    run = subprocess.run([str(cli()), "predict", "--weights", str(FRAMES), "--frames", str(frames), "--kinematics", str(tmp_path / "k.txt"), "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    want = json.loads((out / "predictions.json").read_text())
    p = model.predict(frames=rgb, kinematics=kin)
    got = model.predict(frames=np.asfortranarray(rgb), kinematics=np.asfortranarray(kin))
    samples = want["samples"]
    assert p.labels.tolist() == [s["label"] for s in samples]
    np.testing.assert_allclose(p.probabilities, np.array([s["probs"] for s in samples]), rtol=0, atol=1e-6)
    assert got.labels.tolist() == p.labels.tolist()
    with pytest.raises(ValueError, match="frames: dtype float32, expected uint8 RGB"):
        model.predict(frames=rgb.astype(np.float32), kinematics=kin)
    with pytest.raises(ValueError, match=r"frames: shape \(24, 40, 52\)"):
        model.predict(frames=rgb[..., 0], kinematics=kin)
    with pytest.raises(ValueError, match="give features or frames, not both"):
        model.predict(frames=rgb, features=np.zeros((8, 128)))
    with pytest.raises(ValueError, match="is a features-mode model"):
        engine.load(OFFLINE).predict(frames=rgb, kinematics=kin)
