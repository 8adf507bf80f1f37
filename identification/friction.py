"""Friction and motor-side fits: Coulomb + viscous + Stribeck, rotor inertia, spring stiffness.

Friction model (`vsadyn.friction_law`, that of `vsadyn.Friction`), per joint, velocity ``v`` [rad/s]::

    tau_f(v) = (fc + fs exp(-(v / vs)^2)) tanh(v / v_smooth) + fv v

It is linear in ``fc, fv, fs`` and non-linear in the Stribeck velocity ``vs``.
The fit is a separable non-linear least-squares problem, solved by variable
projection: for each trial ``vs`` the linear parameters come from ordinary
least squares, and ``vs`` minimises the residual (bounded scalar search on
``log vs``), then all parameters are refined together by
``scipy.optimize.least_squares`` (trust-region reflective), whose Jacobian at
the solution gives the parameters' standard deviations.

Motor side of a joint, referred to the link (``B`` rotor inertia, ``K`` spring
stiffness at the recording's level, ``theta - q`` the spring deflection)::

    tau_m = B theta'' + K (theta - q) + tau_f,motor(theta')

is the same problem with two more linear columns, ``theta''`` and ``theta - q``.
The joint torque the robot reports, ``tau_J = K_nominal (theta - q)``, is only
proportional to the measured deflection, so it cannot reveal ``K``; the motor
side does, because ``tau_m`` is measured independently (from the current).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from vsadyn.errors import DimensionError, NonFiniteError, RankDeficientError
from vsadyn.model import friction_law

from .lsq import check_excitation, ols

__all__ = ["FrictionFit", "StiffnessFit", "fit_friction", "fit_motor_side", "fit_stiffness", "friction_columns"]


@dataclass(frozen=True)
class FrictionFit:
    """Result of a (motor-side) friction fit of one joint.

    Parameters
    ----------
    params : dict
        ``fc`` [N m], ``fv`` [N m s/rad], ``fs`` [N m], ``vs`` [rad/s], plus any
        extra linear parameters by name (e.g. ``B`` [kg m^2], ``K`` [N m/rad]).
    std : dict
        Standard deviation of each parameter (same keys).
    rel_std : dict
        Relative standard deviation [%] of each parameter.
    v_smooth : float
        The (fixed) smoothing velocity [rad/s].
    rmse : float
        Root-mean-square residual [N m].
    stribeck : bool
        False when the Stribeck term was left out (``fs = 0``).
    info : dict
        Further diagnostics of the fit.
    """

    params: dict
    std: dict
    rel_std: dict
    v_smooth: float
    rmse: float
    stribeck: bool = True
    info: dict = field(default_factory=dict)

    def torque(self, v) -> np.ndarray:
        """Identified friction torque [N m] at velocity ``v`` [rad/s]."""
        p = self.params
        return friction_law(np.asarray(v, dtype=np.float64), p["fc"], p["fv"], p["fs"], p["vs"], self.v_smooth)


def _columns(v, extra, vs, v_smooth, stribeck):
    th = np.tanh(v / v_smooth)
    cols = [extra] if extra is not None and extra.shape[1] else []
    cols += [th[:, None], v[:, None]]
    if stribeck:
        cols.append((np.exp(-((v / vs) ** 2)) * th)[:, None])
    return np.hstack(cols)


def friction_columns(v: np.ndarray, vs: float, v_smooth: float, stribeck: bool = True,
                     extra: np.ndarray | None = None) -> np.ndarray:
    """The linear design of `fit_friction` at a Stribeck velocity ``vs``, shape (N, e + 2 + stribeck).

    ``[extra, tanh(v / v_smooth), v, exp(-(v / vs)^2) tanh(v / v_smooth)]``: the
    columns of ``extra`` first, then those of ``fc``, ``fv`` and ``fs``.

    Parameters
    ----------
    v : ndarray, shape (N,)
        Velocity [rad/s].
    vs, v_smooth : float
        Stribeck and smoothing velocities [rad/s].
    stribeck : bool
        With the Stribeck column.
    extra : ndarray, shape (N, e), optional
        Further linear columns.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if extra is not None:
        extra = np.asarray(extra, dtype=np.float64).reshape(v.size, -1)
    return _columns(v, extra, float(vs), float(v_smooth), bool(stribeck))


