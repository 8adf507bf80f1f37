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
reads), a fixed number of CPU threads and denormal floats flushed to zero
(``torch.set_flush_denormal(True)``: no slow path when activations or
gradients decay), all restored afterwards, so the same seed and thread count
give bit-identical weights on the same machine.

Threads
-------
``threads=None`` means `default_threads`: half of the CPUs this process may
run on, at least 1 and at most 4. The networks are small (a batch of 1000
windows is a few MFLOP per layer), so more threads gain little, while threads
that share cores (hyper-threads, other processes) make torch's OpenMP threads
wait for one another: on a shared 2-core machine, one thread trained MAD-CNN
many times faster than two. A different thread count rounds some reductions
differently, so the thread count is part of what makes a fit reproducible.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vsadyn.detector_io import read_torch_file
from vsadyn.errors import CheckpointError, ConfigError, DimensionError, NonFiniteError

__all__ = ["default_threads", "torch_threads", "flushed_denormals", "seeded_model", "train_model", "read_envelope",
           "renamed_settings", "ADAM_EPS", "MAX_DEFAULT_THREADS"]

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
    torch.use_deterministic_algorithms(True)
    det.fill_uninitialized_memory = False
    try:
        yield
    finally:
        det.fill_uninitialized_memory = old_fill
        torch.use_deterministic_algorithms(old)


def seeded_model(factory: Callable[[], nn.Module], seed: int) -> nn.Module:
    """Call ``factory()`` with torch's global generator seeded by ``seed``, leaving the global state unchanged."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return factory()


def _l2_penalty(params: list[torch.Tensor]) -> torch.Tensor:
    foreach_norm = getattr(torch, "_foreach_norm", None)
    if foreach_norm is not None:
        return torch.stack(foreach_norm(params)).sum()
    return torch.stack([torch.linalg.vector_norm(p) for p in params]).sum()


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
    opt = torch.optim.Adam(params, lr=lr, betas=(0.9, 0.999), eps=ADAM_EPS, fused=True)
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
                loss = F.cross_entropy(model(Xe[a:a + bs]), ye[a:a + bs]) + l2 * _l2_penalty(params)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                losses[b] = loss.detach()
            total = 0.0
            for v, size in zip(losses.tolist(), sizes):
                total += v * size
            history.append(total / n)
            bar.set_postfix(loss=f"{history[-1]:.4f}")
        model.eval()
    return history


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
