"""Study cells and where they run: in this process, in local processes, or on Ray.

A study is a grid of independent, deterministic **cells** (a seed and a
method of `studies.compare`, say). A cell is a module-level function and its
plain, picklable arguments; its result depends on those only, never on where
or in what order it ran. `run_cells` runs a list of cells and returns their
results in the list's order:

- ``backend="local", workers=1``: one after the other, in this process;
- ``backend="local", workers=N``: ``N`` processes of this machine
  (`concurrent.futures.ProcessPoolExecutor`, started with ``spawn``);
- ``backend="ray"``: tasks on Ray (``pip install 'vsa-collision[cluster]'``):
  a local Ray started for the run (``workers`` CPUs) or an existing cluster
  (``address``, e.g. ``"auto"`` or ``"ray://head:10001"``), which is left running.

What makes the results the same everywhere:

- every cell runs with the same number of threads, ``threads`` (the numerical
  libraries' thread pools through ``threadpoolctl``, and torch's), whatever
  the number of workers: a reduction split over another number of threads
  rounds differently;
- torch flushes denormal floats to zero in every cell
  (``torch.set_flush_denormal(True)``): the same results as long as the CPU
  supports it, and no slow path when a network's activations decay;
- cells read their data from files named by a content hash (the study's
  ``--data`` / ``--cache`` folder), which on a cluster must be a path every
  node sees.

Large inputs are passed as file paths, not values, so nothing big travels
through pickles or Ray's object store.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any, Callable, Iterator, Sequence

from tqdm.auto import tqdm

from vsadyn import ConfigError

__all__ = ["BACKENDS", "add_backend_options", "check_backend_args", "backend_options", "run_cells", "cell_threads"]

#: where cells may run
BACKENDS = ("local", "ray")


def add_backend_options(p: Any) -> None:
    """``--backend``, ``--workers``, ``--address``, ``--threads`` of every study that runs cells."""
    g = p.add_argument_group("where the cells run")
    g.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: this machine's processes; ray: a Ray cluster (pip install '.[cluster]')")
    g.add_argument("--workers", type=int, default=1,
                   help="cells run at once (local: 1 runs them in this process; ray: CPUs of a local Ray)")
    g.add_argument("--address", default=None,
                   help="with --backend ray: an existing cluster ('auto', 'ray://HOST:10001'); none starts a local Ray")
    g.add_argument("--threads", type=int, default=1,
                   help="threads of each cell (torch, BLAS); results depend on it, never on --workers or --backend")


def check_backend_args(p: Any, a: Any) -> None:
    """One-line errors for the options of `add_backend_options`."""
    if a.workers < 1:
        p.error(f"--workers: expected a positive number of workers, got {a.workers}")
    if a.threads < 1:
        p.error(f"--threads: expected a positive number of threads, got {a.threads}")
    if a.address is not None and a.backend != "ray":
        p.error("--address: only with --backend ray")


def backend_options(a: Any) -> dict[str, Any]:
    """The keyword arguments of `run_cells` from parsed options."""
    return {"backend": a.backend, "workers": a.workers, "address": a.address, "threads": a.threads}


@contextlib.contextmanager
def cell_threads(threads: int) -> Iterator[None]:
    """Run the block with ``threads`` threads (torch and the BLAS/OpenMP pools) and denormal floats flushed to
    zero; restores torch's threads and the floating-point mode found on entry afterwards (`learned.training`'s
    `torch_threads` and `flushed_denormals`: one home for both)."""
    from threadpoolctl import threadpool_limits

    from learned.training import flushed_denormals, torch_threads

    with torch_threads(int(threads)), flushed_denormals(), threadpool_limits(limits=int(threads)):
        yield


def _call(fn: Callable[..., Any], args: tuple, threads: int) -> Any:
    """Run one cell with ``threads`` threads everywhere."""
    with cell_threads(threads):
        return fn(*args)


def _importable(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` from its module's import name when it was defined in a script run as ``python -m module``
    (``__main__``, which other processes cannot import by that name)."""
    if getattr(fn, "__module__", None) != "__main__":
        return fn
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    if spec is None or not spec.name:
        raise ConfigError(f"{getattr(fn, '__name__', fn)!r}: a cell function must live in an importable module")
    return getattr(importlib.import_module(spec.name), fn.__name__)


def _local_pool(fn: Callable[..., Any], cells: Sequence[tuple], workers: int, threads: int, bar: Any) -> list[Any]:
    results: list[Any] = [None] * len(cells)
    # the workers' thread pools start at the cell's size (the environment is read when they import numpy)
    env = {k: str(threads) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            pending = {pool.submit(_call, fn, args, threads): i for i, args in enumerate(cells)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    results[pending.pop(f)] = f.result()
                    bar.update(1)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return results


def _ray(fn: Callable[..., Any], cells: Sequence[tuple], workers: int, address: str | None, threads: int,
         bar: Any) -> list[Any]:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--backend ray needs Ray: pip install 'vsa-collision[cluster]'") from exc
    started = not ray.is_initialized()
    if started:
        env = {k: str(threads) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "runtime_env": {"env_vars": env}}
        if address is None:
            kw["num_cpus"] = int(workers) * int(threads)
        else:
            kw["address"] = address
        ray.init(**kw)
    try:
        task = ray.remote(num_cpus=int(threads))(_call)
        refs = [task.remote(fn, args, threads) for args in cells]
        index = {r: i for i, r in enumerate(refs)}
        results: list[Any] = [None] * len(cells)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                results[index[r]] = ray.get(r)
                bar.update(1)
        return results
    finally:
        if started:
            ray.shutdown()


def run_cells(fn: Callable[..., Any], cells: Sequence[tuple], *, backend: str = "local", workers: int = 1,
              address: str | None = None, threads: int = 1, progress: bool = True, desc: str = "cells") -> list[Any]:
    """``[fn(*args) for args in cells]``, run where ``backend`` says, in the order of ``cells``.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled by name for the other processes).
    cells : sequence of tuple
        Each cell's positional arguments (picklable plain values and paths).
    backend : {"local", "ray"}
    workers : int
        Cells at once: ``1`` (local) runs them in this process.
    address : str, optional
        An existing Ray cluster (``backend="ray"``); none starts a local one.
    threads : int
        Threads of every cell (see the module docstring).
    progress : bool
        A progress bar over the cells.
    desc : str
        The bar's label.

    Returns
    -------
    list
        The cells' results, in the order of ``cells``.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend: expected one of {list(BACKENDS)}, got {backend!r}")
    for name, v in (("workers", workers), ("threads", threads)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"{name}: expected a positive integer, got {v!r}")
    cells = [tuple(c) for c in cells]
    fn = _importable(fn)
    with tqdm(total=len(cells), desc=desc, disable=not progress, unit="cell") as bar:
        if backend == "ray":
            return _ray(fn, cells, workers, address, threads, bar)
        if workers == 1 or len(cells) <= 1:
            out = []
            for args in cells:
                out.append(_call(fn, args, threads))
                bar.update(1)
            return out
        return _local_pool(fn, cells, min(workers, len(cells)), threads, bar)