def fit_friction(
    v: np.ndarray,
    y: np.ndarray,
    v_smooth: float,
    extra: np.ndarray | None = None,
    extra_names: tuple = (),
    stribeck: bool = True,
    vs_bounds: tuple = (0.005, 1.0),
) -> FrictionFit:
    """Fit ``y = extra @ c + tau_f(v)`` for one joint by separable non-linear least squares.

    Parameters
    ----------
    v : ndarray, shape (N,)
        Velocity [rad/s] of the friction interface.
    y : ndarray, shape (N,)
        Torque [N m] to explain.
    v_smooth : float
        Known smoothing velocity of the Coulomb term [rad/s].
    extra : ndarray, shape (N, e), optional
        Further linear columns (e.g. acceleration and deflection).
    extra_names : tuple of str, length e
        Names of the extra parameters.
    stribeck : bool
        Fit the Stribeck term (``fs``, ``vs``); otherwise Coulomb + viscous only.
    vs_bounds : (float, float)
        Search interval of the Stribeck velocity [rad/s].

    Raises
    ------
    RankDeficientError
        The velocities do not excite the friction model (e.g. one sign only,
        or too few samples); the message gives the numbers.
    """
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if y.shape != v.shape:
        raise DimensionError(f"y: expected shape {v.shape} like v, got {y.shape}")
    if extra is not None:
        extra = np.asarray(extra, dtype=np.float64)
        if extra.ndim == 1:
            extra = extra[:, None]
        if extra.shape[0] != v.shape[0]:
            raise DimensionError(f"extra: expected shape ({v.shape[0]}, e), got {extra.shape}")
        if len(extra_names) != extra.shape[1]:
            raise DimensionError(f"extra_names: expected {extra.shape[1]} names, got {len(extra_names)}")
    for name, a in (("v", v), ("y", y), ("extra", extra)):
        if a is not None and not np.all(np.isfinite(a)):
            raise NonFiniteError(f"{name}: expected finite values, got NaN or inf")
    n_lin = (0 if extra is None else extra.shape[1]) + 2 + int(stribeck)
    if v.size < 3 * n_lin:
        raise RankDeficientError(
            f"friction fit: rank deficient, {v.size} samples for {n_lin + int(stribeck)} parameters (recording too short)"
        )
    n_pos, n_neg = int(np.count_nonzero(v > v_smooth)), int(np.count_nonzero(v < -v_smooth))
    if min(n_pos, n_neg) < max(3, n_lin):
        raise RankDeficientError(
            f"friction fit: rank deficient, velocity excites one direction only ({n_pos} samples above "
            f"+{v_smooth:g} rad/s, {n_neg} below -{v_smooth:g} rad/s); Coulomb and viscous friction are not separable"
        )
    names = list(extra_names) + ["fc", "fv"] + (["fs"] if stribeck else [])

    def inner(vs):
        W = _columns(v, extra, vs, v_smooth, stribeck)
        c, *_ = np.linalg.lstsq(W, y, rcond=None)
        return c, y - W @ c

    if stribeck:
        lo, hi = np.log(vs_bounds[0]), np.log(vs_bounds[1])
        grid = np.linspace(lo, hi, 25)
        costs = [float(np.sum(inner(np.exp(g))[1] ** 2)) for g in grid]
        i = int(np.argmin(costs))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        opt = scipy.optimize.minimize_scalar(
            lambda g: float(np.sum(inner(np.exp(g))[1] ** 2)), bounds=(a, b), method="bounded",
            options={"xatol": 1e-6},
        )
        vs0 = float(np.exp(opt.x))
        c0, _ = inner(vs0)
        W0 = _columns(v, extra, vs0, v_smooth, True)
        check_excitation(W0, names)

        n_e = n_lin - 3

        def resid(p):
            vs = p[-1]
            return _columns(v, extra, vs, v_smooth, True) @ p[:-1] - y

        def jac(p):
            vs = p[-1]
            W = _columns(v, extra, vs, v_smooth, True)
            fs = p[n_e + 2]
            dvs = fs * np.tanh(v / v_smooth) * np.exp(-((v / vs) ** 2)) * 2.0 * v**2 / vs**3
            return np.hstack([W, dvs[:, None]])

        x0 = np.concatenate([c0, [vs0]])
        lb = np.full(x0.size, -np.inf)
        ub = np.full(x0.size, np.inf)
        lb[-1], ub[-1] = vs_bounds
        x0[-1] = np.clip(x0[-1], vs_bounds[0] * (1 + 1e-9), vs_bounds[1] * (1 - 1e-9))
        sol = scipy.optimize.least_squares(resid, x0, jac=jac, bounds=(lb, ub), method="trf", x_scale="jac",
                                           xtol=1e-12, ftol=1e-12, gtol=1e-12)
        x = sol.x
        r = sol.fun
        J = jac(x)
        dof = max(v.size - x.size, 1)
        s2 = float(np.sum(r**2) / dof)
        try:
            cov = s2 * np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError as exc:
            raise RankDeficientError(f"friction fit: rank deficient Jacobian at the solution: {exc}") from exc
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        names_all = names + ["vs"]
        rmse = float(np.sqrt(np.mean(r**2)))
        info = {"nfev": int(sol.nfev), "vs_projection": vs0}
    else:
        W = _columns(v, extra, 1.0, v_smooth, False)
        res = ols(W, y, names)
        x, std = res.x, res.std
        names_all = names
        rmse = float(np.sqrt(np.mean(res.residual**2)))
        info = {"condition_number": res.condition_number}
    params = {k: float(val) for k, val in zip(names_all, x)}
    stds = {k: float(s) for k, s in zip(names_all, std)}
    if not stribeck:
        params.update(fs=0.0, vs=0.1)
        stds.update(fs=0.0, vs=0.0)
    rel = {k: (100.0 * stds[k] / abs(params[k]) if params[k] != 0 else float("inf")) for k in params}
    return FrictionFit(params, stds, rel, float(v_smooth), rmse, stribeck, info)


