"""Generate a dataset from the command line and print its summary.

Usage::

    python -m vsadyn.generate --protocol paper --out DIR [--seed N] [--scale F]
                              [--figure PNG] [--scenario FILE] [--workers N] [--force]

``--scenario`` is a JSON file of configuration overrides (`vsadyn.config.load_scenario`);
``--figure`` writes a PNG of a stretch of joint torque, velocity, stiffness level
and collision label of the first level-4 test collision recording.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

from .config import load_scenario
from .dataset import PROTOCOLS, generate_dataset
from .errors import VsadynError
from .plots import plot_recording

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vsadyn.generate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--protocol", default="paper", choices=sorted(PROTOCOLS))
    ap.add_argument("--out", required=True, help="dataset folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=float, default=1.0, help="multiplies every duration")
    ap.add_argument("--figure", default=None, help="write a PNG of a stretch of the data")
    ap.add_argument("--scenario", default=None, help="JSON file of configuration overrides")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (results do not depend on it)")
    ap.add_argument("--force", action="store_true", help="regenerate even if an identical dataset exists")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:
        cfg = load_scenario(args.scenario)
        t0 = time.perf_counter()
        ds = generate_dataset(args.protocol, args.out, seed=args.seed, scale=args.scale, config=cfg,
                              n_workers=args.workers, progress=not args.no_progress, force=args.force)
        wall = time.perf_counter() - t0
        print(ds.summary_table())
        print(f"dataset {ds.root} (config {ds.config_hash}) ready in {wall:.1f} s")
        if args.figure:
            recs = ds.entries("test_collision", 4) or ds.entries()
            from .recording import Recording

            rec = Recording.load(ds.root / recs[0]["file"])
            print(f"figure {plot_recording(rec, args.figure)}")
    except VsadynError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
