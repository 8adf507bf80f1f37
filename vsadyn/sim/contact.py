"""Human collisions: an operator's tool pushing on a link.

Contact model (documented assumption): the tool pushes normal to the link at a
fixed distance ``point`` from the link's joint, with a smooth force profile
prescribed in time (the operator's hand drives the tool; the arm's reaction is
too small to change it)::

    F(tau) = F_peak * (1 - cos(pi tau / t_r)) / 2                 0 <= tau < t_r
    F(tau) = F_peak * (1 + cos(pi (tau - t_r) / (d - t_r))) / 2   t_r <= tau < d

with rise time ``t_r`` and duration ``d``; ``direction`` (+1 / -1) says on which
side of the link the tool pushes (+1 along the link's left normal). The tool's
limit switch closes while ``F > switch_threshold``: that is the label.

External joint torque ``tau_ext = J_c(q)^T F n``. On link 1 (index 0) at distance
``s`` from joint 1: ``tau_ext = F dir [s, 0]``. On link 2 (index 1) at distance
``s`` from joint 2: ``tau_ext = F dir [a . R(q2) e_x + s, s]``, i.e.
``[l1 cos q2 + s, s]`` for joint 2 on link 1's x axis.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["Collision", "sample_collisions", "force_profile", "contact_torque", "collision_tracks", "switch_label"]


@dataclass(frozen=True)
class Collision:
    """One contact event.

    Parameters
    ----------
    onset : float
        Start of contact [s] (recording time).
    link : int
        0 (link 1) or 1 (link 2).
    point : float
        Distance of the contact from the link's joint [m].
    peak : float
        Peak force [N].
    rise : float
        Time from onset to peak [s].
    duration : float
        Total contact time [s] (> rise).
    direction : int
        +1 pushes along the link's left normal, -1 the other way.
    """

    onset: float
    link: int
    point: float
    peak: float
    rise: float
    duration: float
    direction: int = 1

    def __post_init__(self) -> None:
        if self.link not in (0, 1):
            raise ConfigError(f"collision link: expected 0 or 1, got {self.link!r}")
        if not (0 < self.rise < self.duration):
            raise ConfigError(f"collision: expected 0 < rise < duration, got rise={self.rise}, duration={self.duration}")
        if not (self.peak >= 0 and self.point >= 0):
            raise ConfigError("collision: expected non-negative peak force and point")
        if self.direction not in (-1, 1):
            raise ConfigError(f"collision direction: expected +1 or -1, got {self.direction!r}")

    @property
    def end(self) -> float:
        return self.onset + self.duration

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def switch_label(force: Any, switch_threshold: float) -> np.ndarray:
    """The collision tool's limit switch: 1 while the contact force exceeds ``switch_threshold`` [N] (the label).

    Parameters
    ----------
    force : array_like, shape (N,)
        Contact force magnitude [N] (0 when there is no contact).
    switch_threshold : float
        The switch's closing force [N] (``collision.switch_threshold``), non-negative.

    Returns
    -------
    ndarray of int8, shape (N,)
    """
    thr = float(switch_threshold)
    if not (np.isfinite(thr) and thr >= 0.0):
        raise ConfigError(f"switch_threshold: expected a non-negative force [N], got {switch_threshold!r}")
    return (np.asarray(force, dtype=np.float64) > thr).astype(np.int8)


def force_profile(c: Collision, t: np.ndarray) -> np.ndarray:
    """Contact force magnitude [N] of collision ``c`` at times ``t`` (0 outside the event)."""
    tau = np.asarray(t, dtype=np.float64) - c.onset
    f = np.zeros_like(tau)
    up = (tau >= 0) & (tau < c.rise)
    dn = (tau >= c.rise) & (tau < c.duration)
    f[up] = 0.5 * c.peak * (1 - np.cos(np.pi * tau[up] / c.rise))
    f[dn] = 0.5 * c.peak * (1 + np.cos(np.pi * (tau[dn] - c.rise) / (c.duration - c.rise)))
    return f


def sample_collisions(
    rng: np.random.Generator,
    duration: float,
    links: Sequence[int],
    link_lengths: tuple[float, float],
    cfg: Mapping[str, Any],
) -> list[Collision]:
    """Random collisions over a recording of ``duration`` [s] (config section ``collision``).

    Onsets follow a renewal process: the first at ``first_onset``, each next one
    ``gap`` after the previous event ended; the link is drawn uniformly from
    ``links``; an event that would end within ``end_margin`` of the end is dropped.
    Peak forces: a share ``light_fraction`` of light touches from ``light_force``,
    the rest from ``force`` (both uniform).
    """
    links = tuple(int(k) for k in links)
    if not links or any(k not in (0, 1) for k in links):
        raise ConfigError(f"collision_links: expected a non-empty subset of (0, 1), got {links}")
    out: list[Collision] = []
    t = float(rng.uniform(*cfg["first_onset"]))
    while True:
        link = links[int(rng.integers(len(links)))]
        d = float(rng.uniform(*cfg["duration"]))
        r = float(rng.uniform(*cfg["rise"]))
        r = min(r, 0.5 * d)
        light = rng.random() < float(cfg["light_fraction"])
        peak = float(rng.uniform(*(cfg["light_force"] if light else cfg["force"])))
        point = float(rng.uniform(*cfg["point"])) * link_lengths[link]
        direction = 1 if rng.random() < 0.5 else -1
        if t + d > duration - float(cfg["end_margin"]):
            break
        out.append(Collision(t, link, point, peak, r, d, direction))
        t = t + d + float(rng.uniform(*cfg["gap"]))
    return out


def collision_tracks(collisions: Sequence[Collision], t: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample contact signals on the grid ``t`` (shape (N,)).

    Returns ``force`` (magnitude [N]), ``signed`` (force times direction [N]),
    ``point`` [m], ``link`` (int8, -1 outside contact) and ``index`` (int32 event
    index, -1 outside). Events must not overlap.
    """
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    force = np.zeros(n)
    signed = np.zeros(n)
    point = np.zeros(n)
    link = np.full(n, -1, dtype=np.int8)
    index = np.full(n, -1, dtype=np.int32)
    for i, c in enumerate(sorted(collisions, key=lambda c: c.onset)):
        k0 = int(np.searchsorted(t, c.onset, side="left"))
        k1 = int(np.searchsorted(t, c.end, side="left"))
        if k1 <= k0:
            continue
        if np.any(index[k0:k1] >= 0):
            raise ConfigError(f"collisions overlap at t = {c.onset:.3f} s")
        f = force_profile(c, t[k0:k1])
        force[k0:k1] = f
        signed[k0:k1] = f * c.direction
        point[k0:k1] = c.point
        link[k0:k1] = c.link
        index[k0:k1] = i
    return {"force": force, "signed": signed, "point": point, "link": link, "index": index}


def contact_torque(
    q: np.ndarray, signed_force: np.ndarray, point: np.ndarray, link: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """True external joint torque ``J_c(q)^T F n`` [N m], shape (..., 2).

    Parameters
    ----------
    q : ndarray, shape (..., 2)
        Link angles [rad].
    signed_force, point : ndarray, shape (...)
        Force times direction [N] and distance from the link's joint [m].
    link : ndarray, shape (...)
        Contact link (0, 1; anything else means no contact).
    a : ndarray, shape (2,)
        Joint 2 position in link 1's frame [m].
    """
    q2 = q[..., 1]
    on1 = (link == 1).astype(np.float64)
    on0 = (link == 0).astype(np.float64)
    lever = a[0] * np.cos(q2) + a[1] * np.sin(q2)
    t0 = signed_force * (on0 * point + on1 * (lever + point))
    t1 = signed_force * on1 * point
    return np.stack([t0, t1], -1)
