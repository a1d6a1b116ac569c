"""MRG-Net (Long et al., ICRA 2021) and the ablations of its Table III, in PyTorch.

Every choice the paper leaves open is documented in docs/model.md. Layouts and parameter
names are what the engine loads (docs/weights.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from .jigsaws import ARM_INPUTS

VARIANTS = ("mrgnet", "gcn_kv", "tcn_kv", "tcn_kv_nosplit", "pure_kin", "pure_vis")
# Video node 0, left arm 1, right arm 2; relations 0 vision->motion, 1 motion->vision,
# 2 between the arms. GCN-KV puts all six edges in one relation.
MRG_EDGES = ((0, 1, 0), (0, 2, 0), (1, 0, 1), (2, 0, 1), (1, 2, 2), (2, 1, 2))
# ED-TCN pools 3 times by 2: inputs are padded to a multiple of 8.
TIME_MULTIPLE = 8
# The longest bounded look-ahead (`ModelConfig.future`), in the model's samples: the delay filter's
# range (tools/delay.py, MAX_FILTER_SAMPLES), 18 s at 3.3 Hz.
MAX_FUTURE = 60
# Where each arm's LSTM sits. "parallel" (the paper): beside the arm's ED-TCN at the full rate,
# the two outputs averaged. "bottleneck" (Liu & Jiang, MICCAI 2018): inside the ED-TCN, between
# encoder and decoder, at 1/8 of the rate; the ED-TCN's output is the branch's.
ARM_LSTMS = ("parallel", "bottleneck")


@dataclass
class ModelConfig:
    variant: str = "mrgnet"
    num_classes: int = 10
    causal: bool = False
    # Causal only: each pooling window ends at its own step (it pools the step before and
    # itself) instead of starting there, so no output depends on a later input (decision
    # delay 0). Without it a causal ED-TCN waits for the rest of its group of 8.
    zero_delay: bool = False
    input_mode: str = "features"  # "features": precomputed u_t; "frames": ResNet-18 on images
    feature_dim: int = 128
    # What each arm's branch takes of its 19 recorded variables (jigsaws.ARM_INPUTS), and how
    # many values that is.
    arm_inputs: str = "euler"
    arm_dim: int = 13
    hidden: int = 64
    kernel: int = 51
    encoder: list = field(default_factory=lambda: [64, 96, 128])
    decoder: list = field(default_factory=lambda: [96, 64, 64])
    gcn_layers: int = 2
    num_bases: int = 2
    dropout: float = 0.2
    # Dropout on each arm LSTM's output, training only like `dropout` (set by the recipe).
    lstm_dropout: float = 0.0
    # Above 0: after each ED-TCN convolution, whole channels are dropped at this rate (Lea et
    # al.'s spatial dropout) instead of single values at `dropout` (set by the recipe).
    spatial_dropout: float = 0.0
    arm_lstm: str = "parallel"
    resnet_width: int = 64  # channels of ResNet-18's first stage (torchvision: 64)
    image_size: int = 224
    # A bounded look-ahead (Goldbraikh et al., "Bounded Future MS-TCN++", 2022): the output at
    # step t labels the sample `future` steps before it, so a label has seen that many samples
    # after its own, and is final that many samples late. Zero-delay causal models only: the
    # network is unchanged; training pairs output t with label t - future (`train.shifted`), and
    # the last `future` samples of a trial take the last output. Set by the recipe.
    future: int = 0

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; expected one of {', '.join(VARIANTS)}")
        if self.input_mode not in ("features", "frames"):
            raise ValueError(f"input_mode must be 'features' or 'frames', got {self.input_mode!r}")
        if len(self.encoder) != len(self.decoder):
            raise ValueError("encoder and decoder need the same number of levels")
        # Inputs are padded to a multiple of TIME_MULTIPLE, which 2^levels must divide.
        if not 1 <= len(self.encoder) <= 3:
            raise ValueError(f"1 to 3 ED-TCN levels (inputs are padded to a multiple of {TIME_MULTIPLE}), got {len(self.encoder)}")
        if self.zero_delay and not self.causal:
            raise ValueError("zero_delay applies to causal models only")
        if self.arm_lstm not in ARM_LSTMS:
            raise ValueError(f"arm_lstm must be one of {', '.join(ARM_LSTMS)}, got {self.arm_lstm!r}")
        if ARM_INPUTS.get(self.arm_inputs) != self.arm_dim:
            raise ValueError(f"arm_inputs {self.arm_inputs!r} with arm_dim {self.arm_dim}: expected one of {', '.join(f'{k} ({v})' for k, v in ARM_INPUTS.items())}")
        # Centring takes the trial's mean, which a causal model does not have when it decides.
        if self.arm_inputs == "matrix_centred" and self.causal:
            raise ValueError("arm_inputs 'matrix_centred' needs the whole trial: offline models only, not causal")
        if type(self.future) is not int or not 0 <= self.future <= MAX_FUTURE:
            raise ValueError(f"future must be an integer from 0 to {MAX_FUTURE} samples, got {self.future!r}")
        if self.future and not self.zero_delay:
            raise ValueError("future is a zero-delay causal model's look-ahead: an offline model sees the whole trial, and a delayed one waits already")

    @property
    def uses_video(self) -> bool:
        return self.variant != "pure_kin"

    @property
    def uses_kinematics(self) -> bool:
        return self.variant != "pure_vis"

    @property
    def relations(self) -> int:
        return {"mrgnet": 3, "gcn_kv": 1}.get(self.variant, 0)

    def edges(self):
        if self.variant == "mrgnet":
            return MRG_EDGES
        if self.variant == "gcn_kv":
            return tuple((s, d, 0) for s, d, _ in MRG_EDGES)
        return ()

    def to_dict(self) -> dict:
        # `future` only where set: files and keys written before it read the same.
        d = dataclasses.asdict(self)
        if not self.future:
            del d["future"]
        return d


def channel_norm(x: torch.Tensor) -> torch.Tensor:
    """Lea's normalised ReLU: per time step, divide by the max over channels (+ 1e-5)."""
    x = F.relu(x)
    return x / (x.amax(dim=1, keepdim=True) + 1e-5)


