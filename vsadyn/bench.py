"""Speed of the simulator on the paper protocol.

Usage::

    python -m vsadyn.bench [--scale F] [--workers N]

Generates the ``paper`` protocol (84 simulated minutes plus the 4 minutes of
excitation splits at scale 1) into a temporary folder and prints, as its last
line, a JSON object with ``realtime_factor`` (simulated seconds per wall second),
``paper_protocol_seconds`` (wall time, files written included), the simulated
seconds, the number of recordings and of workers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from typing import Sequence

from .config import default_config
from .dataset import generate_dataset

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vsadyn.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cfg = default_config()
    nw = int(cfg["sim"]["n_workers"] if args.workers is None else args.workers)
    with tempfile.TemporaryDirectory(prefix="vsadyn-bench-") as tmp:
        t0 = time.perf_counter()
        ds = generate_dataset("paper", tmp, seed=args.seed, scale=args.scale, n_workers=nw, force=True)
        wall = time.perf_counter() - t0
        sim_s = sum(e["duration"] for e in ds.files)
        size = sum(os.path.getsize(os.path.join(tmp, e["file"])) for e in ds.files)
        events = sum(e["events"] for e in ds.files if e["split"] == "test_collision")
    print(ds.summary_table())
    res = {
        "realtime_factor": round(sim_s / wall, 2),
        "paper_protocol_seconds": round(wall, 3),
        "simulated_seconds": round(sim_s, 3),
        "scale": args.scale,
        "n_recordings": len(ds.files),
        "n_workers": nw,
        "n_batches": int(cfg["sim"]["n_batches"]),
        "internal_rate_hz": float(cfg["sim"]["rate"]),
        "test_collision_events": events,
        "bytes_written": size,
        "cpu_count": os.cpu_count(),
    }
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
