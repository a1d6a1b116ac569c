"""PyTorch stepping a zero-delay causal model one sample at a time (the benchmark's anchor for
the engine's stream) gives the offline model's logits, for every variant."""

import pytest
import torch

from tools.bench import TorchStream
from tools.model import ARM_LSTMS, VARIANTS, ModelConfig, MRGNet

SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)


@pytest.mark.parametrize("arm_lstm", ARM_LSTMS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_stepping_is_the_offline_model(variant, arm_lstm):
    torch.manual_seed(VARIANTS.index(variant))
    m = MRGNet(ModelConfig(variant=variant, causal=True, zero_delay=True, arm_lstm=arm_lstm, **SMALL)).eval()
    g = torch.Generator().manual_seed(1)
    t = 29
    v, l, r = torch.randn(t, 12, generator=g), torch.randn(t, 13, generator=g), torch.randn(t, 13, generator=g)
    with torch.inference_mode():
        offline = m(v[None], l[None], r[None])[0]
    st = TorchStream(m)
    stepped = torch.stack([st.push(v[i], l[i], r[i]) for i in range(t)])
    torch.testing.assert_close(stepped, offline, rtol=1e-5, atol=1e-5)


def test_only_zero_delay_models_step():
    with pytest.raises(ValueError, match="zero-delay"):
        TorchStream(MRGNet(ModelConfig(causal=True, **SMALL)))


def test_the_benchmarks_random_model_has_the_datas_gestures(tmp_path):
    # The engine checks a trial's transcription against the model's gestures, so a stand-in
    # model with made-up names (G7 for G11) could not stream a real trial.
    from tools.bench import stream_model

    gestures = ["G1", "G2", "G3", "G4", "G5", "G6", "G8", "G9", "G10", "G11"]
    m, cfg, path = stream_model(None, gestures, lambda _: None, tmp_path / "random.safetensors")
    assert cfg["gestures"] == gestures and m.cfg.num_classes == 10 and m.cfg.zero_delay and path.exists()


def test_stream_rounds_report_each_statistics_median():
    from tools.bench import round_medians, stream_table

    runs = [{"latency_ms": {"p50": p50, "p99": 10 * p50, "max": 20 * p50}, "samples_per_s": 100 / p50} for p50 in (3.0, 1.0, 2.0)]
    m = round_medians(runs)
    assert m["latency_ms"] == {"p50": 2.0, "p99": 20.0, "max": 40.0} and m["samples_per_s"] == 50.0 and m["runs"] == runs
    report = {"trial": "T", "samples": 9, "rounds": 3, "engine": {"adapter": "gpu"} | m, "pytorch": {"version": "v", "threads": 2} | m}
    table = stream_table(report)
    assert "medians of 3 alternating rounds" in table and "| engine | gpu | 2.00 | 20.00 | 40.00 | 50 | 5x |" in table


def test_the_benchmark_runs_an_ensembles_member_0_alone(tmp_path):
    from tools import export
    from tools.bench import one_model

    models = []
    for s in range(2):
        torch.manual_seed(s)
        models.append(MRGNet(ModelConfig(**SMALL)).eval())
    gestures = ["G1", "G2", "G3", "G4", "G5"]
    export.save(models, tmp_path / "e.safetensors", gestures, None, {"features": "split_2"}, sample_stride=3, upsample="nearest")
    m, cfg, path = one_model(tmp_path / "e.safetensors", tmp_path / "work", lambda _: None)
    # The engine is given a file of member 0 alone, which reads as the ensemble's features and rates.
    assert path == tmp_path / "work" / "member0.safetensors" and "members" not in cfg and cfg["features"] == "split_2"
    assert export.sample_stride(cfg) == 3 and export.upsample(cfg) == "nearest"
    torch.testing.assert_close(export.load(path)[0].state_dict(), models[0].state_dict(), rtol=0, atol=0)
    # A single model's file is used as it is.
    export.save(models[1], tmp_path / "one.safetensors", gestures, None)
    assert one_model(tmp_path / "one.safetensors", tmp_path / "work", lambda _: None)[2] == tmp_path / "one.safetensors"


def test_the_whole_trial_benchmark_runs_each_member_at_each_speed_through_the_runner_it_is_given():
    from tools import jigsaws
    from tools.bench_trial import trial_table
    from tools.tests.synthetic import synthetic_trials
    from tools.inference import predict, predict_rows

    trials = synthetic_trials(t=40)
    norm = jigsaws.normalisation(trials)
    members = []
    for s in range(2):
        torch.manual_seed(s)
        members.append(MRGNet(ModelConfig(**dict(SMALL, feature_dim=trials[0].video.shape[1]))).eval())
    calls = []

    def run(model, trial, n, device):
        calls.append((members.index(model), len(trial.labels)))
        return predict(model, trial, n, device)

    args = (members, trials[0], norm, "cpu", 3, "nearest", 3, (0.75, 1.0))
    # ONNX Runtime's runner stands in for PyTorch's forward, and the rest of the pipeline is the same.
    assert (predict_rows(*args, run=run) == predict_rows(*args)).all()
    assert sorted(calls) == [(0, 14), (0, 18), (1, 14), (1, 18)]
    row = {"weights": "weights/x.safetensors", "members": 2, "speeds": [0.75, 1.0], "trial": "B001",
           "counters": {"cpu": {"dispatches": 5, "submits": 1, "read_backs": 1, "flops_necessary": 2e9, "flops_executed": 2e9, "peak_gpu_bytes": 1e6}}}
    for k, v in {"engine_gpu": 40.0, "engine_cpu": 10.0, "pytorch": 5.0, "onnxruntime": 4.0}.items():
        row[k] = {"median_ms": v}
    table = trial_table({"engine_adapter": "lavapipe", "pytorch": "2", "onnxruntime": "1", "rounds": 3, "rows": [row]})
    assert "| `x.safetensors` (2 x 2 runs), B001 | 40.0 | 10.0 | 5.0 | 4.0 | 4.0x | 2.00x | 2.50x |" in table
