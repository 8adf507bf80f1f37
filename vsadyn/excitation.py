"""The excitation trajectory file: the one reader of its format.

An optimised excitation (`identification.excitation` writes it; the simulator
ships one and records it) is a JSON file::

    {"base_freq": f, "n_harmonics": H, "a": [[...], [...]], "b": [[...], [...]], "q0": [q1, q2],
     "duration": T, "val": {... a second trajectory of the same form, held out ...}, ...}

with the joint velocity ``dq_i(t) = sum_l a_il cos(2 pi f l t) + b_il sin(2 pi f l t)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ConfigError, DataFileError, DimensionError, NonFiniteError
from .fileio import read_json

__all__ = ["fourier_coefficients", "load_excitation"]


def fourier_coefficients(coeffs: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check Fourier coefficients ``(a, b)`` (or a mapping with ``"a"``, ``"b"``) of shape (2, H); returns them."""
    if isinstance(coeffs, Mapping):
        a, b = coeffs.get("a"), coeffs.get("b")
    else:
        try:
            a, b = coeffs
        except (TypeError, ValueError) as exc:
            raise ConfigError("Fourier coefficients: expected (a, b) or {'a': ..., 'b': ...}") from exc
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    if a.shape != b.shape or a.shape[0] != 2:
        raise DimensionError(f"Fourier coefficients: expected a and b of shape (2, H), got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise NonFiniteError("Fourier coefficients: expected finite values")
    return a, b


def load_excitation(path: str | Path) -> dict[str, Any] | None:
    """The optimised excitation trajectory, or ``None`` if the file does not exist.

    The file is JSON: ``{"base_freq": f, "n_harmonics": H, "a": [[...]], "b": [[...]],
    "q0": [...], "duration": T}`` and optionally ``"val": {...}`` (a second
    trajectory of the same form, for validation). This is the only function that
    reads the format. Further entries (provenance such as the seed and the
    condition numbers) are passed through unchanged. Raises `DataFileError`
    for an unreadable or malformed file.
    """
    p = Path(path)
    if not p.is_file():
        return None
    d = read_json(p, "excitation file")

    def check(e: Any, where: str) -> dict[str, Any]:
        if not isinstance(e, Mapping):
            raise DataFileError(f"{p}: {where}: expected a JSON object")
        for k in ("base_freq", "a", "b", "q0"):
            if k not in e:
                raise DataFileError(f"{p}: {where}: missing key {k!r}")
        try:
            a, b = fourier_coefficients((e["a"], e["b"]))
            q0 = np.asarray(e["q0"], dtype=np.float64).reshape(-1)
            f = float(e["base_freq"])
        except (DimensionError, NonFiniteError, ConfigError, TypeError, ValueError) as exc:
            raise DataFileError(f"{p}: {where}: {exc}") from exc
        if q0.shape != (2,) or not f > 0:
            raise DataFileError(f"{p}: {where}: expected q0 of 2 values and base_freq > 0")
        out = {k: v for k, v in e.items() if k != "val"}
        out.update(base_freq=f, n_harmonics=a.shape[1], a=a.tolist(), b=b.tolist(), q0=q0.tolist(), source=str(p.name))
        if "duration" in e:
            out["duration"] = float(e["duration"])
        return out

    out = check(d, "excitation")
    if "val" in d:
        out["val"] = check(d["val"], "val")
    return out
