"""PyTorch stepping a zero-delay causal model one sample at a time (the benchmark's anchor for
the engine's stream) gives the offline model's logits, for every variant."""

import pytest
import torch

from tools.bench import TorchStream
from tools.model import VARIANTS, ModelConfig, MRGNet

SMALL = dict(hidden=8, kernel=5, encoder=[4, 6, 8], decoder=[6, 8, 8], feature_dim=12, num_classes=5)


@pytest.mark.parametrize("variant", VARIANTS)
def test_stepping_is_the_offline_model(variant):
    torch.manual_seed(VARIANTS.index(variant))
    m = MRGNet(ModelConfig(variant=variant, causal=True, zero_delay=True, **SMALL)).eval()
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
