"""Train a learned detector on a dataset and write its checkpoint.

Usage::

    python -m learned.train --data DIR --model MAD-CNN --out CKPT [--epochs 30] [--seed 0]
                            [--paper-faithful] [--arm-model MODEL.json] [--with-free] [--no-progress]

Training data is the dataset's ``train_collision`` split (the 4-minute
level-4 collision recordings). ``--with-free`` adds the level-4 free-motion
recording (``train_free``); only meaningful for the hybrid, which then must say
so beside its results. ``--model Hybrid`` needs ``--arm-model`` (the identified
model's JSON). The last line printed is a JSON summary.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

from vsadyn.cli import ArgumentParser, add_progress, run_command

from .detector import LearnedDetector
from .hybrid import HybridDetector
from .models import MODEL_NAMES

__all__ = ["build_parser", "run", "main"]


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m learned.train", __doc__)
    p.add_argument("--data", required=True, help="dataset folder (vsadyn.load_dataset)")
    p.add_argument("--model", default="MAD-CNN", choices=list(MODEL_NAMES), help="architecture")
    p.add_argument("--out", required=True, help="checkpoint file to write")
    p.add_argument("--epochs", type=int, default=30, help="training epochs")
    p.add_argument("--batch-size", type=int, default=1000, help="mini-batch size")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--threads", type=int, default=None, help="torch threads (min(2, cpu count) if not given)")
    p.add_argument("--paper-faithful", action="store_true", help="authors' non-causal preprocessing")
    p.add_argument("--arm-model", default=None, help="identified ArmModel JSON (Hybrid)")
    p.add_argument("--reported-stiffness", default=None,
                   help="Hybrid on series-elastic joints: JSON table (joints x levels) the robot reports tau_J with")
    p.add_argument("--with-free", action="store_true", help="add the level-4 free-motion recording")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Train and write the checkpoint; print and return the JSON summary."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.epochs < 1 or args.batch_size < 1 or not args.lr > 0:
        p.error("--epochs, --batch-size, --lr: expected positive values")
    if args.model == "Hybrid" and args.arm_model is None:
        p.error("--model Hybrid needs --arm-model (the identified model's JSON)")
    if Path(args.out).is_dir():
        p.error(f"--out: {args.out} is a folder; expected a checkpoint file name")
    opts: dict[str, Any] = {}
    if args.reported_stiffness is not None:
        try:
            opts["reported_stiffness"] = json.loads(args.reported_stiffness)
        except json.JSONDecodeError as exc:
            p.error(f"--reported-stiffness: expected a JSON table, got {args.reported_stiffness!r} ({exc})")

    from vsadyn import load_dataset

    ds = load_dataset(args.data)
    recs = list(ds.select(split="train_collision"))
    if args.with_free:
        recs += list(ds.select(split="train_free"))
    kw = dict(model=args.model, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
              threads=args.threads, paper_faithful=args.paper_faithful, progress=args.progress)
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
           "final_loss": det.history_[-1], "recordings": [r.meta.get("name") for r in recs],
           "with_free": bool(args.with_free), "paper_faithful": bool(args.paper_faithful)}
    print(json.dumps(out))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
