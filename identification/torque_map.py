"""The torque map of a robot that logs its own model torque: a per-joint gain, offset and friction.

For a robot without a dynamic model in this library (a commercial arm whose
controller logs its model torque ``tau_dyn``), the map `vsadyn.TorqueMap`::

    tau_m,j ~ a_j tau_dyn,j + b_j + tau_f,j(q'_j)

is identified per joint by the separable non-linear least squares of
`identification.friction.fit_friction` (``a``, ``b`` as extra linear columns,
Coulomb + viscous + Stribeck friction), from collision-free recordings. The
detector on its residual (`observers.TorqueMapResidualDetector`) thresholds
what the map leaves unexplained.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from vsadyn.detector import as_recording_list, require_signals
from vsadyn.errors import TrainingDataError
from vsadyn.model import Friction, TorqueMap
from vsadyn.recording import Recording

from .friction import fit_friction

__all__ = ["fit_torque_map", "V_SMOOTH"]

#: default smoothing velocity of the map's Coulomb term [rad/s]
V_SMOOTH = 0.02


def fit_torque_map(
    recordings: Recording | Sequence[Recording],
    v_smooth: float = V_SMOOTH,
    stribeck: bool = True,
    torque_signal: str = "tau_m",
    reference_signal: str = "tau_dyn",
    velocity_signal: str = "dq",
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

    Returns
    -------
    TorqueMap
        ``info["joints"]`` lists per joint the parameters, the fit's RMSE and the
        parameters' relative standard deviations [%].
    """
    recs = as_recording_list(recordings)
    nj = recs[0].n_joints
    for r in recs:
        require_signals(r, (torque_signal, reference_signal, velocity_signal), "the torque map")
        if r.n_joints != nj:
            raise TrainingDataError(f"fit_torque_map: expected recordings of {nj} joints, got {r.n_joints}")
    v = np.concatenate([r.signal(velocity_signal) for r in recs])
    y = np.concatenate([r.signal(torque_signal) for r in recs])
    ref = np.concatenate([r.signal(reference_signal) for r in recs])
    fits = []
    for j in range(nj):
        extra = np.column_stack([ref[:, j], np.ones(v.shape[0])])
        fits.append(fit_friction(v[:, j], y[:, j], v_smooth, extra=extra, extra_names=("a", "b"), stribeck=stribeck))
    friction = Friction(
        coulomb=np.array([f.params["fc"] for f in fits]),
        viscous=np.array([f.params["fv"] for f in fits]),
        stribeck=np.array([f.params["fs"] for f in fits]),
        v_stribeck=np.array([f.params["vs"] for f in fits]),
        v_smooth=np.full(nj, float(v_smooth)),
    )
    joints = [{"joint": j + 1, **{k: float(val) for k, val in f.params.items()}, "rmse": float(f.rmse),
               **{f"rel_std_{k}": float(val) for k, val in f.rel_std.items()}} for j, f in enumerate(fits)]
    return TorqueMap(gain=np.array([f.params["a"] for f in fits]), offset=np.array([f.params["b"] for f in fits]),
                     friction=friction, torque_signal=torque_signal, reference_signal=reference_signal,
                     velocity_signal=velocity_signal,
                     info={"joints": joints, "n_samples": int(v.shape[0]), "n_recordings": len(recs)})
