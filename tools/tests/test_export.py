"""Weights round-trip through safetensors with their config."""

import os
import stat

import pytest
import torch

from tools import export
from tools.model import ModelConfig, MRGNet


@pytest.mark.parametrize("arm_lstm, version", [("parallel", 2), ("bottleneck", 3)])
def test_round_trip(tmp_path, arm_lstm, version):
    # A file gets the lowest format version that holds its graph.
    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3, arm_lstm=arm_lstm)
    m = MRGNet(cfg).eval()
    p = tmp_path / "w.safetensors"
    export.save(m, p, ["G1", "G2", "G3"], {"left_mean": [0.0] * 13})
    m2, meta = export.load(p)
    assert meta["gestures"] == ["G1", "G2", "G3"] and meta["version"] == version and meta["model"]["hidden"] == 8
    assert meta["model"]["arm_lstm"] == arm_lstm
    x = torch.randn(1, 11, 12), torch.randn(1, 11, 13), torch.randn(1, 11, 13)
    torch.testing.assert_close(m(*x), m2(*x), rtol=0, atol=0)


def test_weights_file_gets_the_umask_mode_not_a_private_one(tmp_path):
    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3)
    p = tmp_path / "w.safetensors"
    old = os.umask(0o022)
    try:
        export.save(MRGNet(cfg), p, ["G1", "G2", "G3"], None)
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644


def test_a_bottleneck_model_under_an_older_version_is_refused(tmp_path):
    import json

    from safetensors.torch import load_file, save_file

    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3, arm_lstm="bottleneck")
    p = tmp_path / "w.safetensors"
    export.save(MRGNet(cfg), p, ["G1", "G2", "G3"], None)
    meta = json.loads(export.metadata(cfg, ["G1", "G2", "G3"], None)["mrgnet"]) | {"version": 2}
    save_file(load_file(str(p)), str(p), metadata={"mrgnet": json.dumps(meta)})
    with pytest.raises(ValueError, match="needs format version 3; this file is version 2"):
        export.read_config(p)


def test_zero_delay_in_a_version_1_file_is_refused_as_the_engine_refuses_it(tmp_path):
    import json

    from safetensors.torch import load_file, save_file

    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3, causal=True, zero_delay=True)
    p = tmp_path / "w.safetensors"
    export.save(MRGNet(cfg), p, ["G1", "G2", "G3"], None)
    meta = json.loads(export.metadata(cfg, ["G1", "G2", "G3"], None)["mrgnet"]) | {"version": 1}
    save_file(load_file(str(p)), str(p), metadata={"mrgnet": json.dumps(meta)})
    with pytest.raises(ValueError, match="'zero_delay' needs format version 2; this file is version 1"):
        export.read_config(p)


@pytest.mark.parametrize("version", [True, 1.0, "2"])
def test_a_version_that_is_not_an_integer_is_refused_as_the_engine_refuses_it(tmp_path, version):
    import json

    from safetensors.torch import load_file, save_file

    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3)
    p = tmp_path / "w.safetensors"
    export.save(MRGNet(cfg), p, ["G1", "G2", "G3"], None)
    meta = json.loads(export.metadata(cfg, ["G1", "G2", "G3"], None)["mrgnet"]) | {"version": version}
    save_file(load_file(str(p)), str(p), metadata={"mrgnet": json.dumps(meta)})
    with pytest.raises(ValueError, match="expected mrgnet-weights v1 or v2 or v3"):
        export.read_config(p)


@pytest.mark.parametrize("stride, rate", [(1, 10), (3, 10 / 3), (5, 2)])
def test_a_models_sample_stride_is_its_sample_rate(tmp_path, stride, rate):
    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3)
    p = tmp_path / "w.safetensors"
    export.save(MRGNet(cfg), p, ["G1", "G2", "G3"], None, sample_stride=stride)
    meta = export.read_config(p)
    # A whole rate stays an integer in the file, as before the stride.
    assert meta["sample_rate_hz"] == rate and type(meta["sample_rate_hz"]) is type(rate)
    assert meta["source_rate_hz"] == 30 and meta["feature_rate_hz"] == 10 and export.sample_stride(meta) == stride


@pytest.mark.parametrize("rate", [7, 20, 0.5 * 10 / 3 * 1.01])
def test_a_rate_that_is_no_whole_step_of_the_features_is_refused(rate):
    with pytest.raises(ValueError, match="takes every k-th sample of the 10 Hz features"):
        export.sample_stride({"sample_rate_hz": rate, "source_rate_hz": 30})


def test_the_padding_multiple_is_two_to_the_levels_and_at_most_three_levels_train():
    two = ModelConfig(hidden=8, kernel=5, encoder=[4, 6], decoder=[6, 8], feature_dim=12, num_classes=3)
    assert export.metadata(two, ["G1", "G2", "G3"], None)["mrgnet"].count('"time_multiple": 4') == 1
    with pytest.raises(ValueError, match="1 to 3 ED-TCN levels"):
        ModelConfig(encoder=[4, 6, 8, 8], decoder=[6, 8, 8, 8])


