"""Compiled, incremental evaluation of the learned detectors' networks: each window's columns computed once.

Three compiled forms of one network, all computing each intermediate value once per sample: the stream
(`IncrementalNetwork.step`, float64), its exact batch form (`IncrementalNetwork.probability_batch`,
float64, equal to the stream bit for bit: the reference) and the **float32 batch form**
(`IncrementalNetwork.probability_batch32`, and `IncrementalNetwork.window_probability32` for ready-made
windows), the default of ``LearnedDetector.score`` (see "The float32 batch form" below).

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
`step` (the stream, `_advance` one sample at a time) and `probability_batch`
(``score(precision="float64")``, `_batch`) are two compiled forms (numba,
float64) of the same computation. The batch form works class by class over chunks of
``_CHUNK`` samples: each class's values at every anchor the chunk needs,
stored channel by channel so that the innermost loop runs over consecutive
samples (vectorised; 1.2-1.8x the per-sample loop on MAD-CNN, 1.2-2x on
1D-CNN, 5-8x on MNN). Each value is formed by the same floating-point
operations in the same order in both forms (bias first, then each tap and each
input in turn, then the activation), so the stream's probabilities equal the
batch's **bit for bit** (tested for every architecture, on recordings that
wrap every ring and cross chunks). The activations (GELU with ``erf``, ReLU)
and the softmax are evaluated in the compiled code (scalar ``erf`` and
``exp``: numba without a vector math library), never in NumPy's vectorised
loops. Against the PyTorch module (float32), the result differs by float32
rounding (tested to 1e-5 in the probability; against the module in float64, to
1e-10).

Edge padding: before the first complete window the missing past is the first
row, exactly as `learned.windows.make_windows` pads: the first row is fed
``span - 1`` times before the first real step (the values that depend on rows
before that are never read).

The float32 batch form
----------------------
`probability_batch32` (`_batch32`) is the batch form in float32: the same
classes, ops and order of operations, over chunks of ``_CHUNK32`` samples
(fixed, counted from sample 0), with three changes that make it seven to
eight times faster than the float64 form on one thread (measured under load;
``python -m learned.bench`` reports both in one run): float32 maps (twice the
vector lanes); the multiply-adds blocked by four
inputs and four outputs (`_gemm32`: four output rows per pass over the
samples, each sum still formed over the inputs in ascending order, with fused
multiply-adds); the GELU with a branch-free rational ``erf`` (`_gelu32`,
within 1e-6 of the exact GELU) instead of the scalar ``math.erf``, so that its
loops are vectorised. The two logits' softmax is taken in float64. The
chunks can be split over threads (``threads``, new threads at each call, which
inherit the caller's floating-point mode): each chunk is computed alone from
the rows it needs, so the result does not depend on the number of
threads, and since every value is formed by the same operations wherever it
falls in a chunk, a sample's probability depends only on its window (not on
the recording's length: causal and deterministic, tested).
`window_probability32` (`_windows32`) evaluates ready-made windows (each on
its own points, `_window_program`) with the same op kernel (`_op32`), so on a
recording's windows it equals `probability_batch32` bit for bit.

The first layer (the ops that read the input rows) is computed in float64
from the float64 rows and rounded to float32 after its activation: rounding
the normalised inputs to float32 alone moves a trained network's probability
by up to 5e-6, half of the error of a float32 evaluation (this costs about
10 % of the speed). Against the exact form the probability differs by float32
rounding, amplified by the network: up to 5.4e-6 on a MAD-CNN trained as
published, over a paper-scale test split (``python -m learned.bench``
measures it), 1e-8 to 1e-7 on untrained networks; tested to be below
`FLOAT32_BOUND` (2e-5). A sample is a **tie** when its exact probability lies
within `TIE_TOL` (1e-4) of the decision threshold; outside ties the float32
decision equals the stream's. `probability_at` gives the exact value of
chosen samples (each evaluated on its window only), which
``LearnedDetector.score`` uses for the samples whose float32 probability lies
within `TIE_TOL` of its threshold: its decisions then equal the stream's on
every sample.
"""

from __future__ import annotations

import itertools
import math
import threading
from typing import Any

import numpy as np
import torch
from numba import njit
from torch import nn

from vsadyn.errors import ConfigError, DimensionError

from .models import CNN1D, MNN, Branch, ModularCNN

__all__ = ["ACT_CODES", "FLOAT32_BOUND", "TIE_TOL", "IncrementalNetwork", "build_incremental"]

#: activation codes of the compiled step
ACT_CODES = {None: 0, "relu": 1, "gelu": 2}
_SQRT1_2 = 1.0 / math.sqrt(2.0)

# op kinds
_CONV, _POOL, _CAT, _ATTN = 0, 1, 2, 3
_OPW = 9  # int fields per op
_TPW = 5  # int fields per tap
# plan header
_H_NOPS, _H_OPS, _H_TAPS, _H_CLS, _H_R, _H_SPAN, _H_NST, _H_OUT, _H_NIN, _H_LO, _H_SCALE, _H_CLIP, _H_NJ, \
    _H_NC, _H_NCLS, _H_LAGS = range(16)
