"""Speed of the simulator on the paper protocol.

Usage::

    python -m vsadyn.bench [--scale F] [--workers N] [--scenario FILE]

Generates the ``paper`` protocol (84 simulated minutes plus the 4 minutes of
excitation splits at scale 1) into a temporary folder and prints, as its last
line, a JSON object with ``realtime_factor`` (simulated seconds per wall second),
``paper_protocol_seconds`` (wall time, files written included), the simulated
seconds, the number of recordings and of workers. ``--scenario`` simulates a
world of `vsadyn.sim.load_worlds` (its test splits in the operation world),
e.g. ``studies/scenarios/realistic.json`` with every unmodelled effect on.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from typing import Any, Sequence

from ..cli import ArgumentParser, add_progress, run_command
from .config import config_hash
from .effects import load_worlds
from .protocol import generate_dataset

__all__ = ["build_parser", "run", "main"]


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m vsadyn.bench", __doc__)
    p.add_argument("--scale", type=float, default=1.0, help="multiplies every duration of the protocol")
    p.add_argument("--workers", type=int, default=None, help="worker processes (the configuration's if not given)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated data")
    p.add_argument("--scenario", default=None, help="a scenario file (one world, or calibration and operation)")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Generate the paper protocol into a temporary folder; print and return the timing figures."""
    p = build_parser()
    args = p.parse_args(argv)
    if not args.scale > 0:
        p.error(f"--scale: expected a positive factor, got {args.scale}")
    if args.workers is not None and args.workers < 1:
        p.error(f"--workers: expected a positive integer, got {args.workers}")
    cfg, op = load_worlds(args.scenario)  # a bad file fails here
    op = None if config_hash(op) == config_hash(cfg) else op
    nw = int(cfg["sim"]["n_workers"] if args.workers is None else args.workers)
    with tempfile.TemporaryDirectory(prefix="vsadyn-bench-") as tmp:
        t0 = time.perf_counter()
        ds = generate_dataset("paper", tmp, seed=args.seed, scale=args.scale, n_workers=nw, force=True,
                              progress=args.progress, config=cfg, operation=op)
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
        "scenario": args.scenario,
        "effects_on": sorted(k for k, v in (op or cfg)["effects"].items() if float(v["scale"]) > 0),
    }
    print(json.dumps(res))
    return res


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
