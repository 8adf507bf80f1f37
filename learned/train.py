"""Train a learned detector on a simulated dataset or on your own recordings, and write its checkpoint.

Usage::

    python -m learned.train --data DIR --out CKPT [--model MAD-CNN] [--channels tau_J dq] [--n-points 11]
                            [--spacing-s S] [--epochs 30] [--seed 0] [--paper-faithful]
                            [--arm-model MODEL.json] [--with-free] [--no-progress]
    python -m learned.train --recordings FILE [FILE ...] --out CKPT [--columns MAP] [--units deg]
                            [--time-unit ms] [--fs HZ] [same options]

Training data: with ``--data``, the dataset's ``train_collision`` split (the
4-minute level-4 collision recordings; `vsadyn.load_dataset`); ``--with-free``
adds the level-4 free-motion recording (``train_free``), only meaningful for
the hybrid, which then must say so beside its results. With
``--recordings``, every file given (`read_recordings`): a ``.npz`` written by
`vsadyn.Recording.save`, or a table (``.csv``, ``.csv.gz``, ``.parquet``,
``.pq``) read by `vsadyn.io.read_table` with the column map ``--columns`` (a
JSON object, inline or in a file: Recording field -> column name(s), e.g.
``{"t": "time", "q": ["q1", "q2"], "tau_J": ["tau1", "tau2"], "label":
"contact"}``; without it, the layout `vsadyn.io.write_table` writes). Every
training recording needs its 0/1 collision ``label``, the same sampling rate
and every signal of ``--channels``.

The window: ``--n-points`` points of the per-joint signals ``--channels``
(joint torque [N m] and velocity [rad/s] as published), spaced ``--spacing-s``
seconds apart (a whole number of samples at the recordings' rate; without it,
10 samples: the paper's 10 ms at 1 kHz). ``--model Hybrid`` needs
``--arm-model`` (the identified model's JSON) and adds the observer's residual
as a further channel. The last line printed is a JSON summary.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.errors import ConfigError, DataFileError, SignalError
from vsadyn.io.tabular import TIME_UNITS
from vsadyn.recording import ANGLE_UNITS, TRUTH_JOINT_FIELDS, Recording

from .detector import LearnedDetector
from .hybrid import HybridDetector
from .models import MODEL_NAMES

__all__ = ["build_parser", "read_recordings", "run", "main", "TABLE_SUFFIXES"]

#: file names `read_recordings` reads as tables (`vsadyn.io.read_table`); ``.npz`` is a `Recording` file
TABLE_SUFFIXES = (".csv", ".csv.gz", ".parquet", ".pq")


def _kind(path: Path) -> str:
    name = path.name.lower()
    if name.endswith(".npz"):
        return "npz"
    if name.endswith(TABLE_SUFFIXES):
        return "table"
    raise ConfigError(f"{path}: expected a recording file (.npz, written by vsadyn.Recording.save) or a table "
                      f"({', '.join(TABLE_SUFFIXES)}, read by vsadyn.io.read_table)")


def read_recordings(paths: Sequence[str | Path], columns: Mapping[str, Any] | None = None,
                    **table_options: Any) -> list[Recording]:
    """A user's recording files as `Recording` objects, in the order given.

    Parameters
    ----------
    paths : sequence of path-like
        ``.npz`` files written by `vsadyn.Recording.save` (read by
        `vsadyn.Recording.load`), or tables ``.csv``, ``.csv.gz``,
        ``.parquet``, ``.pq`` (read by `vsadyn.io.read_table`).
    columns : dict, optional
        The column map of the tables (`vsadyn.io.read_table`); None: the
        layout of `vsadyn.io.write_table`. Not used for ``.npz`` files.
    **table_options
        Further keyword arguments of `vsadyn.io.read_table` (``units``,
        ``time_unit``, ``fs``, ...), for the tables only.

    A ``.npz`` recording without a ``name`` in its ``meta`` is named after
    its file (the stem); a table always is (`vsadyn.io.read_table`).

    Raises
    ------
    ConfigError
        No file, or a file of another kind (by its name).
    DataFileError
        A missing file (every name is checked before any file is read), or
        one that cannot be read (and the errors of the two readers).
    """
    files = [Path(p) for p in paths]
    if not files:
        raise ConfigError("recordings: expected at least one file")
    kinds = [_kind(p) for p in files]
    missing = [str(p) for p in files if not p.is_file()]
    if missing:
        raise DataFileError(f"{missing[0]}: no such recording file" if len(missing) == 1 else
                            f"no such recording files: {missing}")
    out = []
    for p, kind in zip(files, kinds):
        if kind == "npz":
            rec = Recording.load(p)
            rec.meta.setdefault("name", p.stem)  # a recording made with Recording.from_arrays may have none
            out.append(rec)
        else:
            from vsadyn.io import read_table

            out.append(read_table(p, columns, **table_options))
    return out


def _column_map(p: ArgumentParser, text: str | None) -> dict[str, Any] | None:
    """``--columns``: a JSON object, inline (starting with ``{``) or the path of a JSON file."""
    if text is None:
        return None
    if text.lstrip().startswith("{"):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            p.error(f"--columns: expected a JSON object (Recording field -> column name(s)), got {text!r} ({exc})")
    else:
        from vsadyn.fileio import read_json

        value = read_json(text, "column map (JSON)", ConfigError)
    if not isinstance(value, dict):
        p.error(f"--columns: expected a JSON object (Recording field -> column name(s)), got {type(value).__name__}")
    return value


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m learned.train", __doc__)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", default=None, help="dataset folder (vsadyn.load_dataset): its train_collision split")
    src.add_argument("--recordings", nargs="+", default=None, metavar="FILE",
                     help="your own labelled recordings: .npz (vsadyn.Recording.save) or tables "
                          f"({' '.join(TABLE_SUFFIXES)}, vsadyn.io.read_table)")
    p.add_argument("--model", default="MAD-CNN", choices=list(MODEL_NAMES), help="architecture")
    p.add_argument("--out", required=True, help="checkpoint file to write")
    p.add_argument("--channels", nargs="+", default=["tau_J", "dq"], metavar="SIGNAL",
                   help="per-joint input signals (Recording fields or extras)")
    p.add_argument("--n-points", type=int, default=11, help="window points, the current sample included")
    p.add_argument("--spacing-s", type=float, default=None,
                   help="window spacing [s], a whole number of samples at the recordings' rate; not given: 10 samples")
    p.add_argument("--epochs", type=int, default=30, help="training epochs")
    p.add_argument("--batch-size", type=int, default=1000, help="mini-batch size")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default_threads if not given)")
    p.add_argument("--paper-faithful", action="store_true", help="authors' non-causal preprocessing")
    p.add_argument("--arm-model", default=None, help="identified ArmModel JSON (Hybrid)")
    p.add_argument("--reported-stiffness", default=None,
                   help="Hybrid on series-elastic joints: JSON table (joints x levels) the robot reports tau_J with")
    p.add_argument("--with-free", action="store_true", help="with --data: add the level-4 free-motion recording")
    tab = p.add_argument_group("tables (--recordings .csv/.parquet)")
    tab.add_argument("--columns", default=None, metavar="MAP",
                     help="column map, a JSON object or a JSON file (None: vsadyn.io.write_table's layout)")
    tab.add_argument("--units", default="rad", choices=list(ANGLE_UNITS), help="unit of the angular columns")
    tab.add_argument("--time-unit", default="s", choices=list(TIME_UNITS), help="unit of the time column")
    tab.add_argument("--fs", type=float, default=None,
                     help="sampling rate [Hz] of the tables: needed without a time column; with one, it must agree "
                          "with the time stamps (read_table otherwise takes their median step)")
    add_progress(p)
    return p


def _check_channels(recs: Sequence[Recording], channels: Sequence[str]) -> None:
    """Every training recording carries every channel (`SignalError` naming the first that does not)."""
    for r in recs:
        for c in channels:
            try:
                r.signal(c)
            except SignalError as exc:
                raise SignalError(f"--channels: {exc}") from None


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Train and write the checkpoint; print and return the JSON summary."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.epochs < 1 or args.batch_size < 1 or not args.lr > 0:
        p.error("--epochs, --batch-size, --lr: expected positive values")
    if args.n_points < 1:
        p.error(f"--n-points: expected a positive number of window points, got {args.n_points}")
    if args.spacing_s is not None and not (math.isfinite(args.spacing_s) and args.spacing_s > 0):
        p.error(f"--spacing-s: expected a positive duration [s], got {args.spacing_s}")
    if args.threads is not None and args.threads < 1:
        p.error(f"--threads: expected a positive number, got {args.threads}")
    if len(set(args.channels)) != len(args.channels):
        p.error(f"--channels: expected distinct signal names, got {args.channels}")
    truth = [c for c in args.channels if c in TRUTH_JOINT_FIELDS]
    if truth:
        p.error(f"--channels: {truth} are ground truth, which a robot does not measure; expected measured signals")
    if args.with_free and args.data is None:
        p.error("--with-free: only with --data (a dataset's train_free split)")
    if args.data is not None and (args.columns is not None or args.fs is not None):
        p.error("--columns, --fs: only with --recordings (tables)")
    if args.model == "Hybrid" and args.arm_model is None:
        p.error("--model Hybrid needs --arm-model (the identified model's JSON)")
    if Path(args.out).is_dir():
        p.error(f"--out: {args.out} is a folder; expected a checkpoint file name")
    if args.fs is not None and not (math.isfinite(args.fs) and args.fs > 0):
        p.error(f"--fs: expected a positive sampling rate [Hz], got {args.fs}")
    opts: dict[str, Any] = {}
    if args.reported_stiffness is not None:
        try:
            opts["reported_stiffness"] = json.loads(args.reported_stiffness)
        except json.JSONDecodeError as exc:
            p.error(f"--reported-stiffness: expected a JSON table, got {args.reported_stiffness!r} ({exc})")
    columns = _column_map(p, args.columns)

    if args.data is not None:
        from vsadyn import load_dataset

        ds = load_dataset(args.data)
        recs = list(ds.select(split="train_collision"))
        if args.with_free:
            recs += list(ds.select(split="train_free"))
        source = f"dataset:{args.data}"
    else:
        recs = read_recordings(args.recordings, columns, units=args.units, time_unit=args.time_unit, fs=args.fs)
        source = "recordings"
    _check_channels(recs, args.channels)
    kw = dict(model=args.model, channels=tuple(args.channels), n_points=args.n_points, spacing_s=args.spacing_s,
              epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed, threads=args.threads,
              paper_faithful=args.paper_faithful, progress=args.progress)
    if args.model == "Hybrid":
        det = HybridDetector(arm_model=args.arm_model, observer_options=opts, **kw)
    else:
        det = LearnedDetector(**kw)
    t0 = time.perf_counter()
    det.fit(recs)
    train_s = time.perf_counter() - t0
    det.save(args.out)
    out = {"model": args.model, "out": str(args.out), "train_s": round(train_s, 3),
           "n_windows": det.n_train_windows_, "params": det.n_parameters_,
           "final_loss": det.history_[-1], "data": source, "recordings": [r.meta.get("name") for r in recs],
           "channels": list(det.input_channels), "n_points": int(det.window_.n_points),
           "spacing": int(det.window_.spacing), "fs": float(det.fs_),
           "with_free": bool(args.with_free), "paper_faithful": bool(args.paper_faithful)}
    print(json.dumps(out))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