def fit_motor_side(
    ddtheta: np.ndarray,
    deflection: np.ndarray,
    dtheta: np.ndarray,
    tau_m: np.ndarray,
    v_smooth: float,
    stribeck: bool = True,
) -> FrictionFit:
    """Rotor inertia, spring stiffness and motor friction of one joint from the motor side.

    Fits ``tau_m = B theta'' + K (theta - q) + tau_f,motor(theta')`` (see the
    module docstring); the result's ``params`` hold ``B`` [kg m^2], ``K``
    [N m/rad] and the friction parameters.

    Parameters
    ----------
    ddtheta : ndarray, shape (N,)
        Motor acceleration [rad/s^2] (offline, zero-phase differentiated).
    deflection : ndarray, shape (N,)
        Spring deflection ``theta - q`` [rad].
    dtheta : ndarray, shape (N,)
        Motor velocity [rad/s].
    tau_m : ndarray, shape (N,)
        Motor torque [N m].
    v_smooth : float
        Smoothing velocity of the motor friction's Coulomb term [rad/s].
    """
    ddtheta = np.asarray(ddtheta, dtype=np.float64).reshape(-1)
    deflection = np.asarray(deflection, dtype=np.float64).reshape(-1)
    if not (ddtheta.shape == deflection.shape == np.shape(dtheta) == np.shape(tau_m)):
        raise DimensionError(
            f"ddtheta, deflection, dtheta, tau_m: expected equal shapes (N,), got {ddtheta.shape}, "
            f"{deflection.shape}, {np.shape(dtheta)}, {np.shape(tau_m)}"
        )
    extra = np.column_stack([ddtheta, deflection])
    return fit_friction(dtheta, tau_m, v_smooth, extra=extra, extra_names=("B", "K"), stribeck=stribeck)


@dataclass(frozen=True)
class StiffnessFit:
    """Spring stiffness from torque against deflection.

    Parameters
    ----------
    K : float
        Stiffness [N m/rad] (slope through the origin).
    std : float
        Its standard deviation [N m/rad].
    rmse : float
        Residual [N m].
    """

    K: float
    std: float
    rmse: float


def fit_stiffness(torque: np.ndarray, deflection: np.ndarray) -> StiffnessFit:
    """Least-squares slope of ``torque = K deflection`` (a spring at rest length zero).

    Parameters
    ----------
    torque : ndarray, shape (N,)
        Spring torque [N m].
    deflection : ndarray, shape (N,)
        Deflection ``theta - q`` [rad].
    """
    res = ols(np.asarray(deflection, dtype=np.float64).reshape(-1, 1), np.asarray(torque, dtype=np.float64).reshape(-1),
              ["K"])
    return StiffnessFit(float(res.x[0]), float(res.std[0]), float(np.sqrt(np.mean(res.residual**2))))
