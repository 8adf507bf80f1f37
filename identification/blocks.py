"""Opt-in regressor blocks of `identification.identify`: the terms a realistic arm has beyond the rigid model.

Each block is a set of columns added to one side of the regression (or a known
torque taken off its left-hand side), switched on by name in ``identify(...,
blocks=...)``. With deflection ``d = theta - q`` [rad] and its rate ``d'``:

============  ======================================================================================  ===========
block         columns (per joint j, acting on joint j only)                                           side
============  ======================================================================================  ===========
position      ``1, cos q_j, sin q_j, ..., cos(n q_j), sin(n q_j)`` (``n`` = ``harmonics``, default 2):  link
              a position-dependent torque ``tau_pos,j(q_j)`` (a cable's pull, an offset), coefficients
              ``[c0, a1, b1, a2, b2]`` [N m]
spring        ``d, d u^2 / (1 + u^2)`` (``u = K_l d / T_l``) at every level the recordings hold: ``K_l``  motor
              and the bounded hardening ``c_l`` per level (`identification.springs`; ``tau_m - B theta''
              - tau_f,motor`` against ``d``), then known on the link side's left-hand side
hysteresis    ``-tanh(d'_j / v_h)`` (a Coulomb-like deflection hysteresis ``H``, the limit of a Dahl   link
              model with a short memory) and ``K_l tanh(d_j / d_w)`` (a lost motion of half-width
              ``w`` seen through the spring) [N m, rad]
payload       none: the declared payload's torque (``Y(q, q', q'')`` of the carrying link times the   link
              payload's parameters; a recording's declaration, or one `vsadyn.Payload` such as
              `identification.identify_payload` gives) is taken off the left-hand side
============  ======================================================================================  ===========

**A block the data cannot excite is reported, never fitted.** `excitation_report`
gives, per block, the condition number of its (unit-norm) columns after the
other columns are projected out, and each column's share of its variance that
the other columns do not explain (``share``: 1 for a column the excitation
reveals on its own, 0 for one the rest already spans, e.g. ``cos q_1`` beside
link 1's gravity columns). A column whose share is below ``min_share`` is
dropped (its coefficient 0); a block whose remaining condition number exceeds
``max_condition`` is dropped whole. The report says which.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from vsadyn.errors import ConfigError, DimensionError
from vsadyn.model import ArmModel, position_basis
from vsadyn.payload import Payload, payload_runs
from vsadyn.recording import Recording

__all__ = ["BLOCKS", "check_blocks", "position_columns", "position_names", "hysteresis_columns", "hysteresis_names",
           "spring_columns", "payload_torque", "excitation_report", "MIN_SHARE", "MAX_CONDITION"]

#: the blocks, in the order their columns follow the rigid model's
BLOCKS = ("position", "spring", "hysteresis", "payload")
#: a column whose share of variance the other columns leave is below this is not fitted (0.5 %: the excitation floor
#: of every identified term, `identification.springs` too)
MIN_SHARE = 0.005
#: a block whose projected columns' condition number exceeds this is not fitted
MAX_CONDITION = 1e4


def check_blocks(blocks: Sequence[str] | None) -> tuple[str, ...]:
    """The blocks as a tuple in `BLOCKS` order; `ConfigError` for an unknown name."""
    if blocks is None:
        return ()
    if isinstance(blocks, str):
        blocks = (blocks,)
    bad = [b for b in blocks if b not in BLOCKS]
    if bad:
        raise ConfigError(f"blocks: expected names among {list(BLOCKS)}, got {bad}")
    return tuple(b for b in BLOCKS if b in blocks)


def position_names(nj: int, harmonics: int) -> list[str]:
    """Column names of the position block, e.g. ``"pos2_cos1"``."""
    out = []
    for j in range(nj):
        out.append(f"pos{j + 1}_c0")
        for k in range(1, harmonics + 1):
            out += [f"pos{j + 1}_cos{k}", f"pos{j + 1}_sin{k}"]
    return out


def position_columns(q: np.ndarray, harmonics: int = 2) -> np.ndarray:
    """The position block, shape (N, nj, nj (1 + 2 harmonics)): joint j's Fourier columns on row j.

    The columns are `vsadyn.model.position_basis` (the law's one home), laid
    out block-diagonally so that joint j's coefficients act on joint j only.

    Parameters
    ----------
    q : ndarray, shape (N, nj)
        Link angle [rad].
    harmonics : int
        Highest harmonic (>= 0; 0 is a constant torque per joint).
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2:
        raise DimensionError(f"q: expected shape (N, nj), got {q.shape}")
    basis = position_basis(q, harmonics)
    n, nj, w = basis.shape
    out = np.zeros((n, nj, nj * w))
    for j in range(nj):
        out[:, j, j * w:(j + 1) * w] = basis[:, j]
    return out


def hysteresis_names(nj: int) -> list[str]:
    """Column names of the hysteresis block: ``"hyst1"`` (H [N m]), ``"lost1"`` (w [rad]), ..."""
    return [n for j in range(nj) for n in (f"hyst{j + 1}", f"lost{j + 1}")]


def hysteresis_columns(d: np.ndarray, dd: np.ndarray, K: np.ndarray, rate: float, scale: float) -> np.ndarray:
    """The hysteresis block, shape (N, nj, 2 nj): ``-tanh(d'_j / rate)`` and ``K_j tanh(d_j / scale)`` on row j.

    Parameters
    ----------
    d, dd : ndarray, shape (N, nj)
        Deflection [rad] and its rate [rad/s].
    K : ndarray, shape (N, nj)
        Each sample's spring stiffness [N m/rad].
    rate, scale : float
        The smoothing rate ``v_h`` [rad/s] and deflection ``d_w`` [rad].
    """
    d, dd, K = (np.asarray(a, dtype=np.float64) for a in (d, dd, K))
    if d.ndim != 2 or dd.shape != d.shape or K.shape != d.shape:
        raise DimensionError(f"d, dd, K: expected equal shapes (N, nj), got {d.shape}, {dd.shape}, {K.shape}")
    if not (np.isfinite(rate) and rate > 0 and np.isfinite(scale) and scale > 0):
        raise ConfigError(f"rate, scale: expected > 0, got {rate!r}, {scale!r}")
    n, nj = d.shape
    out = np.zeros((n, nj, 2 * nj))
    for j in range(nj):
        out[:, j, 2 * j] = -np.tanh(dd[:, j] / rate)
        out[:, j, 2 * j + 1] = K[:, j] * np.tanh(d[:, j] / scale)
    return out


def spring_columns(d: np.ndarray, cubic: bool = True) -> np.ndarray:
    """The spring block of one joint at one level, shape (N, 1 + cubic): ``d`` and ``d^3``.

    Parameters
    ----------
    d : ndarray, shape (N,)
        Deflection [rad].
    """
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    return np.stack([d, d**3], axis=1) if cubic else d[:, None]


def payload_torque(model: ArmModel, rec: Recording, index: np.ndarray, q: np.ndarray, dq: np.ndarray,
                   ddq: np.ndarray, payload: Payload | str = "declared") -> np.ndarray:
    """The payload's torque at the kept samples of one recording, shape (N, nj) [N m].

    ``rnea(model + payload) - rnea(model)``: the dynamics are linear in the
    inertial parameters, so this is the carrying link's regressor times the
    payload's point-mass parameters, whatever the model's own inertias.

    Parameters
    ----------
    model : ArmModel
    rec : Recording
        The recording the samples come from (its declaration with ``"declared"``).
    index : ndarray of int, shape (N,)
        The kept samples' indices in ``rec``.
    q, dq, ddq : ndarray, shape (N, nj)
        The processed states at those samples.
    payload : vsadyn.Payload or "declared"
        One payload for every sample, or each sample's declaration (none: zero).
    """
    index = np.asarray(index, dtype=np.int64)
    out = np.zeros(q.shape)
    if isinstance(payload, Payload):
        runs = [(0, rec.n_samples, payload)]
    elif payload == "declared":
        runs = payload_runs(rec) or []
    else:
        raise ConfigError(f"payload: expected a vsadyn.Payload or 'declared', got {payload!r}")
    for a, b, p in runs:
        if p.mass == 0.0:
            continue
        m = (index >= a) & (index < b)
        if not m.any():
            continue
        out[m] = model.inverse_dynamics(q[m], dq[m], ddq[m], payload=p) - model.inverse_dynamics(q[m], dq[m], ddq[m])
    return out


def excitation_report(W: np.ndarray, columns: dict[str, np.ndarray], names: Sequence[str],
                      min_share: float = MIN_SHARE, max_condition: float = MAX_CONDITION) -> dict[str, Any]:
    """How well the data excite each block's columns, and which are fitted.

    Parameters
    ----------
    W : ndarray, shape (n, p)
        The whole (weighted) design matrix.
    columns : dict block -> ndarray of int
        Each block's column indices in ``W``.
    names : sequence of str, length p
        Every column's name.
    min_share, max_condition : float
        See the module docstring.

    Returns
    -------
    dict
        Per block: ``columns`` (names), ``share`` (per column), ``condition`` (of
        the kept projected columns; inf for none), ``fitted`` and ``dropped``
        (names), ``drop`` (indices in ``W``), ``excited`` (any column fitted).
    """
    W = np.asarray(W, dtype=np.float64)
    norms = np.linalg.norm(W, axis=0)
    Wn = W / np.where(norms > 0, norms, 1.0)
    out: dict[str, Any] = {}
    for block, cols in columns.items():
        cols = np.asarray(cols, dtype=np.int64)
        rest = np.setdiff1d(np.arange(W.shape[1]), np.concatenate([c for c in columns.values()]))
        # the other blocks' columns that are themselves fitted count as "the rest" too
        others = [np.setdiff1d(c, out[b]["drop"]) for b, c in columns.items() if b != block and b in out]
        rest = np.concatenate([rest] + others) if others else rest
        Q, _ = np.linalg.qr(Wn[:, rest]) if rest.size else (np.zeros((W.shape[0], 0)), None)
        B = Wn[:, cols]
        P = B - Q @ (Q.T @ B)
        share = np.where(norms[cols] > 0, np.sum(P**2, axis=0) / np.maximum(np.sum(B**2, axis=0), 1e-300), 0.0)
        keep = share >= min_share
        cond = float(np.linalg.cond(P[:, keep] / np.linalg.norm(P[:, keep], axis=0))) if keep.any() else float("inf")
        while keep.any() and not cond <= max_condition:
            # the least excited remaining column goes first
            worst = np.flatnonzero(keep)[np.argmin(share[keep])]
            keep[worst] = False
            cond = float(np.linalg.cond(P[:, keep] / np.linalg.norm(P[:, keep], axis=0))) if keep.any() \
                else float("inf")
        out[block] = {"columns": [names[c] for c in cols], "share": share.tolist(), "condition": cond,
                      "fitted": [names[c] for c in cols[keep]], "dropped": [names[c] for c in cols[~keep]],
                      "drop": cols[~keep].tolist(), "excited": bool(keep.any()),
                      "min_share": float(min_share), "max_condition": float(max_condition)}
    return out
