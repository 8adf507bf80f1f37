"""Training's fast path: the same numbers as the plain published loop, determinism, and its FLOP count."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from learned.models import build_model
from learned.training import (
    ADAM_EPS,
    _FusedAdam,
    _deterministic,
    _l2_penalty,
    _with_penalty_grads,
    epoch_flops,
    flushed_denormals,
    matmul_gflops,
    seeded_model,
    step_flops,
    step_gemm_gflops,
    torch_threads,
    train_model,
)


def _bits(t: torch.Tensor) -> torch.Tensor:
    """A float32 tensor's bit patterns (so that -0.0 and 0.0 differ); any other tensor as it is."""
    t = t.detach().contiguous()
    return t.view(torch.int32) if t.dtype == torch.float32 and t.ndim else t


def _same_bits(a, b) -> bool:
    return all(torch.equal(_bits(u), _bits(v)) for u, v in zip(a, b))


def _data(n: int = 530, seed: int = 3, channels: int = 4):
    rng = np.random.default_rng(seed)
    return rng.random((n, channels, 11), dtype=np.float32), rng.integers(0, 2, n)


# --------------------------------------------------------- the same numbers


@pytest.mark.parametrize("l2", [1e-3, 0.0, 0.37])
def test_penalty_gradients_equal_autograds_bit_for_bit(l2):
    g = torch.Generator().manual_seed(0)
    params = [torch.randn(s, generator=g, requires_grad=True) for s in [(16, 2, 3), (16,), (64, 64), (2, 64)]]
    params += [torch.zeros(16, requires_grad=True), torch.tensor([0.0, -0.0], requires_grad=True)]
    loss_grads = [torch.randn(p.shape, generator=g) for p in params]
    ce = sum((p * w).sum() for p, w in zip(params, loss_grads))  # d ce / d p = w
    ref = torch.autograd.grad(ce + l2 * _l2_penalty(params), params)
    with torch.no_grad():
        pen, got = _with_penalty_grads(params, loss_grads, l2)
        assert torch.equal(pen, l2 * _l2_penalty(params))
    assert _same_bits(ref, got)
    # a parameter the loss does not reach gets the penalty's gradient alone
    with torch.no_grad():
        _, got = _with_penalty_grads(params, [None] + loss_grads[1:], l2)
    ce = sum((p * w).sum() for p, w in zip(params[1:], loss_grads[1:]))
    ref = torch.autograd.grad(ce + l2 * _l2_penalty(params), params)
    assert _same_bits(ref, got)


@pytest.mark.parametrize("fallback", [False, True])
def test_fused_adam_equals_torch_adam_bit_for_bit(fallback, monkeypatch):
    if fallback:  # a torch without the kernel: torch.optim.Adam does the step
        monkeypatch.setattr("learned.training._FUSED_ADAM", None)
    g = torch.Generator().manual_seed(1)
    a = [torch.randn(s, generator=g) for s in [(16, 2, 3), (16,), (64, 64)]]
    b = [t.clone() for t in a]
    ref = torch.optim.Adam([torch.nn.Parameter(t) for t in a], lr=1e-3, betas=(0.9, 0.999), eps=ADAM_EPS,
                           fused=True)
    ours = _FusedAdam(b, lr=1e-3, betas=(0.9, 0.999), eps=ADAM_EPS)
    assert (ours._opt is not None) == fallback
    with torch.no_grad():
        for _ in range(5):
            grads = [torch.randn(t.shape, generator=g) for t in a]
            for p, gr in zip(ref.param_groups[0]["params"], grads):
                p.grad = gr.clone()
            ref.step()
            ours.step(grads)
    assert _same_bits(ref.param_groups[0]["params"], b)


def _plain_loop(model, X, y, epochs, batch_size, lr, l2, seed):
    """The published loop as first written: torch.optim.Adam, the penalty in the graph, loss.backward()."""
    Xt, yt = torch.from_numpy(X), torch.from_numpy(y)
    gen = torch.Generator().manual_seed(seed)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=lr, betas=(0.9, 0.999), eps=ADAM_EPS, fused=True)
    history = []
    with _deterministic(), flushed_denormals():
        model.train()
        for _ in range(epochs):
            perm = torch.randperm(len(Xt), generator=gen)
            total = 0.0
            for i in range(0, len(Xt), batch_size):
                idx = perm[i:i + batch_size]
                loss = F.cross_entropy(model(Xt[idx]), yt[idx]) + l2 * _l2_penalty(params)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            history.append(total / len(Xt))
        model.eval()
    return history


@pytest.mark.parametrize("name", ["MAD-CNN", "M-CNN", "1D-CNN"])
def test_train_model_equals_the_plain_loop_bit_for_bit(name):
    X, y = _data()
    a = seeded_model(lambda: build_model(name), 4)
    b = seeded_model(lambda: build_model(name), 4)
    hist = train_model(a, X, y, epochs=2, batch_size=100, seed=9, threads=1)
    with torch_threads(1):
        ref = _plain_loop(b, X, y, 2, 100, 1e-3, 1e-3, 9)
    assert _same_bits(a.state_dict().values(), b.state_dict().values())
    assert hist == ref


