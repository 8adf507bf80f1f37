"""Eval-mode inference on ready-made windows: BatchNorm folded into the convolutions, in torch (float32).

`FrozenModularCNN` takes a trained `ModularCNN` (MAD-CNN and its ablations,
the hybrid) in eval mode and precomputes, per branch, the convolution
matrices with BatchNorm's running statistics folded in (banded, or the
centre tap's matrix for a pointwise convolution, as `learned.models`
applies them) and, for attention on one token, the product of the value and
output projections. `probability_batch` evaluates the same network on a batch
of windows with torch float32; it equals the module's own eval-mode forward to
about 1e-6 (tested to 1e-5). `TorchInference` wraps any other module (MNN,
1D-CNN) with the same method.

No detector path runs this form any more: ``LearnedDetector.score`` (float32
by default, exact float64 with ``precision="float64"``), ``score_windows``
(windows given by the caller) and the stream all run the compiled incremental
network of `learned.incremental`, whose float32 window form is about ten times
faster than this one on ready-made windows (measured under load on 2 CPUs:
0.53 M against 54 k windows/s; ``python -m learned.bench`` reports
``madcnn_windows_vs_torch``). This form stays as an independent float32
evaluation of the folded network (``LearnedDetector._infer``, the tests, the
bench's comparison).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .models import BandedConv1d, Branch, ModularCNN

__all__ = ["FrozenModularCNN", "TorchInference", "make_inference"]


def _fold_conv_bn(conv: BandedConv1d, bn: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """The matrix and bias of ``bn(conv(x))`` in eval mode: (in * t_in, out * t_out) banded, or (in, out) for
    a pointwise convolution (with bias (out * t_out,) or (out,))."""
    s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    shift = bn.bias - bn.running_mean * s
    if conv.pointwise_tap is not None:
        return conv.weight[:, :, conv.pointwise_tap].t() * s, conv.bias * s + shift
    w, b = conv.banded_weight()
    s_rep = conv.per_column(s)
    return w * s_rep, b * s_rep + conv.per_column(shift)


class _FrozenBranch:
    def __init__(self, br: Branch) -> None:
        with torch.no_grad():
            w1, b1 = _fold_conv_bn(br.conv1, br.bn1)
            w2, b2 = _fold_conv_bn(br.conv2, br.bn2)
            self.t = [(w1.detach().float().contiguous(), b1.detach().float().contiguous()),
                      (w2.detach().float().contiguous(), b2.detach().float().contiguous()),
                      (br.fc.weight.t().detach().float().contiguous(), br.fc.bias.detach().float().contiguous())]
        self.convs = (br.conv1, br.conv2)

    def torch(self, x: torch.Tensor) -> torch.Tensor:
        """Features (batch, n_out) of windows ``x`` (batch, in, T); each map as `Branch` lays it out."""
        h = x
        for (w, b), conv in zip(self.t[:2], self.convs):
            n = h.shape[0]
            if conv.pointwise_tap is not None:
                rows = h.transpose(1, 2).reshape(n * conv.t_in, conv.in_channels)
                h = F.gelu(torch.addmm(b, rows, w))
            else:
                h = F.gelu(torch.addmm(b, h.reshape(n, -1), w))
            # (batch, time, channels) -> the pooled map (batch, channels, time // 2)
            h = F.max_pool1d(h.view(n, conv.t_out, conv.out_channels).transpose(1, 2), 2)
        w, b = self.t[2]
        return F.gelu(torch.addmm(b, h.flatten(1), w))


class FrozenModularCNN:
    """Folded eval-mode form of a `ModularCNN` (see the module docstring)."""

    def __init__(self, net: ModularCNN) -> None:
        self.nj, self.nc, self.T = net.n_joints, net.n_channels, net.n_points
        self.modular, self.shared, self.mode = net.modular, net.shared, net.attention_mode
        self.nf = net.n_features
        self.branches = [_FrozenBranch(b) for b in net.branches]
        with torch.no_grad():
            lin: list[tuple[torch.Tensor, torch.Tensor]] = []
            att = net.attention
            self.att_t = None
            if self.mode == "token":
                e = att.embed_dim
                wv, bv = att.in_proj_weight[2 * e:], att.in_proj_bias[2 * e:]
                wo, bo = att.out_proj.weight, att.out_proj.bias
                lin.append(((wo @ wv).t(), wo @ bv + bo))
            elif self.mode == "joints":
                e = att.embed_dim
                self.att_t = [(att.in_proj_weight[i * e:(i + 1) * e].t().detach().float().contiguous(),
                               att.in_proj_bias[i * e:(i + 1) * e].detach().float().contiguous()) for i in range(3)]
                self.att_t.append((att.out_proj.weight.t().detach().float().contiguous(),
                                   att.out_proj.bias.detach().float().contiguous()))
            if net.extra is not None:
                lin.append((net.extra.weight.t(), net.extra.bias))
            lin.append((net.out.weight.t(), net.out.bias))
            self.lin_t = [(w.detach().float().contiguous(), b.detach().float().contiguous()) for w, b in lin]
        self.has_att = self.mode is not None

    # ---------------------------------------------------------------- torch
    def _features_t(self, x: torch.Tensor) -> torch.Tensor:
        B = x.shape[0]
        if not self.modular:
            return self.branches[0].torch(x)
        if self.shared:
            return self.branches[0].torch(x.reshape(B * self.nj, self.nc, self.T)).reshape(B, -1)
        c = self.nc
        return torch.cat([br.torch(x[:, j * c:(j + 1) * c]) for j, br in enumerate(self.branches)], dim=1)

    def logits_batch(self, x: torch.Tensor) -> torch.Tensor:
        """Logits, shape (B, 2), for windows ``x`` of shape (B, nj*nc, T), float32."""
        f = F.gelu(self._features_t(x))
        lin = self.lin_t
        if self.mode == "token":
            w, b = lin[0]
            f = F.gelu(torch.addmm(b, f, w))
            lin = lin[1:]
        elif self.mode == "joints":
            B = f.shape[0]
            tok = f.view(B, self.nj, self.nf)
            (wq, bq), (wk, bk), (wv, bv), (wo, bo) = self.att_t
            q, k, v = tok @ wq + bq, tok @ wk + bk, tok @ wv + bv
            a = torch.softmax(q @ k.transpose(1, 2) / np.sqrt(self.nf), dim=-1) @ v
            f = F.gelu((a @ wo + bo).reshape(B, -1))
        for i, (w, b) in enumerate(lin):
            f = torch.addmm(b, f, w)
            if i < len(lin) - 1:
                f = F.gelu(f)
        return f

    def probability_batch(self, x: torch.Tensor) -> torch.Tensor:
        """Collision probability, shape (B,), float32."""
        return torch.softmax(self.logits_batch(x), dim=1)[:, 1]


class TorchInference:
    """The same method for any module, by its own eval-mode forward."""

    def __init__(self, net: nn.Module) -> None:
        self.net = net.eval()

    def probability_batch(self, x: torch.Tensor) -> torch.Tensor:
        """Collision probability, shape (B,), float32, of windows ``x`` (B, channels, T)."""
        return torch.softmax(self.net(x), dim=1)[:, 1]


def make_inference(net: nn.Module) -> FrozenModularCNN | TorchInference:
    """The fastest exact inference form for ``net`` (eval mode)."""
    net.eval()
    if isinstance(net, ModularCNN):
        return FrozenModularCNN(net)
    return TorchInference(net)