class _CpuConv1d(torch.autograd.Function):
    """conv1d with the same forward and gradients, but a faster weight gradient on CPU.

    oneDNN's backward-weights kernel for kernel-51 convolutions runs well below its forward
    speed. The weight gradient is itself a correlation, dW[o, i, k] =
    sum_{b,t} g[b, o, t] x[b, i, t + k], i.e. a forward conv1d with batch and channels swapped
    (input x^T [Cin, B, L], filters g^T [Cout, B, T]), which is faster; what it saves is measured
    by `python -m tools.experiments.step_cost` (docs/model.md). Same sums, other rounding order.
    """

    @staticmethod
    def forward(ctx, x, weight, bias):
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        return F.conv1d(x, weight, bias)

    @staticmethod
    def backward(ctx, g):
        x, weight = ctx.saved_tensors
        gx = gw = gb = None
        if ctx.needs_input_grad[0]:
            gx = F.conv_transpose1d(g, weight)
        if ctx.needs_input_grad[1]:
            gw = F.conv1d(x.transpose(0, 1), g.transpose(0, 1)).transpose(0, 1)
        if ctx.has_bias and ctx.needs_input_grad[2]:
            gb = g.sum(dim=(0, 2))
        return gx, gw, gb


class TemporalConv(nn.Conv1d):
    """Conv1d over time keeping length T: 'same' (centred) or causal (left) zero padding."""

    def __init__(self, cin: int, cout: int, k: int, causal: bool):
        super().__init__(cin, cout, k, padding=0)
        self.pad = (k - 1, 0) if causal else ((k - 1) // 2, k - 1 - (k - 1) // 2)

    def forward(self, x):
        x = F.pad(x, self.pad)
        # Autocast would hand the custom backward mixed dtypes; it keeps the stock path.
        if self.training and x.device.type == "cpu" and torch.is_grad_enabled() and not torch.is_autocast_enabled("cpu"):
            return _CpuConv1d.apply(x, self.weight, self.bias)
        return super().forward(x)


class EDTCN(nn.Module):
    """Lea's encoder-decoder TCN on [B, C, T] with T a multiple of 2^levels.

    `mask [B, 1, T]` marks real steps. Steps past a trial's end are zeroed before every
    convolution, so a trial's output does not depend on how far it was padded: the same as
    running it alone with zero padding at its end (what the engine does).
    """

    def __init__(self, cin: int, cfg: ModelConfig, mid_lstm: bool = False):
        super().__init__()
        self.zero_delay = cfg.zero_delay
        self.enc = nn.ModuleList()
        c = cin
        for w in cfg.encoder:
            self.enc.append(TemporalConv(c, w, cfg.kernel, cfg.causal))
            c = w
        # An LSTM over the pooled sequence, as wide as the encoder's output, so the decoder's
        # shapes do not change. Unidirectional, so it keeps a causal model causal.
        self.mid_lstm = nn.LSTM(c, c, batch_first=True) if mid_lstm else None
        self.mid_drop = nn.Dropout(cfg.lstm_dropout) if mid_lstm else None
        self.dec = nn.ModuleList()
        for w in cfg.decoder:
            self.dec.append(TemporalConv(c, w, cfg.kernel, cfg.causal))
            c = w
        self.drop = nn.Dropout1d(cfg.spatial_dropout) if cfg.spatial_dropout else nn.Dropout(cfg.dropout)
        self.out_dim = c

    def forward(self, x, mask):
        masks = [mask]
        h = x * mask
        for conv in self.enc:
            h = channel_norm(self.drop(conv(h))) * masks[-1]
            h, m = h, masks[-1]
            if self.zero_delay:
                # Windows (2i - 1, 2i): the pooled step i needs nothing after step 2i. A zero
                # before step 0 pools as nothing, since channel-normed values are >= 0.
                h, m = F.pad(h, (1, 0)), F.pad(m, (1, 0))
            h = F.max_pool1d(h, 2)
            masks.append(F.max_pool1d(m, 2))
        if self.mid_lstm is not None:
            # Steps past a trial's end come after its real ones: they cannot reach them.
            h = self.mid_drop(self.mid_lstm(h.transpose(1, 2))[0]).transpose(1, 2) * masks[-1]
        for i, conv in enumerate(self.dec):
            m = masks[len(self.enc) - 1 - i]
            h = F.interpolate(h, scale_factor=2, mode="nearest") * m
            h = channel_norm(self.drop(conv(h))) * m
        return h


class ArmBranch(nn.Module):
    """One arm's kinematics: an ED-TCN and a unidirectional LSTM in parallel, averaged; or
    (arm_lstm "bottleneck") an ED-TCN with the LSTM inside it."""

    def __init__(self, cin: int, cfg: ModelConfig):
        super().__init__()
        bottleneck = cfg.arm_lstm == "bottleneck"
        self.tcn = EDTCN(cin, cfg, mid_lstm=bottleneck)
        self.lstm = None if bottleneck else nn.LSTM(cin, cfg.hidden, batch_first=True)
        self.lstm_drop = None if bottleneck else nn.Dropout(cfg.lstm_dropout)
        if self.tcn.out_dim != cfg.hidden:
            raise ValueError("the kinematic TCN's last decoder width must equal the LSTM hidden size")

    def forward(self, x, mask):  # x [B, T, C]
        tcn = self.tcn(x.transpose(1, 2), mask).transpose(1, 2)
        if self.lstm is None:
            return tcn
        lstm, _ = self.lstm(x)
        return (tcn + self.lstm_drop(lstm)) / 2


class RGCNLayer(nn.Module):
    """Relational graph convolution with basis decomposition, no self-loop:
    h_i' = bias + sum_r sum_{j in N_i^r} h_j W_r / |N_i^r|, W_r = sum_b coeff[r, b] bases[b]."""

    def __init__(self, fin: int, fout: int, edges, num_nodes: int, num_rel: int, num_bases: int):
        super().__init__()
        self.bases = nn.Parameter(torch.empty(num_bases, fin, fout))
        self.coeff = nn.Parameter(torch.empty(num_rel, num_bases))
        self.bias = nn.Parameter(torch.zeros(fout))
        nn.init.xavier_uniform_(self.bases)
        nn.init.xavier_uniform_(self.coeff)
        adj = torch.zeros(num_rel, num_nodes, num_nodes)
        for s, d, r in edges:
            adj[r, d, s] = 1.0
        deg = adj.sum(dim=2, keepdim=True)
        self.register_buffer("adj", adj / deg.clamp(min=1.0), persistent=False)

    def forward(self, h):  # h [G, N, F_in]
        w = torch.einsum("rb,bio->rio", self.coeff, self.bases)
        msgs = torch.einsum("gnf,rfo->grno", h, w)
        return torch.einsum("rds,grso->gdo", self.adj, msgs) + self.bias


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        h = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(h)) + idt)


