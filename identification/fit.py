"""Identify the arm from a generated dataset and validate it on the held-out excitation.

Usage::

    python -m identification.fit --data DIR --out model.json [--method wls] [--torque identified]

``DIR`` is a dataset folder (`vsadyn.load_dataset`; the simulator writes them). Only
the collision-free level-4 recordings a lab would record for identification
are used: ``train_free`` and ``excitation``; ``excitation_val`` is held out for
validation. The command prints a parameter table (identified, nominal, true,
relative standard deviation, symmetric relative error) and the validation
metrics (joint-torque RMSE per joint, absolute and relative to the joint-torque
noise floor, R^2), and writes the identified `vsadyn.ArmModel` to ``--out`` with
the metrics in its ``info``.

The starting model is the dataset's nominal model (the manifest's
``models.nominal``, as a lab knows its robot), or ``--nominal MODEL.json``; the
true model for the parameter errors is the manifest's ``models.true`` when the
data are simulated (``--true MODEL.json`` otherwise; without it the parameter
errors are left out). The noise floor is the sensor noise the dataset's
configuration states (``sensors.tau_J_noise``) when the manifest carries it, and
otherwise is estimated from the data; the estimate is printed beside it either way.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from vsadyn.cli import ArgumentParser, run_command
from vsadyn.dataset import Dataset, load_dataset
from vsadyn.errors import DataFileError
from vsadyn.model import ArmModel

from .identify import estimate_noise_floor, identify, level_stretches, parameter_table

__all__ = ["main", "format_table", "run", "fit_and_validate", "print_summary", "dataset_models"]


def format_table(rows: list[dict]) -> str:
    """The parameter table as fixed-width text."""
    head = f"{'parameter':34s} {'identified':>12s} {'nominal':>12s} {'true':>12s} {'rel.std%':>9s} {'err id%':>8s} {'err nom%':>8s}"
    out = [head, "-" * len(head)]
    for r in rows:
        t = r.get("true")

        def err(x):
            if t is None or t == 0.0:
                return "       -"
            den = abs(x) + abs(t)
            return f"{(200.0 * abs(x - t) / den if den > 0 else 0.0):8.3f}"

        out.append(
            f"{r['name'][:34]:34s} {r['identified']:12.5g} {r['nominal']:12.5g} "
            f"{(f'{t:12.5g}' if t is not None else '           -')} {min(r['rel_std'], 9999.0):9.3f} "
            f"{err(r['identified'])} {err(r['nominal'])}"
        )
    return "\n".join(out)


def dataset_models(ds: Dataset) -> tuple[ArmModel | None, ArmModel | None]:
    """The ``(nominal, true)`` models a dataset's manifest carries (None where it has none)."""
    models = ds.manifest.get("models") or {}
    if not isinstance(models, Mapping):
        raise DataFileError(f"{ds.root}/manifest.json: 'models' expected an object")
    out = []
    for key in ("nominal", "true"):
        d = models.get(key)
        try:
            out.append(None if d is None else ArmModel.from_dict(d))
        except DataFileError as exc:
            raise DataFileError(f"{ds.root}/manifest.json: models.{key}: {exc}") from exc
    return out[0], out[1]