_HEADER = 16
#: samples per chunk of the batch form (its class maps stay in the cache)
_CHUNK = 512
#: bound on |float32 - float64| of a probability (tested; ``python -m learned.bench`` measures it). Float32's unit
#: roundoff is 2**-24 = 6.0e-8, but a trained network amplifies it: the BatchNorm folded into the convolutions
#: and the head's folded attention make sums whose terms are much larger than the result, so the error is that of
#: the terms. Measured: 5.4e-6 on a MAD-CNN trained as published (30 epochs, 4 minutes), over a paper-scale
#: test split of 480 k samples (the PyTorch module itself in float32: up to 9.5e-6 from the float64 one on an
#: 8-epoch MAD-CNN, where this form gives 3.8e-6); 1e-8 to 1e-7 on untrained networks
FLOAT32_BOUND = 2e-5
#: a float32 probability within this of the decision threshold may decide otherwise than the exact one (a tie):
#: five times `FLOAT32_BOUND`, eighteen times the largest error measured on a trained MAD-CNN
TIE_TOL = 1e-4


# ------------------------------------------------------------------ compiled step


@njit(cache=True, inline="always")
def _act(code: int, v: float) -> float:
    if code == 1:
        return max(0.0, v)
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
                y[o] = max(u, v)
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
            top = max(top, sc[u])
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
    m = max(l0, l1)
    e0, e1 = math.exp(l0 - m), math.exp(l1 - m)
    return e1 / (e0 + e1)


@njit(cache=True)
def _put_row(plan, st, k, row):
    c0 = plan[_H_CLS]
    base = plan[c0] + (k % plan[_H_R]) * plan[c0 + 1]
    for i in range(plan[_H_NIN]):
        st[base + i] = row[i]


@njit(cache=True)
def _batch(wts, plan, feats, out, chunk):
    """Probabilities of every row of ``feats`` (N, n_in) (normalised), edge-padded with the first row.

    The same values as `_advance` stepped over the rows, computed class by class over chunks of ``chunk``
    samples: each class's map holds, channel by channel, its values at every anchor the chunk's windows
    need (column-major, so that the innermost loop runs over consecutive samples and is vectorised). Every
    value is formed by the same operations in the same order as in `_advance` (bias first, then each tap
    and input in turn, then the activation), so the two agree bit for bit.
    """
    n = feats.shape[0]
    ncls, c0, l0 = plan[_H_NCLS], plan[_H_CLS], plan[_H_LAGS]
    o0, t0 = plan[_H_OPS], plan[_H_TAPS]
    base = np.empty(ncls, np.int64)  # each class's map in `buf`: (width, stride) from base
    stride = np.empty(ncls, np.int64)
    total = 0
    for c in range(ncls):
        stride[c] = chunk + plan[l0 + 2 * c + 1] - plan[l0 + 2 * c]
        base[c] = total
        total += plan[c0 + 2 * c + 1] * stride[c]
    buf = np.empty(total)
    for r0 in range(0, n, chunk):
        m = min(n, r0 + chunk) - r0
        # the input map: anchors r0 - max lag ... (rows before the first are the first row)
        w0, a0 = plan[c0 + 1], r0 - plan[l0 + 1]
        X = buf[base[0]:base[0] + w0 * stride[0]].reshape((w0, stride[0]))
        for j in range(m + plan[l0 + 1] - plan[l0]):
            a = a0 + j
            row = feats[max(0, a)]
            for i in range(w0):
                X[i, j] = row[i]
        for q in range(plan[_H_NOPS]):
            b = o0 + q * _OPW
            kind, oc, lag = plan[b], plan[b + 1], plan[b + 2]
            width = plan[c0 + 2 * oc + 1]
            hi = plan[l0 + 2 * oc + 1]
            ln = m + hi - lag  # anchors of this class that the chunk needs
            Y = buf[base[oc]:base[oc] + width * stride[oc]].reshape((width, stride[oc]))
            if kind == _CONV:
                n_out, bias, ts, te, act = plan[b + 3], plan[b + 4], plan[b + 5], plan[b + 6], plan[b + 7]
                for o in range(n_out):
                    bo = wts[bias + o]
                    yr = Y[o]
                    for j in range(ln):
                        yr[j] = bo
                for tp in range(ts, te):
                    tb = t0 + tp * _TPW
                    ic = plan[tb]
                    sh = plan[l0 + 2 * ic + 1] - hi + lag - plan[tb + 1]  # input index of this class's j = 0
                    ioff, n_in, w = plan[tb + 2], plan[tb + 3], plan[tb + 4]
                    Xi = buf[base[ic]:base[ic] + plan[c0 + 2 * ic + 1] * stride[ic]].reshape(
                        (plan[c0 + 2 * ic + 1], stride[ic]))
                    W = wts[w:w + n_in * n_out].reshape((n_in, n_out))
                    for i in range(n_in):
                        xr = Xi[ioff + i, sh:sh + ln]
                        for o in range(n_out):
                            wio = W[i, o]
                            yr = Y[o]
                            for j in range(ln):
                                yr[j] += wio * xr[j]
                if act != 0:
                    for o in range(n_out):
                        yr = Y[o]
                        for j in range(ln):
                            yr[j] = _act(act, yr[j])
            elif kind == _POOL:
                ca, cb = plan[b + 4], plan[b + 6]
                sa = plan[l0 + 2 * ca + 1] - hi + lag - plan[b + 5]
                sb = plan[l0 + 2 * cb + 1] - hi + lag - plan[b + 7]
                A = buf[base[ca]:base[ca] + width * stride[ca]].reshape((width, stride[ca]))
                B = buf[base[cb]:base[cb] + width * stride[cb]].reshape((width, stride[cb]))
                for o in range(width):
                    ar, br, yr = A[o, sa:sa + ln], B[o, sb:sb + ln], Y[o]
                    for j in range(ln):
                        u, v = ar[j], br[j]
                        yr[j] = max(u, v)
            elif kind == _CAT:
                ts, te, act = plan[b + 5], plan[b + 6], plan[b + 7]
                o = 0
                for tp in range(ts, te):
                    tb = t0 + tp * _TPW
                    ic = plan[tb]
                    sh = plan[l0 + 2 * ic + 1] - hi + lag - plan[tb + 1]
                    Xi = buf[base[ic]:base[ic] + plan[c0 + 2 * ic + 1] * stride[ic]].reshape(
                        (plan[c0 + 2 * ic + 1], stride[ic]))
                    for i in range(plan[tb + 3]):
                        xr, yr = Xi[plan[tb + 2] + i, sh:sh + ln], Y[o]
                        for j in range(ln):
                            yr[j] = _act(act, xr[j])
                        o += 1
            else:  # _ATTN, sample by sample on gathered tokens
                nj, nf, ic, w, act = plan[b + 3], plan[b + 4], plan[b + 5], plan[b + 7], plan[b + 8]
                sh = plan[l0 + 2 * ic + 1] - hi + lag - plan[b + 6]
                Xi = buf[base[ic]:base[ic] + nj * nf * stride[ic]].reshape((nj * nf, stride[ic]))
                tok, y = np.empty(nj * nf), np.empty(nj * nf)
                for j in range(ln):
                    for i in range(nj * nf):
                        tok[i] = Xi[i, sh + j]
                    _attention(wts[w:w + 4 * nf * (nf + 1)], tok, y, nj, nf, act)
                    for i in range(nj * nf):
                        Y[i, j] = y[i]
        oc = plan[_H_OUT]
        L = buf[base[oc]:base[oc] + 2 * stride[oc]].reshape((2, stride[oc]))
        for j in range(m):
            l0_, l1_ = L[0, j], L[1, j]
            top = max(l0_, l1_)
            e0, e1 = math.exp(l0_ - top), math.exp(l1_ - top)
            out[r0 + j] = e1 / (e0 + e1)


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
                z = min(max(z, 0.0), 1.0)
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


