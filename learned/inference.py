"""Eval-mode inference: BatchNorm folded into the convolutions, in torch (batches) and numpy (one window).

`FrozenModularCNN` takes a trained `ModularCNN` (MAD-CNN and its ablations,
the hybrid) in eval mode and precomputes, per branch, the banded convolution
matrices with BatchNorm's running statistics folded in, and, for attention on
one token, the product of the value and output projections. It then evaluates
the same network

- on a batch with torch float32 (`probability_batch`, used by ``score``), and
- on one window with numpy float64 (`probability_one`, used by the streaming
  step; a few microseconds per matrix product instead of torch's per-call
  overhead).

Both equal the module's own eval-mode forward to about 1e-6 (tested to 1e-5).
`TorchInference` wraps any other module (MNN, 1D-CNN) with the same two methods.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.special import erf
from torch import nn

from .models import Branch, ModularCNN

__all__ = ["FrozenModularCNN", "TorchInference", "make_inference"]

_SQRT1_2 = 1.0 / np.sqrt(2.0)


def _gelu_np(x: np.ndarray) -> np.ndarray:
    return 0.5 * x * (1.0 + erf(x * _SQRT1_2))


def _fold_conv_bn(conv, bn) -> tuple[torch.Tensor, torch.Tensor]:
    w, b = conv.banded_weight()
    s = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    s_rep = conv.per_column(s)
    shift = conv.per_column(bn.bias - bn.running_mean * s)
    return w * s_rep, b * s_rep + shift


class _FrozenBranch:
    def __init__(self, br: Branch) -> None:
        with torch.no_grad():
            w1, b1 = _fold_conv_bn(br.conv1, br.bn1)
            w2, b2 = _fold_conv_bn(br.conv2, br.bn2)
            self.t = [(w1.detach().float().contiguous(), b1.detach().float().contiguous()),
                      (w2.detach().float().contiguous(), b2.detach().float().contiguous()),
                      (br.fc.weight.t().detach().float().contiguous(), br.fc.bias.detach().float().contiguous())]
        self.n = [(w.double().numpy(), b.double().numpy()) for w, b in self.t]
        self.c = (br.conv1.out_channels, br.conv2.out_channels)
        self.tl = (br.conv1.t_out, br.conv2.t_out)

    # the convolutions' columns are time-major (see `Branch`): pool over axis 1 of (batch, time, channels),
    # then read the last map in (channels, time) order as ``fc`` does
    def torch(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for (w, b), c, t in zip(self.t[:2], self.c, self.tl):
            h = F.gelu(torch.addmm(b, h.reshape(h.shape[0], -1), w)).view(h.shape[0], t, c)
            m = t // 2
            h = torch.maximum(h[:, 0:2 * m:2], h[:, 1:2 * m:2])  # no gradient here: the pairs' maximum
        w, b = self.t[2]
        return F.gelu(torch.addmm(b, h.transpose(1, 2).reshape(h.shape[0], -1), w))

    def numpy(self, x: np.ndarray) -> np.ndarray:
        h = x
        for (w, b), c, t in zip(self.n[:2], self.c, self.tl):
            h = _gelu_np(h.reshape(h.shape[0], -1) @ w + b)
            m = t // 2
            h = h.reshape(h.shape[0], t, c)
            h = np.maximum(h[:, 0:2 * m:2], h[:, 1:2 * m:2])
        w, b = self.n[2]
        return _gelu_np(h.transpose(0, 2, 1).reshape(h.shape[0], -1) @ w + b)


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
                self.att_t.append((att.out_proj.weight.t().detach().float().contiguous(), att.out_proj.bias.detach().float().contiguous()))
                self.att_n = [(w.double().numpy(), b.double().numpy()) for w, b in self.att_t]
            if net.extra is not None:
                lin.append((net.extra.weight.t(), net.extra.bias))
            lin.append((net.out.weight.t(), net.out.bias))
            self.lin_t = [(w.detach().float().contiguous(), b.detach().float().contiguous()) for w, b in lin]
        self.lin_n = [(w.double().numpy(), b.double().numpy()) for w, b in self.lin_t]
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

    # ---------------------------------------------------------------- numpy
    def probability_one(self, x: np.ndarray) -> float:
        """Collision probability of one window ``x`` of shape (nj*nc, T)."""
        if not self.modular:
            f = self.branches[0].numpy(x.reshape(1, -1))[0]
        elif self.shared:
            f = self.branches[0].numpy(x.reshape(self.nj, -1)).reshape(-1)
        else:
            c = self.nc
            f = np.concatenate([br.numpy(x[j * c:(j + 1) * c].reshape(1, -1))[0]
                                for j, br in enumerate(self.branches)])
        f = _gelu_np(f)
        lin = self.lin_n
        if self.mode == "token":
            w, b = lin[0]
            f = _gelu_np(f @ w + b)
            lin = lin[1:]
        elif self.mode == "joints":
            tok = f.reshape(self.nj, self.nf)
            (wq, bq), (wk, bk), (wv, bv), (wo, bo) = self.att_n
            q, k, v = tok @ wq + bq, tok @ wk + bk, tok @ wv + bv
            s = q @ k.T / np.sqrt(self.nf)
            s = np.exp(s - s.max(axis=1, keepdims=True))
            a = (s / s.sum(axis=1, keepdims=True)) @ v
            f = _gelu_np((a @ wo + bo).reshape(-1))
        for i, (w, b) in enumerate(lin):
            f = f @ w + b
            if i < len(lin) - 1:
                f = _gelu_np(f)
        z = f - f.max()
        e = np.exp(z)
        return float(e[1] / e.sum())


class TorchInference:
    """The same two methods for any module, by its own eval-mode forward."""

    def __init__(self, net: nn.Module) -> None:
        self.net = net.eval()

    def probability_batch(self, x: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.net(x), dim=1)[:, 1]

    def probability_one(self, x: np.ndarray) -> float:
        with torch.inference_mode():
            t = torch.from_numpy(np.asarray(x, dtype=np.float32)).unsqueeze(0)
            return float(torch.softmax(self.net(t), dim=1)[0, 1])


def make_inference(net: nn.Module) -> FrozenModularCNN | TorchInference:
    """The fastest exact inference form for ``net`` (eval mode)."""
    net.eval()
    if isinstance(net, ModularCNN):
        return FrozenModularCNN(net)
    return TorchInference(net)
