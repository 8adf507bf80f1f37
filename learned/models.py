"""Network architectures: MAD-CNN, its ablations, MNN and 1D-CNN.

Every architecture is a plain `torch.nn.Module` with the same constructor shape
``Model(n_joints, n_channels, n_points, **options)`` and the same input layout

    x : tensor, shape (batch, n_joints * n_channels, n_points), float32

where the channel axis is **joint-major** (channel ``j * n_channels + c`` is
signal ``c`` of joint ``j``) and the time axis runs from the oldest window point
to the current sample (``x[..., -1]`` is sample k). Every model returns the two
class logits, shape (batch, 2) (index 1 = collision); the collision probability
is ``softmax(logits)[:, 1]``.

Architectures (``build_model(name, ...)``; `MODEL_NAMES` lists the names):

- ``"MAD-CNN"``: per-joint branch Conv1d(C->16, k=3, dilation 4, padding 4) ->
  BatchNorm -> GELU -> MaxPool(2) -> Conv1d(16->32, k=3, dilation 8, padding 8)
  -> BatchNorm -> GELU -> MaxPool(2) -> flatten -> Linear(->32) -> GELU; one
  branch module shared by all joints (the authors' code; ``shared=False`` gives
  one branch per joint); concatenate (32 * n_joints) -> GELU -> single-head
  self-attention -> GELU -> Linear(->2). Attention as in the authors' code is
  ``nn.MultiheadAttention(32 * n_joints, 1)`` on a sequence of **one** token
  (``attention="token"``): its softmax weight is exactly 1, so it reduces to the
  value and output projections; ``attention="joints"`` attends over the joints
  as tokens (n_joints tokens of 32). ``extra_fc=True`` adds the paper's further
  64-unit GELU layer before the output layer.
- ``"M-CNN"``: modular, no dilation (dilation 1, padding 1), no attention.
- ``"MD-CNN"``: modular with dilation, no attention.
- ``"MA-CNN"``: modular with attention, no dilation.
- ``"AD-CNN"``: not modular: one branch sees all joints' channels as one input
  (n_joints * C input channels) with dilation and attention; its branch ends in
  Linear(->32 * n_joints) so the attention and head have MAD-CNN's width.
- ``"MNN"`` (Kim et al. 2021): one fully connected sub-network per joint,
  (C * n_points)-15-15-15-1 with ReLU, on that joint's window; the joints'
  outputs are combined by n_joints-15-15-2. The sources give the layer widths,
  not the activation; ReLU is this library's choice.
- ``"1D-CNN"`` (Park et al. 2020): a small non-modular convolution stack over
  time with all signals as channels: Conv1d(n_joints*C->32, k=3, padding 1) ->
  ReLU -> Conv1d(32->32, k=3, padding 1) -> ReLU -> MaxPool(2) -> flatten ->
  Linear(->64) -> ReLU -> Linear(64->2). Two 3-tap layers cover 5 window
  points (50 ms at the default spacing), the short multi-signal receptive field
  Park et al. describe, and the size (about 14 k parameters) is comparable to
  MAD-CNN's branches so the comparison is about structure, not capacity.
- ``"Hybrid"``: MAD-CNN with a third per-joint channel (the momentum observer's
  residual); the architecture is MAD-CNN's, built with ``n_channels=3``.

Convolutions hold their parameters as ordinary ``nn.Conv1d`` modules (same
``state_dict`` keys and shapes) but, because the windows are only a few points
long, apply them as the equivalent banded (Toeplitz) matrix in one GEMM, which
is several times faster on a CPU than the convolution kernel and equal to
``F.conv1d`` up to float rounding (tested). A convolution whose only tap that
ever meets the window is the centre one (MAD-CNN's second convolution:
dilation 8 on 5 points, padding 8) is a pointwise (1 x 1) convolution: it is
applied as one (batch * time, in) x (in, out) product, a fifth of the banded
product's work. Inside a branch the convolutions' outputs are time-major,
(batch, time, channels), so that BatchNorm runs on a contiguous (batch * time,
channels) matrix, whose CPU kernel is several times faster than on (batch,
channels, time); each max-pool reads that map transposed and returns (batch,
channels, time), the layout the next convolution and the flatten read. The
statistics and the result are the same (tested against ``nn.Conv1d`` +
``nn.BatchNorm1d`` + ``F.max_pool1d``). In a training step the gradient of the
second pooled map, which the flatten hands back channel-major, is passed on
time-major, the layout of the map itself, for which the max-pool's backward is
several times faster (`_TimeMajorGrad`: a copy, the same numbers).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from vsadyn.errors import ConfigError, DimensionError

__all__ = [
    "BandedConv1d",
    "Branch",
    "max_pool2",
    "ModularCNN",
    "MNN",
    "CNN1D",
    "MODEL_NAMES",
    "MODEL_SPECS",
    "build_model",
    "count_parameters",
]


def _conv_out_len(t_in: int, kernel: int, dilation: int, padding: int) -> int:
    return t_in + 2 * padding - dilation * (kernel - 1)


_LAYOUTS = ("ct", "tc")


class BandedConv1d(nn.Conv1d):
    """A stride-1 `nn.Conv1d` on inputs of a fixed length, applied as one banded matrix product.

    Parameters
    ----------
    in_channels, out_channels, kernel_size, dilation, padding : int
        As for `nn.Conv1d` (zero padding, stride 1).
    t_in : int
        Length of the input's time axis.
    in_layout, out_layout : {"ct", "tc"}
        Axis order of the input and of the output after the batch axis:
        ``"ct"`` (channels, time) as for `nn.Conv1d` (the default), or ``"tc"``
        (time, channels). The parameters mean the same in every layout.

    Input (batch, in_channels, t_in) or (batch, t_in, in_channels); output
    (batch, out_channels, t_out) or (batch, t_out, out_channels), with
    ``t_out = t_in + 2 padding - dilation (kernel_size - 1)``.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, *, dilation: int = 1,
                 padding: int = 0, t_in: int, in_layout: str = "ct", out_layout: str = "ct") -> None:
        super().__init__(in_channels, out_channels, kernel_size, dilation=dilation, padding=padding)
        for name, v in (("in_layout", in_layout), ("out_layout", out_layout)):
            if v not in _LAYOUTS:
                raise ConfigError(f"{name}: expected 'ct' or 'tc', got {v!r}")
        self.in_layout, self.out_layout = in_layout, out_layout
        t_out = _conv_out_len(t_in, kernel_size, dilation, padding)
        if t_out < 1:
            raise ConfigError(
                f"Conv1d(kernel {kernel_size}, dilation {dilation}, padding {padding}) needs an input of at least "
                f"{dilation * (kernel_size - 1) - 2 * padding + 1} points, got {t_in}"
            )
        self.t_in, self.t_out = int(t_in), int(t_out)
        # index of weight.flatten() for each entry of the (in*t_in, out*t_out) matrix; the extra slot is zero
        zero_slot = out_channels * in_channels * kernel_size
        idx = torch.full((in_channels, t_in, out_channels, t_out), zero_slot, dtype=torch.long)
        flat = torch.arange(out_channels).view(1, -1) * in_channels + torch.arange(in_channels).view(-1, 1)
        for j in range(kernel_size):
            for o in range(t_out):
                ti = o + j * dilation - padding
                if 0 <= ti < t_in:
                    idx[:, ti, :, o] = flat * kernel_size + j
        if in_layout == "tc":
            idx = idx.permute(1, 0, 2, 3)
        if out_layout == "tc":
            idx = idx.permute(0, 1, 3, 2)
        self.register_buffer("band_index", idx.reshape(in_channels * t_in, out_channels * t_out).contiguous(),
                             persistent=False)
        # the one tap that meets the window at every output, aligned with it (a pointwise convolution), or None
        valid = [[j for j in range(kernel_size) if 0 <= o + j * dilation - padding < t_in] for o in range(t_out)]
        centre = [j for j in range(kernel_size) if j * dilation == padding]
        self.pointwise_tap = (centre[0] if t_out == t_in and centre and all(v == centre for v in valid)
                              else None)

    def per_column(self, v: torch.Tensor) -> torch.Tensor:
        """A per-output-channel vector ``v`` (out_channels,) spread over the matrix's columns (out*t_out,)."""
        return v.repeat_interleave(self.t_out) if self.out_layout == "ct" else v.repeat(self.t_out)

    def banded_weight(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The equivalent matrix, shape (in*t_in, out*t_out), and bias, shape (out*t_out,).

        In eval mode without autograd the result is cached until the weights change.
        """
        frozen = not self.training and not torch.is_grad_enabled()
        if frozen:
            key = (self.weight._version, self.bias._version, self.weight.data_ptr(), self.bias.data_ptr())
            cached = getattr(self, "_band_cache", None)
            if cached is not None and cached[0] == key:
                return cached[1], cached[2]
        w = torch.cat([self.weight.reshape(-1), self.weight.new_zeros(1)])[self.band_index]
        b = self.per_column(self.bias)
        if frozen:
            self._band_cache = (key, w, b)
        return w, b

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape_in = (self.in_channels, self.t_in) if self.in_layout == "ct" else (self.t_in, self.in_channels)
        if x.ndim != 3 or tuple(x.shape[1:]) != shape_in:
            raise DimensionError(f"x: expected shape (batch, {shape_in[0]}, {shape_in[1]}), got {tuple(x.shape)}")
        if self.pointwise_tap is not None:
            return self._pointwise(x)
        w, b = self.banded_weight()
        shape_out = (self.out_channels, self.t_out) if self.out_layout == "ct" else (self.t_out, self.out_channels)
        return torch.addmm(b, x.reshape(x.shape[0], -1), w).view(x.shape[0], *shape_out)

    def _pointwise(self, x: torch.Tensor) -> torch.Tensor:
        """The convolution when only the centre tap meets the window: one (batch * time, in) x (in, out) product."""
        n = x.shape[0]
        rows = (x.transpose(1, 2) if self.in_layout == "ct" else x).reshape(n * self.t_in, self.in_channels)
        y = torch.addmm(self.bias, rows, self.weight[:, :, self.pointwise_tap].t()).view(n, self.t_out,
                                                                                        self.out_channels)
        return y if self.out_layout == "tc" else y.transpose(1, 2)


def max_pool2(x: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``MaxPool1d(2)`` (stride 2, trailing odd point dropped) along ``dim`` of a 2-D or 3-D tensor.

    `F.max_pool1d(x, 2)` on the view with ``dim`` last (no copy), moved back:
    the values and gradients of ``F.max_pool1d`` (on a tie, the first of the
    pair gets the gradient).
    """
    if x.ndim not in (2, 3):
        raise DimensionError(f"x: expected a 2-D or 3-D tensor, got shape {tuple(x.shape)}")
    dim = dim % x.ndim
    return F.max_pool1d(x.movedim(dim, -1), 2).movedim(-1, dim)


class _TimeMajorGrad(torch.autograd.Function):
    """The identity on a pooled map (batch, channels, time) stored time-major; its backward hands the
    gradient on in that same (time-major) memory layout.

    The max-pool's backward (``max_pool2d_with_indices_backward``) is fast when its gradient has the memory
    layout of its input (time-major here) and several times slower otherwise; the flatten before ``fc``
    hands back a channel-major gradient. Only a copy: the values, and so the training, are unchanged.
    """

    @staticmethod
    def forward(ctx: Any, h: torch.Tensor) -> torch.Tensor:
        return h.view_as(h)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        return grad.transpose(1, 2).contiguous().transpose(1, 2)


class Branch(nn.Module):
    """The per-joint feature extractor of MAD-CNN and its ablations.

    Input (batch, in_channels, n_points); output (batch, n_out), float32.
    ``dilations=(4, 8)`` for the dilated models, ``(1, 1)`` for M-CNN / MA-CNN;
    padding equals the dilation, so each convolution keeps the length. The
    convolutions' outputs are time-major (batch, time, channels) so that each
    BatchNorm sees a (batch * time, channels) matrix; each max-pool reads the
    map transposed (a view) and returns it in (channels, time) order, which
    ``conv2`` reads and which ``fc`` reads flattened, as after ``nn.Conv1d``.
    """

    def __init__(self, in_channels: int, n_points: int, n_out: int = 32, dilations: tuple[int, int] = (4, 8),
                 widths: tuple[int, int] = (16, 32)) -> None:
        super().__init__()
        d1, d2 = dilations
        w1, w2 = widths
        self.conv1 = BandedConv1d(in_channels, w1, 3, dilation=d1, padding=d1, t_in=n_points, out_layout="tc")
        self.bn1 = nn.BatchNorm1d(w1)
        t1 = self.conv1.t_out // 2
        self.conv2 = BandedConv1d(w1, w2, 3, dilation=d2, padding=d2, t_in=t1, out_layout="tc")
        self.bn2 = nn.BatchNorm1d(w2)
        t2 = self.conv2.t_out // 2
        if t2 < 1:
            raise ConfigError(f"n_points: a branch needs at least 4 window points, got {n_points}")
        self.fc = nn.Linear(w2 * t2, n_out)
        self.act = nn.GELU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.max_pool1d(self.act(self._bn(self.bn1, self.conv1(x))).transpose(1, 2), 2)  # (batch, 16, t1)
        h = F.max_pool1d(self.act(self._bn(self.bn2, self.conv2(h))).transpose(1, 2), 2)  # (batch, 32, t2)
        if self.training and h.requires_grad:  # a training step (not an export or eval-mode trace)
            h = _TimeMajorGrad.apply(h)
        return self.act(self.fc(h.flatten(1)))

    @staticmethod
    def _bn(bn: nn.BatchNorm1d, h: torch.Tensor) -> torch.Tensor:
        """BatchNorm of a time-major map (batch, time, channels) as one (batch * time, channels) matrix."""
        b, t, c = h.shape
        return bn(h.reshape(b * t, c)).view(b, t, c)


class ModularCNN(nn.Module):
    """MAD-CNN and its ablations (see the module docstring).

    Parameters
    ----------
    n_joints, n_channels, n_points : int
        Input layout (batch, n_joints * n_channels, n_points).
    modular : bool
        One branch per joint's channels (True) or one branch on all channels (AD-CNN).
    dilation : bool
        Dilations (4, 8) if True, (1, 1) otherwise.
    attention : {"token", "joints", None}
        Self-attention as in the authors' code (one token), over joints as tokens, or none.
    shared : bool
        Share one branch module between the joints (the authors' code) or not.
    extra_fc : bool
        Add the paper text's 64-unit GELU layer before the output layer.

    Notes
    -----
    The shared branch is applied to all joints at once, as one batch of
    ``batch * n_joints`` windows, so its BatchNorm layers normalise with
    statistics pooled over the joints both in training (batch statistics) and
    in eval (running statistics). Calling the shared module once per joint
    instead would normalise each joint by its own batch statistics in training
    but by a blend of the joints' running statistics in eval, a train/eval
    mismatch that shows up as false positives.
    """

    def __init__(self, n_joints: int = 2, n_channels: int = 2, n_points: int = 11, *, modular: bool = True,
                 dilation: bool = True, attention: str | None = "token", shared: bool = True,
                 extra_fc: bool = False, n_features: int = 32) -> None:
        super().__init__()
        if attention not in ("token", "joints", None):
            raise ConfigError(f"attention: expected 'token', 'joints' or None, got {attention!r}")
        self.n_joints, self.n_channels, self.n_points = int(n_joints), int(n_channels), int(n_points)
        self.modular, self.shared, self.attention_mode = bool(modular), bool(shared), attention
        self.n_features = int(n_features)
        dil = (4, 8) if dilation else (1, 1)
        width = self.n_features * self.n_joints
        if self.modular:
            n_br = 1 if self.shared else self.n_joints
            self.branches = nn.ModuleList(Branch(self.n_channels, self.n_points, self.n_features, dil)
                                          for _ in range(n_br))
        else:
            self.branches = nn.ModuleList([Branch(self.n_joints * self.n_channels, self.n_points, width, dil)])
        self.act = nn.GELU()
        if attention == "token":
            self.attention = nn.MultiheadAttention(width, 1, batch_first=True)
        elif attention == "joints":
            self.attention = nn.MultiheadAttention(self.n_features, 1, batch_first=True)
        else:
            self.attention = None
        self.extra = nn.Linear(width, 64) if extra_fc else None
        self.out = nn.Linear(64 if extra_fc else width, 2)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Concatenated branch outputs, shape (batch, n_features * n_joints)."""
        if x.ndim != 3 or x.shape[1] != self.n_joints * self.n_channels or x.shape[2] != self.n_points:
            raise DimensionError(
                f"x: expected shape (batch, {self.n_joints * self.n_channels}, {self.n_points}), got {tuple(x.shape)}"
            )
        if not self.modular:
            return self.branches[0](x)
        c = self.n_channels
        if self.shared:
            # the joints as one batch of B * n_joints: BatchNorm pools its statistics over the joints in
            # training exactly as its running statistics do in eval (see the class docstring)
            b = x.shape[0]
            return self.branches[0](x.reshape(b * self.n_joints, c, self.n_points)).reshape(b, -1)
        return torch.cat([br(x[:, j * c:(j + 1) * c]) for j, br in enumerate(self.branches)], dim=1)

    def _attend(self, f: torch.Tensor) -> torch.Tensor:
        att = self.attention
        if self.attention_mode == "token":
            # a sequence of one token: the softmax weight is exactly 1, so the block is out_proj(v_proj(f))
            e = f.shape[1]
            v = F.linear(f, att.in_proj_weight[2 * e:], att.in_proj_bias[2 * e:])
            return att.out_proj(v)
        tokens = f.view(f.shape[0], self.n_joints, self.n_features)
        a, _ = att(tokens, tokens, tokens, need_weights=False)
        return a.reshape(f.shape[0], -1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.act(self.features(x))
        if self.attention is not None:
            f = self.act(self._attend(f))
        if self.extra is not None:
            f = self.act(self.extra(f))
        return self.out(f)


class MNN(nn.Module):
    """Modularized neural network (Kim et al. 2021), see the module docstring.

    Input (batch, n_joints * n_channels, n_points); output logits (batch, 2).
    """

    def __init__(self, n_joints: int = 2, n_channels: int = 2, n_points: int = 11, *, hidden: int = 15) -> None:
        super().__init__()
        self.n_joints, self.n_channels, self.n_points = int(n_joints), int(n_channels), int(n_points)
        n_in = self.n_channels * self.n_points
        self.joint_nets = nn.ModuleList(
            nn.Sequential(nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                          nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))
            for _ in range(self.n_joints)
        )
        self.combine = nn.Sequential(nn.Linear(self.n_joints, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                     nn.ReLU(), nn.Linear(hidden, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _check_input(x, self.n_joints * self.n_channels, self.n_points)
        c = self.n_channels
        z = torch.cat([net(x[:, j * c:(j + 1) * c].flatten(1)) for j, net in enumerate(self.joint_nets)], dim=1)
        return self.combine(z)


class CNN1D(nn.Module):
    """1-D convolutional baseline (Park et al. 2020), see the module docstring.

    Input (batch, n_joints * n_channels, n_points); output logits (batch, 2).
    """

    def __init__(self, n_joints: int = 2, n_channels: int = 2, n_points: int = 11, *, width: int = 32,
                 hidden: int = 64) -> None:
        super().__init__()
        self.n_joints, self.n_channels, self.n_points = int(n_joints), int(n_channels), int(n_points)
        cin = self.n_joints * self.n_channels
        self.conv1 = BandedConv1d(cin, width, 3, padding=1, t_in=self.n_points)
        self.conv2 = BandedConv1d(width, width, 3, padding=1, t_in=self.n_points)
        t = self.n_points // 2
        if t < 1:
            raise ConfigError(f"n_points: 1D-CNN needs at least 2 window points, got {n_points}")
        self.fc = nn.Linear(width * t, hidden)
        self.out = nn.Linear(hidden, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _check_input(x, self.n_joints * self.n_channels, self.n_points)
        x = F.max_pool1d(F.relu(self.conv2(F.relu(self.conv1(x)))), 2)
        return self.out(F.relu(self.fc(x.flatten(1))))


def _check_input(x: torch.Tensor, n_ch: int, n_points: int) -> None:
    if x.ndim != 3 or x.shape[1] != n_ch or x.shape[2] != n_points:
        raise DimensionError(f"x: expected shape (batch, {n_ch}, {n_points}), got {tuple(x.shape)}")


#: name -> (class, fixed options): the architecture of each name and the options its name fixes
MODEL_SPECS: dict[str, tuple[type[nn.Module], dict[str, Any]]] = {
    "MAD-CNN": (ModularCNN, {"modular": True, "dilation": True, "attention": "token"}),
    "M-CNN": (ModularCNN, {"modular": True, "dilation": False, "attention": None}),
    "MD-CNN": (ModularCNN, {"modular": True, "dilation": True, "attention": None}),
    "MA-CNN": (ModularCNN, {"modular": True, "dilation": False, "attention": "token"}),
    "AD-CNN": (ModularCNN, {"modular": False, "dilation": True, "attention": "token"}),
    "MNN": (MNN, {}),
    "1D-CNN": (CNN1D, {}),
    "Hybrid": (ModularCNN, {"modular": True, "dilation": True, "attention": "token"}),
}
MODEL_NAMES: tuple[str, ...] = tuple(MODEL_SPECS)


def build_model(name: str, n_joints: int = 2, n_channels: int = 2, n_points: int = 11,
                **options: Any) -> nn.Module:
    """Build the registered architecture ``name`` for the given input layout.

    ``options`` are passed to the class (e.g. ``shared=False``,
    ``attention="joints"``, ``extra_fc=True`` for the MAD-CNN family); an option
    that fixes the architecture's identity (``modular``, ``dilation`` and, for
    the ablations without attention, ``attention``) cannot be overridden.

    Parameters
    ----------
    name : str
        One of `MODEL_NAMES`.
    n_joints : int
        Joints of the input.
    n_channels : int
        Signals per joint.
    n_points : int
        Points of a window.
    **options
        Options of the architecture's class.

    Returns
    -------
    torch.nn.Module

    Examples
    --------
    >>> from learned import build_model, count_parameters
    >>> count_parameters(build_model("MAD-CNN", n_joints=2, n_channels=2, n_points=11))
    20626
    """
    if name not in MODEL_SPECS:
        raise ConfigError(f"model: expected one of {list(MODEL_NAMES)}, got {name!r}")
    cls, fixed = MODEL_SPECS[name]
    clash = sorted(k for k in options if k in fixed and not (k == "attention" and fixed[k] is not None))
    if clash:
        raise ConfigError(f"{name}: options {clash} define the architecture and cannot be changed")
    kw = dict(fixed)
    kw.update(options)
    try:
        return cls(n_joints, n_channels, n_points, **kw)
    except TypeError as exc:
        raise ConfigError(f"{name}: unknown option ({exc})") from exc


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters.

    Parameters
    ----------
    model : torch.nn.Module

    Returns
    -------
    int
    """
    return int(sum(p.numel() for p in model.parameters() if p.requires_grad))
