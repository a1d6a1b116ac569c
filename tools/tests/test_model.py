"""The reference model: shapes of every variant, the R-GCN against a hand-computed case,
padding independence, causality, the CPU training convolution against conv1d."""

import pytest
import torch

import torch.nn.functional as F

from tools.model import ARM_LSTMS, VARIANTS, ModelConfig, MRGNet, RGCNLayer, TemporalConv

SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)


def inputs(b, t, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, t, 12, generator=g), torch.randn(b, t, 13, generator=g), torch.randn(b, t, 13, generator=g)


@pytest.mark.parametrize("arm_lstm", ARM_LSTMS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_runs_at_awkward_lengths(variant, arm_lstm):
    m = MRGNet(ModelConfig(variant=variant, arm_lstm=arm_lstm, **SMALL)).eval()
    for t in (1, 13, 37):
        logits, inter = m(*inputs(2, t), intermediates=True)
        assert logits.shape == (2, t, 5)
        assert all(v.shape[1] == t for v in inter.values())


def test_full_size_parameter_count():
    n = sum(p.numel() for p in MRGNet(ModelConfig()).parameters())
    assert 6_500_000 < n < 7_200_000, n


def test_rgcn_hand_computed():
    # 3 nodes, 2 relations, 1 feature: W_0 = 2, W_1 = 10, bias 0.5; edges 0-r0->2, 1-r0->2,
    # 0-r1->1; x = [1, 3, 5]. Node 0: 0.5; node 1: 10 * 1 + 0.5; node 2: 2 * (1 + 3) / 2 + 0.5.
    layer = RGCNLayer(1, 1, [(0, 2, 0), (1, 2, 0), (0, 1, 1)], 3, 2, 2)
    with torch.no_grad():
        layer.bases.copy_(torch.tensor([1.0, 2.0]).view(2, 1, 1))
        layer.coeff.copy_(torch.tensor([[0.0, 1.0], [2.0, 4.0]]))
        layer.bias.fill_(0.5)
    out = layer(torch.tensor([1.0, 3.0, 5.0]).view(1, 3, 1))
    assert out.flatten().tolist() == [0.5, 10.5, 4.5]


@pytest.mark.parametrize("arm_lstm", ARM_LSTMS)
def test_output_does_not_depend_on_padding(arm_lstm):
    # A trial alone and the same trial padded inside a batch give the same logits.
    m = MRGNet(ModelConfig(arm_lstm=arm_lstm, **SMALL)).eval()
    v, l, r = inputs(1, 21)
    alone = m(v, l, r)
    vb, lb, rb = inputs(1, 40, seed=1)
    vb[:, :21], lb[:, :21], rb[:, :21] = v, l, r
    both = m(vb, lb, rb, lengths=torch.tensor([21]))
    torch.testing.assert_close(both[:, :21], alone, rtol=1e-5, atol=1e-5)


def test_causal_model_does_not_see_the_future():
    m = MRGNet(ModelConfig(causal=True, **SMALL)).eval()
    v, l, r = inputs(1, 24)
    a = m(v, l, r)
    v2, l2, r2 = v.clone(), l.clone(), r.clone()
    v2[:, 20:] += 5
    l2[:, 20:] += 5
    b = m(v2, l2, r2)
    # Pooling groups steps by 8 at the deepest level: steps before the group of 16..23 only.
    torch.testing.assert_close(a[:, :16], b[:, :16])
    assert not torch.allclose(a[:, 20:], b[:, 20:])


@pytest.mark.parametrize("arm_lstm", ARM_LSTMS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_zero_delay_output_depends_on_no_later_input(variant, arm_lstm):
    # Every step t, not only group boundaries: changing inputs from t + 1 on leaves steps <= t.
    torch.manual_seed(VARIANTS.index(variant))  # a fixed model: a random one may be flat there
    m = MRGNet(ModelConfig(variant=variant, causal=True, zero_delay=True, arm_lstm=arm_lstm, **SMALL)).eval()
    v, l, r = inputs(1, 29)
    a = m(v, l, r)
    for t in (0, 3, 8, 15, 22):
        v2, l2, r2 = v.clone(), l.clone(), r.clone()
        v2[:, t + 1 :] += 5
        l2[:, t + 1 :] -= 3
        r2[:, t + 1 :] += 2
        b = m(v2, l2, r2)
        torch.testing.assert_close(a[:, : t + 1], b[:, : t + 1])
        assert not torch.allclose(a[:, t + 1 :], b[:, t + 1 :])


@pytest.mark.parametrize("arm_lstm", ARM_LSTMS)
def test_zero_delay_output_does_not_depend_on_padding(arm_lstm):
    m = MRGNet(ModelConfig(causal=True, zero_delay=True, arm_lstm=arm_lstm, **SMALL)).eval()
    v, l, r = inputs(1, 21)
    alone = m(v, l, r)
    vb, lb, rb = inputs(1, 40, seed=1)
    vb[:, :21], lb[:, :21], rb[:, :21] = v, l, r
    torch.testing.assert_close(m(vb, lb, rb, lengths=torch.tensor([21]))[:, :21], alone, rtol=1e-5, atol=1e-5)


def test_bottleneck_lstm_runs_at_an_eighth_of_the_rate_inside_the_arm_tcn():
    m = MRGNet(ModelConfig(arm_lstm="bottleneck", **SMALL)).eval()
    names = {k for k in m.state_dict() if k.startswith("left.")}
    assert not any(k.startswith("left.lstm.") for k in names)
    # As wide as the encoder's output (8), so the decoder is unchanged.
    assert m.left.tcn.mid_lstm.weight_ih_l0.shape == (4 * 8, 8)
    assert m.video_tcn.mid_lstm is None
    steps = []
    hook = m.left.tcn.mid_lstm.register_forward_hook(lambda mod, args, out: steps.append(args[0].shape[1]))
    m(*inputs(1, 37))
    hook.remove()
    assert steps == [40 // 8]


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="unknown variant"):
        ModelConfig(variant="mrg")
    with pytest.raises(ValueError, match="causal models only"):
        ModelConfig(zero_delay=True)
    with pytest.raises(ValueError, match="arm_lstm must be one of parallel, bottleneck"):
        ModelConfig(arm_lstm="middle")


@pytest.mark.parametrize("cin,cout,k,t,causal", [(5, 7, 51, 60, False), (13, 4, 5, 9, True), (3, 3, 1, 4, False), (8, 2, 51, 30, True)])
def test_training_convolution_matches_conv1d(cin, cout, k, t, causal):
    # Training on CPU takes its own weight-gradient path; its outputs and all three gradients
    # must be conv1d's.
    g = torch.Generator().manual_seed(cin * 100 + t)
    conv = TemporalConv(cin, cout, k, causal)
    x = torch.randn(3, cin, t, generator=g, requires_grad=True)
    grad_out = torch.randn(3, cout, t, generator=g)
    out = conv(x)
    assert type(out.grad_fn).__name__ == "_CpuConv1dBackward"
    got = torch.autograd.grad(out, (x, conv.weight, conv.bias), grad_out)
    ref_out = F.conv1d(F.pad(x, conv.pad), conv.weight, conv.bias)
    want = torch.autograd.grad(ref_out, (x, conv.weight, conv.bias), grad_out)
    torch.testing.assert_close(out, ref_out)
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def test_inference_keeps_the_stock_convolution():
    conv = TemporalConv(3, 2, 5, False)
    x = torch.randn(1, 3, 8, requires_grad=True)
    assert type(conv.eval()(x).grad_fn).__name__ == "ConvolutionBackward0"
    with torch.no_grad():
        assert conv.train()(x).grad_fn is None
