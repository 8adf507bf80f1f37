"""The payload description: what a cobot's user declares about the load the arm carries.

Every cobot controller asks for the same three things (Franka's "load" of the
end effector, Universal Robots' payload and centre of gravity, KUKA's and
Doosan's tool weight and centre of mass): the mass, its centre of mass in the
frame of the link that carries it (the flange), and which link that is. A
`Payload` is that declaration, or the result of `identification.identify_payload`,
or the simulator's true load; all three are the same object.

The dynamic effect is that of a point mass at ``com`` added to the link's body
(`vsadyn.ArmModel.with_payload`): the link's mass, first moment and inertia grow
by ``m``, ``m c`` and ``m (|c|^2 1 - c c^T)``, so that gravity, inertia and the
Coriolis terms include it.

A `vsadyn.Recording` carries the declared payload per sample (``payload_mass``,
``payload_com``: piecewise constant, changing at the logged grasp and release
events) and, where known, the true one (``payload_mass_true``,
``payload_com_true``); in a recording the payload sits on the last link (the
flange), as a cobot declares it. `payload_runs` cuts a recording into its
stretches of one payload.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError, DataFileError, DimensionError
from .fileio import atomic_write_json, read_json

__all__ = ["Payload", "PAYLOAD_FORMAT", "payload_runs"]

PAYLOAD_FORMAT = "vsadyn.Payload"


@dataclass(frozen=True)
class Payload:
    """A point-mass payload on one link of an arm.

    Parameters
    ----------
    mass : float
        Mass [kg], finite and >= 0 (0: no payload).
    com : sequence of 3 floats
        Centre of mass [m] in the frame of the link that carries it (Pinocchio's
        joint frame of that link); stored as a tuple of floats.
    link : int
        The link that carries it, 0-based as the joints (``-1``: the last link,
        the flange). `vsadyn.ArmModel.with_payload` checks it against the model.

    Raises
    ------
    ConfigError
        A mass that is negative or not finite, a centre of mass that is not
        finite, a link that is not an integer.
    DimensionError
        A centre of mass that is not 3 values.

    Examples
    --------
    >>> p = Payload(0.8, (0.2, 0.0, 0.0))
    >>> Payload.from_dict(p.to_dict()) == p
    True
    """

    mass: float
    com: tuple = (0.0, 0.0, 0.0)
    link: int = -1

    def __post_init__(self) -> None:
        try:
            m = float(self.mass)
        except (TypeError, ValueError):
            raise ConfigError(f"payload mass: expected a number [kg], got {self.mass!r}") from None
        if not (math.isfinite(m) and m >= 0):
            raise ConfigError(f"payload mass: expected a finite mass >= 0 [kg], got {self.mass!r}")
        try:
            c = np.asarray(self.com, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"payload com: expected 3 numbers [m], got {self.com!r}") from None
        if c.shape != (3,):
            raise DimensionError(f"payload com: expected shape (3,) (x, y, z in the link's frame), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ConfigError(f"payload com: expected finite values [m], got {c.tolist()}")
        if isinstance(self.link, bool) or not isinstance(self.link, (int, np.integer)):
            raise ConfigError(f"payload link: expected an integer link index (-1 for the last), got {self.link!r}")
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "com", tuple(float(v) for v in c))
        object.__setattr__(self, "link", int(self.link))

    @property
    def first_moment(self) -> np.ndarray:
        """``mass * com`` [kg m], shape (3,)."""
        return self.mass * np.asarray(self.com)

    def joint_index(self, n_joints: int) -> int:
        """The 0-based link index for an arm of ``n_joints`` joints; `ConfigError` if outside it."""
        j = self.link + n_joints if self.link < 0 else self.link
        if not 0 <= j < n_joints:
            raise ConfigError(f"payload link: expected a link of this arm (-{n_joints}..{n_joints - 1}), "
                              f"got {self.link}")
        return j

    # ------------------------------------------------------------- files
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description: ``{"format", "version", "mass", "com", "link"}``."""
        return {"format": PAYLOAD_FORMAT, "version": 1, "mass": self.mass, "com": list(self.com), "link": self.link}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Payload":
        """The payload of `to_dict`; `DataFileError` for any other description."""
        if not isinstance(d, Mapping) or d.get("format") != PAYLOAD_FORMAT or d.get("version") != 1:
            got = (d.get("format"), d.get("version")) if isinstance(d, Mapping) else type(d).__name__
            raise DataFileError(f"expected a {PAYLOAD_FORMAT} version 1 description, got {got!r}")
        try:
            return cls(mass=d["mass"], com=tuple(d["com"]), link=d.get("link", -1))
        except KeyError as exc:
            raise DataFileError(f"payload description lacks the entry {exc}") from exc
        except (ConfigError, DimensionError, TypeError) as exc:
            raise DataFileError(f"payload description is invalid: {exc}") from exc

    def save_json(self, path: str | Path) -> Path:
        """Write the payload as JSON, atomically."""
        return atomic_write_json(path, self.to_dict())

    @classmethod
    def load_json(cls, path: str | Path) -> "Payload":
        """Read a payload written by `save_json`; `DataFileError` for a bad file."""
        p = Path(path)
        try:
            return cls.from_dict(read_json(p, "payload file"))
        except DataFileError as exc:
            raise DataFileError(f"{p}: {exc}") from exc


def payload_runs(recording: Any, truth: bool = False) -> list[tuple[int, int, Payload]] | None:
    """The stretches of one payload of a recording: ``[(start, stop, Payload), ...]`` covering every sample.

    Parameters
    ----------
    recording : vsadyn.Recording
    truth : bool
        The true payload (``payload_mass_true``, ``payload_com_true``) instead of the declared one.

    Returns
    -------
    list of (int, int, Payload) or None
        Sample ranges ``start:stop`` in time order with the payload on the last
        link (``link=-1``); None when the recording carries no such payload.
    """
    suffix = "_true" if truth else ""
    mass = getattr(recording, "payload_mass" + suffix, None)
    com = getattr(recording, "payload_com" + suffix, None)
    if mass is None or com is None:
        return None
    mass = np.asarray(mass, dtype=np.float64)
    com = np.asarray(com, dtype=np.float64)
    n = mass.shape[0]
    if n == 0:
        return []
    change = np.flatnonzero((mass[1:] != mass[:-1]) | np.any(com[1:] != com[:-1], axis=1)) + 1
    bounds = [0, *change.tolist(), n]
    return [(a, b, Payload(float(mass[a]), tuple(com[a].tolist()))) for a, b in zip(bounds[:-1], bounds[1:])]
