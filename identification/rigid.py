"""Identify a rigid serial arm with joint-torque sensing: base parameters and joint friction.

For a robot whose joints are rigid (no series spring: a Franka Panda, a KUKA
iiwa, any URDF arm) and which reports the torque at each joint, the measured
joint torque is the link dynamics plus the joint friction::

    tau_J = M(q) q'' + C(q, q') q' + g(q) + tau_f(q')
          = Y_b(q, q', q'') beta + F(q') phi

with ``Y_b`` the base columns of Pinocchio's joint torque regressor
(`identification.regressor`), ``beta`` the base parameters and ``F`` the
Coulomb + viscous columns of the library's one friction law
(`vsadyn.friction_law`, smoothed by ``tanh(v / v_smooth)``). Optionally the
Stribeck term ``fs exp(-(v / vs)^2) tanh(v / v_smooth)`` is added: it is linear
in ``fs`` and non-linear in ``vs``, which is found by variable projection (the
linear parameters solved for each trial ``vs``).

The procedure:

1. offline zero-phase processing of each recording
   (`identification.signals.process_recording`: low-pass, central differences
   for ``q'`` and ``q''``, ends trimmed, decimated); the recording's causal
   ``dq`` is not used;
2. the stacked design ``[Y_b, F]`` and a least-squares solve (`identification.lsq`:
   OLS, WLS per joint, or IRLS);
3. a full standard parameter vector consistent with ``beta`` and closest to the
   nominal one (`BaseParameters.full_parameters`), so that RNEA of the
   identified model reproduces ``Y_b beta`` exactly.

Collisions are refused, not cut out: a recording with ``label == 1`` samples
raises `TrainingDataError` (cut it into collision-free pieces first with
`vsadyn.collision_free_segments`; filtering across a cut would smear the
contact into the neighbouring samples).

Example::

    from identification import identify_rigid
    res = identify_rigid(recordings, pin_model, v_smooth=0.02)   # pin_model: a pinocchio.Model
    res.model            # ArmModel "identified": base parameters + link_friction
    res.validate(held_out)["rmse"]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import scipy.optimize

from vsadyn.detector import as_recording_list, require_signals
from vsadyn.errors import (
    ConfigError,
    DimensionError,
    RankDeficientError,
    TrainingDataError,
)
from vsadyn.model import ArmModel, Friction, inertial_consistency
from vsadyn.recording import Recording

from .identify import process_recordings
from .lsq import LSQResult, irls, ols, wls
from .metrics import r2, rmse
from .regressor import (
    BaseParameters,
    base_parameters,
    friction_regressor,
    stacked_regressor,
)
from .signals import FilterSpec, ProcessedSignals

__all__ = ["identify_rigid", "identify_rigid_signals", "RigidIdentification"]

_METHODS = ("ols", "wls", "irls")

#: search interval of the Stribeck velocity [rad/s] (that of `identification.friction.fit_friction`)
VS_BOUNDS = (0.005, 1.0)


@dataclass
class RigidIdentification:
    """What `identify_rigid` found.

    Parameters
    ----------
    model : ArmModel
        The identified model, named ``"identified"``: link inertias whose base
        parameters are the identified ones (unidentifiable combinations keep the
        nominal values), ``link_friction`` the identified joint friction (zero
        when ``friction=False``); the nominal's other fields (actuators,
        gravity, kinematics) unchanged. ``model.info["identification"]`` is ``info``.
    base : BaseParameters
        The base-parameter reduction used.
    lsq : LSQResult
        The least-squares result; ``lsq.x`` holds the base parameters, then per
        joint ``fc, fv`` (and ``fs`` with Stribeck), joint after joint.
    friction : Friction or None
        The identified joint friction (None when ``friction=False``).
    info : dict
        JSON-serialisable diagnostics: ``rmse`` [N m] and ``r2`` per joint on the
        fitted rows, ``condition_number`` of the (weighted) regressor, ``method``,
        ``n_samples``, ``n_rows``, ``filter``, ``v_smooth``, ``v_exclude``,
        ``base_names``, ``rel_std`` [%], ``recordings``.
    nominal : ArmModel
        The model identification started from.
    filter_spec : FilterSpec
        The offline processing used (applied again by `validate`).
    """

    model: ArmModel
    base: BaseParameters
    lsq: LSQResult
    friction: Friction | None
    info: dict
    nominal: ArmModel
    filter_spec: FilterSpec = field(default_factory=FilterSpec)

    @property
    def beta(self) -> np.ndarray:
        """Identified base parameters, shape (nb,) [SI]."""
        return self.lsq.x[: self.base.n_base].copy()

    def predict_joint_torque(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """Joint torque of the identified model, RNEA plus friction, shape (N, nj) [N m].

        Parameters
        ----------
        q, dq, ddq : ndarray, shape (N, nj)
            Link angle [rad], velocity [rad/s], acceleration [rad/s^2].
        """
        m = self.model
        tau = m.inverse_dynamics(np.asarray(q), np.asarray(dq), np.asarray(ddq))
        return tau.reshape(-1, m.n_joints) + m.link_friction.torque(dq)

    def validate(self, recordings: Sequence[Recording] | Recording) -> dict:
        """Joint-torque prediction on (held-out) collision-free recordings.

        Each recording gets the same offline processing as the training data;
        the prediction is compared with the raw measured ``tau_J`` at the kept samples.

        Returns
        -------
        dict
            ``rmse`` [N m] and ``r2`` per joint, ``rel_rmse`` (RMSE over the
            standard deviation of the measured torque, per joint), ``n_samples``.
        """
        recs = as_recording_list(recordings)
        for r in recs:
            _check_recording(r, self.model.n_joints)
        sig = process_recordings(recs, self.filter_spec)
        pred = self.predict_joint_torque(sig.q, sig.dq, sig.ddq)
        meas = sig.tau_J
        e = rmse(meas, pred)
        return {"rmse": e.tolist(), "r2": r2(meas, pred).tolist(),
                "rel_rmse": (e / np.maximum(np.std(meas, axis=0), 1e-300)).tolist(), "n_samples": sig.n_samples}


def _check_recording(rec: Recording, nj: int) -> None:
    if not isinstance(rec, Recording):
        raise TypeError(f"expected a vsadyn.Recording, got {type(rec).__name__}")
    name = rec.meta.get("name", "?")
    if rec.n_joints != nj:
        raise DimensionError(f"recording {name!r}: expected {nj} joints like the model, got {rec.n_joints}")
    require_signals(rec, ("tau_J",), "rigid identification")
    if rec.label is not None and np.any(rec.label):
        raise TrainingDataError(
            f"recording {name!r}: expected collision-free motion, got {rec.n_events} collision events "
            f"({int(np.count_nonzero(rec.label))} samples with label 1); cut it with vsadyn.collision_free_segments"
        )


def _has_friction(fr: Friction) -> bool:
    return bool(np.any(fr.coulomb != 0) or np.any(fr.viscous != 0) or np.any(fr.stribeck != 0))


def _smoothing_velocity(nominal: ArmModel, v_smooth: Any) -> np.ndarray:
    nj = nominal.n_joints
    if v_smooth is None:
        if not _has_friction(nominal.link_friction):
            raise ConfigError(
                f"v_smooth: the nominal model {nominal.name!r} has no joint friction to take the Coulomb term's "
                "smoothing velocity from; pass v_smooth=... [rad/s] (a scalar or one value per joint), or "
                "friction=False"
            )
        return nominal.link_friction.v_smooth.copy()
    vs = np.asarray(v_smooth, dtype=np.float64).reshape(-1)
    if vs.size == 1:
        vs = np.full(nj, float(vs[0]))
    if vs.shape != (nj,):
        raise DimensionError(f"v_smooth: expected a scalar or {nj} values (one per joint), got {vs.shape[0]}")
    if not (np.all(np.isfinite(vs)) and np.all(vs > 0)):
        raise ConfigError(f"v_smooth: expected positive velocities [rad/s], got {vs.tolist()}")
    return vs


def _stribeck_columns(v: np.ndarray, v_smooth: np.ndarray, v_stribeck: np.ndarray) -> np.ndarray:
    """Stribeck columns ``exp(-(v_j / vs_j)^2) tanh(v_j / v_smooth_j)`` on joint j, shape (N, nj, nj)."""
    n, nj = v.shape
    out = np.zeros((n, nj, nj))
    idx = np.arange(nj)
    out[:, idx, idx] = np.exp(-((v / v_stribeck) ** 2)) * np.tanh(v / v_smooth)
    return out


def _solve(method: str, W: np.ndarray, y: np.ndarray, groups: np.ndarray, names: list) -> LSQResult:
    if method == "ols":
        return ols(W, y, names)
    if method == "wls":
        return wls(W, y, groups, names)
    return irls(W, y, groups, names)


def identify_rigid_signals(
    signals: ProcessedSignals,
    nominal: Any,
    *,
    method: str = "wls",
    friction: bool = True,
    stribeck: bool = False,
    base: BaseParameters | None = None,
    v_exclude: float = 0.0,
    v_smooth: Any = None,
    filter_spec: FilterSpec | None = None,
) -> RigidIdentification:
    """The least-squares step of `identify_rigid` on signals already processed.

    Parameters
    ----------
    signals : ProcessedSignals
        ``q``, ``dq``, ``ddq`` and ``tau_J``, shape (N, nj) each (e.g. from
        `identification.signals.process_recording`, or exact ones in a test).
    nominal, method, friction, stribeck, base, v_exclude, v_smooth
        See `identify_rigid`.
    filter_spec : FilterSpec, optional
        The processing that produced ``signals`` (kept in the result for `validate`).

    Returns
    -------
    RigidIdentification
    """
    if method not in _METHODS:
        raise ConfigError(f"method: expected one of {list(_METHODS)}, got {method!r}")
    nominal = ArmModel.from_pinocchio(nominal)
    nj = nominal.n_joints
    if nominal.nq != nj:
        raise DimensionError(f"nominal: expected nq == nv (revolute or prismatic joints), got nq={nominal.nq}, nv={nj}")
    if not isinstance(signals, ProcessedSignals):
        raise TypeError(f"signals: expected identification.signals.ProcessedSignals, got {type(signals).__name__}")
    if signals.tau_J is None:
        raise DimensionError("signals: expected a tau_J array of shape (N, nj), got None")
    if signals.q.ndim != 2 or signals.q.shape[1] != nj:
        raise DimensionError(f"signals.q: expected shape (N, {nj}) like the model, got {signals.q.shape}")
    if not (np.isfinite(v_exclude) and v_exclude >= 0):
        raise ConfigError(f"v_exclude: expected a velocity >= 0 [rad/s], got {v_exclude!r}")
    if stribeck and not friction:
        raise ConfigError("stribeck=True needs friction=True (the Stribeck term is part of the joint friction)")
    bp = base_parameters(nominal) if base is None else base
    if not isinstance(bp, BaseParameters) or bp.n_standard != 10 * nj:
        raise DimensionError(f"base: expected BaseParameters of {10 * nj} standard parameters (the model's {nj} "
                             f"links), got {getattr(bp, 'n_standard', type(bp).__name__)}")
    vsm = _smoothing_velocity(nominal, v_smooth) if friction else None

    q, dq, ddq, tau = signals.q, signals.dq, signals.ddq, signals.tau_J
    n = signals.n_samples
    Yb = bp.reduce(stacked_regressor(nominal, q, dq, ddq))  # (N, nj, nb)
    parts = [Yb]
    names = list(bp.names)
    if friction:
        parts.append(friction_regressor(dq, vsm))
        names += [f"{k}{j + 1}" for j in range(nj) for k in ("fc", "fv")]
    D = np.concatenate(parts, axis=2)
    keep = (np.abs(dq) >= v_exclude).reshape(-1)
    if np.count_nonzero(keep) == 0:
        raise RankDeficientError(f"regressor: rank deficient, no sample moves faster than v_exclude = {v_exclude:g} "
                                 "rad/s")
    groups = np.tile(np.arange(nj), n)[keep]
    y = tau.reshape(-1)[keep]
    W0 = D.reshape(-1, D.shape[2])[keep]

    vst = None
    if stribeck:
        names_s = names + [f"fs{j + 1}" for j in range(nj)]
        first = _solve(method, W0, y, groups, names)
        sw = np.sqrt(first.weights)

        def design(log_vs: np.ndarray) -> np.ndarray:
            S = _stribeck_columns(dq, vsm, np.exp(log_vs)).reshape(-1, nj)[keep]
            return np.hstack([W0, S])

        def projected(log_vs: np.ndarray) -> np.ndarray:
            Wv = design(log_vs) * sw[:, None]
            x, *_ = np.linalg.lstsq(Wv, y * sw, rcond=None)
            return y * sw - Wv @ x

        lo, hi = np.log(VS_BOUNDS[0]), np.log(VS_BOUNDS[1])
        sol = scipy.optimize.least_squares(projected, np.full(nj, 0.5 * (lo + hi)), bounds=(lo, hi),
                                           x_scale=1.0, diff_step=1e-3)
        vst = np.exp(sol.x)
        fit = _solve(method, design(sol.x), y, groups, names_s)
        names = names_s
    else:
        fit = _solve(method, W0, y, groups, names)

    nb = bp.n_base
    beta = fit.x[:nb]
    pi_full = bp.full_parameters(beta, nominal.inertial_parameters())
    if friction:
        phi = fit.x[nb : nb + 2 * nj].reshape(nj, 2)
        fr = Friction(
            coulomb=phi[:, 0].copy(), viscous=phi[:, 1].copy(),
            stribeck=fit.x[nb + 2 * nj :].copy() if stribeck else np.zeros(nj),
            v_stribeck=vst if stribeck else nominal.link_friction.v_stribeck.copy(),
            v_smooth=vsm.copy(),
        )
    else:
        fr = None
    resid = np.full(n * nj, np.nan)
    resid[keep] = fit.residual
    resid = resid.reshape(n, nj)
    pred = tau - resid
    e = np.array([np.sqrt(np.nanmean(resid[:, j] ** 2)) for j in range(nj)])
    r2s = []
    for j in range(nj):
        m = np.isfinite(resid[:, j])
        r2s.append(float(r2(tau[m, j:j + 1], pred[m, j:j + 1])[0]) if m.sum() > 1 else float("nan"))
    spec = FilterSpec() if filter_spec is None else filter_spec
    info = {
        "method": method,
        "friction": bool(friction),
        "stribeck": bool(stribeck),
        "n_samples": int(n),
        "n_rows": int(np.count_nonzero(keep)),
        "n_base": int(nb),
        "rmse": e.tolist(),
        "r2": r2s,
        "condition_number": float(fit.condition_number),
        "rel_std": [float(x) if np.isfinite(x) else None for x in fit.rel_std],
        "parameter_names": names,
        "filter": spec.to_dict(),
        "v_smooth": None if vsm is None else vsm.tolist(),
        "v_exclude": float(v_exclude),
        # a rigid robot's full parameters are the nominal's minimum-norm change: kept as they are, and said
        "physical_consistency": inertial_consistency(pi_full),
    }
    model = nominal.with_inertial_parameters(pi_full, name="identified", check=False).replace(
        link_friction=fr if fr is not None else Friction.zero(nj), info={"identification": info},
    )
    return RigidIdentification(model=model, base=bp, lsq=fit, friction=fr, info=info, nominal=nominal,
                               filter_spec=spec)


def identify_rigid(
    recordings: Sequence[Recording] | Recording,
    nominal: Any,
    *,
    method: str = "wls",
    friction: bool = True,
    stribeck: bool = False,
    filter_spec: FilterSpec | None = None,
    base: BaseParameters | None = None,
    v_exclude: float = 0.0,
    v_smooth: Any = None,
) -> RigidIdentification:
    """Identify the base parameters and joint friction of a rigid arm from its joint-torque recordings.

    Parameters
    ----------
    recordings : Recording or list of Recording
        Collision-free motion with ``q`` [rad] and ``tau_J`` [N m] (the joint
        torque as measured: link dynamics plus joint friction), shape (N, nj),
        sampled uniformly. The recordings' ``dq`` is not used: velocities and
        accelerations come from the offline zero-phase processing of ``q``.
    nominal : ArmModel or pinocchio.Model
        Kinematics and gravity, and the reference for the parameters the data
        cannot reveal (a plain Pinocchio model is wrapped by
        `vsadyn.ArmModel.from_pinocchio`).
    method : {"ols", "wls", "irls"}
        Least squares: ordinary, weighted per joint, or Huber-reweighted per joint.
    friction : bool
        Fit per-joint Coulomb + viscous joint friction.
    stribeck : bool
        Fit the Stribeck term too (``fs`` linear, ``vs`` per joint by variable
        projection in `VS_BOUNDS`).
    filter_spec : FilterSpec, optional
        Offline processing (the defaults of `identification.signals`).
    base : BaseParameters, optional
        Base-parameter reduction (`base_parameters` of ``nominal`` if omitted).
    v_exclude : float
        Rows of a joint whose filtered velocity magnitude is below this [rad/s]
        are left out (around a velocity reversal the friction changes faster
        than the filtered signals follow); 0 keeps every row.
    v_smooth : float or array_like, shape (nj,), optional
        Smoothing velocity of the Coulomb term [rad/s]. Default: that of the
        nominal model's joint friction; required when the nominal model has none
        (e.g. a plain ``pinocchio.Model``) and ``friction`` is True.

    Returns
    -------
    RigidIdentification

    Raises
    ------
    DimensionError
        A recording with another joint count than the model, or too short to filter.
    SignalError
        A recording without ``tau_J``.
    NonFiniteError
        NaN or inf in ``q`` or ``tau_J``.
    TrainingDataError
        No recording, or a recording with collisions (``label == 1``).
    RankDeficientError
        The motion does not excite every base parameter and friction term
        (message: numerical rank, condition number, least excited parameter).
    ConfigError
        An unknown ``method``, a bad ``v_exclude``, or no smoothing velocity to use.
    TypeError
        ``nominal`` neither an `ArmModel` nor a ``pinocchio.Model``, or ``filter_spec`` not a `FilterSpec`.
    """
    if method not in _METHODS:
        raise ConfigError(f"method: expected one of {list(_METHODS)}, got {method!r}")
    nom = ArmModel.from_pinocchio(nominal)
    if friction:
        _smoothing_velocity(nom, v_smooth)  # fail before the processing
    spec = FilterSpec() if filter_spec is None else filter_spec
    if not isinstance(spec, FilterSpec):
        raise TypeError(f"filter_spec: expected an identification.FilterSpec, got {type(spec).__name__}")
    recs = as_recording_list(recordings)
    for r in recs:
        _check_recording(r, nom.n_joints)
    sig = process_recordings(recs, spec)
    res = identify_rigid_signals(sig, nom, method=method, friction=friction, stribeck=stribeck, base=base,
                                 v_exclude=v_exclude, v_smooth=v_smooth, filter_spec=spec)
    res.info["recordings"] = [r.meta.get("name", "?") for r in recs]
    return res
