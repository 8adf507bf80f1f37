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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vsadyn.detector import as_recording_list, require_signals
from vsadyn.errors import ConfigError, TrainingDataError
from vsadyn.model import Friction, TorqueMap, position_basis
from vsadyn.recording import Recording

from .blocks import MAX_CONDITION, MIN_SHARE, check_blocks, excitation_report, position_names
from .friction import FrictionFit, fit_friction, friction_columns

__all__ = ["TORQUE_MAP_BLOCKS", "V_SMOOTH", "fit_torque_map"]

#: default smoothing velocity of the map's Coulomb term [rad/s]
V_SMOOTH = 0.02
#: the identification blocks that apply to a torque map (see the module docstring)
TORQUE_MAP_BLOCKS = ("position",)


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
        The excitation check's limits (`identification.blocks.excitation_report`).

    Returns
    -------
    TorqueMap
        ``info["joints"]`` lists per joint the parameters, the fit's RMSE and the
        parameters' relative standard deviations [%]; with blocks,
        ``info["blocks"]`` holds the block's excitation report per joint
        (``columns``, ``share``, ``condition``, ``fitted``, ``dropped``,
        ``excited``) and ``info["harmonics"]``.

    Raises
    ------
    ConfigError
        An unknown block, a block that does not apply to a torque map, or bad ``harmonics``.
    """
    use = check_blocks(blocks)
    bad = [b for b in use if b not in TORQUE_MAP_BLOCKS]
    if bad:
        raise ConfigError(f"blocks: a torque map takes blocks among {list(TORQUE_MAP_BLOCKS)} (no spring deflection, "
                          f"no link model here), got {bad}")
    if "position" in use:
        position_basis(np.zeros(1), harmonics)  # checks harmonics before any fit
    recs = as_recording_list(recordings)
    nj = recs[0].n_joints
    signals = (torque_signal, reference_signal, velocity_signal) + ((position_signal,) if use else ())
    for r in recs:
        require_signals(r, signals, "the torque map")
        if r.n_joints != nj:
            raise TrainingDataError(f"fit_torque_map: expected recordings of {nj} joints, got {r.n_joints}")
    v = np.concatenate([r.signal(velocity_signal) for r in recs])
    y = np.concatenate([r.signal(torque_signal) for r in recs])
    ref = np.concatenate([r.signal(reference_signal) for r in recs])
    fits = []
    reports = []
    position = None
    if "position" in use:
        position = np.zeros((nj, 1 + 2 * int(harmonics)))
        basis = position_basis(np.concatenate([r.signal(position_signal) for r in recs]), harmonics)
        names = position_names(nj, harmonics)
    for j in range(nj):
        extra = np.column_stack([ref[:, j], np.ones(v.shape[0])])
        plain = fit_friction(v[:, j], y[:, j], v_smooth, extra=extra, extra_names=("a", "b"), stribeck=stribeck)
        if position is None:
            fits.append(plain)
            continue
        fit, report = _fit_with_position(v[:, j], y[:, j], extra, basis[:, j], names[j * position.shape[1]:
                                         (j + 1) * position.shape[1]], plain, v_smooth, stribeck, min_share,
                                         max_condition)
        fits.append(fit)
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
