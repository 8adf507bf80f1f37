"""Compiled, incremental evaluation of the learned detectors' networks: each window's columns computed once.

A detector's network sees, at sample k, the window of the samples ``k - (T -
1) s, ..., k - s, k`` (``T`` points at a spacing of ``s`` samples). Most of
what it computes at sample k was already computed at an earlier sample: a
column of a causal convolution depends on a few inputs at fixed distances, so
the column that sits at window position t at sample k sits at position t - 1
at sample k + s (the window has moved by one point). `IncrementalNetwork`
evaluates every architecture of `learned.models` (MAD-CNN and its ablations,
the hybrid's network, MNN, 1D-CNN) so that each distinct intermediate value
is computed **once**, at the first sample that needs it, and kept in a ring
buffer until the last sample that needs it.

Which values recur
------------------
Every intermediate value (a column of a layer's output) is named by a
*class* and a *lag*: the class says how the value is computed from the
classes below it (which layer, which taps of the kernel fall inside the
window, at which relative lags); the lag says how many samples before k its
newest input lies. A class is a function of the absolute sample index of its
anchor ``k - lag``: the same class at the same anchor is the same number,
whichever sample's window it appears in. The classes are found once, from
the architecture, by following the window symbolically:

- the input: window position t is the input row at lag ``(T - 1 - t) s``;
- a convolution (kernel 3, dilation d, zero padding d): output position t
  reads input positions ``t - d, t, t + d``; those outside the window are the
  zero padding, so a column near the window's edges (fewer taps) is a class
  of its own. MAD-CNN's first convolution on 11 points with dilation 4 has
  three: positions 0-3 (taps 1, 2), 4-6 (all three taps), 7-10 (taps 0, 1);
  its second (dilation 8 on 5 points) reads only its centre tap;
- a max-pool of stride 2 pairs positions (2u, 2u + 1). The pairs are fixed
  to the window, so a pooled value recurs only every **two** window moves:
  the pair at sample k + 2s is the pair at sample k moved by one pooled
  position, while at sample k + s the pairs straddle the old ones. Naming a
  pooled value by its pair (the two input classes and their relative lag)
  captures this without any special case: the pairs of odd and even sample
  phases are different anchors of the same classes. A trailing odd position
  is dropped, and a class that nothing reads is never computed (MAD-CNN's
  last conv column);
- a dense layer (a branch's ``fc`` on the flattened map, the head's layers,
  the token attention folded into one matrix, the joints attention) reads
  every position of its input: its value is new at every sample.

At each sample exactly one new value per class is computed: the one at the
class's smallest lag (every other lag's value was the smallest-lag value of
an earlier sample and is read from the class's ring, which holds ``span``
anchors). The convolutions' BatchNorm is folded into their weights and
biases (running statistics, eval mode); a step of MAD-CNN computes, per
joint, three columns of the first convolution (16 channels each), three
pooled pairs, three columns of the second (32), two pooled maps and one
``fc`` (64 -> 32), then the head: about 12 k multiply-adds, where the whole
window needs 15 k (42 k as the banded matrices of `learned.inference`). The
head and the ``fc`` are new at every sample; the convolutions' share shrinks
from 11 columns per layer to 3.

Exactness
---------
`step` (the stream) and `probability_batch` (``score``/``predict``) run the
**same compiled step** (`_advance`, numba, float64) on the same sequence of
input rows: the batch form is a loop over the recording's rows. Every value is
therefore computed by the same floating-point operations in the same order
in both, and the stream's probabilities equal the batch's **bit for bit**
(tested for every architecture, on recordings that wrap every ring). The
activations (GELU with ``erf``, ReLU) and the softmax are evaluated in the
compiled code, never in NumPy's vectorised loops. Against the PyTorch module
(float32), the result differs by float32 rounding (tested to 1e-5 in the
probability; against the module in float64, to 1e-10).

Edge padding: before the first complete window the missing past is the first
row, exactly as `learned.windows.make_windows` pads: the first row is fed
``span - 1`` times before the first real step (the values that depend on rows
before that are never read).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from numba import njit
from torch import nn

from vsadyn.errors import ConfigError, DimensionError

from .models import CNN1D, MNN, Branch, ModularCNN

__all__ = ["IncrementalNetwork", "build_incremental", "ACT_CODES"]

#: activation codes of the compiled step
ACT_CODES = {None: 0, "relu": 1, "gelu": 2}
_SQRT1_2 = 1.0 / math.sqrt(2.0)

# op kinds
_CONV, _POOL, _CAT, _ATTN = 0, 1, 2, 3
_OPW = 9  # int fields per op
_TPW = 5  # int fields per tap
# plan header
_H_NOPS, _H_OPS, _H_TAPS, _H_CLS, _H_R, _H_SPAN, _H_NST, _H_OUT, _H_NIN, _H_LO, _H_SCALE, _H_CLIP, _H_NJ, \
    _H_NC = range(14)
_HEADER = 14


# ------------------------------------------------------------------ compiled step


@njit(cache=True, inline="always")
def _act(code: int, v: float) -> float:
    if code == 1:
        return v if v > 0.0 else 0.0
    if code == 2:
        return 0.5 * v * (1.0 + math.erf(v * _SQRT1_2))
    return v


@njit(cache=True)
def _advance(wts, plan, st, k):
    """Compute every class's new value at step ``k`` (the input row of step k already in its ring).

    Every array access goes through a slice (a view) indexed from 0, so that the compiled loops need no
    negative-index checks and the innermost loop over the outputs is vectorised.
    """
    R = plan[_H_R]
    o0, t0, c0 = plan[_H_OPS], plan[_H_TAPS], plan[_H_CLS]
    for q in range(plan[_H_NOPS]):
        b = o0 + q * _OPW
        kind = plan[b]
        oc = plan[b + 1]
        width = plan[c0 + 2 * oc + 1]
        out = plan[c0 + 2 * oc] + ((k - plan[b + 2]) % R) * width
        y = st[out:out + width]
        if kind == _CONV:
            n_out, bias, ts, te, act = plan[b + 3], plan[b + 4], plan[b + 5], plan[b + 6], plan[b + 7]
            bv = wts[bias:bias + n_out]
            for o in range(n_out):
                y[o] = bv[o]
            for tp in range(ts, te):
                tb = t0 + tp * _TPW
                ic = plan[tb]
                src = plan[c0 + 2 * ic] + ((k - plan[tb + 1]) % R) * plan[c0 + 2 * ic + 1] + plan[tb + 2]
                n_in, w = plan[tb + 3], plan[tb + 4]
                xv = st[src:src + n_in]
                W = wts[w:w + n_in * n_out].reshape((n_in, n_out))
                for i in range(n_in):
                    x = xv[i]
                    wr = W[i]
                    for o in range(n_out):
                        y[o] += wr[o] * x
            if act != 0:
                for o in range(n_out):
                    y[o] = _act(act, y[o])
        elif kind == _POOL:
            ca, cb = plan[b + 4], plan[b + 6]
            sa = plan[c0 + 2 * ca] + ((k - plan[b + 5]) % R) * plan[c0 + 2 * ca + 1]
            sb = plan[c0 + 2 * cb] + ((k - plan[b + 7]) % R) * plan[c0 + 2 * cb + 1]
            av, bw = st[sa:sa + width], st[sb:sb + width]
            for o in range(width):
                u, v = av[o], bw[o]
                y[o] = u if u >= v else v
        elif kind == _CAT:
            ts, te, act = plan[b + 5], plan[b + 6], plan[b + 7]
            o = 0
            for tp in range(ts, te):
                tb = t0 + tp * _TPW
                ic = plan[tb]
                src = plan[c0 + 2 * ic] + ((k - plan[tb + 1]) % R) * plan[c0 + 2 * ic + 1] + plan[tb + 2]
                xv = st[src:src + plan[tb + 3]]
                for i in range(xv.shape[0]):
                    y[o] = _act(act, xv[i])
                    o += 1
        else:  # _ATTN: one-head self-attention over nj tokens of nf features, then the activation
            nj, nf, ic, w, act = plan[b + 3], plan[b + 4], plan[b + 5], plan[b + 7], plan[b + 8]
            src = plan[c0 + 2 * ic] + ((k - plan[b + 6]) % R) * plan[c0 + 2 * ic + 1]
            _attention(wts[w:w + 4 * nf * (nf + 1)], st[src:src + nj * nf], y, nj, nf, act)


@njit(cache=True)
def _attention(w, tok, y, nj, nf, act):
    """``y = act(MHA(tok))`` for ``nj`` tokens of ``nf`` features; ``w``: q, k, v and out projections (in, out)."""
    blk = nf * (nf + 1)
    proj = np.empty((3, nj, nf))
    for m in range(3):
        W = w[m * blk:m * blk + nf * nf].reshape((nf, nf))
        bias = w[m * blk + nf * nf:(m + 1) * blk]
        for t in range(nj):
            for o in range(nf):
                proj[m, t, o] = bias[o]
            for i in range(nf):
                x = tok[t * nf + i]
                for o in range(nf):
                    proj[m, t, o] += W[i, o] * x
    scale = 1.0 / math.sqrt(nf)
    a = np.empty(nf)
    sc = np.empty(nj)
    Wo = w[3 * blk:3 * blk + nf * nf].reshape((nf, nf))
    bo = w[3 * blk + nf * nf:4 * blk]
    for t in range(nj):
        top = -np.inf
        for u in range(nj):
            s = 0.0
            for i in range(nf):
                s += proj[0, t, i] * proj[1, u, i]
            sc[u] = s * scale
            if sc[u] > top:
                top = sc[u]
        tot = 0.0
        for u in range(nj):
            sc[u] = math.exp(sc[u] - top)
            tot += sc[u]
        for i in range(nf):
            a[i] = 0.0
        for u in range(nj):
            p = sc[u] / tot
            for i in range(nf):
                a[i] += p * proj[2, u, i]
        for o in range(nf):
            y[t * nf + o] = bo[o]
        for i in range(nf):
            x = a[i]
            for o in range(nf):
                y[t * nf + o] += Wo[i, o] * x
        for o in range(nf):
            y[t * nf + o] = _act(act, y[t * nf + o])


@njit(cache=True)
def _probability(plan, st, k):
    """Softmax of the two logits of step ``k``: the collision probability."""
    oc = plan[_H_OUT]
    c0 = plan[_H_CLS]
    base = plan[c0 + 2 * oc] + (k % plan[_H_R]) * plan[c0 + 2 * oc + 1]
    l0, l1 = st[base], st[base + 1]
    m = l0 if l0 >= l1 else l1
    e0, e1 = math.exp(l0 - m), math.exp(l1 - m)
    return e1 / (e0 + e1)


@njit(cache=True)
def _put_row(plan, st, k, row):
    c0 = plan[_H_CLS]
    base = plan[c0] + (k % plan[_H_R]) * plan[c0 + 1]
    for i in range(plan[_H_NIN]):
        st[base + i] = row[i]


@njit(cache=True)
def _batch(wts, plan, feats, out):
    """Probabilities of every row of ``feats`` (N, n_in) (normalised), edge-padded with the first row."""
    st = np.zeros(plan[_H_NST])
    n = feats.shape[0]
    k = plan[_H_SPAN]  # any start >= the largest lag keeps every ring index non-negative
    for _ in range(plan[_H_SPAN] - 1):
        _put_row(plan, st, k, feats[0])
        _advance(wts, plan, st, k)
        k += 1
    for r in range(n):
        _put_row(plan, st, k, feats[r])
        _advance(wts, plan, st, k)
        out[r] = _probability(plan, st, k)
        k += 1


@njit(cache=True)
def _stream_step(wts, plan, st, cols):
    """One stream step on raw features ``cols`` (nc arrays of nj values); -1.0 (nothing changed) when a value
    is not finite.

    ``st[0]`` is the step index (it starts at ``span``, as in `_batch`), ``st[1]`` is 1 once started; the
    rings follow. The row is normalised as `learned.windows.MinMaxScaler.transform` does (``(raw - lo) /
    scale``, clipped to [0, 1] when ``clip``), with the same operations.
    """
    nj, nc = plan[_H_NJ], plan[_H_NC]
    lo, sc = plan[_H_LO], plan[_H_SCALE]
    clip = plan[_H_CLIP] != 0
    row = np.empty(nj * nc)
    for c in range(nc):
        col = cols[c]
        for j in range(nj):
            v = col[j]
            if not math.isfinite(v):
                return -1.0
            i = j * nc + c
            z = (v - wts[lo + i]) / wts[sc + i]
            if clip:
                z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
            row[i] = z
    k = int(st[0])
    if st[1] == 0.0:
        for _ in range(plan[_H_SPAN] - 1):
            _put_row(plan, st, k, row)
            _advance(wts, plan, st, k)
            k += 1
        st[1] = 1.0
    _put_row(plan, st, k, row)
    _advance(wts, plan, st, k)
    p = _probability(plan, st, k)
    st[0] = k + 1
    return p


# ------------------------------------------------------------------ plan builder


class _Plan:
    """The symbolic window: classes (how each value is computed), weights, and the values each layer holds."""

    def __init__(self, n_in: int, n_points: int, spacing: int) -> None:
        self.T, self.s = int(n_points), int(spacing)
        self.span = (self.T - 1) * self.s + 1
        self.chunks: list[np.ndarray] = []
        self.n_w = 0
        self.recipes: list[tuple] = [("input",)]
        self.widths: list[int] = [int(n_in)]
        self.index: dict[tuple, int] = {}

    def weight(self, a: Any) -> int:
        """Store ``a`` (flattened, float64) and return its offset."""
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1))
        off = self.n_w
        self.chunks.append(a)
        self.n_w += a.size
        return off

    def value(self, recipe: tuple, width: int, lags: list[int]) -> tuple[int, int]:
        """The value (class, lag) of ``recipe`` whose inputs are at ``lags`` (absolute) in recipe order.

        The recipe is made relative to its newest input (the smallest lag): equal relative recipes are one class.
        """
        ref = min(lags)
        rel = self._relative(recipe, ref)
        cls = self.index.get(rel)
        if cls is None:
            cls = len(self.recipes)
            self.index[rel] = cls
            self.recipes.append(rel)
            self.widths.append(int(width))
        return cls, ref

    @staticmethod
    def _relative(recipe: tuple, ref: int) -> tuple:
        kind = recipe[0]
        if kind in ("conv", "cat"):
            head, taps = recipe[:-1], recipe[-1]
            return head + (tuple((c, lag - ref) + tuple(rest) for c, lag, *rest in taps),)
        if kind == "pool":
            (ca, la), (cb, lb) = recipe[2], recipe[3]
            return (kind, recipe[1], (ca, la - ref), (cb, lb - ref))
        if kind == "attn":
            c, lag = recipe[-1]
            return recipe[:-1] + ((c, lag - ref),)
        raise ConfigError(f"unknown recipe {kind!r}")

    # ----------------------------------------------------------------- layers
    def inputs(self) -> list[tuple[int, int]]:
        """The window's input positions, oldest first: (input class 0, lag)."""
        return [(0, (self.T - 1 - t) * self.s) for t in range(self.T)]

    def conv(self, vals: list, weight: np.ndarray, bias: np.ndarray, dilation: int, padding: int, act: str | None,
             in_off: int = 0) -> list:
        """A stride-1 convolution (weight (out, in, K), zero padding) over the positions ``vals``."""
        n_out, n_in, K = weight.shape
        t_out = len(vals) + 2 * padding - dilation * (K - 1)
        if t_out < 1:
            raise ConfigError(f"convolution of {len(vals)} points: kernel {K}, dilation {dilation}, padding "
                              f"{padding} leaves no output")
        blocks = [self.weight(weight[:, :, j].T) for j in range(K)]  # (in, out) per tap
        b = self.weight(bias)
        out = []
        for t in range(t_out):
            taps, lags = [], []
            for j in range(K):
                i = t + j * dilation - padding
                if 0 <= i < len(vals):
                    c, lag = vals[i]
                    taps.append((c, lag, in_off, n_in, blocks[j]))
                    lags.append(lag)
            if not taps:
                raise ConfigError(f"convolution output {t} reads only padding")
            out.append(self.value(("conv", n_out, b, ACT_CODES[act], tuple(taps)), n_out, lags))
        return out

    def pool(self, vals: list) -> list:
        """``MaxPool1d(2)``: pairs (2u, 2u + 1), a trailing odd position dropped."""
        out = []
        for u in range(len(vals) // 2):
            a, c = vals[2 * u], vals[2 * u + 1]
            width = self.widths[a[0]]
            out.append(self.value(("pool", width, a, c), width, [a[1], c[1]]))
        return out

    def dense(self, vals: list, weight: np.ndarray, bias: np.ndarray, act: str | None,
              in_offs: list[int] | None = None) -> tuple[int, int]:
        """A linear layer on the concatenation of ``vals`` (weight (out, sum of widths) in that order)."""
        n_out = weight.shape[0]
        taps, lags, col = [], [], 0
        for i, (c, lag) in enumerate(vals):
            off = 0 if in_offs is None else in_offs[i][0]
            n = self.widths[c] if in_offs is None else in_offs[i][1]
            taps.append((c, lag, off, n, self.weight(weight[:, col:col + n].T)))
            lags.append(lag)
            col += n
        if col != weight.shape[1]:
            raise DimensionError(f"dense layer: expected {weight.shape[1]} inputs, got {col}")
        return self.value(("conv", n_out, self.weight(bias), ACT_CODES[act], tuple(taps)), n_out, lags)

    def flat_dense(self, vals: list, weight: np.ndarray, bias: np.ndarray, act: str | None,
                   in_off: int = 0, n_in: int | None = None) -> tuple[int, int]:
        """A linear layer on a map flattened channel-major (index ``c * T + t``, as after a ``(C, T)`` layout)."""
        n_out, T = weight.shape[0], len(vals)
        n = self.widths[vals[0][0]] if n_in is None else n_in
        if weight.shape[1] != n * T:
            raise DimensionError(f"dense layer: expected {n * T} inputs ({n} channels x {T} points), "
                                 f"got {weight.shape[1]}")
        w3 = weight.reshape(n_out, n, T)
        taps = [(c, lag, in_off, n, self.weight(w3[:, :, t].T)) for t, (c, lag) in enumerate(vals)]
        return self.value(("conv", n_out, self.weight(bias), ACT_CODES[act], tuple(taps)), n_out,
                          [lag for _, lag in vals])

    def cat(self, vals: list, act: str | None) -> tuple[int, int]:
        """The concatenation of ``vals`` with an activation."""
        width = sum(self.widths[c] for c, _ in vals)
        taps = tuple((c, lag, 0, self.widths[c], 0) for c, lag in vals)
        return self.value(("cat", width, ACT_CODES[act], taps), width, [lag for _, lag in vals])

    def attention(self, val: tuple[int, int], att: nn.MultiheadAttention, nj: int, act: str | None) -> tuple[int, int]:
        """One-head self-attention over ``nj`` tokens (the joints' features), then ``act``."""
        e = att.embed_dim
        ipw = _np(att.in_proj_weight)
        ipb = _np(att.in_proj_bias)
        parts = []
        for m in range(3):
            parts += [ipw[m * e:(m + 1) * e].T, ipb[m * e:(m + 1) * e]]
        parts += [_np(att.out_proj.weight).T, _np(att.out_proj.bias)]
        w = self.weight(np.concatenate([p.reshape(-1) for p in parts]))
        return self.value(("attn", nj, e, w, ACT_CODES[act], val), nj * e, [val[1]])

    # ------------------------------------------------------------------- emit
    def compile(self, final: tuple[int, int], n_joints: int, n_channels: int, lo: np.ndarray, scale: np.ndarray,
                clip: bool) -> "IncrementalNetwork":
        """Keep the classes the output needs, give each its smallest lag, lay out the rings and the op table."""
        if self.widths[final[0]] != 2 or final[1] != 0:
            raise ConfigError("the network's output must be two logits of the current sample")
        lagsets: dict[int, set[int]] = {}
        todo = [final]
        while todo:
            c, lag = todo.pop()
            if lag in lagsets.setdefault(c, set()):
                continue
            lagsets[c].add(lag)
            for ic, rel in _inputs_of(self.recipes[c]):
                todo.append((ic, lag + rel))
        if max(max(v) for v in lagsets.values()) > self.span - 1:
            raise ConfigError("a value outside the window")  # cannot happen: every lag is a window position's
        lo_off = self.weight(np.asarray(lo, dtype=np.float64).reshape(-1))
        sc_off = self.weight(np.asarray(scale, dtype=np.float64).reshape(-1))
        live = sorted(lagsets)  # creation order is topological
        remap = {c: i for i, c in enumerate(live)}
        R = self.span
        cls_rows, n_st = [], 2  # a stream's state opens with [step index, started]
        for c in live:
            cls_rows += [n_st, self.widths[c]]
            n_st += R * self.widths[c]
        ops, taps = [], []
        for c in live:
            rec = self.recipes[c]
            if rec[0] == "input":
                continue
            lag = min(lagsets[c])
            op = [0] * _OPW
            op[1], op[2] = remap[c], lag
            if rec[0] in ("conv", "cat"):
                op[0] = _CONV if rec[0] == "conv" else _CAT
                op[3] = rec[1]
                op[4] = rec[2] if rec[0] == "conv" else 0
                op[5] = len(taps)
                for ic, rel, off, n, w in rec[-1]:
                    taps.append([remap[ic], lag + rel, off, n, w])
                op[6] = len(taps)
                op[7] = rec[3] if rec[0] == "conv" else rec[2]
            elif rec[0] == "pool":
                (ca, ra), (cb, rb) = rec[2], rec[3]
                op[0], op[3] = _POOL, rec[1]
                op[4:8] = [remap[ca], lag + ra, remap[cb], lag + rb]
            else:  # attn
                _, nj, e, w, act, (ic, rel) = rec
                op[0] = _ATTN
                op[3:9] = [nj, e, remap[ic], lag + rel, w, act]
            ops.append(op)
        header = [0] * _HEADER
        header[_H_NOPS] = len(ops)
        header[_H_OPS] = _HEADER
        header[_H_TAPS] = _HEADER + _OPW * len(ops)
        header[_H_CLS] = header[_H_TAPS] + _TPW * len(taps)
        header[_H_R], header[_H_SPAN], header[_H_NST] = R, self.span, n_st
        header[_H_OUT] = remap[final[0]]
        header[_H_NIN] = self.widths[0]
        header[_H_LO], header[_H_SCALE], header[_H_CLIP] = lo_off, sc_off, int(bool(clip))
        header[_H_NJ], header[_H_NC] = int(n_joints), int(n_channels)
        flat = header + [v for op in ops for v in op] + [v for t in taps for v in t] + cls_rows
        plan = np.array(flat, dtype=np.int64)
        wts = np.concatenate(self.chunks) if self.chunks else np.zeros(0)
        counts = {"classes": len(live) - 1, "ops": len(ops), "state_floats": n_st}
        return IncrementalNetwork(wts, plan, self.span, counts)


def _inputs_of(recipe: tuple) -> list[tuple[int, int]]:
    kind = recipe[0]
    if kind == "input":
        return []
    if kind in ("conv", "cat"):
        return [(c, rel) for c, rel, *_ in recipe[-1]]
    if kind == "pool":
        return [recipe[2], recipe[3]]
    return [recipe[-1]]


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().to(torch.float64).cpu().numpy()


def _folded(conv: nn.Conv1d, bn: nn.BatchNorm1d) -> tuple[np.ndarray, np.ndarray]:
    """Weight (out, in, K) and bias (out,) of ``bn(conv(x))`` in eval mode (running statistics), float64."""
    s = _np(bn.weight) / np.sqrt(_np(bn.running_var) + bn.eps)
    w = _np(conv.weight) * s[:, None, None]
    b = _np(conv.bias) * s + (_np(bn.bias) - _np(bn.running_mean) * s)
    return w, b


def _branch(plan: _Plan, br: Branch, in_off: int, n_in: int) -> tuple[int, int]:
    vals = plan.inputs()
    w1, b1 = _folded(br.conv1, br.bn1)
    h = plan.pool(plan.conv(vals, w1, b1, br.conv1.dilation[0], br.conv1.padding[0], "gelu", in_off))
    w2, b2 = _folded(br.conv2, br.bn2)
    h = plan.pool(plan.conv(h, w2, b2, br.conv2.dilation[0], br.conv2.padding[0], "gelu"))
    return plan.flat_dense(h, _np(br.fc.weight), _np(br.fc.bias), "gelu")


def _modular(plan: _Plan, net: ModularCNN) -> tuple[int, int]:
    nj, nc = net.n_joints, net.n_channels
    if net.modular:
        feats = [_branch(plan, net.branches[0 if net.shared else j], j * nc, nc) for j in range(nj)]
    else:
        feats = [_branch(plan, net.branches[0], 0, nj * nc)]
    f = plan.cat(feats, "gelu")
    att = net.attention
    if net.attention_mode == "token":
        # a sequence of one token: out_proj(v_proj(f)), folded into one matrix as in `learned.inference`
        e = att.embed_dim
        wv, bv = _np(att.in_proj_weight)[2 * e:], _np(att.in_proj_bias)[2 * e:]
        wo, bo = _np(att.out_proj.weight), _np(att.out_proj.bias)
        f = plan.dense([f], wo @ wv, wo @ bv + bo, "gelu")
    elif net.attention_mode == "joints":
        f = plan.attention(f, att, nj, "gelu")
    if net.extra is not None:
        f = plan.dense([f], _np(net.extra.weight), _np(net.extra.bias), "gelu")
    return plan.dense([f], _np(net.out.weight), _np(net.out.bias), None)


def _cnn1d(plan: _Plan, net: CNN1D) -> tuple[int, int]:
    vals = plan.inputs()
    h = plan.conv(vals, _np(net.conv1.weight), _np(net.conv1.bias), net.conv1.dilation[0], net.conv1.padding[0],
                  "relu")
    h = plan.conv(h, _np(net.conv2.weight), _np(net.conv2.bias), net.conv2.dilation[0], net.conv2.padding[0], "relu")
    f = plan.flat_dense(plan.pool(h), _np(net.fc.weight), _np(net.fc.bias), "relu")
    return plan.dense([f], _np(net.out.weight), _np(net.out.bias), None)


def _mnn(plan: _Plan, net: MNN) -> tuple[int, int]:
    nc = net.n_channels
    vals = plan.inputs()
    outs = []
    for j, sub in enumerate(net.joint_nets):
        lin = [m for m in sub if isinstance(m, nn.Linear)]
        z = plan.flat_dense(vals, _np(lin[0].weight), _np(lin[0].bias), "relu", in_off=j * nc, n_in=nc)
        for i, m in enumerate(lin[1:]):
            z = plan.dense([z], _np(m.weight), _np(m.bias), "relu" if i < len(lin) - 2 else None)
        outs.append(z)
    lin = [m for m in net.combine if isinstance(m, nn.Linear)]
    z = plan.dense(outs, _np(lin[0].weight), _np(lin[0].bias), "relu")
    for i, m in enumerate(lin[1:]):
        z = plan.dense([z], _np(m.weight), _np(m.bias), "relu" if i < len(lin) - 2 else None)
    return z


def _check_sequential(net: MNN) -> None:
    for sub in list(net.joint_nets) + [net.combine]:
        kinds = [type(m) for m in sub]
        if any(k not in (nn.Linear, nn.ReLU) for k in kinds):
            raise ConfigError(f"MNN: expected Linear and ReLU layers only, got {[k.__name__ for k in kinds]}")


# ------------------------------------------------------------------ public form


class IncrementalNetwork:
    """A fitted network compiled for incremental evaluation (module docstring); build it with `build_incremental`.

    Attributes
    ----------
    span : int
        Samples of one window (``(n_points - 1) spacing + 1``): the length of every ring.
    counts : dict
        ``classes`` (distinct values computed per step), ``ops`` and ``state_floats`` (the rings' size).
    """

    def __init__(self, wts: np.ndarray, plan: np.ndarray, span: int, counts: dict[str, int]) -> None:
        self.wts, self.plan, self.span, self.counts = wts, plan, int(span), dict(counts)
        self.n_joints = int(plan[_H_NJ])
        self.n_channels = int(plan[_H_NC])

    def probability_batch(self, feats: np.ndarray) -> np.ndarray:
        """Collision probability of every sample of a recording's normalised features.

        Parameters
        ----------
        feats : ndarray, shape (N, n_joints, n_channels) or (N, n_joints * n_channels)
            Normalised features (`learned.windows.MinMaxScaler.transform`), in sample order.

        Returns
        -------
        ndarray, shape (N,), float64
            ``p[k]`` of the window ending at sample k (edge padding before the first complete window),
            equal bit for bit to `step` fed the same rows.
        """
        f = np.ascontiguousarray(np.asarray(feats, dtype=np.float64).reshape(len(feats), -1))
        if f.shape[1] != self.n_joints * self.n_channels:
            raise DimensionError(f"feats: expected {self.n_joints * self.n_channels} values per sample "
                                 f"({self.n_joints} joints x {self.n_channels} channels), got {f.shape[1]}")
        out = np.empty(f.shape[0])
        if f.shape[0]:
            _batch(self.wts, self.plan, f, out)
        return out

    def new_state(self) -> np.ndarray:
        """A fresh stream state, float64: ``[step index, started]`` and the rings."""
        st = np.zeros(int(self.plan[_H_NST]))
        st[0] = self.span
        return st

    def step(self, state: np.ndarray, cols: tuple[np.ndarray, ...]) -> float:
        """Advance ``state`` by one sample; the collision probability of the window ending at it.

        Parameters
        ----------
        state : ndarray
            From `new_state`, updated in place.
        cols : tuple of ndarray, shape (n_joints,), float64
            The sample's **raw** features, one array per channel [their units]; normalised inside with
            the fitted ``lo``/``scale`` (and clip).

        Returns
        -------
        float
            The probability, or -1.0 when a value is not finite (``state`` is then unchanged).
        """
        return _stream_step(self.wts, self.plan, state, cols)


def build_incremental(net: nn.Module, spacing: int, lo: np.ndarray, scale: np.ndarray,
                      clip: bool = False) -> IncrementalNetwork:
    """Compile a fitted `learned.models` network (eval mode) for incremental evaluation.

    Parameters
    ----------
    net : ModularCNN, CNN1D or MNN
        The trained module; its parameters (BatchNorm's running statistics included) are copied.
    spacing : int
        Window spacing [samples].
    lo, scale : ndarray, shape (n_joints, n_channels)
        The stream's min-max normalisation (`learned.windows.MinMaxScaler`'s ``lo_`` and ``scale_``).
    clip : bool
        Clip normalised stream rows to [0, 1].

    Raises
    ------
    ConfigError
        A module that is not one of the library's architectures.
    """
    if isinstance(net, ModularCNN):
        nj, nc, T = net.n_joints, net.n_channels, net.n_points
        build = _modular
    elif isinstance(net, CNN1D):
        nj, nc, T = net.n_joints, net.n_channels, net.n_points
        build = _cnn1d
    elif isinstance(net, MNN):
        _check_sequential(net)
        nj, nc, T = net.n_joints, net.n_channels, net.n_points
        build = _mnn
    else:
        raise ConfigError(f"expected a learned.models architecture (ModularCNN, CNN1D, MNN), got {type(net).__name__}")
    lo, scale = np.asarray(lo, dtype=np.float64), np.asarray(scale, dtype=np.float64)
    if lo.shape != (nj, nc) or scale.shape != (nj, nc):
        raise DimensionError(f"lo, scale: expected shape ({nj}, {nc}), got {lo.shape}, {scale.shape}")
    plan = _Plan(nj * nc, T, int(spacing))
    with torch.no_grad():
        final = build(plan, net)
    return plan.compile(final, nj, nc, lo, scale, clip)
