"""The torque map of a robot that logs its own model torque: a per-joint gain, offset and friction.

For a robot without a dynamic model in this library (a commercial arm whose
controller logs its model torque ``tau_dyn``), the map `vsadyn.TorqueMap`::

    tau_m,j ~ a_j tau_dyn,j + b_j + tau_f,j(q'_j) [+ tau_pos,j(q_j)]

is identified per joint by the separable non-linear least squares of
`identification.friction.fit_friction` (``a``, ``b`` as extra linear columns,
Coulomb + viscous + Stribeck friction), from collision-free recordings. The
detector on its residual (`observers.TorqueMapResidualDetector`) thresholds
what the map leaves unexplained.

Opt-in blocks (``blocks=("position",)``): of the identification blocks of
`identification.blocks`, the one that applies to a rigid-joint robot's map
is ``"position"``, a Fourier series in the joint's own angle up to
``harmonics`` (`vsadyn.model.position_basis`; a cable's pull, a gravity the
controller's model gets wrong), read at sample k only. The others do not
apply: ``"spring"`` and ``"hysteresis"`` are laws of a series spring's
deflection ``theta - q``, which a rigid joint does not have (a hysteresis in
the direction of ``q'``, ``tanh(q' / v_h)``, is the friction law's own Coulomb
column), and ``"payload"`` needs a link model that the map does not have (the
controller's ``tau_dyn`` carries its payload). Each joint's block columns
pass `identification.blocks.excitation_report` first, on the design at the
plain fit's Stribeck velocity: a column the data cannot excite (``c0`` always:
the offset ``b`` spans it) is reported and left out, never fitted.

**The map's identification card** (``info["card"]``, the rows of
`identification.card`): per joint, the gain ``a<j>``, the offset ``b<j>``,
the friction ``fc<j>``, ``fv<j>``, ``fs<j>``, the Stribeck velocity ``vs<j>``
and the position block's columns (``c0`` left out: ``b`` is that column), each
with its value, its 95 % interval (value +- 1.96 std of the fit), its
excitation share (``a``, ``b`` and the friction: the share of the unit-norm
column's variance the other columns of the final design leave,
`identification.springs.projected_share`, equal to ``1 / [(Wn^T Wn)^-1]_ii``;
the position columns: `identification.blocks.excitation_report`'s), its band,
its prior and its status. The rules, joint by joint:

- a term whose share is under ``min_share`` is not excited, and one that
  leaves its band is not physical: both fall back to their **prior** (``a = 1``,
  the reference taken at its word; ``b = 0``; friction ``0``) and the rest of
  the joint is refitted by linear least squares with it held (at the plain
  fit's Stribeck velocity), until no term breaks a rule; one
  `vsadyn.IdentificationWarning` names them (`identification.card.warn_fallbacks`);
- the friction coefficients are dissipative: ``s fc, s fv, s fs >= 0`` with ``s``
  the torque signal's direction against the velocity (``torque_sign``; by default
  inferred per joint as the sign of the fitted friction's power ``sum v tau_f(v)``
  on the data: a motor current may count against the joint's velocity, so an
  all-negative law is a sign convention, a mixed one is not physical);
- the gain has a band only where the caller gives one (``gain_band``, e.g.
  `GAIN_BAND` for a reference torque in the torque signal's own units): a
  controller's model torque is often on its own scale (the Doosan stream's
  README says so), where no band around 1 holds;
- one term is held at a time, then the rules run again on the refit: where a
  friction column is not excited, the Stribeck term goes first (the refinement
  that shares the Coulomb column), else the least excited term; then the
  band's breakers, the Stribeck term first;
- a Stribeck velocity at an end of the fit's search interval is ``bound``
  (clipped: not determined inside it); with ``fs`` fallen back the map has no
  Stribeck term and the card no ``vs`` row.

Where every term keeps its fit, the map is the plain fit number for number.
``info["domain"]`` is the map's `vsadyn.ValidityDomain`: the range per joint
of the velocity (``velocity`` where the map reads ``dq``), and of the reference
and the angle (``signals``) seen in fitting, so that any recording can be
checked per sample (`vsadyn.ValidityDomain.of`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from vsadyn.detector import as_recording_list, require_signals
from vsadyn.domain import ValidityDomain
from vsadyn.errors import ConfigError, SignalError, TrainingDataError
from vsadyn.model import Friction, TorqueMap, friction_law, position_basis
from vsadyn.recording import Recording

from . import card as _card
from .blocks import MAX_CONDITION, MIN_SHARE, check_blocks, excitation_report, position_names
from .friction import FrictionFit, fit_friction, friction_columns
from .lsq import ols
from .springs import projected_share

__all__ = ["TORQUE_MAP_BLOCKS", "V_SMOOTH", "GAIN_BAND", "VS_BOUNDS", "fit_torque_map"]

#: default smoothing velocity of the map's Coulomb term [rad/s]
V_SMOOTH = 0.02
#: the identification blocks that apply to a torque map (see the module docstring)
TORQUE_MAP_BLOCKS = ("position",)
#: a band for the gain ``a`` where the reference torque is in the torque signal's units (not used by default)
GAIN_BAND = (0.5, 1.5)
#: the search interval of the Stribeck velocity [rad/s] (`identification.friction.fit_friction`'s default)
VS_BOUNDS = (0.005, 1.0)
#: the priors a term falls back to: the reference taken at its word, no offset, no friction
PRIORS = {"a": 1.0, "b": 0.0, "fc": 0.0, "fv": 0.0, "fs": 0.0}


def fit_torque_map(
    recordings: Recording | Sequence[Recording],
    v_smooth: float = V_SMOOTH,
    stribeck: bool = True,
    torque_signal: str = "tau_m",
    reference_signal: str = "tau_dyn",
    velocity_signal: str = "dq",
    blocks: Sequence[str] | None = None,
    harmonics: int = 2,
    position_signal: str = "q",
    min_share: float = MIN_SHARE,
    max_condition: float = MAX_CONDITION,
    gain_band: Sequence[float] | None = None,
    torque_sign: float | Sequence[float] | None = None,
) -> TorqueMap:
    """Fit `vsadyn.TorqueMap` on collision-free recordings (every sample is used).

    Parameters
    ----------
    recordings : Recording or list of Recording
        Collision-free stretches (e.g. `vsadyn.collision_free_segments`).
    v_smooth : float
        Smoothing velocity of the Coulomb term [rad/s] (fixed, not fitted).
    stribeck : bool
        Fit the Stribeck term.
    torque_signal, reference_signal, velocity_signal : str
        The signals of the map (`vsadyn.Recording.signal`).
    blocks : sequence of str, optional
        Opt-in blocks among `TORQUE_MAP_BLOCKS` (default none: the plain map, number for number).
    harmonics : int
        Highest harmonic of the ``"position"`` block (>= 0).
    position_signal : str
        The angle the ``"position"`` block reads [rad].
    min_share, max_condition : float
        The excitation check's limits (`identification.blocks.excitation_report`; ``min_share`` is the floor
        of every term of the card).
    gain_band : (float, float), optional
        The gain's admissible band ``[low, high]`` (e.g. `GAIN_BAND`); default none: any gain.
    torque_sign : float or sequence of float, optional
        Per joint (or one for all), +1 where the torque signal counts along the velocity, -1 against it: the
        friction's sign rule; default inferred per joint (see the module docstring).

    Returns
    -------
    TorqueMap
        ``info["joints"]`` lists per joint the parameters, the fit's RMSE and the
        parameters' relative standard deviations [%]; with blocks,
        ``info["blocks"]`` holds the block's excitation report per joint
        (``columns``, ``share``, ``condition``, ``fitted``, ``dropped``,
        ``excited``) and ``info["harmonics"]``; ``info["card"]`` the
        identification card (`identification.card`, the module docstring),
        ``info["rules"]`` its rules, ``info["torque_sign"]`` the sign per joint
        and ``info["domain"]`` the validity domain (`vsadyn.ValidityDomain.to_dict`).

    Raises
    ------
    ConfigError
        An unknown block, a block that does not apply to a torque map, bad ``harmonics``, a bad ``gain_band``
        or ``torque_sign``.

    Warns
    -----
    IdentificationWarning
        A term of the card fell back to its prior or sits at its band's end (`identification.card.warn_fallbacks`).
    """
    use = check_blocks(blocks)
    bad = [b for b in use if b not in TORQUE_MAP_BLOCKS]
    if bad:
        raise ConfigError(f"blocks: a torque map takes blocks among {list(TORQUE_MAP_BLOCKS)} (no spring deflection, "
                          f"no link model here), got {bad}")
    if "position" in use:
        position_basis(np.zeros(1), harmonics)  # checks harmonics before any fit
    band = _check_gain_band(gain_band)
    recs = as_recording_list(recordings)
    nj = recs[0].n_joints
    signs = _check_signs(torque_sign, nj)
    signals = (torque_signal, reference_signal, velocity_signal) + ((position_signal,) if use else ())
    for r in recs:
        require_signals(r, signals, "the torque map")
        if r.n_joints != nj:
            raise TrainingDataError(f"fit_torque_map: expected recordings of {nj} joints, got {r.n_joints}")
    v = np.concatenate([r.signal(velocity_signal) for r in recs])
    y = np.concatenate([r.signal(torque_signal) for r in recs])
    ref = np.concatenate([r.signal(reference_signal) for r in recs])
    ang = np.concatenate([r.signal(position_signal) for r in recs]) if all(
        _has(r, position_signal) for r in recs) else None
    domain, joint_domains = _domain(v, ref, ang, velocity_signal, reference_signal, position_signal)
    fits = []
    reports = []
    card: list[dict[str, Any]] = []
    position = None
    if "position" in use:
        position = np.zeros((nj, 1 + 2 * int(harmonics)))
        basis = position_basis(ang, harmonics)
        names = position_names(nj, harmonics)
    for j in range(nj):
        extra = np.column_stack([ref[:, j], np.ones(v.shape[0])])
        plain = fit_friction(v[:, j], y[:, j], v_smooth, extra=extra, extra_names=("a", "b"), stribeck=stribeck)
        report = None
        fit, cols, col_names = plain, extra, ["a", "b"]
        if position is not None:
            jn = names[j * position.shape[1]:(j + 1) * position.shape[1]]
            fit, report = _fit_with_position(v[:, j], y[:, j], extra, basis[:, j], jn, plain, v_smooth, stribeck,
                                             min_share, max_condition)
            keep = [i for i, name in enumerate(jn) if name in fit.params]
            cols, col_names = np.hstack([extra, basis[:, j][:, keep]]), ["a", "b"] + [jn[i] for i in keep]
        s = signs[j] if signs is not None else _dissipation_sign(v[:, j], plain)
        fit, rows = _checked(j + 1, fit, v[:, j], y[:, j], cols, col_names, v_smooth, stribeck, min_share, band, s,
                             signs is not None, report, joint_domains[j])
        fits.append(fit)
        card += rows
        if position is not None:
            reports.append({"joint": j + 1, **report})
            for i, name in enumerate(report["columns"]):
                position[j, i] = fit.params.get(name, 0.0)
    friction = Friction(
        coulomb=np.array([f.params["fc"] for f in fits]),
        viscous=np.array([f.params["fv"] for f in fits]),
        stribeck=np.array([f.params["fs"] for f in fits]),
        v_stribeck=np.array([f.params["vs"] for f in fits]),
        v_smooth=np.full(nj, float(v_smooth)),
    )
    joints = [{"joint": j + 1, **{k: float(val) for k, val in f.params.items()}, "rmse": float(f.rmse),
               **{f"rel_std_{k}": float(val) for k, val in f.rel_std.items()}} for j, f in enumerate(fits)]
    info = {"joints": joints, "n_samples": int(v.shape[0]), "n_recordings": len(recs)}
    extra_kw = {}
    if use:
        info.update(blocks={"position": reports}, harmonics=int(harmonics))
        if any(rep["excited"] for rep in reports):
            extra_kw = {"position": position, "position_signal": position_signal}
    card = _card.finite(card)
    info.update(card=card, torque_sign=[float(f.info["torque_sign"]) for f in fits],
                rules={"min_share": float(min_share), "gain_band": None if band is None else list(band),
                       "gain_prior": PRIORS["a"], "offset_prior": PRIORS["b"], "friction": "s f >= 0 (s: torque_sign)",
                       "friction_prior": PRIORS["fc"], "vs_bounds": list(VS_BOUNDS)},
                domain=domain.to_dict())
    _card.warn_fallbacks(card, "torque map", stacklevel=3)
    return TorqueMap(gain=np.array([f.params["a"] for f in fits]), offset=np.array([f.params["b"] for f in fits]),
                     friction=friction, torque_signal=torque_signal, reference_signal=reference_signal,
                     velocity_signal=velocity_signal, info=info, **extra_kw)


def _fit_with_position(v: np.ndarray, y: np.ndarray, extra: np.ndarray, basis: np.ndarray, names: Sequence[str],
                       plain: FrictionFit, v_smooth: float, stribeck: bool, min_share: float,
                       max_condition: float) -> tuple[FrictionFit, dict]:
    """One joint's map with its position columns: the excitation check on the design at the plain fit's
    Stribeck velocity, then the fit with the columns it keeps (the plain fit itself where it keeps none)."""
    W = friction_columns(v, plain.params["vs"], v_smooth, stribeck, extra=np.hstack([extra, basis]))
    cols = np.arange(extra.shape[1], extra.shape[1] + basis.shape[1])
    all_names = ["a", "b"] + list(names) + ["fc", "fv"] + (["fs"] if stribeck else [])
    rep = excitation_report(W, {"position": cols}, all_names, min_share, max_condition)["position"]
    keep = [i for i, name in enumerate(names) if name in rep["fitted"]]
    report = {k: rep[k] for k in ("columns", "share", "condition", "fitted", "dropped", "excited")}
    if not keep:
        return plain, report
    fit = fit_friction(v, y, v_smooth, extra=np.hstack([extra, basis[:, keep]]),
                       extra_names=("a", "b", *[names[i] for i in keep]), stribeck=stribeck)
    return fit, report


# ------------------------------------------------------------------------------------------------ the card's rules
def _check_gain_band(gain_band: Sequence[float] | None) -> tuple[float, float] | None:
    if gain_band is None:
        return None
    try:
        lo, hi = (float(x) for x in gain_band)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"gain_band: expected [low, high], got {gain_band!r}") from exc
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ConfigError(f"gain_band: expected finite low < high, got {gain_band!r}")
    return lo, hi


def _check_signs(torque_sign: float | Sequence[float] | None, nj: int) -> np.ndarray | None:
    if torque_sign is None:
        return None
    s = np.broadcast_to(np.asarray(torque_sign, dtype=np.float64), (nj,)) if np.ndim(torque_sign) == 0 else \
        np.asarray(torque_sign, dtype=np.float64)
    if s.shape != (nj,) or not np.all(np.isin(s, (-1.0, 1.0))):
        raise ConfigError(f"torque_sign: expected +1 or -1, one or one per joint ({nj}), got {torque_sign!r}")
    return s.copy()


def _has(rec: Recording, name: str) -> bool:
    try:
        rec.signal(name)
    except SignalError:
        return False
    return True


def _domain(v: np.ndarray, ref: np.ndarray, ang: np.ndarray | None, velocity_signal: str, reference_signal: str,
            position_signal: str) -> tuple[ValidityDomain, list[dict[str, list[float]]]]:
    """The map's validity domain (the velocity, the reference and the angle per joint) and each joint's ranges."""
    rng = lambda x: np.stack([x.min(axis=0), x.max(axis=0)], axis=1)  # noqa: E731
    ranges = {velocity_signal: rng(v), reference_signal: rng(ref)}
    if ang is not None and position_signal not in ranges:
        ranges[position_signal] = rng(ang)
    vel = ranges[velocity_signal] if velocity_signal == "dq" else None
    dom = ValidityDomain(velocity=vel, signals={k: r for k, r in ranges.items() if vel is None or k != "dq"})
    per_joint = [{k: r[j].tolist() for k, r in ranges.items()} for j in range(v.shape[1])]
    return dom, per_joint


def _dissipation_sign(v: np.ndarray, fit: FrictionFit) -> float:
    """The torque signal's direction against the velocity the fitted friction shows: the sign of its power on the
    data, ``sum v tau_f(v)`` (+1 where it vanishes)."""
    p = fit.params
    power = float(np.sum(v * friction_law(v, p["fc"], p["fv"], p["fs"], p["vs"], fit.v_smooth)))
    return -1.0 if power < 0.0 else 1.0


def _refit(v: np.ndarray, y: np.ndarray, cols: np.ndarray, col_names: Sequence[str], fit: FrictionFit,
           v_smooth: float, stribeck: bool, held: dict[str, float]) -> FrictionFit:
    """The joint's linear terms by least squares with ``held`` (name -> value) fixed, at ``fit``'s Stribeck
    velocity (not refitted)."""
    vs = fit.params["vs"]
    st = stribeck and "fs" not in held
    W = friction_columns(v, vs, v_smooth, st, extra=cols)
    names = list(col_names) + ["fc", "fv"] + (["fs"] if st else [])
    target = y - sum((val * W[:, names.index(n)] for n, val in held.items() if n in names), np.zeros_like(y))
    free = [i for i, n in enumerate(names) if n not in held]
    params = {n: float(held.get(n, 0.0)) for n in names}
    std = {n: 0.0 for n in names}
    resid = target
    if free:
        res = ols(W[:, free], target, [names[i] for i in free])
        for k, i in enumerate(free):
            params[names[i]], std[names[i]] = float(res.x[k]), float(res.std[k])
        resid = res.residual
    params.setdefault("fs", float(held.get("fs", 0.0)))
    std.setdefault("fs", 0.0)
    params["vs"], std["vs"] = vs, fit.std.get("vs", 0.0)
    rel = {k: (100.0 * std[k] / abs(params[k]) if params[k] != 0 else float("inf")) for k in params}
    return FrictionFit(params, std, rel, float(v_smooth), float(np.sqrt(np.mean(resid**2))), fit.stribeck,
                       {**fit.info, "held": dict(held), "refit": "linear least squares at the fit's vs"})


def _checked(joint: int, fit: FrictionFit, v: np.ndarray, y: np.ndarray, cols: np.ndarray, col_names: Sequence[str],
             v_smooth: float, stribeck: bool, min_share: float, gain_band: tuple[float, float] | None, sign: float,
             sign_given: bool, report: dict | None, domain: dict[str, list[float]]
             ) -> tuple[FrictionFit, list[dict[str, Any]]]:
    """One joint's rules (the module docstring): the fit, refitted with every term that breaks one held at its
    prior, and the joint's card rows."""
    friction = ("fc", "fv", "fs") if stribeck else ("fc", "fv")
    held: dict[str, tuple[str, str]] = {}  # name -> (status, reason)
    shares: dict[str, float] = {}
    for _ in range(len(col_names) + len(friction) + 1):
        st = stribeck and "fs" not in held
        W = friction_columns(v, fit.params["vs"], v_smooth, st, extra=cols)
        names = list(col_names) + ["fc", "fv"] + (["fs"] if st else [])
        free = [i for i, n in enumerate(names) if n not in held]
        for k, i in enumerate(free):
            shares[names[i]] = projected_share(W[:, free], k)
        weak, bad = {}, {}
        for n in ("a", "b") + friction:
            if n in held or n not in names:
                continue
            val = fit.params[n]
            if shares[n] < min_share:
                weak[n] = (f"share of variance {100 * shares[n]:.2g} % (floor {100 * min_share:g} %): not excited; "
                           f"its prior {PRIORS[n]:g}, the rest refitted")
            elif n == "a" and gain_band is not None and not gain_band[0] <= val <= gain_band[1]:
                bad[n] = (f"{val:.4g} outside the gain band [{gain_band[0]:g}, {gain_band[1]:g}]; its prior "
                          f"{PRIORS[n]:g}, the rest refitted")
            elif n in friction and sign * val < 0.0:
                bad[n] = (f"{val:.4g}: friction is dissipative ({'>= 0' if sign > 0 else '<= 0'} with the torque "
                          f"sign {sign:+g}{'' if sign_given else ', inferred'}); 0, the rest refitted")
        if not weak and not bad:
            break
        # one term at a time, then the rules again on the refit: the Stribeck term first where the friction is not
        # excited (it is the refinement that shares the Coulomb column), else the least excited; then the band's
        # breakers, the Stribeck term first
        if weak:
            n = "fs" if "fs" in names and "fs" not in held and set(weak) & set(friction) else min(weak, key=shares.get)
            held[n] = ("prior", weak.get(n) or (
                f"the friction is not excited (share of variance of {', '.join(sorted(set(weak) & set(friction)))} "
                f"under {100 * min_share:g} %): the Stribeck term goes first; 0, the rest refitted"))
        else:
            n = next(k for k in ("fs", "fv", "fc", "a", "b") if k in bad)
            held[n] = ("prior", bad[n])
        fit = _refit(v, y, cols, col_names, fit, v_smooth, stribeck, {n: PRIORS.get(n, 0.0) for n in held})
    fit = FrictionFit(fit.params, fit.std, fit.rel_std, fit.v_smooth, fit.rmse, fit.stribeck,
                      {**fit.info, "torque_sign": float(sign)})

    def row(n: str, group: str, unit: str, band: Any, prior: Any, share: float | None,
            status: str | None = None, reason: str | None = None) -> dict[str, Any]:
        val = float(fit.params.get(n, 0.0))
        if status is None:
            status, reason = held.get(n, ("fitted", None))
        sd = fit.std.get(n)
        iv = [val - 1.96 * sd, val + 1.96 * sd] if status != "prior" and sd is not None else None
        return {"term": n if n.startswith("pos") else f"{n}{joint}", "group": group, "unit": unit, "value": val,
                "interval": iv, "share": share, "band": band, "prior": prior, "status": status, "reason": reason,
                "domain": domain}

    fband: Any = [0.0, None] if sign > 0 else \
        f"<= 0 (the torque signal counts against the velocity{'' if sign_given else ': inferred'})"
    rows = [row("a", "gain", "-", list(gain_band) if gain_band is not None else "any (no gain band given)",
                PRIORS["a"], shares.get("a")),
            row("b", "offset", "torque", None, PRIORS["b"], shares.get("b"))]
    rows += [row(n, "friction", unit, fband, PRIORS[n], shares.get(n))
             for n, unit in (("fc", "torque"), ("fv", "torque s/rad"), ("fs", "torque")) if n in friction]
    if stribeck:
        vs = float(fit.params["vs"])
        status, reason = "fitted", None
        if not VS_BOUNDS[0] * (1 + 1e-6) < vs < VS_BOUNDS[1] * (1 - 1e-6):
            status, reason = "bound", (f"at an end of the search interval [{VS_BOUNDS[0]:g}, {VS_BOUNDS[1]:g}] rad/s: "
                                       "not determined inside it")
        if "fs" not in held:  # without the Stribeck term the map has no vs
            rows.append(row("vs", "friction", "rad/s", list(VS_BOUNDS), None, None, status, reason))
    if report is not None:
        share = dict(zip(report["columns"], report["share"]))
        for n in report["columns"]:
            if n.endswith("_c0"):
                continue  # the offset b is that column
            if n in report["fitted"]:
                rows.append(row(n, "position", "torque", None, 0.0, float(share[n])))
            else:
                rows.append(row(n, "position", "torque", None, 0.0, float(share[n]), "prior",
                                f"share of variance {100 * share[n]:.2g} % (floor {100 * min_share:g} %) or the block's "
                                "condition number over its limit: not excited; 0"))
    return fit, rows
