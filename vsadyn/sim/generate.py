"""Generate a dataset from the command line and print its summary.

Usage::

    python -m vsadyn.generate --protocol paper --out DIR [--seed N] [--scale F]
                              [--figure PNG] [--scenario FILE] [--workers N] [--force]

``--scenario`` is a JSON file of configuration overrides (`vsadyn.sim.config.load_scenario`);
``--figure`` writes a PNG of a stretch of joint torque, velocity, stiffness level
and collision label of the first level-4 test collision recording.
"""

from __future__ import annotations

import time
from typing import Sequence

from ..cli import ArgumentParser, add_progress, run_command
from ..dataset import Dataset
from ..recording import Recording
from .config import load_scenario
from .plots import plot_recording
from .protocol import PROTOCOLS, generate_dataset

__all__ = ["build_parser", "run", "main"]


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m vsadyn.generate", __doc__)
    p.add_argument("--protocol", default="paper", choices=sorted(PROTOCOLS), help="data protocol")
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument("--scale", type=float, default=1.0, help="multiplies every duration")
    p.add_argument("--figure", default=None, help="write a PNG of a stretch of the data")
    p.add_argument("--scenario", default=None, help="JSON file of configuration overrides")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes, results do not depend on it (the configuration's sim.n_workers if not given)")
    p.add_argument("--force", action="store_true", help="regenerate even if an identical dataset exists")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> Dataset:
    """Generate (or reuse) the dataset; print its summary; returns it."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        p.error(f"--workers: expected a positive integer, got {args.workers}")
    cfg = load_scenario(args.scenario)
    t0 = time.perf_counter()
    ds = generate_dataset(args.protocol, args.out, seed=args.seed, scale=args.scale, config=cfg,
                          n_workers=args.workers, progress=args.progress, force=args.force)
    wall = time.perf_counter() - t0
    print(ds.summary_table())
    print(f"dataset {ds.root} (config {ds.config_hash}) ready in {wall:.1f} s")
    if args.figure:
        recs = ds.entries("test_collision", 4) or ds.entries()
        rec = Recording.load(ds.root / recs[0]["file"])
        print(f"figure {plot_recording(rec, args.figure)}")
    return ds


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
