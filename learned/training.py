"""Training as published: Adam, batch 1000, 30 epochs, cross-entropy + L2 norm penalty.

The loss is ``cross_entropy(logits, y) + l2 * sum_p ||p||_2`` over all the
model's parameters (the sum of the parameters' L2 norms, not their squares, as
in the authors' code). Each epoch draws a permutation of the windows from a
seeded `torch.Generator`; the windows (one contiguous tensor, built once by the
caller) are gathered in that order into one contiguous copy per epoch, and the
mini-batches are consecutive slices of it (views: no per-batch indexing, and
the loss of each batch is kept as a tensor and read once per epoch). The
batches are the same windows in the same order as indexing the permutation
batch by batch. The model's initial weights come from the same seed
(`seeded_model`). Training runs with ``torch.use_deterministic_algorithms(True)``,
(without torch's filling of new tensors' memory, which no operator here
reads, and without importing torch's compiler for it), a fixed number of CPU
threads and denormal floats flushed to zero (``torch.set_flush_denormal(True)``:
no slow path when activations or gradients decay), all restored afterwards, so
the same seed and thread count give bit-identical weights on the same machine.

A step back-propagates the cross-entropy alone (`torch.autograd.grad`), adds the
penalty's gradient in closed form (`_with_penalty_grads`: the operations
autograd runs for it, batched) and takes the Adam step with the kernel of
``torch.optim.Adam(fused=True)`` called directly (`_FusedAdam`). The losses,
the weights and the optimiser's state are bit-identical to the plain loop
(``loss.backward()`` through the penalty, then ``torch.optim.Adam``; tested),
with less work per step and, in a fresh process, without the 1.5-2 s import of
``torch._dynamo`` that `torch.optim` and `torch.use_deterministic_algorithms`
trigger.

Threads
-------
``threads=None`` means `default_threads`: half of the CPUs this process may
run on, at least 1 and at most 4. The networks are small (a batch of 1000
windows is a few MFLOP per layer), so more threads gain little, while threads
that share cores (hyper-threads, other processes) make torch's OpenMP threads
wait for one another at every operator: on this project's 2-core machine with
other jobs running (load average 3 to 6), a paper-settings MAD-CNN step took
about 13 ms on one thread and 120-265 ms on two (torch's OpenMP spins while it
waits), still 26-29 ms on two with ``OMP_WAIT_POLICY=PASSIVE`` set before torch
is imported. A single training on an otherwise idle machine may ask for more
(``threads=``, ``--threads``). A different thread count rounds some reductions
differently, so the thread count is part of what makes a fit reproducible.

Cost
----
At the paper's settings (MAD-CNN, 2 joints x 2 channels x 11 points, batch
1000, 239 800 windows) a step runs 136.2 MFLOP of matrix products (50.6 forward,
85.6 backward; `step_flops`) and an epoch 32.66 GFLOP (`epoch_flops`). On one
thread of this project's 2-core machine a large float32 GEMM runs at about 80
GFLOP/s (`matmul_gflops`), a step's own small GEMMs replayed alone at about 45
(`step_gemm_gflops`), and the whole step at about 12 per second of CPU time:
most of a step is the element-wise, memory-bound work on the branches' feature
maps (BatchNorm, GELU, max-pool and their backward) and the per-operator cost
of about a hundred small operators. ``torch.compile`` of the step (inductor)
measured slower per step (14.5 against 13.1 ms) after 40-120 s of compiling.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vsadyn.detector_io import read_torch_file
from vsadyn.errors import CheckpointError, ConfigError, DimensionError, NonFiniteError

__all__ = ["default_threads", "torch_threads", "flushed_denormals", "seeded_model", "train_model", "read_envelope",
           "renamed_settings", "step_flops", "epoch_flops", "matmul_gflops", "step_gemm_gflops", "ADAM_EPS",
           "MAX_DEFAULT_THREADS"]

ADAM_EPS = 1e-7  # the paper's Adam epsilon (Keras default; PyTorch's is 1e-8)
#: the most threads `default_threads` chooses
MAX_DEFAULT_THREADS = 4


def _usable_cpus() -> int:
    """CPUs this process may run on (its affinity where the platform has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def default_threads() -> int:
    """CPU threads for torch when ``threads`` is None: half of the usable CPUs, in [1, `MAX_DEFAULT_THREADS`].

    See the module docstring: 1 on a 2-CPU machine, 2 on 4, 4 on 8 or more.
    """
    return max(1, min(MAX_DEFAULT_THREADS, _usable_cpus() // 2))


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads (``None``: `default_threads`), then restore."""
    old = torch.get_num_threads()
    torch.set_num_threads(int(n) if n else default_threads())
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _denormals_flushed() -> bool:
    """Whether torch's floating-point mode flushes denormals now (a float64 denormal times one gives zero)."""
    return (torch.tensor([1e-310], dtype=torch.float64) * 1.0).item() == 0.0


@contextlib.contextmanager
def flushed_denormals() -> Iterator[None]:
    """Run the block with denormal floats flushed to zero (``torch.set_flush_denormal(True)``), then restore
    the mode found on entry."""
    was = _denormals_flushed()
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(was)


@contextlib.contextmanager
def _deterministic() -> Iterator[None]:
    """Deterministic algorithms on, without filling every new tensor's memory with NaN first.

    With deterministic algorithms, torch by default also fills the memory of every ``torch.empty`` (the
    outputs of most operators) so that reading it uninitialised is reproducible; no operator of these
    networks reads it, and the filling was the costliest single operator of a training step. Both settings
    are restored afterwards.
    """
    import torch.utils.deterministic as det

    old, old_fill = torch.are_deterministic_algorithms_enabled(), det.fill_uninitialized_memory
    old_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    _set_deterministic(True, False)
    det.fill_uninitialized_memory = False
    try:
        yield
    finally:
        det.fill_uninitialized_memory = old_fill
        _set_deterministic(old, old_warn)


def _set_deterministic(mode: bool, warn_only: bool) -> None:
    """``torch.use_deterministic_algorithms(mode, warn_only=warn_only)`` without importing ``torch._inductor``.

    The public call also sets ``torch._inductor.config.deterministic``, importing the compiler stack (about
    2 s of a fresh process) for a flag only compiled code reads; eager operators read torch's own flag,
    which is all that is set here while the compiler is not loaded.
    """
    if "torch._inductor.config" in sys.modules or not hasattr(torch._C, "_set_deterministic_algorithms"):
        torch.use_deterministic_algorithms(mode, warn_only=warn_only)
    else:
        torch._C._set_deterministic_algorithms(mode, warn_only=warn_only)


def seeded_model(factory: Callable[[], nn.Module], seed: int) -> nn.Module:
    """Call ``factory()`` with torch's global generator seeded by ``seed``, leaving the global state unchanged."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return factory()


def _norms(params: list[torch.Tensor]) -> list[torch.Tensor]:
    foreach_norm = getattr(torch, "_foreach_norm", None)
    if foreach_norm is not None:
        return list(foreach_norm(params))
    return [torch.linalg.vector_norm(p) for p in params]


def _l2_penalty(params: list[torch.Tensor]) -> torch.Tensor:
    """``sum_p ||p||_2``, differentiable (the penalty as an autograd graph; see `_with_penalty_grads`)."""
    return torch.stack(_norms(params)).sum()


def _with_penalty_grads(params: list[torch.Tensor], grads: Sequence[torch.Tensor | None],
                        l2: float) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """``l2 * sum_p ||p||_2`` and the gradients ``grads`` (of the loss without it) with its gradient added.

    The same numbers, bit for bit, as back-propagating ``loss + l2 * _l2_penalty(params)`` (tested): autograd
    sends ``float32(l2)`` to each norm, whose backward is ``(p / ||p||) * float32(l2)`` (0 where the norm is
    0), and adds it to the loss's gradient of ``p`` (one sum of two terms, in either order the same). Done
    here, without the penalty in the graph, it costs a handful of batched (``_foreach``) operations instead of
    a few dozen autograd nodes per batch. Call under ``torch.no_grad()``.
    """
    # the layout `torch.optim` would see (autograd's AccumulateGrad gives .grad its parameter's layout)
    grads = [None if g is None else g.contiguous() if p.is_contiguous() else g for p, g in zip(params, grads)]
    norms = _norms(params)
    stacked = torch.stack(norms)
    penalty = stacked.sum() * l2
    unit = torch._foreach_div(params, norms)
    zero = (stacked == 0).nonzero().flatten().tolist()
    for i in zero:  # 0 / 0: autograd's norm backward gives 0 there
        unit[i].zero_()
    pen = torch._foreach_mul(unit, torch.ones((), dtype=stacked.dtype) * l2)
    if all(g is not None for g in grads):
        return penalty, list(torch._foreach_add(list(grads), pen))
    return penalty, [q if g is None else g + q for g, q in zip(grads, pen)]


#: the kernel of ``torch.optim.Adam(fused=True)`` on this torch (None: not there)
_FUSED_ADAM = getattr(torch, "_fused_adam_", None)


class _FusedAdam:
    """``torch.optim.Adam(params, lr, betas, eps, fused=True)`` without the `torch.optim.Optimizer` machinery.

    The same state (``step`` a float32 scalar tensor, ``exp_avg`` and ``exp_avg_sq`` zeros like each
    parameter) and the same kernel, ``torch._fused_adam_``, called as `torch.optim.Adam` calls it, so the
    same weights bit for bit (tested against `torch.optim.Adam`). It saves the optimiser's per-step Python
    work and, in a fresh process, the import of ``torch._dynamo`` (about 1.5 s) that `torch.optim` triggers.
    Where torch has no ``_fused_adam_``, `torch.optim.Adam` (fused) does the step.
    """

    def __init__(self, params: list[torch.Tensor], *, lr: float, betas: tuple[float, float], eps: float) -> None:
        self.params, self.lr, self.betas, self.eps = params, float(lr), betas, float(eps)
        self._kernel = _FUSED_ADAM
        self._opt = None
        if self._kernel is None:
            self._opt = torch.optim.Adam(params, lr=lr, betas=betas, eps=eps, fused=True)
            return
        self.exp_avg = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in params]
        self.exp_avg_sq = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in params]
        self.steps = [torch.zeros((), dtype=torch.float32, device=p.device) for p in params]

    def step(self, grads: Sequence[torch.Tensor]) -> None:
        """One Adam step of every parameter with its gradient in ``grads`` (same order)."""
        if self._opt is not None:
            for p, g in zip(self.params, grads):
                p.grad = g
            self._opt.step()
            for p in self.params:
                p.grad = None
            return
        torch._foreach_add_(self.steps, 1)
        self._kernel(self.params, list(grads), self.exp_avg, self.exp_avg_sq, [], self.steps, amsgrad=False,
                     lr=self.lr, beta1=self.betas[0], beta2=self.betas[1], weight_decay=0.0, eps=self.eps,
                     maximize=False, grad_scale=None, found_inf=None)


def train_model(model: nn.Module, X: np.ndarray | torch.Tensor, y: np.ndarray | torch.Tensor, *,
                epochs: int = 30, batch_size: int = 1000, lr: float = 1e-3, l2: float = 1e-3, seed: int = 0,
                threads: int | None = None, progress: bool = False, desc: str = "train") -> list[float]:
    """Train ``model`` in place on windows ``X`` with labels ``y``.

    Parameters
    ----------
    model : nn.Module
        Any architecture of `learned.models` (input (batch, channels, time)).
    X : array, shape (N, channels, time), float32
        Normalised windows.
    y : array, shape (N,), int
        0 = collision-free, 1 = collision.
    epochs, batch_size, lr, l2, seed : training settings (paper: 30, 1000, 1e-3, 1e-3).
    threads : int or None
        Torch CPU threads (None: `default_threads`).
    progress : bool
        Show a tqdm bar over the epochs.

    Returns
    -------
    list of float
        Mean training loss per epoch.
    """
    Xt = torch.as_tensor(X, dtype=torch.float32)
    yt = torch.as_tensor(y).long()
    if Xt.ndim != 3 or yt.shape != (Xt.shape[0],):
        raise DimensionError(f"X, y: expected shapes (N, channels, time) and (N,), got {tuple(Xt.shape)}, {tuple(yt.shape)}")
    if Xt.shape[0] == 0:
        raise DimensionError("X: expected at least one training window, got 0")
    if not torch.isfinite(Xt).all():
        raise NonFiniteError("X: expected finite windows, got NaN or infinite values")
    for name, v in (("epochs", epochs), ("batch_size", batch_size)):
        if int(v) != v or v < 1:
            raise ConfigError(f"{name}: expected a positive integer, got {v!r}")
    if not (lr > 0):
        raise ConfigError(f"lr: expected a positive learning rate, got {lr!r}")
    from tqdm.auto import tqdm

    n, bs = Xt.shape[0], int(batch_size)
    Xt = Xt.contiguous()
    gen = torch.Generator().manual_seed(int(seed))
    params = [p for p in model.parameters() if p.requires_grad]
    adam = _FusedAdam(params, lr=lr, betas=(0.9, 0.999), eps=ADAM_EPS)
    starts = range(0, n, bs)
    sizes = [min(bs, n - a) for a in starts]
    history: list[float] = []
    with torch_threads(threads), _deterministic(), flushed_denormals():
        model.train()
        losses = torch.empty(len(sizes))
        bar = tqdm(range(int(epochs)), desc=desc, disable=not progress, leave=False)
        for _ in bar:
            perm = torch.randperm(n, generator=gen)
            Xe, ye = Xt.index_select(0, perm), yt.index_select(0, perm)  # this epoch's order, contiguous
            for b, a in enumerate(starts):
                ce = F.cross_entropy(model(Xe[a:a + bs]), ye[a:a + bs])
                grads = torch.autograd.grad(ce, params, allow_unused=True)
                with torch.no_grad():
                    penalty, grads = _with_penalty_grads(params, grads, l2)
                    adam.step(grads)
                    torch.add(ce, penalty, out=losses[b])
            total = 0.0
            for v, size in zip(losses.tolist(), sizes):
                total += v * size
            history.append(total / n)
            bar.set_postfix(loss=f"{history[-1]:.4f}")
        model.eval()
    return history


#: the matrix products a training step runs (what `step_flops` counts and `step_gemm_gflops` times)
_GEMMS = ("aten.mm.default", "aten.addmm.default", "aten.bmm.default", "aten.baddbmm.default")


def _counted_step(model: nn.Module, batch: int, x_shape: tuple[int, int], mode: Any) -> None:
    """One training step's forward and backward (as `train_model` runs them) of a copy of ``model`` on random
    windows, inside the dispatch mode ``mode``."""
    import copy

    m = copy.deepcopy(model).train()
    params = [p for p in m.parameters() if p.requires_grad]
    g = torch.Generator().manual_seed(0)
    x = torch.rand((int(batch), *x_shape), generator=g)
    y = torch.randint(0, 2, (int(batch),), generator=g)
    with mode:
        torch.autograd.grad(F.cross_entropy(m(x), y), params, allow_unused=True)


def step_flops(model: nn.Module, batch: int, x_shape: tuple[int, int]) -> int:
    """Floating-point operations of one training step, forward and backward, on ``batch`` windows.

    Counted by `torch.utils.flop_counter.FlopCounterMode` on the step as `train_model` runs it: every
    matrix product (``2 m n k`` each; the banded convolutions' products with their zeros, as executed), not
    the element-wise work (BatchNorm, GELU, max-pool, the norm penalty, Adam), which is memory-bound.

    Parameters
    ----------
    model : nn.Module
        The network (copied; its weights and statistics are left alone).
    batch : int
        Windows in the batch.
    x_shape : (int, int)
        A window's (channels, time).

    Returns
    -------
    int
    """
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    _counted_step(model, batch, x_shape, counter)
    return int(counter.get_total_flops())


def epoch_flops(model: nn.Module, n_windows: int, batch_size: int, x_shape: tuple[int, int]) -> int:
    """`step_flops` summed over one epoch of ``n_windows`` windows in batches of ``batch_size`` (the last one
    possibly smaller).

    Parameters
    ----------
    model : nn.Module
        The network (copied).
    n_windows : int
        Training windows of the epoch.
    batch_size : int
        Windows per batch.
    x_shape : (int, int)
        A window's (channels, time).

    Returns
    -------
    int
    """
    full, rest = divmod(int(n_windows), int(batch_size))
    return full * step_flops(model, batch_size, x_shape) + (step_flops(model, rest, x_shape) if rest else 0)


def _best_time(fn: Callable[[], Any], reps: int) -> float:
    fn()
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def matmul_gflops(threads: int | None = None, size: int = 2048, reps: int = 3) -> float:
    """The machine's peak for training's kernel: GFLOP/s of a large float32 matrix product.

    The best of ``reps`` timed ``(size x size) @ (size x size)`` products (``2 size^3`` FLOPs) with
    ``threads`` torch threads (None: `default_threads`), the GEMM kernel every product of a training step
    runs, at a size where it reaches its best rate.

    Parameters
    ----------
    threads : int or None
        Torch threads.
    size : int
        Rows and columns of the matrices.
    reps : int
        Timed products (after one untimed).

    Returns
    -------
    float
    """
    with torch_threads(threads):
        g = torch.Generator().manual_seed(0)
        a, b = torch.rand(size, size, generator=g), torch.rand(size, size, generator=g)
        return 2.0 * size ** 3 / _best_time(lambda: torch.mm(a, b), reps) / 1e9


def step_gemm_gflops(model: nn.Module, batch: int, x_shape: tuple[int, int], threads: int | None = None,
                     reps: int = 20) -> float:
    """GFLOP/s of a training step's own matrix products alone: the same products (shapes, memory layouts)
    recorded from one step, replayed back to back with ``threads`` torch threads, best of ``reps``.

    Between `matmul_gflops` (the kernel at its best size) and the training's achieved rate: what these
    small products can reach, with no element-wise work or Python in between.

    Parameters
    ----------
    model : nn.Module
        The network (copied).
    batch : int
        Windows in the batch.
    x_shape : (int, int)
        A window's (channels, time).
    threads : int or None
        Torch threads of the replay (None: `default_threads`).
    reps : int
        Timed replays (after one untimed).

    Returns
    -------
    float
    """
    from torch.utils._python_dispatch import TorchDispatchMode

    calls: list[tuple[Any, tuple, dict]] = []

    class _Record(TorchDispatchMode):
        def __torch_dispatch__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
            if str(func) in _GEMMS:
                copy_ = [a.detach().clone() if isinstance(a, torch.Tensor) else a for a in args]
                calls.append((func, tuple(copy_), dict(kwargs or {})))
            return func(*args, **(kwargs or {}))

    _counted_step(model, batch, x_shape, _Record())
    flops = step_flops(model, batch, x_shape)

    def replay() -> None:
        for func, args, kwargs in calls:
            func(*args, **kwargs)

    with torch_threads(threads):
        return flops / _best_time(replay, reps) / 1e9


def read_envelope(path: "str | os.PathLike", fmt: str, version: int) -> dict:
    """A checkpoint's dict, read with ``torch.load(weights_only=True)``, of format ``fmt`` and ``version``.

    Raises `CheckpointError` for a missing, truncated, corrupted or unsafe file, another format or version.
    """
    path = Path(path)
    ck = read_torch_file(path)
    if not isinstance(ck, dict) or ck.get("format") != fmt:
        found = ck.get("format") if isinstance(ck, dict) else type(ck).__name__
        raise CheckpointError(f"{path}: expected a {fmt} checkpoint, got {found!r}")
    if ck.get("version") != version:
        raise CheckpointError(f"{path}: expected {fmt} version {version}, got {ck.get('version')!r}")
    return ck


def renamed_settings(settings: Any, renamed: Mapping[str, str], path: "str | os.PathLike") -> dict[str, Any]:
    """A copy of saved constructor settings with every renamed parameter under its current name.

    Parameters
    ----------
    settings : dict
        The settings as a file stores them (a checkpoint's ``config`` or ``params``).
    renamed : mapping of str to str
        Old parameter name -> current name (e.g. ``{"n_threads": "threads"}``).
    path : path-like
        The file, for messages.

    Raises
    ------
    CheckpointError
        ``settings`` is not a dict, or holds a parameter under both its old and its current name.
    """
    if not isinstance(settings, Mapping):
        raise CheckpointError(f"{path}: expected the saved settings as a dict, got {type(settings).__name__}")
    out = dict(settings)
    for old, new in renamed.items():
        if old in out:
            if new in out:
                raise CheckpointError(f"{path}: the saved settings hold both {old!r} (the old name) and {new!r}; "
                                      f"expected one of them")
            out[new] = out.pop(old)
    return out
