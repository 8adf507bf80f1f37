"""Speed of the simulator on the paper protocol.

Usage::

    python -m vsadyn.bench [--scale F] [--workers N] [--scenario FILE] [--no-integration]
    python -m vsadyn.bench --impacts N [--reference]

Simulates the ``paper`` protocol (84 simulated minutes plus the 4 minutes of
excitation splits at scale 1) twice: once keeping nothing of the recordings (the
integration alone: each run's preparation, closed loop and recording, in the
simulating processes), then generating the dataset into a temporary folder (the
whole path: simulate and write, each process writing its own files, and the
manifest).
It prints, as its last line, a JSON object with ``integration_realtime_factor``
and ``realtime_factor`` (simulated seconds per wall second of the two passes),
``integration_seconds`` and ``paper_protocol_seconds`` (their wall times),
``phase_seconds`` (the whole path's seconds per phase, summed over the processes:
``start`` (a worker's start), ``prepare``, ``integrate`` (the compiled loop),
``record``, ``sink`` (writing the file); `vsadyn.sim.simulator.PHASES`) and ``phase_realtime_factor`` (simulated
seconds per second of each phase, one process's rate), the simulated seconds,
the number of recordings and of workers. ``--no-integration`` skips the first
pass. ``--scenario`` simulates a world of `vsadyn.sim.load_worlds` (its test
splits in the operation world), e.g. ``studies/scenarios/realistic.json`` with
every unmodelled effect on.

``--impacts N`` times the impact simulator of the safety loop instead
(`vsadyn.sim.impact`): ``N`` impacts of the safety study (its default
configuration) at level 4 against the clamped hand, the open loop with its
saved states and every acting reaction branched at the contact start plus the
latency, as `studies.safety` runs them; the last line's JSON object gives the
wall time per impact (``per_impact_ms``, after a first pass that loads the
compiled loop) and, with ``--reference``, the Python loop's (``reference=True``)
and the ratio.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..cli import ArgumentParser, add_progress, run_command
from . import simulator
from .arm import nominal_arm, true_arm
from .config import config_hash
from .effects import load_worlds
from .protocol import generate_dataset, protocol_scenarios

__all__ = ["build_parser", "main", "run", "run_impacts", "run_integration"]


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m vsadyn.bench", __doc__)
    p.add_argument("--scale", type=float, default=1.0, help="multiplies every duration of the protocol")
    p.add_argument("--workers", type=int, default=None, help="worker processes (the configuration's if not given)")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated data")
    p.add_argument("--scenario", default=None, help="a scenario file (one world, or calibration and operation)")
    p.add_argument("--impacts", type=int, default=None,
                   help="time the safety loop's impact simulator on this many impacts instead of the protocol")
    p.add_argument("--reference", action="store_true",
                   help="with --impacts: time the Python loop too (the compiled loop's reference)")
    p.add_argument("--no-integration", action="store_true",
                   help="time the whole path only (not the integration alone first)")
    add_progress(p)
    return p


def run_impacts(n: int, seed: int = 0, reference: bool = False) -> dict[str, Any]:
    """Time the impact simulator on ``n`` impacts (see the module docstring); returns the figures.

    Parameters
    ----------
    n : int
        Impacts (`vsadyn.sim.impact.sample_impacts` of ``seed``).
    seed : int
        Their seed.
    reference : bool
        Time the Python loop as well.

    Returns
    -------
    dict
    """
    from .body import body_region
    from .impact import ImpactSimulator, sample_impacts
    from .reactions import REACTIONS, parse_reaction

    sim = ImpactSimulator(sample_impacts(seed, n), 4, body_region("hand", "clamped"))
    acting = [r for r in REACTIONS if parse_reaction(r).acts]
    src = np.tile(np.arange(n), len(acting))

    def once(ref: bool) -> float:
        t0 = time.perf_counter()
        ol = sim.run(save_states=True, reference=ref)
        k = ol.contact_start[src]
        sim.run(src=src, reactions=[r for r in acting for _ in range(n)], react_at=k + sim.latency_n,
                directions=ol.tau_ext[k, :, src], branch=ol, reference=ref)
        return time.perf_counter() - t0

    once(False)  # loads (or compiles) the compiled loop
    wall = once(False)
    runs = n * (1 + len(acting))
    res: dict[str, Any] = {"impacts": n, "runs": runs, "reactions": acting, "samples_per_run": sim.N,
                           "impact_seconds": round(wall, 4), "per_impact_ms": round(1000.0 * wall / n, 2)}
    if reference:
        ref_wall = once(True)
        res.update({"reference_seconds": round(ref_wall, 4), "reference_per_impact_ms": round(1000.0 * ref_wall / n, 2),
                    "ratio": round(ref_wall / wall, 2)})
    res["cpu_count"] = os.cpu_count()
    return res


class _Discard:
    """The sink of the integration pass: nothing of a recording is kept but its duration."""

    def __call__(self, rec: Any) -> float:
        return float(rec.duration)


def run_integration(cfg: Any, op: Any, seed: int, scale: float, n_workers: int,
                    progress: bool = False) -> dict[str, Any]:
    """Simulate the paper protocol of the worlds ``cfg`` and ``op`` (None: one world) as `generate_dataset`
    does, keeping nothing (no file written); returns the wall time, the simulated seconds and the phases.
    """
    scenarios = protocol_scenarios("paper", seed, scale, cfg, operation=op is not None)
    worlds = None if op is None else [op if sc.meta["session"] == "operation" else cfg for sc in scenarios]
    t0 = time.perf_counter()
    durations = simulator.simulate(scenarios, true_arm(cfg), cfg, progress=progress, n_workers=n_workers,
                                   nominal=nominal_arm(cfg), sink=_Discard(), run_configs=worlds)
    wall = time.perf_counter() - t0
    return {"seconds": wall, "simulated_seconds": float(sum(durations)), "phases": dict(simulator.PHASES)}


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Generate the paper protocol into a temporary folder (or time the impact simulator, ``--impacts``); print and
    return the timing figures."""
    p = build_parser()
    args = p.parse_args(argv)
    if not args.scale > 0:
        p.error(f"--scale: expected a positive factor, got {args.scale}")
    if args.workers is not None and args.workers < 1:
        p.error(f"--workers: expected a positive integer, got {args.workers}")
    if args.impacts is not None and args.impacts < 1:
        p.error(f"--impacts: expected a positive number of impacts, got {args.impacts}")
    if args.reference and args.impacts is None:
        p.error("--reference: only with --impacts")
    if args.impacts is not None:
        res = run_impacts(args.impacts, args.seed, args.reference)
        print(json.dumps(res))
        return res
    cfg, op = load_worlds(args.scenario)  # a bad file fails here
    op = None if config_hash(op) == config_hash(cfg) else op
    nw = int(cfg["sim"]["n_workers"] if args.workers is None else args.workers)
    integ = None
    if not args.no_integration:
        integ = run_integration(cfg, op, args.seed, args.scale, nw, args.progress)
    with tempfile.TemporaryDirectory(prefix="vsadyn-bench-") as tmp:
        t0 = time.perf_counter()
        ds = generate_dataset("paper", tmp, seed=args.seed, scale=args.scale, n_workers=nw, force=True,
                              progress=args.progress, config=cfg, operation=op)
        wall = time.perf_counter() - t0
        phases = dict(simulator.PHASES)
        sim_s = sum(e["duration"] for e in ds.files)
        size = sum(os.path.getsize(os.path.join(tmp, e["file"])) for e in ds.files)
        events = sum(e["events"] for e in ds.files if e["split"] == "test_collision")
    print(ds.summary_table())
    res: dict[str, Any] = {}
    if integ is not None:
        res["integration_realtime_factor"] = round(integ["simulated_seconds"] / integ["seconds"], 2)
    res["realtime_factor"] = round(sim_s / wall, 2)
    if integ is not None:
        res["integration_seconds"] = round(integ["seconds"], 3)
    res.update({
        "paper_protocol_seconds": round(wall, 3),
        "phase_seconds": {k: round(v, 3) for k, v in phases.items()},
        "phase_realtime_factor": {k: round(sim_s / v, 1) if v > 0 else None for k, v in phases.items()},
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
    })
    print(json.dumps(res))
    return res


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