# ------------------------------------------------------------------ float32 batch form

#: samples per chunk of the float32 batch form, and windows per chunk of its window form; fixed, so that the
#: chunks, hence every value, do not depend on the recording's length or on the number of threads
_CHUNK32 = 512
_WCHUNK32 = 256
#: floating-point flags of the float32 kernels: ``contract`` lets a multiply and the add that follows it be one
#: fused multiply-add (the same in every loop, vector or scalar: each value is still formed by the same
#: operations in the same order, whatever its position in a chunk)
_MATH32 = {"contract"}
_F32 = np.float32
_Z32, _HALF32, _ONE32, _FOUR32, _SQRT1_2_32 = _F32(0.0), _F32(0.5), _F32(1.0), _F32(4.0), _F32(_SQRT1_2)
# erf(x) = x P(x^2) / Q(x^2) on [-4, 4] (+-1 beyond in float32): the rational approximation of Eigen's
# ``generic_fast_erf_float`` (absolute error 6.5e-8 in exact arithmetic, 4.5e-7 in float32; the GELU it gives
# is within 1e-6 of the exact one, 9.3e-7 near -5.6, tested in tests/test_learned_batch.py)
_EA1, _EA3, _EA5, _EA7, _EA9, _EA11, _EA13 = (_F32(v) for v in (
    -1.60960333262415e-02, -2.95459980854025e-03, -7.34990630326855e-04, -5.69250639462346e-05,
    -2.10102402082508e-06, 2.77068142495902e-08, -2.72614225801306e-10))
_EB0, _EB2, _EB4, _EB6, _EB8 = (_F32(v) for v in (
    -1.42647390514189e-02, -7.37332916720468e-03, -1.68282697438203e-03, -2.13374055278905e-04,
    -1.45660718464996e-05))


@njit(cache=True, inline="always", fastmath=_MATH32, error_model="numpy")
def _gelu32(v):
    """GELU in float32 without branches (``0.5 v (1 + erf(v / sqrt 2))``, the rational erf above): loops
    over it are vectorised."""
    x = min(max(v * _SQRT1_2_32, -_FOUR32), _FOUR32)
    x2 = x * x
    p = _EA13 * x2 + _EA11
    p = p * x2 + _EA9
    p = p * x2 + _EA7
    p = p * x2 + _EA5
    p = p * x2 + _EA3
    p = p * x2 + _EA1
    q = _EB8 * x2 + _EB6
    q = q * x2 + _EB4
    q = q * x2 + _EB2
    q = q * x2 + _EB0
    return _HALF32 * v * (_ONE32 + x * p / q)


@njit(cache=True, fastmath=_MATH32, error_model="numpy")
def _act32(Y, n, ln, act):
    """The activation ``act`` in place on rows ``0..n-1``, columns ``0..ln-1`` of ``Y`` (one loop per code)."""
    if act == 2:
        for o in range(n):
            yr = Y[o]
            for j in range(ln):
                yr[j] = _gelu32(yr[j])
    elif act == 1:
        for o in range(n):
            yr = Y[o]
            for j in range(ln):
                yr[j] = max(_Z32, yr[j])


