"""The notebooks run end to end at a small scale (so they cannot rot)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ["identification.ipynb", "stiffness_levels.ipynb"]
MIN_FIGURES = {"identification.ipynb": 5, "stiffness_levels.ipynb": 1}


def _shared_dataset(tmp_path_factory) -> Path:
    # one small dataset per pytest run (generate_dataset reuses a folder with the same configuration)
    return tmp_path_factory.getbasetemp() / "ident_dataset_scale0.05"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, tmp_path_factory, monkeypatch):
    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    assert any(c.cell_type == "markdown" for c in nb.cells) and any(c.cell_type == "code" for c in nb.cells)
    monkeypatch.setenv("VSA_NOTEBOOK_SCALE", "0.05")
    monkeypatch.setenv("VSA_NOTEBOOK_DATA", str(_shared_dataset(tmp_path_factory)))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    monkeypatch.setenv("PYTHONPATH", path)
    client = nbclient.NotebookClient(nb, timeout=240, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT / "notebooks")}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    # identification: excitation, signals, friction curves, torque prediction, parameter errors
    assert len(images) >= MIN_FIGURES[name]
    if name == "identification.ipynb":
        text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                       if o.output_type == "stream")
        assert "RMSE" in text and "motor side K" in text
    if name == "stiffness_levels.ipynb":
        text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                       if o.output_type == "stream")
        assert "levels [2, 3] fitted" in text
    out = ROOT / "runs" / "notebooks"
    out.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, out / name)  # the executed copy, for reading (runs/ is not tracked)
