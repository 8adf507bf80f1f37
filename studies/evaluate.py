"""Evaluate a trained learned detector (a checkpoint of ``python -m learned.train``) on a dataset's test splits.

What it shows
-------------
The common evaluation of `studies.compare` (DFn, DD, FPn per stiffness level,
causal and paper-mode continuous filters, the operating point) for one detector
trained elsewhere, on the ``test_collision`` and ``test_free`` recordings of a
dataset (`vsadyn.load_dataset`; the simulator writes them).

Run
---
``python -m studies.evaluate --checkpoint CKPT --data DIR --out DIR
[--arm-model MODEL.json] [--reported-stiffness JSON]``. A Hybrid checkpoint
needs the identified model its residual was computed with (``--arm-model``)
and, for series-elastic joints, the table the robot reports tau_J with. Writes
``results.json`` (schema of `studies.compare`), ``results.md`` and the
trade-off figure ``figures/tradeoff.png``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

from vsadyn import ArmModel, CheckpointError, DataFileError, __version__, load_dataset
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.detector import streaming_step_us
from vsadyn.metrics import (
    CF_MODES,
    PRE_ONSET_MS,
    RELEASE_MS,
    RESET_S,
    SCALES,
    build_results,
    evaluate_detector,
    write_results,
)

from . import report

__all__ = ["build_parser", "load_detector", "run", "main"]

LEVELS = ("4", "3", "2")
SWEEP_MS = tuple(float(c) for c in range(0, 21))


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.evaluate", __doc__)
    p.add_argument("--checkpoint", required=True, help="checkpoint file (python -m learned.train --out)")
    p.add_argument("--data", required=True, help="dataset folder with test_collision and test_free splits")
    p.add_argument("--out", default="runs/evaluate", help="output folder")
    p.add_argument("--arm-model", default=None, help="identified ArmModel JSON (a Hybrid checkpoint's residual)")
    p.add_argument("--reported-stiffness", default=None,
                   help="Hybrid on series-elastic joints: JSON table (joints x levels) the robot reports tau_J with")
    add_progress(p)
    return p


def load_detector(path: str | Path, arm_model: str | Path | None = None, reported_stiffness: Any = None):
    """The detector a checkpoint holds (`learned.LearnedDetector` or `learned.HybridDetector`)."""
    from learned import HybridDetector, LearnedDetector

    ck = LearnedDetector.read_checkpoint(path)
    kind = ck.get("detector")
    if kind == "LearnedDetector":
        return LearnedDetector.load(path)
    if kind == "HybridDetector":
        if arm_model is None:
            raise CheckpointError(f"{path}: a HybridDetector checkpoint; pass --arm-model (the identified model its "
                                  "residual was computed with)")
        opts = {} if reported_stiffness is None else {"reported_stiffness": reported_stiffness}
        return HybridDetector.load(path, arm_model=ArmModel.load_json(arm_model), observer_options=opts)
    raise CheckpointError(f"{path}: holds a {kind!r}; expected a LearnedDetector or HybridDetector checkpoint")


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, load, evaluate, write ``--out``; returns the results object."""
    p = build_parser()
    a = p.parse_args(argv)
    reported = None
    if a.reported_stiffness is not None:
        try:
            reported = json.loads(a.reported_stiffness)
        except json.JSONDecodeError as exc:
            p.error(f"--reported-stiffness: expected a JSON table, got {a.reported_stiffness!r} ({exc})")
    det = load_detector(a.checkpoint, a.arm_model, reported)  # a wrong checkpoint fails before anything is read
    ds = load_dataset(a.data)
    test = {lv: ds.select("test_collision", int(lv)) + ds.select("test_free", int(lv)) for lv in LEVELS}
    test = {lv: recs for lv, recs in test.items() if recs}
    if not test:
        raise DataFileError(f"{a.data}: no test_collision or test_free recordings to evaluate on")
    t0 = time.perf_counter()
    name = det.model
    ev = evaluate_detector(det, test, name=name, cf_ms=SWEEP_MS, modes=CF_MODES, progress=a.progress)
    fs, rows, curve = ev.fs, ev.rows, ev.curve
    example = next(r for recs in test.values() for r in recs)
    info = {name: {"kind": det.kind, "train_s": 0.0, "step_us": streaming_step_us(det, example, 2000),
                   "note": f"loaded from {Path(a.checkpoint).name}"}}
    contact = all(r.contact_force is not None for recs in test.values() for r in recs)
    config = {"checkpoint": str(a.checkpoint), "dataset": str(a.data), "fs": fs, "levels": list(test),
              "library_version": __version__, "cf_ms_sweep": list(SWEEP_MS),
              "evaluation": {"reset_s": RESET_S, "release_ms": RELEASE_MS,
                             "window": "at the true contact start (contact_force > 0)" if contact
                             else f"{PRE_ONSET_MS:g} ms before the label onset"},
              "evaluation_s": round(time.perf_counter() - t0, 1)}
    results = build_results(config, info, rows, [ev.operating_point], tradeoff={
        "fa_key": ev.fa_key, "budget": ev.budget, "scales": list(SCALES), "curves": {name: curve}, "points": {}})
    out = Path(a.out)
    write_results(out / "results.json", results)
    report.write_markdown(out / "results.md", results, title=f"{name} from {Path(a.checkpoint).name}")
    from .figures import tradeoff as draw

    draw({name: curve}, out / "figures" / "tradeoff.png", budget=ev.budget,
         title=f"{name}: detected share against false alarms")
    print((out / "results.md").read_text())
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return results


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