@njit(cache=True, fastmath=_MATH32, error_model="numpy")
def _gemm32(Y, X, ioff, sh, W, ln):
    """``Y[o, j] += sum_i W[i, o] X[ioff + i, sh + j]`` for ``j < ln``, the inputs ``i`` in ascending order.

    Blocked by four inputs (then two, then one) and four outputs (each pass over j reads the block's input rows
    and updates four output rows); the sum of each block is written left to right, ``y + w0 x0 + w1 x1 + w2
    x2 + w3 x3``, so every output is still the sum over the inputs in ascending order, as in the unblocked
    loop.
    """
    n_in, n_out = W.shape
    i = 0
    while i + 4 <= n_in:
        x0r, x1r = X[ioff + i, sh:sh + ln], X[ioff + i + 1, sh:sh + ln]
        x2r, x3r = X[ioff + i + 2, sh:sh + ln], X[ioff + i + 3, sh:sh + ln]
        o = 0
        while o + 4 <= n_out:
            y0, y1, y2, y3 = Y[o], Y[o + 1], Y[o + 2], Y[o + 3]
            a00, a01, a02, a03 = W[i, o], W[i, o + 1], W[i, o + 2], W[i, o + 3]
            a10, a11, a12, a13 = W[i + 1, o], W[i + 1, o + 1], W[i + 1, o + 2], W[i + 1, o + 3]
            a20, a21, a22, a23 = W[i + 2, o], W[i + 2, o + 1], W[i + 2, o + 2], W[i + 2, o + 3]
            a30, a31, a32, a33 = W[i + 3, o], W[i + 3, o + 1], W[i + 3, o + 2], W[i + 3, o + 3]
            for j in range(ln):
                x0, x1, x2, x3 = x0r[j], x1r[j], x2r[j], x3r[j]
                y0[j] = y0[j] + a00 * x0 + a10 * x1 + a20 * x2 + a30 * x3
                y1[j] = y1[j] + a01 * x0 + a11 * x1 + a21 * x2 + a31 * x3
                y2[j] = y2[j] + a02 * x0 + a12 * x1 + a22 * x2 + a32 * x3
                y3[j] = y3[j] + a03 * x0 + a13 * x1 + a23 * x2 + a33 * x3
            o += 4
        while o < n_out:
            y0 = Y[o]
            a0, a1, a2, a3 = W[i, o], W[i + 1, o], W[i + 2, o], W[i + 3, o]
            for j in range(ln):
                y0[j] = y0[j] + a0 * x0r[j] + a1 * x1r[j] + a2 * x2r[j] + a3 * x3r[j]
            o += 1
        i += 4
    while i + 2 <= n_in:
        x0r, x1r = X[ioff + i, sh:sh + ln], X[ioff + i + 1, sh:sh + ln]
        o = 0
        while o + 4 <= n_out:
            y0, y1, y2, y3 = Y[o], Y[o + 1], Y[o + 2], Y[o + 3]
            a00, a01, a02, a03 = W[i, o], W[i, o + 1], W[i, o + 2], W[i, o + 3]
            a10, a11, a12, a13 = W[i + 1, o], W[i + 1, o + 1], W[i + 1, o + 2], W[i + 1, o + 3]
            for j in range(ln):
                x0, x1 = x0r[j], x1r[j]
                y0[j] = y0[j] + a00 * x0 + a10 * x1
                y1[j] = y1[j] + a01 * x0 + a11 * x1
                y2[j] = y2[j] + a02 * x0 + a12 * x1
                y3[j] = y3[j] + a03 * x0 + a13 * x1
            o += 4
        while o < n_out:
            y0 = Y[o]
            a0, a1 = W[i, o], W[i + 1, o]
            for j in range(ln):
                y0[j] = y0[j] + a0 * x0r[j] + a1 * x1r[j]
            o += 1
        i += 2
    while i < n_in:
        xr = X[ioff + i, sh:sh + ln]
        for o in range(n_out):
            w = W[i, o]
            yr = Y[o]
            for j in range(ln):
                yr[j] = yr[j] + w * xr[j]
        i += 1


@njit(cache=True)
def _map32(buf, s):
    """The map ``s = (base, rows, stride, shift)`` of ``buf``: a (rows, stride) view, and the column of j = 0."""
    return buf[s[0]:s[0] + s[1] * s[2]].reshape((s[1], s[2])), s[3]


