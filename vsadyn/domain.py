"""The validity domain of an identified model: the range of inputs its calibration saw.

An identified term is only known where its data were: a spring law between the
deflections it was fitted on, a link model at the velocities and payloads it
was excited with. `ValidityDomain` records those ranges, per joint and (for the
springs) per stiffness level:

==============  ==================================================  ============
quantity        range recorded (``[min, max]``)                     per
==============  ==================================================  ============
deflection      ``theta - q`` [rad]                                 joint, level
torque          the reported joint torque ``tau_J`` [N m]           joint, level
velocity        the link velocity ``dq`` [rad/s]                    joint
payload_mass    the declared payload's mass [kg] (0 without one)    arm
signals         any named signal (`Recording.signal`), optional     joint
==============  ==================================================  ============

``signals`` holds the ranges of further inputs by signal name, e.g. a torque
map's reference torque ``tau_dyn`` and angle ``q`` (`identification.fit_torque_map`):
a model that is no spring law still says where its data end.

`ValidityDomain.outside` answers, for every sample of any `Recording`, whether
it lies outside: a sample at a level the calibration never held is outside,
and so is one beyond a range widened by ``margin`` (a share of each range's
span on either side, for the noise the raw signals carry beyond the filtered
calibration's). `ValidityDomain.share_outside` gives the share per level, what
a report prints. The identification stores the domain in the model's
``info["domain"]`` (`ValidityDomain.of`), so that a detector or a wrapper can
read it from the model it was given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError, DataFileError, DimensionError

__all__ = ["ValidityDomain", "DOMAIN_MARGIN", "QUANTITIES"]

#: each range is widened by this share of its span on either side
DOMAIN_MARGIN = 0.05
#: the quantities a domain checks, in report order
QUANTITIES = ("deflection", "torque", "velocity", "payload_mass")


def _span(lo_hi: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = lo_hi[..., 0], lo_hi[..., 1]
    w = (hi - lo) * margin
    return lo - w, hi + w


@dataclass
class ValidityDomain:
    """The ranges of a model's calibration data (see the module docstring).

    Parameters
    ----------
    deflection, torque : dict level -> ndarray, shape (nj, 2)
        Per stiffness level the calibration held, ``[min, max]`` per joint [rad], [N m].
    velocity : ndarray, shape (nj, 2)
        ``[min, max]`` of the link velocity per joint [rad/s].
    payload_mass : ndarray, shape (2,)
        ``[min, max]`` of the declared payload mass [kg].
    margin : float
        Share of each span added on either side (`DOMAIN_MARGIN`).
    signals : dict name -> ndarray, shape (nj, 2)
        ``[min, max]`` per joint of further signals by name (`Recording.signal`); default none.
    """

    deflection: dict = field(default_factory=dict)
    torque: dict = field(default_factory=dict)
    velocity: np.ndarray | None = None
    payload_mass: np.ndarray = field(default_factory=lambda: np.zeros(2))
    margin: float = DOMAIN_MARGIN
    signals: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ConfigError(f"margin: expected a share >= 0, got {self.margin!r}")
        nj = None
        for name in ("deflection", "torque"):
            table = {}
            for lv, r in dict(getattr(self, name)).items():
                a = np.asarray(r, dtype=np.float64)
                if a.ndim != 2 or a.shape[1] != 2 or (nj is not None and a.shape[0] != nj):
                    raise DimensionError(f"{name}[{lv}]: expected shape (nj, 2), got {a.shape}")
                if not np.all(np.isfinite(a)) or np.any(a[:, 0] > a[:, 1]):
                    raise ConfigError(f"{name}[{lv}]: expected finite [min, max] ranges, got {a.tolist()}")
                nj = a.shape[0]
                table[int(lv)] = a
            setattr(self, name, table)
        if set(self.deflection) != set(self.torque):
            raise ConfigError(f"deflection, torque: expected the same levels, got {sorted(self.deflection)} and "
                              f"{sorted(self.torque)}")
        if self.velocity is not None:
            v = np.asarray(self.velocity, dtype=np.float64)
            if v.ndim != 2 or v.shape[1] != 2 or (nj is not None and v.shape[0] != nj):
                raise DimensionError(f"velocity: expected shape (nj, 2), got {v.shape}")
            self.velocity = v
        p = np.asarray(self.payload_mass, dtype=np.float64)
        if p.shape != (2,) or not np.all(np.isfinite(p)) or p[0] > p[1]:
            raise ConfigError(f"payload_mass: expected a finite [min, max] [kg], got {p.tolist()}")
        self.payload_mass = p
        sig = {}
        for name, r in dict(self.signals).items():
            if name in QUANTITIES + ("level",):
                raise ConfigError(f"signals: {name!r} is a quantity of the domain, not a signal name")
            a = np.asarray(r, dtype=np.float64)
            if a.ndim != 2 or a.shape[1] != 2:
                raise DimensionError(f"signals[{name!r}]: expected shape (nj, 2), got {a.shape}")
            if not np.all(np.isfinite(a)) or np.any(a[:, 0] > a[:, 1]):
                raise ConfigError(f"signals[{name!r}]: expected finite [min, max] ranges, got {a.tolist()}")
            sig[str(name)] = a
        self.signals = sig

    @property
    def levels(self) -> list[int]:
        """The stiffness levels the calibration held."""
        return sorted(self.deflection)

    # ---------------------------------------------------------------------------- the question
    def outside(self, rec: Any, detail: bool = False) -> np.ndarray | dict[str, np.ndarray]:
        """Whether each sample of ``rec`` lies outside the domain.

        Parameters
        ----------
        rec : vsadyn.Recording
            Any recording with ``q`` and ``dq``; the deflection and torque are
            checked where it has ``theta``, ``tau_J`` and ``stiffness_level``, the
            payload where it declares one (``payload_mass``).
        detail : bool
            Return each quantity's mask instead of their union.

        Returns
        -------
        ndarray of bool, shape (N,)
            True where any quantity of any joint is outside (or, with ``detail``,
            a dict quantity -> mask (N,), plus ``"level"``: a level the calibration
            never held, and one per name of ``signals``).

        Raises
        ------
        SignalError
            ``rec`` lacks a signal of ``signals``.
        """
        n = int(rec.n_samples)
        out = {k: np.zeros(n, dtype=bool) for k in QUANTITIES + ("level",)}
        if self.velocity is not None and rec.dq is not None:
            if rec.dq.shape[1] != self.velocity.shape[0]:
                raise DimensionError(f"recording: expected {self.velocity.shape[0]} joints, got {rec.dq.shape[1]}")
            lo, hi = _span(self.velocity, self.margin)
            out["velocity"] = np.any((rec.dq < lo) | (rec.dq > hi), axis=1)
        lvl = rec.stiffness_level
        if lvl is not None and (self.deflection or rec.theta is not None):
            known = np.isin(lvl, self.levels)
            out["level"] = np.any(~known, axis=1)
            d = None if rec.theta is None else rec.theta - rec.q
            for lv in self.levels:
                at = lvl == lv
                if not at.any():
                    continue
                for name, x in (("deflection", d), ("torque", rec.tau_J)):
                    if x is None:
                        continue
                    lo, hi = _span(getattr(self, name)[lv], self.margin)
                    out[name] |= np.any(at & ((x < lo) | (x > hi)), axis=1)
        m = getattr(rec, "payload_mass", None)
        if m is not None:
            lo, hi = _span(self.payload_mass, self.margin)
            m = np.asarray(m, dtype=np.float64)
            out["payload_mass"] = np.isfinite(m) & ((m < lo - 1e-12) | (m > hi + 1e-12))
        for name, r in self.signals.items():
            x = rec.signal(name)
            if x.shape[1] != r.shape[0]:
                raise DimensionError(f"recording: expected {r.shape[0]} joints of {name!r}, got {x.shape[1]}")
            lo, hi = _span(r, self.margin)
            out[name] = np.any((x < lo) | (x > hi), axis=1)
        if detail:
            return out
        return np.logical_or.reduce(list(out.values()))

    def share_outside(self, recordings: Any, by_level: bool = True) -> dict[str, Any]:
        """The share of samples outside the domain, over ``recordings``, and per quantity.

        Returns
        -------
        dict
            ``all`` (share over every sample), ``n_samples``, ``quantities``
            (share per quantity, `QUANTITIES`, ``"level"`` and each of ``signals``) and, with
            ``by_level``, ``levels``: the same per stiffness level (a sample
            counts at the level of its joints when they agree, else at
            ``"mixed"``).
        """
        recs = [recordings] if hasattr(recordings, "n_samples") else list(recordings)
        tot: dict[str, Any] = {}

        def add(key: str, masks: Mapping[str, np.ndarray], sel: np.ndarray) -> None:
            e = tot.setdefault(key, {"n": 0, "out": 0, **{q: 0 for q in masks}})
            e["n"] += int(sel.sum())
            e["out"] += int((np.logical_or.reduce(list(masks.values())) & sel).sum())
            for q, mk in masks.items():
                e[q] += int((mk & sel).sum())

        for r in recs:
            masks = self.outside(r, detail=True)
            add("all", masks, np.ones(r.n_samples, dtype=bool))
            if by_level and r.stiffness_level is not None:
                lv = r.stiffness_level
                same = np.all(lv == lv[:, :1], axis=1)
                for v in np.unique(lv[same, 0]):
                    add(str(int(v)), masks, same & (lv[:, 0] == v))
                if (~same).any():
                    add("mixed", masks, ~same)

        def shares(e: Mapping[str, int]) -> dict[str, Any]:
            n = max(e["n"], 1)
            return {"n_samples": e["n"], "share": e["out"] / n,
                    "quantities": {q: v / n for q, v in e.items() if q not in ("n", "out")}}

        res = shares(tot["all"]) if "all" in tot else {"n_samples": 0, "share": 0.0, "quantities": {}}
        if by_level:
            res["levels"] = {k: shares(v) for k, v in sorted(tot.items()) if k != "all"}
        return res

    # ---------------------------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        d = {"deflection": {str(k): v.tolist() for k, v in self.deflection.items()},
             "torque": {str(k): v.tolist() for k, v in self.torque.items()},
             "velocity": None if self.velocity is None else self.velocity.tolist(),
             "payload_mass": self.payload_mass.tolist(), "margin": float(self.margin)}
        if self.signals:  # a domain without signals keeps its earlier form
            d["signals"] = {k: v.tolist() for k, v in self.signals.items()}
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ValidityDomain":
        if not isinstance(d, Mapping):
            raise DataFileError(f"domain: expected an object, got {type(d).__name__}")
        unknown = set(d) - {"deflection", "torque", "velocity", "payload_mass", "margin", "signals"}
        if unknown:
            raise DataFileError(f"domain: unknown entries {sorted(unknown)}")
        try:
            return cls(deflection={int(k): v for k, v in d.get("deflection", {}).items()},
                       torque={int(k): v for k, v in d.get("torque", {}).items()},
                       velocity=d.get("velocity"), payload_mass=d.get("payload_mass", [0.0, 0.0]),
                       margin=float(d.get("margin", DOMAIN_MARGIN)), signals=dict(d.get("signals") or {}))
        except (TypeError, ValueError) as exc:
            raise DataFileError(f"domain: {exc}") from exc

    @classmethod
    def of(cls, model: Any) -> "ValidityDomain | None":
        """The domain an identified model carries (``model.info["domain"]``), or None."""
        d = getattr(model, "info", {}).get("domain")
        return None if d is None else cls.from_dict(d)
