"""Design the simulated arm's optimised excitation (`identification.excitation`) and write its file.

What it shows
-------------
The condition number of the identification regressor (base inertial parameters
plus link Coulomb/viscous columns) for the optimised periodic Fourier excitation
of the simulated DVSA arm, beside the median of random Fourier trajectories of
the same period, harmonics and length, and two floors under it: what the
velocity limits allow any trajectory (`condition_floor`), and what the chosen
Fourier family allows at best (`family_friction_cap`).

Run
---
``python -m studies.excitation --out vsadyn/sim/data/excitation.json`` regenerates
the file the simulator ships (its ``excitation`` and ``excitation_val`` splits
use it). The arm and its limits are the simulator's (`vsadyn.sim.nominal_arm`,
``config["motion"]``); the optimiser itself takes them from the caller.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from identification.excitation import (
    check_trajectory,
    condition_floor,
    excitation_box,
    family_friction_cap,
    limits,
    link_lengths,
    optimise_excitation,
    random_fourier,
    regressor_condition,
)
from identification.regressor import base_parameters
from vsadyn.cli import ArgumentParser, run_command
from vsadyn.errors import ConfigError
from vsadyn.fileio import atomic_write_json
from vsadyn.sim import default_config, nominal_arm

__all__ = ["build_parser", "run", "main"]


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.excitation", __doc__)
    p.add_argument("--out", required=True, help="output JSON (e.g. vsadyn/sim/data/excitation.json)")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimiser's starts and the random baseline")
    p.add_argument("--base-freq", type=float, default=0.1, help="fundamental frequency [Hz]")
    p.add_argument("--harmonics", type=int, default=5, help="harmonics per joint")
    p.add_argument("--duration", type=float, default=120.0, help="identification trajectory length [s]")
    p.add_argument("--val-duration", type=float, default=60.0, help="held-out trajectory length [s]")
    p.add_argument("--starts", type=int, default=8, help="random starts of the optimiser")
    p.add_argument("--random", type=int, default=20, help="random trajectories for the comparison")
    p.add_argument("--family-starts", type=int, default=100,
                   help="starts of the search for the family's friction cap (family_friction_cap)")
    return p


def run(argv: Sequence[str] | None = None) -> dict:
    """Optimise the excitation and its held-out twin, compare with random trajectories, write ``--out``."""
    p = build_parser()
    args = p.parse_args(argv)
    if args.base_freq <= 0 or args.harmonics < 1 or args.duration <= 0 or args.val_duration <= 0:
        p.error("--base-freq, --harmonics, --duration, --val-duration: expected positive values")
    if args.starts < 1 or args.random < 1 or args.family_starts < 1:
        p.error("--starts, --random, --family-starts: expected positive integers")
    t0 = time.perf_counter()
    cfg = default_config()
    model = nominal_arm(cfg)
    bp = base_parameters(model)
    traj, info = optimise_excitation(model, cfg, args.base_freq, args.harmonics, args.duration, args.seed,
                                     args.starts, bp=bp)
    val, vinfo = optimise_excitation(model, cfg, args.base_freq, args.harmonics, args.val_duration,
                                     args.seed + 1000, max(args.starts // 2, 1), bp=bp)
    for name, tr in (("excitation", traj), ("val", val)):
        chk = check_trajectory(tr, model, cfg)
        if not (chk["in_joint_space"] and chk["velocity_ok"] and chk["acceleration_ok"] and chk["rest_at_start"]):
            raise ConfigError(f"excitation: the optimised {name} trajectory violates a constraint: {chk}")
    v_max, a_max, theta_m = limits(cfg, model.n_joints)
    box = excitation_box(*link_lengths(model), theta_m)
    rng = np.random.default_rng(args.seed + 2000)
    rand = [regressor_condition(random_fourier(rng, args.base_freq, args.harmonics, args.duration, box, v_max, a_max),
                                model, bp) for _ in range(args.random)]
    c_r = float(np.median(rand))
    out = traj.to_dict()
    vd = val.to_dict()
    vd["condition_number"] = vinfo["condition_number"]
    out.update(
        val=vd,
        condition_number=info["condition_number"],
        random_condition_median=c_r,
        random_condition_quartiles=[float(np.percentile(rand, 25)), float(np.percentile(rand, 75))],
        n_random=args.random,
        seed=args.seed,
        limits={"v_max": v_max.tolist(), "a_max": a_max.tolist(), "theta_m": theta_m, "box": box.tolist()},
        floor=condition_floor(traj, model, cfg, bp, family_cap=family_friction_cap(
            model, cfg, args.base_freq, args.harmonics, n_starts=args.family_starts, seed=args.seed)),
        regressor="base inertial parameters (QR-pivoted Pinocchio regressor) + link Coulomb/viscous columns, "
                  "SI units, 200 samples per period",
    )
    print(f"optimised condition number {info['condition_number']:.2f}; held-out {vinfo['condition_number']:.2f}")
    print(f"random Fourier trajectories ({args.random}): median {c_r:.2f} "
          f"(ratio {info['condition_number'] / c_r:.3f}); {time.perf_counter() - t0:.1f} s")
    fl = out["floor"]
    print(f"largest singular value {fl['sv_max']:.1f}, smallest {fl['sv_min']:.2f}; the link Coulomb/viscous "
          f"columns cap the smallest at {', '.join(f'{c:.2f}' for c in fl['friction_cap'])} (joints) within v_max, "
          f"so no trajectory with this largest value gets below {fl['floor']:.1f} "
          f"({fl['floor'] / c_r:.3f} of random)")
    j = int(np.argmin(fl["family_cap"]))
    print(f"within this family ({args.base_freq:g} Hz, {args.harmonics} harmonics, the optimiser's limits) the best "
          f"friction pair found on joint {j + 1} alone reaches {fl['family_cap'][j]:.2f} "
          f"({fl['family_cap'][j] / fl['friction_cap'][j]:.0%} of its cap); with the largest singular value at "
          f"least |g| sqrt(N) = {fl['gravity_bound']:.1f}, no member gets below {fl['family_floor']:.1f} "
          f"({fl['family_floor'] / c_r:.3f} of random)")
    atomic_write_json(args.out, out)
    print(f"wrote {args.out}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