@njit(cache=True, fastmath=_MATH32, error_model="numpy")
def _op32(wts, plan, b, buf, Y, src, ln):
    """Evaluate the op at ``plan[b]`` in float32 on ``ln`` consecutive values of its class into ``Y`` (width,
    >= ln); its k-th input (tap, or pooled pair member) is the map ``src[k]`` of ``buf`` (`_map32`).

    The same operations in the same order as `_advance` (bias first, then each tap and each input in turn,
    then the activation), in float32, with `_gelu32` for the GELU.
    """
    t0 = plan[_H_TAPS]
    kind = plan[b]
    if kind == _CONV:
        n_out, bias, ts, te, act = plan[b + 3], plan[b + 4], plan[b + 5], plan[b + 6], plan[b + 7]
        for o in range(n_out):
            bo = wts[bias + o]
            yr = Y[o]
            for j in range(ln):
                yr[j] = bo
        for k in range(te - ts):
            tb = t0 + (ts + k) * _TPW
            ioff, n_in, w = plan[tb + 2], plan[tb + 3], plan[tb + 4]
            X, sh = _map32(buf, src[k])
            _gemm32(Y, X, ioff, sh, wts[w:w + n_in * n_out].reshape((n_in, n_out)), ln)
        _act32(Y, n_out, ln, act)
    elif kind == _POOL:
        A, sa = _map32(buf, src[0])
        B, sb = _map32(buf, src[1])
        for o in range(plan[b + 3]):
            ar, br, yr = A[o, sa:sa + ln], B[o, sb:sb + ln], Y[o]
            for j in range(ln):
                yr[j] = max(ar[j], br[j])
    elif kind == _CAT:
        ts, te, act = plan[b + 5], plan[b + 6], plan[b + 7]
        o = 0
        for k in range(te - ts):
            tb = t0 + (ts + k) * _TPW
            X, sh = _map32(buf, src[k])
            for i in range(plan[tb + 3]):
                xr, yr = X[plan[tb + 2] + i, sh:sh + ln], Y[o]
                for j in range(ln):
                    yr[j] = xr[j]
                o += 1
        _act32(Y, o, ln, act)
    else:  # _ATTN, sample by sample on gathered tokens (float64 inside, as `_attention`)
        nj, nf, w, act = plan[b + 3], plan[b + 4], plan[b + 7], plan[b + 8]
        X, sh = _map32(buf, src[0])
        tok, y = np.empty(nj * nf), np.empty(nj * nf)
        w64 = wts[w:w + 4 * nf * (nf + 1)].astype(np.float64)
        for j in range(ln):
            for i in range(nj * nf):
                tok[i] = X[i, sh + j]
            _attention(w64, tok, y, nj, nf, act)
            for i in range(nj * nf):
                Y[i, j] = y[i]


def _op_inputs(plan: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inputs of every op, in `_op32`'s order: ``ins[at[q]:at[q + 1]]`` holds op q's (class, absolute lag);
    ``first[q]`` is 1 for an op of the first layer (every input of it is an input row)."""
    t0, o0 = int(plan[_H_TAPS]), int(plan[_H_OPS])
    rows, at = [], [0]
    for q in range(int(plan[_H_NOPS])):
        b = o0 + q * _OPW
        kind = int(plan[b])
        if kind == _POOL:
            rows += [[plan[b + 4], plan[b + 5]], [plan[b + 6], plan[b + 7]]]
        elif kind == _ATTN:
            rows.append([plan[b + 5], plan[b + 6]])
        else:
            rows += [[plan[t0 + tp * _TPW], plan[t0 + tp * _TPW + 1]] for tp in range(plan[b + 5], plan[b + 6])]
        at.append(len(rows))
    ins = np.array(rows, np.int64).reshape(-1, 2)
    first = np.array([int(not ins[a:b, 0].any()) for a, b in itertools.pairwise(at)], np.int64)
    return ins, np.array(at, np.int64), first


@njit(cache=True, nogil=True, fastmath=_MATH32, error_model="numpy")
def _batch32(wts32, wts, plan, ins, ins_at, first, feats, out, chunk, c_lo, c_hi):
    """Float32 probabilities of the rows of chunks ``c_lo .. c_hi - 1`` (of ``chunk`` rows each) of ``feats``
    (N, n_in) (normalised, float64), edge-padded with the first row, into ``out``.

    `_batch`'s layout and order (each class's values at every anchor the chunk needs, channel by channel), in
    float32 (``wts32``) but for the first layer (``first``), which reads the rows in float64 (``wts``) and is
    rounded to float32 after its activation. Each value is formed by the same operations in the same order
    whatever the chunk, so a sample's probability does not depend on where its chunk starts, on the
    recording's length or on the thread. ``ins``, ``ins_at``, ``first``: `_op_inputs`. The two logits are
    read in float64 for the softmax.
    """
    n = feats.shape[0]
    ncls, c0, l0, o0 = plan[_H_NCLS], plan[_H_CLS], plan[_H_LAGS], plan[_H_OPS]
    base = np.empty(ncls, np.int64)
    stride = np.empty(ncls, np.int64)
    total = 0
    for c in range(ncls):
        stride[c] = chunk + plan[l0 + 2 * c + 1] - plan[l0 + 2 * c]
        base[c] = total
        total += plan[c0 + 2 * c + 1] * stride[c]
    buf = np.empty(total, np.float32)
    w0 = plan[c0 + 1]
    buf64 = np.empty(total)  # float64 maps of the input and the first layer, at their places in `buf`'s layout
    src = np.empty((np.max(ins_at[1:] - ins_at[:-1]), 4), np.int64)
    for ch in range(c_lo, c_hi):
        r0 = ch * chunk
        m = min(n, r0 + chunk) - r0
        a0 = r0 - plan[l0 + 1]
        X = buf[base[0]:base[0] + w0 * stride[0]].reshape((w0, stride[0]))
        X64 = buf64[base[0]:base[0] + w0 * stride[0]].reshape((w0, stride[0]))
        for j in range(m + plan[l0 + 1] - plan[l0]):
            row = feats[max(0, a0 + j)]
            for i in range(w0):
                X64[i, j] = row[i]
                X[i, j] = row[i]
        for q in range(plan[_H_NOPS]):
            b = o0 + q * _OPW
            oc, lag = plan[b + 1], plan[b + 2]
            hi = plan[l0 + 2 * oc + 1]
            for k in range(ins_at[q + 1] - ins_at[q]):
                ic, il = ins[ins_at[q] + k, 0], ins[ins_at[q] + k, 1]
                src[k, 0], src[k, 1], src[k, 2] = base[ic], plan[c0 + 2 * ic + 1], stride[ic]
                src[k, 3] = plan[l0 + 2 * ic + 1] - hi + lag - il  # the input's column of j = 0
            width = plan[c0 + 2 * oc + 1]
            Y = buf[base[oc]:base[oc] + width * stride[oc]].reshape((width, stride[oc]))
            ln = m + hi - lag
            if first[q]:
                Y64 = buf64[base[oc]:base[oc] + width * stride[oc]].reshape((width, stride[oc]))
                _op32(wts, plan, b, buf64, Y64, src, ln)
                _round_into(Y, Y64, width, ln)
            else:
                _op32(wts32, plan, b, buf, Y, src, ln)
        oc = plan[_H_OUT]
        L = buf[base[oc]:base[oc] + 2 * stride[oc]].reshape((2, stride[oc]))
        for j in range(m):
            _softmax_into(out, r0 + j, L[0, j], L[1, j])


@njit(cache=True, inline="always")
def _round_into(Y, Y64, width, ln):
    """``Y[:width, :ln] = Y64[:width, :ln]`` rounded to float32."""
    for o in range(width):
        yr, xr = Y[o], Y64[o]
        for j in range(ln):
            yr[j] = xr[j]


@njit(cache=True, inline="always")
def _softmax_into(out, k, a, b):
    """``out[k]``: the softmax's second component of the logits ``a``, ``b`` (float64, as `_probability`)."""
    l0_, l1_ = np.float64(a), np.float64(b)
    top = max(l0_, l1_)
    e0, e1 = math.exp(l0_ - top), math.exp(l1_ - top)
    out[k] = e1 / (e0 + e1)


