"""How far an identified model is from the world's truth, on the operation session's data: what a report shows.

`model_check` gives, for one seed of a comparison:

- ``stiffness``: the identified stiffness per level and joint beside the
  design table and (a simulation knows it) the true one, with the card's
  status of each;
- ``domain``: the share of the operation samples outside the model's validity
  domain (`vsadyn.ValidityDomain`), per level and per quantity;
- ``residuals``: the link-side momentum observer's residual standard deviation
  on the operation free motion, on the identified model (with the declared
  payload: what MOB-const reads) and on the world's true model (with the true
  payload: MOB-true's), per level and payload bin (`PAYLOAD_BINS`, by the
  true payload mass where a recording has it, else the declared one), per
  joint, and their ratio. The ratio's goal is at most `RESIDUAL_GOAL` in every
  cell; a third column, the identified model with the true payload, separates
  what the payload's declaration costs from what identification does.

Each is computed from plain recordings and models; the report renders them
(`studies.report`).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from vsadyn import ArmModel, Recording, ValidityDomain

__all__ = ["model_check", "residual_table", "stiffness_table", "PAYLOAD_BINS", "RESIDUAL_GOAL", "OBSERVER_START_S"]

#: payload bins [kg]: (name, low, high], "none" is exactly no payload
PAYLOAD_BINS = (("none", -np.inf, 0.0), ("<0.5", 0.0, 0.5), ("0.5-1", 0.5, 1.0), (">1", 1.0, np.inf))
#: the goal: the identified model's residual std within this factor of the true model's in every cell
RESIDUAL_GOAL = 1.5
#: the residual is read from this long after each recording's start [s] (the observer's own start)
OBSERVER_START_S = 0.5
#: a cell needs this many samples [s of data] to be reported
MIN_CELL_S = 2.0


def stiffness_table(model: ArmModel, design: np.ndarray, true: ArmModel | None = None) -> list[dict[str, Any]]:
    """One row per (level, joint): identified, design, true (or None), and the card's status and reason."""
    card = {r["term"]: r for r in model.info.get("identification", {}).get("card", [])}
    out = []
    nj, nl = model.stiffness_table.shape
    for lv in range(nl, 0, -1):
        for j in range(nj):
            row = card.get(f"K{lv}_{j + 1}", {})
            out.append({"level": lv, "joint": j + 1, "identified": float(model.stiffness_table[j, lv - 1]),
                        "design": float(design[j, lv - 1]),
                        "true": None if true is None else float(true.stiffness_table[j, lv - 1]),
                        "status": row.get("status"), "reason": row.get("reason")})
    return out


def _bin(mass: np.ndarray) -> np.ndarray:
    out = np.full(mass.shape, -1, dtype=np.int64)
    for i, (_, lo, hi) in enumerate(PAYLOAD_BINS):
        out[(mass > lo) & (mass <= hi)] = i
    out[mass == 0.0] = 0
    return out


def residual_table(identified: ArmModel, true: ArmModel | None, recordings: Sequence[Recording],
                   reported_stiffness: Any = None, gains: float = 50.0) -> list[dict[str, Any]]:
    """The momentum observer's residual std per level and payload bin: identified against true.

    Parameters
    ----------
    identified : ArmModel
        The identified model (read with each recording's declared payload).
    true : ArmModel or None
        The world's true model (read with the true payload); None: that column is left out.
    recordings : sequence of Recording
        Collision-free recordings (the operation session's free motion); a sample counts at its level when
        every joint is at it.
    reported_stiffness : array_like, optional
        The table the robot reports ``tau_J`` with (the observers' option).
    gains : float
        The observer gain [1/s] (MOB-const's).

    Returns
    -------
    list of dict
        Per (level, bin): ``n_samples``, ``identified``, ``identified_true_payload``, ``true`` (std per joint
        [N m], about each cell's mean) and ``ratio`` (identified / true per joint).
    """
    from observers import MomentumObserver

    opts = {} if reported_stiffness is None else {"reported_stiffness": reported_stiffness}
    obs = {"identified": MomentumObserver(identified, gains, **opts)}
    has_truth = all(r.payload_mass_true is not None or r.payload_mass is None for r in recordings)
    if has_truth:
        obs["identified_true_payload"] = MomentumObserver(identified, gains, payload="true", **opts)
    if true is not None and has_truth:
        obs["true"] = MomentumObserver(true, gains, payload="true", **opts)
    acc: dict[tuple[int, int], dict[str, list[np.ndarray]]] = {}
    for rec in recordings:
        k0 = int(round(OBSERVER_START_S * rec.fs))
        if rec.n_samples <= k0 or rec.stiffness_level is None:
            continue
        res = {k: o.residual(rec)[k0:] for k, o in obs.items()}
        lv = rec.stiffness_level[k0:]
        same = np.all(lv == lv[:, :1], axis=1)
        mass = rec.payload_mass_true if rec.payload_mass_true is not None else rec.payload_mass
        b = _bin(np.zeros(rec.n_samples - k0) if mass is None else np.asarray(mass[k0:], dtype=np.float64))
        valid = np.ones(rec.n_samples - k0, dtype=bool) if rec.valid is None else rec.valid[k0:].astype(bool)
        for level in np.unique(lv[same, 0]):
            for i in range(len(PAYLOAD_BINS)):
                sel = same & (lv[:, 0] == level) & (b == i) & valid
                if sel.any():
                    cell = acc.setdefault((int(level), i), {k: [] for k in res})
                    for k, r in res.items():
                        cell[k].append(r[sel])
    out = []
    fs = recordings[0].fs if recordings else 1000.0
    for (level, i), cell in sorted(acc.items(), key=lambda kv: (-kv[0][0], kv[0][1])):
        n = int(sum(x.shape[0] for x in cell["identified"]))
        if n < MIN_CELL_S * fs:
            continue
        row: dict[str, Any] = {"level": level, "payload": PAYLOAD_BINS[i][0], "n_samples": n}
        for k, parts in cell.items():
            row[k] = np.concatenate(parts).std(axis=0).tolist()
        if "true" in row:
            row["ratio"] = (np.asarray(row["identified"]) / np.maximum(np.asarray(row["true"]), 1e-12)).tolist()
        out.append(row)
    return out


def model_check(identified: ArmModel, design: np.ndarray, test: Mapping[Any, Sequence[Recording]],
                free: Mapping[Any, Sequence[Recording]], true: ArmModel | None = None,
                reported_stiffness: Any = None) -> dict[str, Any]:
    """`stiffness_table`, the share of ``test``'s samples outside the domain, and `residual_table` on ``free``.

    ``test[level]`` and ``free[level]`` are the operation session's recordings (every test recording, and the
    collision-free ones); the domain's shares are per sample level (`vsadyn.ValidityDomain.share_outside`).
    """
    dom = ValidityDomain.of(identified)
    share = None if dom is None else dom.share_outside([r for recs in test.values() for r in recs])
    return {"stiffness": stiffness_table(identified, design, true), "domain": share,
            "domain_ranges": None if dom is None else dom.to_dict(),
            "residuals": residual_table(identified, true, [r for recs in free.values() for r in recs],
                                        reported_stiffness),
            "residual_goal": RESIDUAL_GOAL}