class ResNet18(nn.Module):
    """torchvision's ResNet-18 architecture and parameter names, `width` channels in the first
    stage (torchvision: 64), fc -> `out_dim`. No pretrained weights are downloaded."""

    def __init__(self, out_dim: int, width: int = 64):
        super().__init__()
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        c = width
        for i, (w, s) in enumerate([(width, 1), (2 * width, 2), (4 * width, 2), (8 * width, 2)], 1):
            setattr(self, f"layer{i}", nn.Sequential(BasicBlock(c, w, s), BasicBlock(w, w, 1)))
            c = w
        self.fc = nn.Linear(c, out_dim)

    def forward(self, x):  # [N, 3, H, W]
        h = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        for i in range(1, 5):
            h = getattr(self, f"layer{i}")(h)
        return self.fc(h.mean(dim=(2, 3)))


class MRGNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        if cfg.input_mode == "frames" and cfg.uses_video:
            self.resnet = ResNet18(cfg.feature_dim, cfg.resnet_width)
        if cfg.uses_video:
            self.video_tcn = EDTCN(cfg.feature_dim, cfg)
        if cfg.uses_kinematics:
            if cfg.variant == "tcn_kv_nosplit":
                self.kin = ArmBranch(2 * cfg.arm_dim, cfg)
            else:
                self.left = ArmBranch(cfg.arm_dim, cfg)
                self.right = ArmBranch(cfg.arm_dim, cfg)
        if cfg.relations:
            self.gcn = nn.ModuleList(
                RGCNLayer(cfg.hidden, cfg.hidden, cfg.edges(), 3, cfg.relations, cfg.num_bases) for _ in range(cfg.gcn_layers)
            )
        self.drop = nn.Dropout(cfg.dropout)
        head_in = {"pure_vis": 1, "pure_kin": 2, "tcn_kv_nosplit": 2}.get(cfg.variant, 3) * cfg.hidden
        if cfg.uses_video and self.video_tcn.out_dim != cfg.hidden:
            raise ValueError("the video TCN's last decoder width must equal hidden")
        self.fc = nn.Linear(head_in, cfg.num_classes)

    def forward(self, video=None, left=None, right=None, lengths=None, intermediates: bool = False):
        """video: [B, T, feature_dim] features or [B, T, 3, H, W] frames; left/right:
        [B, T, arm_dim] normalised arm inputs; lengths: [B] real lengths (default: all T).
        Returns logits [B, T, classes] (and a dict of intermediates if asked)."""
        x = video if video is not None else left
        b, t = x.shape[0], x.shape[1]
        if lengths is None:
            lengths = torch.full((b,), t, dtype=torch.long, device=x.device)
        t8 = -(-t // TIME_MULTIPLE) * TIME_MULTIPLE
        mask = (torch.arange(t8, device=x.device)[None, :] < lengths[:, None]).to(x.dtype)[:, None, :]

        def pad(v):
            return F.pad(v, (0, 0, 0, t8 - t)) if v is not None and t8 != t else v

        out = {}
        nodes = []
        if self.cfg.uses_video:
            if self.cfg.input_mode == "frames":
                u = self.resnet(video.flatten(0, 1)).view(b, t, -1)
            else:
                u = video
            out["u"] = u
            s = self.video_tcn(pad(u).transpose(1, 2), mask).transpose(1, 2)
            out["s"] = s[:, :t]
            nodes.append(s)
        if self.cfg.uses_kinematics:
            if self.cfg.variant == "tcn_kv_nosplit":
                k = self.kin(pad(torch.cat([left, right], dim=2)), mask)
                out["k"] = k[:, :t]
                nodes.append(k)
            else:
                kl, kr = self.left(pad(left), mask), self.right(pad(right), mask)
                out["k_left"], out["k_right"] = kl[:, :t], kr[:, :t]
                nodes += [kl, kr]
        if self.cfg.relations:
            h = torch.stack(nodes, dim=2).flatten(0, 1)  # [B*T8, 3, hidden]
            for i, layer in enumerate(self.gcn):
                h = self.drop(F.relu(layer(h)))
                out[f"gcn{i}"] = h.view(b, t8, 3, -1)[:, :t]
            feat = h.flatten(1).view(b, t8, -1)
        else:
            feat = torch.cat(nodes, dim=2)
        logits = self.fc(feat)[:, :t]
        out["logits"] = logits
        return (logits, out) if intermediates else logits