@njit(cache=True, nogil=True, fastmath=_MATH32, error_model="numpy")
def _windows32(wts32, wts, plan, prog, psrc, slots, points, windows, out, chunk, c_lo, c_hi):
    """Float32 probabilities of ready-made windows (B, n_in, T) (normalised, float64), chunks ``c_lo .. c_hi -
    1`` of ``chunk`` windows, into ``out``.

    The values a window needs, (class, lag) by (class, lag) (`_window_program`), each over a chunk of windows:
    ``slots[s] = (row, width)`` places value s in the buffer (``width`` rows of ``chunk`` from row ``row``),
    ``points[s]`` is the window point of an input value (-1 for the others); ``prog`` lists, in order, the op
    (its offset in ``plan``), the output slot, the first of its input slots in ``psrc``, their number and
    whether the op is of the first layer (float64, as in `_batch32`). `_op32` evaluates each, so a window's
    probability equals `_batch32`'s at the sample it ends at, bit for bit.
    """
    n = windows.shape[0]
    total = 0
    for s in range(slots.shape[0]):
        total = max(total, (slots[s, 0] + slots[s, 1]) * chunk)
    buf = np.empty(total, np.float32)
    buf64 = np.empty(total)
    src = np.empty((max(1, np.max(prog[:, 3])), 4), np.int64)
    last = slots.shape[0] - 1  # the output's slot
    for ch in range(c_lo, c_hi):
        r0 = ch * chunk
        m = min(n, r0 + chunk) - r0
        for s in range(slots.shape[0]):
            t = points[s]
            if t < 0:
                continue
            X = buf[slots[s, 0] * chunk:(slots[s, 0] + slots[s, 1]) * chunk].reshape((slots[s, 1], chunk))
            X64 = buf64[slots[s, 0] * chunk:(slots[s, 0] + slots[s, 1]) * chunk].reshape((slots[s, 1], chunk))
            for j in range(m):
                for i in range(slots[s, 1]):
                    X64[i, j] = windows[r0 + j, i, t]
                    X[i, j] = windows[r0 + j, i, t]
        for r in range(prog.shape[0]):
            b, ys, k0 = prog[r, 0], prog[r, 1], prog[r, 2]
            for k in range(prog[r, 3]):
                s = psrc[k0 + k]
                src[k, 0], src[k, 1], src[k, 2], src[k, 3] = slots[s, 0] * chunk, slots[s, 1], chunk, 0
            y0, y1 = slots[ys, 0] * chunk, (slots[ys, 0] + slots[ys, 1]) * chunk
            Y = buf[y0:y1].reshape((slots[ys, 1], chunk))
            if prog[r, 4]:
                Y64 = buf64[y0:y1].reshape((slots[ys, 1], chunk))
                _op32(wts, plan, b, buf64, Y64, src, m)
                _round_into(Y, Y64, slots[ys, 1], m)
            else:
                _op32(wts32, plan, b, buf, Y, src, m)
        L = buf[slots[last, 0] * chunk:(slots[last, 0] + 2) * chunk].reshape((2, chunk))
        for j in range(m):
            _softmax_into(out, r0 + j, L[0, j], L[1, j])


