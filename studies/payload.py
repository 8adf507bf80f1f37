"""The payload from a short static routine: `identification.identify_payload` against the truth.

What it shows
-------------
A cobot's operator declares the payload (mass, centre of mass) or lets the
robot identify it. This study simulates the static payload routine
(`vsadyn.sim.payload_routine`: a few poses, each approached from both sides,
held at rest and averaged over about 1 s) for seeded random payloads in the
operation session of a world (``--scenario``, the realistic world by default:
every unmodelled effect on, the thermal clock an hour into the session), and
identifies each payload from it with `identification.identify_payload`:

- on the arm's **nominal model** (the URDF a user has, not the simulator's
  plant; its stiffness table is what the joint-torque channel reports), from
  the joint-torque sensor (``tau_J``, the spring deflection times the
  reported stiffness) and from the motor side (``tau_m``);
- with a **tare** (the same routine without payload, run once: its torque at
  each pose replaces the model's gravity, so the model's own gravity error, a
  cable's pull and the sensors' offsets cancel) and without one.

A reference row uses the simulator's own plant model (exact inertias and
stiffness), which no user has: what is left there is the unmodelled effects'
share. Each payload's mass error [%] and centre-of-mass error [cm] against the
truth, per variant; the goal is at most 5 % of the mass and 1 cm.

Payloads: mass uniform in ``--mass`` kg, centre of mass at 50-100 % of link 2
along it, up to 2 cm across it (the realistic world's payloads), one seed per
payload.

Run
---
::

    python -m studies.payload --out runs/payload [--quick] [--payloads 12] [--seed 0] [--scenario realistic]

Writes ``results.json`` (one row per payload and variant, and the summary),
``results.md`` and ``figures/payload_errors.png``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from identification import fit_payload
from vsadyn import ConfigError, Payload, __version__
from vsadyn.cli import ArgumentParser, add_progress, run_command
from vsadyn.fileio import atomic_write_json, atomic_write_text
from vsadyn.metrics import jsonable
from vsadyn.sim import load_worlds, merge_config, nominal_arm, operation_world, payload_routine, simulate, true_arm

from . import protocol
from .markdown import fmt, table

__all__ = ["FORMAT", "GOAL_MASS", "GOAL_COM_M", "VARIANTS", "draw_payloads", "study", "render_markdown", "run",
           "main", "POSE_TOL"]

FORMAT = "studies.payload"
#: the goal: the mass within 5 % and the centre of mass within 1 cm
GOAL_MASS = 0.05
GOAL_COM_M = 0.01
#: (name, model, torque channel, tare): the identification variants; "plant" is the reference row of the
#: simulator's own plant model (its stiffness reported exactly), which no user has
VARIANTS = (("tau_J, tare", "nominal", "tau_J", True), ("tau_J, no tare", "nominal", "tau_J", False),
            ("tau_m, tare", "nominal", "tau_m", True), ("tau_m, no tare", "nominal", "tau_m", False),
            ("plant model, tau_J, tare (reference)", "plant", "tau_J", True))
#: link 2's length [m] (the payload's lever), the paper's arm
LINK2_M = 0.25
#: how far a loaded pose may lie from its tare pose [rad]: the link sags on its springs under the payload
#: (about tau / K: 0.01-0.02 rad for 1.5 kg at the stiffest level), so the two runs' rests differ by that much
POSE_TOL = 0.05
#: the realistic world's payloads: along link 2 at this share of its length, and this far across it [m]
POINT = (0.5, 1.0)
ACROSS_M = 0.02


def draw_payloads(n: int, seed: int, mass: tuple[float, float]) -> list[Payload]:
    """``n`` payloads on link 2: mass uniform in ``mass`` [kg], centre of mass at `POINT` of `LINK2_M` along
    the link and within `ACROSS_M` across it (the arm's plane), from ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        m = float(rng.uniform(*mass))
        x = float(rng.uniform(*POINT)) * LINK2_M
        y = float(rng.uniform(-ACROSS_M, ACROSS_M))
        out.append(Payload(m, (x, y, 0.0)))
    return out


def study(world: dict[str, Any], payloads: Sequence[Payload], seed: int, progress: bool = True,
          workers: int = 1, move_s: float = 1.0, hold_s: float = 2.0, pose_tol: float = POSE_TOL) -> dict[str, Any]:
    """Simulate the routine for each payload and a tare in ``world``, identify every payload per variant.

    ``move_s`` and ``hold_s``: each move's and each rest's length [s] (`vsadyn.sim.payload_routine`);
    ``pose_tol`` [rad]: how far a loaded rest may lie from the tare's (`identification.fit_payload`).
    """
    models = {"nominal": nominal_arm(), "plant": true_arm()}
    cfg = merge_config(world, {"sim": {"n_batches": 1, "n_workers": 1}})
    kw = {"move_s": move_s, "hold_s": hold_s}
    scenarios = [payload_routine(p, seed=(seed, i), **kw) for i, p in enumerate(payloads)]
    scenarios.append(payload_routine(Payload(0.0), seed=(seed, len(payloads)), name="tare", **kw))
    *recs, tare = simulate(scenarios, config=cfg, progress=progress, n_workers=workers)
    rows = []
    for i, (p, rec) in enumerate(zip(payloads, recs)):
        for name, which, torque, use_tare in VARIANTS:
            model = models[which]
            fit = fit_payload(rec, model, torque=torque, tare=tare if use_tare else None, pose_tol=pose_tol,
                              reported_stiffness=model.stiffness_table if torque == "tau_J" else None)
            e = fit.payload
            rows.append({"payload": i, "variant": name, "mass": p.mass, "com": list(p.com), "mass_est": e.mass,
                         "com_est": list(e.com), "mass_err_pct": 100.0 * (e.mass - p.mass) / p.mass,
                         "com_err_cm": 100.0 * float(np.linalg.norm(np.subtract(e.com, p.com)[:2])),
                         "poses": int(fit.poses.n_poses)})
    summary = {}
    for name, *_ in VARIANTS:
        r = [x for x in rows if x["variant"] == name]
        me = np.abs([x["mass_err_pct"] for x in r])
        ce = np.array([x["com_err_cm"] for x in r])
        summary[name] = {"mass_err_pct_median": float(np.median(me)), "mass_err_pct_max": float(me.max()),
                         "com_err_cm_median": float(np.median(ce)), "com_err_cm_max": float(ce.max()),
                         "within_goal": int(np.sum((me <= 100 * GOAL_MASS) & (ce <= 100 * GOAL_COM_M))),
                         "n": len(r)}
    return {"rows": rows, "summary": summary}


def render_markdown(res: dict[str, Any]) -> str:
    """The summary per variant, then every payload."""
    cfg = res["config"]
    out = ["# The payload from the static routine against the truth", "",
           f"`identification.identify_payload` on the nominal model (and the plant's, a reference), "
           f"{cfg['payloads']} payloads "
           f"({cfg['mass'][0]:g}-{cfg['mass'][1]:g} kg on link 2, seed {cfg['seed']}), the routine simulated in the "
           f"operation session of `{cfg['scenario']}`. Goal: mass within {100 * GOAL_MASS:g} %, centre of mass "
           f"within {100 * GOAL_COM_M:g} cm (in the arm's plane; gravity never acts along the joint axes).", ""]
    body = [[name, fmt(s["mass_err_pct_median"], 2), fmt(s["mass_err_pct_max"], 2), fmt(s["com_err_cm_median"], 2),
             fmt(s["com_err_cm_max"], 2), f"{s['within_goal']}/{s['n']}"] for name, s in res["summary"].items()]
    out += table(["variant", "|mass error| median (%)", "max (%)", "CoM error median (cm)", "max (cm)",
                  "within the goal"], body)
    out += ["## Every payload", ""]
    body = [[str(r["payload"]), r["variant"], fmt(r["mass"], 3), fmt(r["mass_est"], 3), fmt(r["mass_err_pct"], 2),
             fmt(r["com_err_cm"], 2)] for r in res["rows"]]
    out += table(["payload", "variant", "mass (kg)", "identified (kg)", "mass error (%)", "CoM error (cm)"], body)
    out.append(f"Wall time {cfg['wall_s']:.0f} s.")
    return "\n".join(out) + "\n"


def _figure(res: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, *_ in VARIANTS:
        r = [x for x in res["rows"] if x["variant"] == name]
        axes[0].plot([x["mass"] for x in r], [x["mass_err_pct"] for x in r], "o", label=name)
        axes[1].plot([x["mass"] for x in r], [x["com_err_cm"] for x in r], "o", label=name)
    for ax, goal, what in ((axes[0], 100 * GOAL_MASS, "mass error (%)"), (axes[1], 100 * GOAL_COM_M, "CoM error (cm)")):
        ax.axhline(goal, color="k", lw=0.8, ls="--")
        if what.startswith("mass"):
            ax.axhline(-goal, color="k", lw=0.8, ls="--")
        ax.set_xlabel("true mass (kg)")
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("identify_payload against the truth (dashed: the goal)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path


def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.payload", __doc__)
    p.add_argument("--out", default="runs/payload", help="output folder")
    p.add_argument("--scenario", default="realistic",
                   help="the world: a shipped scenario name (studies/scenarios/<name>.json) or a file; its "
                        "operation session runs the routine")
    p.add_argument("--payloads", type=int, default=None, help="how many payloads (12; 3 with --quick)")
    p.add_argument("--mass", type=float, nargs=2, default=[0.2, 1.5], help="the payloads' mass range [kg]")
    p.add_argument("--seed", type=int, default=0, help="seed of the payloads and the sensors' noise")
    p.add_argument("--quick", action="store_true", help="three payloads")
    p.add_argument("--move-s", type=float, default=1.0, help="each move of the routine [s]")
    p.add_argument("--hold-s", type=float, default=2.0,
                   help="each rest of the routine [s] (0.5 s settle, then 1 s averaged)")
    p.add_argument("--pose-tol", type=float, default=POSE_TOL,
                   help="how far a loaded rest may lie from the tare's [rad] (the link sags on its springs)")
    p.add_argument("--workers", type=int, default=1, help="simulation processes")
    add_progress(p)
    return p


def run(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The study: parse ``argv``, simulate, identify, write ``--out``; returns the results."""
    p = build_parser()
    a = p.parse_args(argv)
    n = a.payloads if a.payloads is not None else (3 if a.quick else 12)
    if n < 1:
        p.error(f"--payloads: expected at least 1, got {n}")
    if not 0 < a.mass[0] <= a.mass[1] or not np.all(np.isfinite(a.mass)):
        p.error(f"--mass: expected 0 < low <= high [kg], got {a.mass}")
    if not (a.move_s > 0 and a.hold_s >= 1.5):
        p.error(f"--move-s > 0 and --hold-s >= 1.5 expected (0.5 s settle, 1 s averaged), got {a.move_s} and "
                f"{a.hold_s}")
    if not a.pose_tol > 0:
        p.error(f"--pose-tol: expected a positive angle [rad], got {a.pose_tol}")
    if a.seed < 0 or a.workers < 1:
        p.error(f"--seed >= 0 and --workers >= 1 expected, got {a.seed} and {a.workers}")
    _, operation = load_worlds(protocol.world_file(a.scenario))  # a bad scenario fails here, before anything
    world = operation if operation["session"]["operation"] else operation_world(operation)
    t0 = time.perf_counter()
    res = study(world, draw_payloads(n, a.seed, tuple(a.mass)), a.seed, a.progress, a.workers, a.move_s, a.hold_s,
                a.pose_tol)
    if not res["rows"]:
        raise ConfigError("expected at least one payload row")
    res = jsonable({"format": FORMAT, "version": 1,
                    "config": {"scenario": a.scenario, "payloads": n, "mass": list(a.mass), "seed": a.seed,
                               "move_s": a.move_s, "hold_s": a.hold_s, "pose_tol": a.pose_tol,
                               "goal": {"mass": GOAL_MASS, "com_m": GOAL_COM_M},
                               "models": {"nominal": "vsadyn.sim.nominal_arm()", "plant": "vsadyn.sim.true_arm()"},
                               "library_version": __version__, "wall_s": round(time.perf_counter() - t0, 1)},
                    **res})
    out = Path(a.out)
    atomic_write_json(out / "results.json", res)
    text = render_markdown(res)
    atomic_write_text(out / "results.md", text)
    fig = _figure(res, out / "figures" / "payload_errors.png")
    print(text)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'} and {fig}")
    return res


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
