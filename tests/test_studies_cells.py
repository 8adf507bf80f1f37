"""Study cells: the same grid gives the same results in this process, in local processes and on Ray."""

from __future__ import annotations

import importlib.machinery
import json
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch

from studies import cells, compare
from studies.cells import cell_threads, run_cells
from vsadyn import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _square_and_threads(x: float) -> tuple[float, int]:
    """A cell: its value and the torch threads it ran with."""
    return x * x, torch.get_num_threads()


def _train_tiny(seed: int) -> list[float]:
    """A cell whose result depends on the thread count unless the runner fixes it: a seeded matrix product."""
    g = torch.Generator().manual_seed(seed)
    a = torch.randn(300, 400, generator=g, dtype=torch.float64)
    b = torch.randn(400, 200, generator=g, dtype=torch.float64)
    return (a @ b).sum(dim=0)[:5].tolist()


def test_cells_come_back_in_order_with_the_cell_threads():
    out = run_cells(_square_and_threads, [(float(i),) for i in range(5)], threads=1, progress=False)
    assert [v for v, _ in out] == [float(i * i) for i in range(5)]
    assert {t for _, t in out} == {1}


def test_cell_threads_restores_torch_threads_and_denormals():
    before = torch.get_num_threads()
    tiny = torch.tensor([1e-310], dtype=torch.float64)
    with cell_threads(1):
        assert torch.get_num_threads() == 1
        assert (tiny * 1.0).item() == 0.0  # flushed inside a cell
    assert torch.get_num_threads() == before
    assert (tiny * 1.0).item() == 1e-310  # kept outside


def test_local_processes_equal_this_process():
    grid = [(s,) for s in range(4)]
    here = run_cells(_train_tiny, grid, workers=1, progress=False)
    pool = run_cells(_train_tiny, grid, workers=2, progress=False)
    assert pool == here


@pytest.mark.parametrize("kwargs, msg", [
    ({"backend": "slurm"}, r"backend: expected one of \['local', 'ray'\], got 'slurm'"),
    ({"workers": 0}, r"workers: expected a positive integer, got 0"),
    ({"threads": 1.5}, r"threads: expected a positive integer, got 1.5"),
])
def test_run_cells_refuses_bad_options(kwargs, msg):
    with pytest.raises(ConfigError, match=msg):
        run_cells(_square_and_threads, [(1.0,)], progress=False, **kwargs)


@pytest.mark.parametrize("argv, msg", [
    (["--workers", "0"], "--workers: expected a positive number of workers, got 0"),
    (["--threads", "0"], "--threads: expected a positive number of threads, got 0"),
    (["--address", "auto"], "--address: only with --backend ray"),
])
def test_compare_backend_options_errors(argv, msg):
    r = subprocess.run([sys.executable, "-m", "studies.compare", "--out", "unused", *argv], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"error: {msg}"]


# ---------------------------------------------------------------------------- the comparison's grid
#: a small grid that still trains a network in every cell of a learned method (threads and denormals matter there)
GRID = ["--quick", "--epochs", "3", "--seeds", "0", "1", "--methods", "MOB-const", "MAD-CNN", "Always-on",
        "--no-progress"]


@pytest.fixture(scope="module")
def grid_runs(tmp_path_factory, sim_data):
    """The same two-seed grid with one local worker, two local workers and a local Ray with 2 CPUs."""
    base = tmp_path_factory.mktemp("grid")
    data = sim_data
    runs = {"local-1": ["--workers", "1"], "local-2": ["--workers", "2"]}
    try:
        import ray  # noqa: F401
        runs["ray"] = ["--backend", "ray", "--workers", "2"]
    except ImportError:
        pass
    out = {}
    for name, opts in runs.items():
        compare.run([*GRID, "--out", str(base / name), "--data", str(data), *opts])
        out[name] = json.loads((base / name / "results.json").read_text())
    return out


def test_grid_rows_are_bit_identical_with_one_and_two_local_workers(grid_runs):
    a, b = grid_runs["local-1"], grid_runs["local-2"]
    assert a["config"]["seeds"] == [0, 1]
    assert a["rows"] and a["rows"] == b["rows"]
    assert a["operating_points"] == b["operating_points"]


def test_grid_rows_are_bit_identical_on_ray(grid_runs):
    if "ray" not in grid_runs:
        pytest.skip("Ray is not installed: pip install '.[cluster]' (make test installs it)")
    assert grid_runs["ray"]["rows"] == grid_runs["local-1"]["rows"]


def test_grid_seeds_differ(grid_runs):
    """Two seeds are two experiments: the learned row's spread across them is not zero."""
    rows = [r for r in grid_runs["local-1"]["rows"] if r["method"] == "MAD-CNN" and r.get("n_seeds") == 2]
    assert rows
    assert any(np.isfinite(r.get("DFn_std", np.nan)) and r["DFn_std"] > 0 for r in rows)


def test_cell_function_defined_in_main_is_imported_by_its_module_name(monkeypatch):
    """``python -m studies.compare`` defines the cell in ``__main__``; other processes import it by name."""
    def method_cell():  # what the cell looks like from inside ``python -m studies.compare``
        return None

    method_cell.__module__ = "__main__"
    main = types.ModuleType("__main__")
    main.__spec__ = importlib.machinery.ModuleSpec("studies.compare", None)
    monkeypatch.setitem(sys.modules, "__main__", main)
    assert cells._importable(method_cell) is compare.method_cell
    main.__spec__ = None  # a plain script: nothing to import it from
    with pytest.raises(ConfigError, match="must live in an importable module"):
        cells._importable(method_cell)