def _window_program(plan: np.ndarray, n_points: int, spacing: int) -> tuple[np.ndarray, ...]:
    """The (class, lag) values one window needs and their order, for `_windows32`.

    From the output (lag 0) down: an op computing class c at its smallest lag ``L0`` reads input ``(ic, l)``;
    at lag ``L`` it reads ``(ic, l + L - L0)``. Inputs (class 0) at lag ``(T - 1 - t) s`` are window point t.
    """
    c0, o0 = int(plan[_H_CLS]), int(plan[_H_OPS])
    nops = int(plan[_H_NOPS])
    ins, ins_at, first = _op_inputs(plan)
    op_of = {int(plan[o0 + q * _OPW + 1]): q for q in range(nops)}
    need: dict[int, set[int]] = {int(plan[_H_OUT]): {0}}
    for q in reversed(range(nops)):  # ops are in topological order
        b = o0 + q * _OPW
        oc, lag0 = int(plan[b + 1]), int(plan[b + 2])
        for lag in need.get(oc, ()):
            for ic, il in ins[ins_at[q]:ins_at[q + 1]]:
                need.setdefault(int(ic), set()).add(int(il) + lag - lag0)
    slot: dict[tuple[int, int], int] = {}
    rows, points, prog, psrc = [], [], [], []
    at = 0
    order = [0] + [int(plan[o0 + q * _OPW + 1]) for q in range(nops)]
    for c in order:
        width = int(plan[c0 + 2 * c + 1])
        for lag in sorted(need.get(c, ())):
            if c == 0:
                if lag % spacing or not 0 <= lag // spacing < n_points:
                    raise ConfigError(f"an input at lag {lag} is not a window point")  # cannot happen
                points.append(n_points - 1 - lag // spacing)
            else:
                q = op_of[c]
                b = o0 + q * _OPW
                k0 = len(psrc)
                for ic, il in ins[ins_at[q]:ins_at[q + 1]]:
                    psrc.append(slot[(int(ic), int(il) + lag - int(plan[b + 2]))])
                prog.append([b, len(rows), k0, len(psrc) - k0, first[q]])
                points.append(-1)
            slot[(c, lag)] = len(rows)
            rows.append([at, width])
            at += width
    out = slot[(int(plan[_H_OUT]), 0)]
    if out != len(rows) - 1:
        raise ConfigError("the output is not the last value")  # cannot happen: the output is the last class
    return (np.array(prog, np.int64).reshape(-1, 5), np.array(psrc, np.int64), np.array(rows, np.int64),
            np.array(points, np.int64))


def _in_threads(kernel: Any, args: tuple, n_chunks: int, threads: int) -> None:
    """Run ``kernel(*args, c_lo, c_hi)`` over chunks ``0 .. n_chunks - 1`` split into ``threads`` contiguous
    ranges, each in its own new thread (the calling thread runs the first).

    The chunks are fixed (`_CHUNK32`), so the result does not depend on ``threads``. New threads inherit the
    caller's floating-point mode (denormals flushed or kept), so every chunk is computed under one mode.
    """
    threads = max(1, min(int(threads), n_chunks // 4))  # at least four chunks per thread
    if threads == 1:
        kernel(*args, 0, n_chunks)
        return
    cuts = [n_chunks * i // threads for i in range(threads + 1)]
    errors: list[Exception] = []

    def work(lo: int, hi: int) -> None:
        try:
            kernel(*args, lo, hi)
        except Exception as exc:  # noqa: BLE001 - re-raised in the caller
            errors.append(exc)

    pool = [threading.Thread(target=work, args=(cuts[i], cuts[i + 1])) for i in range(1, threads)]
    for t in pool:
        t.start()
    work(cuts[0], cuts[1])
    for t in pool:
        t.join()
    if errors:
        raise errors[0]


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
                clip: bool) -> IncrementalNetwork:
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
        cls_rows, lag_rows, n_st = [], [], 2  # a stream's state opens with [step index, started]
        for c in live:
            cls_rows += [n_st, self.widths[c]]
            lag_rows += [min(lagsets[c]), max(lagsets[c])]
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
        header[_H_NCLS] = len(live)
        header[_H_LAGS] = header[_H_CLS] + len(cls_rows)
        flat = header + [v for op in ops for v in op] + [v for t in taps for v in t] + cls_rows + lag_rows
        plan = np.array(flat, dtype=np.int64)
        wts = np.concatenate(self.chunks) if self.chunks else np.zeros(0)
        counts = {"classes": len(live) - 1, "ops": len(ops), "state_floats": n_st}
        return IncrementalNetwork(wts, plan, self.span, counts, n_points=self.T, spacing=self.s)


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

    Parameters
    ----------
    wts : ndarray
        The network's weights, flat.
    plan : ndarray
        The compiled program of operations over ``wts``.
    span : int
        Samples of one window.
    counts : dict
        Sizes of the compiled network (below).

    Attributes
    ----------
    span : int
        Samples of one window (``(n_points - 1) spacing + 1``): the length of every ring.
    counts : dict
        ``classes`` (distinct values computed per step), ``ops`` and ``state_floats`` (the rings' size).
    """

    def __init__(self, wts: np.ndarray, plan: np.ndarray, span: int, counts: dict[str, int],
                 n_points: int | None = None, spacing: int | None = None) -> None:
        self.wts, self.plan, self.span, self.counts = wts, plan, int(span), dict(counts)
        self.n_joints = int(plan[_H_NJ])
        self.n_channels = int(plan[_H_NC])
        self.n_points = None if n_points is None else int(n_points)
        self.spacing = None if spacing is None else int(spacing)
        self._wts32 = self._ins = self._window_prog = None

    def _features(self, feats: np.ndarray) -> np.ndarray:
        f = np.ascontiguousarray(np.asarray(feats, dtype=np.float64).reshape(len(feats), -1))
        if f.shape[1] != self.n_joints * self.n_channels:
            raise DimensionError(f"feats: expected {self.n_joints * self.n_channels} values per sample "
                                 f"({self.n_joints} joints x {self.n_channels} channels), got {f.shape[1]}")
        return f

    def _float32(self) -> tuple[np.ndarray, ...]:
        """The weights in float32 and the ops' inputs (`_op_inputs`), made on first use."""
        if self._wts32 is None:
            self._ins = _op_inputs(self.plan)
            self._wts32 = self.wts.astype(np.float32)
        return (self._wts32, *self._ins)

    def probability_batch(self, feats: np.ndarray) -> np.ndarray:
        """Collision probability of every sample of a recording's normalised features: the exact float64 form.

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
        f = self._features(feats)
        out = np.empty(f.shape[0])
        if f.shape[0]:
            _batch(self.wts, self.plan, f, out, _CHUNK)
        return out

    def probability_batch32(self, feats: np.ndarray, threads: int = 1) -> np.ndarray:
        """`probability_batch` in float32 (module docstring, "The float32 batch form"): 7-8x faster.

        Parameters
        ----------
        feats : ndarray, shape (N, n_joints, n_channels) or (N, n_joints * n_channels)
            Normalised features, in sample order (float64; cast to float32 inside).
        threads : int
            Threads to split the recording's chunks over; the result does not depend on it.

        Returns
        -------
        ndarray, shape (N,), float64
            The probabilities of the float32 network: within float32 rounding of `probability_batch`'s,
            and a function of the window ending at each sample only (not of the recording's length,
            of where a chunk starts, or of ``threads``).
        """
        f = self._features(feats)
        out = np.empty(f.shape[0])
        if f.shape[0]:
            wts32, ins, at, first = self._float32()
            n_chunks = -(-f.shape[0] // _CHUNK32)
            _in_threads(_batch32, (wts32, self.wts, self.plan, ins, at, first, f, out, _CHUNK32), n_chunks,
                        threads)
        return out

    def probability_at(self, feats: np.ndarray, index: np.ndarray) -> np.ndarray:
        """The exact float64 probabilities of the samples ``index`` of a recording: ``probability_batch(feats)
        [index]``, bit for bit, computed on the windows of those samples only.

        A sample's value depends on its window only (``span`` rows), and is formed by the same operations
        wherever the batch form starts, so each group of samples less than ``span`` apart is evaluated on its
        rows from ``span - 1`` before its first (from row 0, edge padding included, near the start).

        Parameters
        ----------
        feats : ndarray, shape (N, n_joints, n_channels) or (N, n_joints * n_channels)
            Normalised features.
        index : array of int
            Sample indices in ``[0, N)``, any order.

        Returns
        -------
        ndarray, shape (len(index),), float64

        Raises
        ------
        DimensionError
            An index outside the recording.
        """
        f = self._features(feats)
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        out = np.empty(idx.size)
        if idx.size == 0:
            return out
        if idx.min() < 0 or idx.max() >= f.shape[0]:
            raise DimensionError(f"index: expected samples in [0, {f.shape[0]}), got {int(idx.min())} to "
                                 f"{int(idx.max())}")
        order = np.argsort(idx, kind="stable")
        srt = idx[order]
        cuts = np.flatnonzero(np.diff(srt) >= self.span) + 1
        vals = np.empty(idx.size)
        for g0, g1 in zip(np.r_[0, cuts], np.r_[cuts, srt.size]):
            a, b = int(srt[g0]), int(srt[g1 - 1])
            s0 = max(0, a - self.span + 1)
            seg = np.empty(b + 1 - s0)
            _batch(self.wts, self.plan, f[s0:b + 1], seg, _CHUNK)
            vals[g0:g1] = seg[srt[g0:g1] - s0]
        out[order] = vals
        return out

    def window_probability32(self, windows: np.ndarray, threads: int = 1) -> np.ndarray:
        """Float32 probabilities of ready-made normalised windows, each evaluated on its own points.

        Parameters
        ----------
        windows : ndarray, shape (B, n_joints * n_channels, n_points)
            Normalised windows, laid out as `learned.windows.make_windows` builds them (read in float64: the
            first layer is computed in float64, as in `probability_batch32`).
        threads : int
            Threads to split the windows' chunks over; the result does not depend on it.

        Returns
        -------
        ndarray, shape (B,), float64
            Equal bit for bit to `probability_batch32` at the samples the windows end at (the same
            operations on the same values), when the windows are a recording's features' in float64.

        Raises
        ------
        ConfigError
            A network compiled without its window geometry (``n_points``, ``spacing``).
        DimensionError
            Windows of another shape.
        """
        if self.n_points is None or self.spacing is None:
            raise ConfigError("this network was compiled without its window geometry (n_points, spacing)")
        w = np.ascontiguousarray(windows, dtype=np.float64)
        exp = (self.n_joints * self.n_channels, self.n_points)
        if w.ndim != 3 or w.shape[1:] != exp:
            raise DimensionError(f"windows: expected shape (B, {exp[0]}, {exp[1]}), got {w.shape}")
        if self._window_prog is None:
            self._window_prog = _window_program(self.plan, self.n_points, self.spacing)
        out = np.empty(w.shape[0])
        if w.shape[0]:
            wts32 = self._float32()[0]
            n_chunks = -(-w.shape[0] // _WCHUNK32)
            _in_threads(_windows32, (wts32, self.wts, self.plan, *self._window_prog, w, out, _WCHUNK32), n_chunks,
                        threads)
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