def test_an_ensemble_round_trips_and_is_refused_where_the_engine_refuses_it(tmp_path):
    import json

    from safetensors.torch import load_file, save_file

    cfg = ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3)
    models = []
    for s in range(3):
        torch.manual_seed(s)
        models.append(MRGNet(cfg).eval())
    p = tmp_path / "e.safetensors"
    export.save(models, p, ["G1", "G2", "G3"], None)
    back, meta = export.load_members(p)
    assert meta["version"] == 5 and meta["members"] == 3 and len(back) == 3
    assert all(n.startswith(("member0.", "member1.", "member2.")) for n in load_file(str(p)))
    x = torch.randn(1, 11, 12), torch.randn(1, 11, 13), torch.randn(1, 11, 13)
    for m, b in zip(models, back):
        torch.testing.assert_close(m(*x), b(*x), rtol=0, atol=0)
    with pytest.raises(ValueError, match="an ensemble of 3 models; load it with load_members"):
        export.load(p)
    # A single model's file reads as a list of one.
    export.save(models[0], tmp_path / "one.safetensors", ["G1", "G2", "G3"], None)
    assert len(export.load_members(tmp_path / "one.safetensors")[0]) == 1
    with pytest.raises(ValueError, match="share one config"):
        export.save([models[0], MRGNet(ModelConfig(hidden=8, kernel=3, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3))], p, ["G1", "G2", "G3"], None)
    with pytest.raises(ValueError, match="offline or zero-delay model taking features"):
        export.save([MRGNet(ModelConfig(**(cfg.to_dict() | {"causal": True})))] * 2, p, ["G1", "G2", "G3"], None)
    # A zero-delay ensemble is version 11 (an older engine refuses it as not offline), and reads back.
    live = ModelConfig(**(cfg.to_dict() | {"causal": True, "zero_delay": True}))
    export.save([MRGNet(live), MRGNet(live)], tmp_path / "live.safetensors", ["G1", "G2", "G3"], None)
    back, lcfg = export.load_members(tmp_path / "live.safetensors")
    assert lcfg["version"] == 11 and len(back) == 2
    # Metadata the engine refuses: members in an older version, out of range; a member's tensor gone.
    tensors = load_file(str(p))
    good = json.loads(export.metadata(cfg, ["G1", "G2", "G3"], None, members=3)["mrgnet"])
    for meta, want in ((good | {"version": 4}, "'members' needs format version 5"), (good | {"members": 9}, "from 1 to 8, got 9")):
        save_file(tensors, str(p), metadata={"mrgnet": json.dumps(meta)})
        with pytest.raises(ValueError, match=want):
            export.read_config(p)
    # With min_segment (format 7), as the engine reads it: written above 1 only, offline only.
    export.save(models, p, ["G1", "G2", "G3"], None, min_segment=5)
    meta = export.read_config(p)
    assert meta["version"] == 7 and meta["min_segment"] == export.min_segment(meta) == 5 and meta["members"] == 3
    export.save(models, p, ["G1", "G2", "G3"], None, min_segment=1)
    assert "min_segment" not in export.read_config(p) and export.min_segment(export.read_config(p)) == 0
    with pytest.raises(ValueError, match="offline models only"):
        export.save(MRGNet(ModelConfig(**(cfg.to_dict() | {"causal": True}))), p, ["G1", "G2", "G3"], None, min_segment=5)
    for bad in (101, 5.0):
        with pytest.raises(ValueError, match="0 to 100 samples"):
            export.save(models, p, ["G1", "G2", "G3"], None, min_segment=bad)
    merged = json.loads(export.metadata(cfg, ["G1", "G2", "G3"], None, members=3, min_segment=5)["mrgnet"])
    causal = good | {"version": 7, "min_segment": 5, "members": 1, "model": good["model"] | {"causal": True}}
    for meta, want in ((merged | {"version": 6}, "'min_segment' needs format version 7"), (merged | {"min_segment": 2.0}, "from 0 to 100, got 2.0"), (causal, "offline models only")):
        save_file(tensors, str(p), metadata={"mrgnet": json.dumps(meta)})
        with pytest.raises(ValueError, match=want):
            export.read_config(p)
    gone = {k: v for k, v in tensors.items() if k != "member1.fc.bias"}
    save_file(gone, str(p), metadata={"mrgnet": json.dumps(good)})
    with pytest.raises(ValueError, match=r"member 1: missing tensors \['fc.bias'\]"):
        export.load_members(p)


def test_speeds_round_trip_in_format_8_and_are_refused_where_the_engine_refuses_them(tmp_path):
    torch.manual_seed(0)
    model = MRGNet(ModelConfig(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=3))
    norm = {k: [0.0] * 13 if "mean" in k else [1.0] * 13 for k in ("left_mean", "left_std", "right_mean", "right_std")}
    path = tmp_path / "s.safetensors"
    export.save(model, path, ["G1", "G2", "G3"], norm, sample_stride=3, upsample="nearest", speeds=(0.75, 1.0, 1.25))
    cfg = export.read_config(path)
    assert cfg["version"] == 8 and export.speeds(cfg) == (0.75, 1.0, 1.25)
    export.save(model, path, ["G1", "G2", "G3"], norm, sample_stride=3)
    plain = export.read_config(path)
    assert "speeds" not in plain and plain["version"] < 8 and export.speeds(plain) == (1.0,)
    for speeds, stride, match in (((1.0, 1.25), 1, "k above 1"), ((0.75,), 3, "one of them 1"), ((1.25, 1.0), 3, "increasing"), ((1.0, 2.0), 3, "from 0.5 to 1.5")):
        with pytest.raises(ValueError, match=match):
            export.save(model, path, ["G1", "G2", "G3"], norm, sample_stride=stride, speeds=speeds)
