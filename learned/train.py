"""Train a learned detector on a dataset and write its checkpoint.

Usage::

    python -m learned.train --data DIR --model MAD-CNN --out CKPT [--epochs 30] [--seed 0]
                            [--paper-faithful] [--arm-model MODEL.json] [--with-free] [--progress]

Training data is the dataset's ``train_collision`` split (the 4-minute
level-4 collision recordings). ``--with-free`` adds the level-4 free-motion
recording (``train_free``); only meaningful for the hybrid, which then must say
so beside its results. ``--model Hybrid`` needs ``--arm-model`` (the identified
model's JSON). The last line printed is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from .detector import LearnedDetector
from .hybrid import HybridDetector
from .models import MODEL_NAMES


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m learned.train", description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="dataset folder (vsadyn.dataset)")
    ap.add_argument("--model", default="MAD-CNN", choices=list(MODEL_NAMES))
    ap.add_argument("--out", required=True, help="checkpoint file to write")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--batch-size", type=int, default=1000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--paper-faithful", action="store_true", help="authors' non-causal preprocessing")
    ap.add_argument("--arm-model", default=None, help="identified ArmModel JSON (Hybrid)")
    ap.add_argument("--with-free", action="store_true", help="add the level-4 free-motion recording")
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args(argv)

    from vsadyn.dataset import load_dataset

    ds = load_dataset(args.data)
    recs = list(ds.select(split="train_collision"))
    if args.with_free:
        recs += list(ds.select(split="train_free"))
    kw = dict(model=args.model, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
              n_threads=args.threads, paper_faithful=args.paper_faithful, progress=args.progress)
    if args.model == "Hybrid":
        if args.arm_model is None:
            ap.error("--model Hybrid needs --arm-model (the identified model's JSON)")
        det = HybridDetector(arm_model=args.arm_model, **kw)
    else:
        det = LearnedDetector(**kw)
    t0 = time.perf_counter()
    det.fit(recs)
    train_s = time.perf_counter() - t0
    det.save(args.out)
    print(json.dumps({"model": args.model, "out": str(args.out), "train_s": round(train_s, 3),
                      "n_windows": det.n_train_windows_, "params": det.n_parameters_,
                      "final_loss": det.history_[-1], "recordings": [r.meta.get("name") for r in recs],
                      "with_free": bool(args.with_free), "paper_faithful": bool(args.paper_faithful)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