def _branch_without_the_grad_layout(br, x):
    """`Branch.forward` without `_TimeMajorGrad` (what the flatten hands back goes to the max-pool as is)."""
    h = F.max_pool1d(br.act(br._bn(br.bn1, br.conv1(x))).transpose(1, 2), 2)
    h = F.max_pool1d(br.act(br._bn(br.bn2, br.conv2(h))).transpose(1, 2), 2)
    return br.act(br.fc(h.flatten(1)))


def test_the_time_major_gradient_changes_no_number():
    br = seeded_model(lambda: build_model("MAD-CNN"), 2).branches[0].train()
    x = torch.randn(300, 2, 11, generator=torch.Generator().manual_seed(5), requires_grad=True)
    w = torch.randn(300, 32, generator=torch.Generator().manual_seed(6))
    params = [x, *br.parameters()]
    with torch_threads(1):
        out = br(x)
        got = torch.autograd.grad((out * w).sum(), params)
        ref_out = _branch_without_the_grad_layout(br, x)
        ref = torch.autograd.grad((ref_out * w).sum(), params)
    assert torch.equal(out, ref_out) and _same_bits(got, ref)


# -------------------------------------------------------------- determinism


@pytest.mark.parametrize("threads", [1, 2])
def test_training_is_bit_reproducible_at_a_fixed_thread_count(threads):
    X, y = _data(400, seed=8)
    runs = []
    for _ in range(2):
        m = seeded_model(lambda: build_model("MAD-CNN"), 7)
        hist = train_model(m, X, y, epochs=2, batch_size=128, seed=7, threads=threads)
        runs.append((m.state_dict(), hist))
    (a, ha), (b, hb) = runs
    assert ha == hb
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_deterministic_mode_is_set_without_loading_the_compiler():
    code = ("import sys, torch\n"
            "from learned.training import _deterministic\n"
            "torch.use_deterministic_algorithms(False)\n"
            "was = 'torch._inductor' in sys.modules\n"
            "with _deterministic():\n"
            "    assert torch.are_deterministic_algorithms_enabled()\n"
            "    assert not torch.is_deterministic_algorithms_warn_only_enabled()\n"
            "assert not torch.are_deterministic_algorithms_enabled()\n"
            "print(was, 'torch._inductor' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[-1] == out[-2]  # imported now only if it was imported before
    with _deterministic():
        pass
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        with _deterministic():
            assert not torch.is_deterministic_algorithms_warn_only_enabled()
        assert torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()
    finally:
        torch.use_deterministic_algorithms(False)


# --------------------------------------------------------------- the FLOPs


def _gemm(m: int, k: int, n: int) -> int:
    return 2 * m * k * n


def _madcnn_step_flops_by_hand(B: int, nj: int, C: int, T: int, attention: bool, dilation: bool) -> int:
    """A MAD-CNN-family step from the layer shapes: forward, weight and input gradients (no input gradient of
    the first layer: the windows need none). Banded convolutions count their full (in*t, out*t) matrix, a
    pointwise one its (in, out) matrix per time point."""
    rows = B * nj  # the shared branch sees every joint's window as a row
    t1 = T // 2  # both convolutions keep the length
    t2 = t1 // 2
    conv1 = _gemm(rows, C * T, 16 * T)
    pointwise = dilation and 8 >= t1  # dilation 8 on t1 points: only the centre tap meets the window
    conv2 = _gemm(rows * t1, 16, 32) if pointwise else _gemm(rows, 16 * t1, 32 * t1)
    fc = _gemm(rows, 32 * t2, 32)
    width = 32 * nj
    head = 2 * _gemm(B, width, width) if attention else 0  # value and output projections (one token)
    out = _gemm(B, width, 2)
    forward = conv1 + conv2 + fc + head + out
    return forward + forward + (forward - conv1)


@pytest.mark.parametrize("name,nj,T,B", [("MAD-CNN", 2, 11, 1000), ("MAD-CNN", 1, 8, 7), ("M-CNN", 3, 11, 5)])
def test_step_flops_equal_a_hand_count(name, nj, T, B):
    spec = {"MAD-CNN": (True, True), "M-CNN": (False, False)}[name]
    net = build_model(name, n_joints=nj, n_channels=2, n_points=T)
    assert step_flops(net, B, (2 * nj, T)) == _madcnn_step_flops_by_hand(B, nj, 2, T, *spec)


def test_epoch_flops_of_the_paper_settings():
    net = build_model("MAD-CNN")
    per_step = _madcnn_step_flops_by_hand(1000, 2, 2, 11, True, True)
    assert per_step == 136_192_000
    assert epoch_flops(net, 239_800, 1000, (4, 11)) == 239 * per_step + _madcnn_step_flops_by_hand(800, 2, 2, 11,
                                                                                                  True, True)
    assert epoch_flops(net, 2000, 1000, (4, 11)) == 2 * per_step
    before = {k: v.clone() for k, v in net.state_dict().items()}
    step_flops(net, 10, (4, 11))  # counted on a copy: no BatchNorm statistics change
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())


def test_measured_rates_are_positive():
    assert matmul_gflops(1, size=256, reps=1) > 0
    assert step_gemm_gflops(build_model("MAD-CNN"), 50, (4, 11), threads=1, reps=1) > 0