def fit_and_validate(train: list, val: list, nominal: ArmModel, true: ArmModel | None = None,
                     config: Mapping[str, Any] | None = None, method: str = "wls", torque: str = "identified"):
    """Identify from ``train`` recordings, starting from ``nominal``, and validate on ``val``.

    ``true`` (optional) gives the parameter errors; ``config`` (optional, a
    dataset's configuration) gives the sensor noise floor. Returns ``(result,
    summary)``: the `IdentificationResult` (its model's ``info`` holds the
    validation) and a JSON-serialisable summary.
    """
    t0 = time.perf_counter()
    res = identify(train, nominal, method=method, torque=torque)
    floor_cfg = None
    if config is not None and "sensors" in config and "tau_J_noise" in config["sensors"]:
        floor_cfg = np.broadcast_to(np.asarray(config["sensors"]["tau_J_noise"], dtype=np.float64),
                                    (nominal.n_joints,)).copy()
    floor_est = np.sqrt(np.mean([estimate_noise_floor(r, "tau_J") ** 2 for r in val], axis=0))
    metrics = res.validate(val, true_model=true, noise_floor=floor_cfg)
    if floor_cfg is not None:
        metrics["noise_floor_source"] = "dataset configuration sensors.tau_J_noise"
    metrics["noise_floor_estimated"] = floor_est.tolist()
    train_metrics = res.validate(train, noise_floor=metrics["noise_floor"])
    rows = parameter_table(res, true)
    summary = {
        "train": res.report["recordings"],
        "validation": metrics,
        "training_fit": {"tau_J": train_metrics["tau_J"], "tau_m": train_metrics["tau_m"]},
        "parameters": rows,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    info = res.model.info["identification"]
    info["validation"] = metrics
    info["parameters"] = rows
    info["training_fit"] = summary["training_fit"]
    return res, summary


def print_summary(summary: dict) -> None:
    """Print the parameter table and the validation metrics of `fit_and_validate`."""
    metrics = summary["validation"]
    print(format_table(summary["parameters"]))
    print()
    v = metrics["tau_J"]
    fl = metrics["noise_floor"]
    print(f"held-out {', '.join(metrics['recordings'])}: {metrics['n_samples']} samples")
    print(f"noise floor tau_J [N m]: {np.round(fl, 4).tolist()} ({metrics['noise_floor_source']}); "
          f"estimated from data: {np.round(metrics['noise_floor_estimated'], 4).tolist()}")
    for j in range(len(fl)):
        print(f"  joint {j}: tau_J RMSE {v['rmse'][j]:.4f} N m = {v['rmse_over_noise'][j]:.3f} x noise floor, "
              f"R^2 {v['r2'][j]:.6f}; tau_m RMSE {metrics['tau_m']['rmse'][j]:.4f} N m")
    pe = metrics.get("parameter_errors")
    if pe is None:
        print("no true model: parameter errors not computed")
        return
    print(f"symmetric relative parameter error: median {100 * pe['median_identified']:.2f} % "
          f"(nominal model {100 * pe['median_nominal']:.2f} %), max {100 * pe['max_identified']:.2f} % "
          f"({pe['worst_identified']}) over {pe['n_compared']} parameters with a non-zero true value")


def run_dataset(data: str | Path, out: str | Path | None = None, method: str = "wls", torque: str = "identified",
                verbose: bool = True, nominal: ArmModel | None = None, true: ArmModel | None = None) -> dict:
    """Identify from dataset folder ``data``, validate, optionally save the model to ``out``; returns the summary."""
    ds = load_dataset(data)
    cfg = ds.manifest.get("config")
    m_nom, m_true = dataset_models(ds)
    nominal = m_nom if nominal is None else nominal
    true = m_true if true is None else true
    if nominal is None:
        raise DataFileError(f"{data}: the manifest carries no nominal model (models.nominal); pass --nominal MODEL.json")
    train = ds.select(split="train_free", level=4) + ds.select(split="excitation", level=4)
    val = ds.select(split="excitation_val", level=4)
    if not train:
        raise DataFileError(f"{data}: no train_free or excitation recordings at level 4")
    if not val:
        raise DataFileError(f"{data}: no excitation_val recording at level 4 to validate on")
    # the stretches at level 4 (a world that switches levels during motion logs it)
    train, val = level_stretches(train), level_stretches(val)
    res, summary = fit_and_validate(train, val, nominal, true, cfg, method, torque)
    summary["data"] = str(data)
    if out is not None:
        res.model.save_json(out)
    if verbose:
        print_summary(summary)
        if out is not None:
            print(f"wrote {out} ({summary['seconds']} s)")
    return summary


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m identification.fit", __doc__)
    p.add_argument("--data", required=True, help="dataset folder (vsadyn.load_dataset)")
    p.add_argument("--out", required=True, help="identified model JSON")
    p.add_argument("--method", default="wls", choices=["ols", "wls", "irls"], help="least-squares method")
    p.add_argument("--torque", default="identified", choices=["identified", "reported"],
                   help="link regression on K_id (theta - q) or on the reported tau_J")
    p.add_argument("--nominal", default=None, help="starting model JSON (default: the manifest's nominal model)")
    p.add_argument("--true", default=None, help="true model JSON for parameter errors (default: the manifest's)")
    return p


def run(argv: Sequence[str] | None = None) -> dict:
    """The command's work: parse ``argv``, identify, write ``--out``; returns the summary."""
    args = build_parser().parse_args(argv)
    nominal = None if args.nominal is None else ArmModel.load_json(args.nominal)
    true = None if args.true is None else ArmModel.load_json(args.true)
    return run_dataset(args.data, args.out, args.method, args.torque, nominal=nominal, true=true)


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
