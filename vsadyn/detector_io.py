"""Saving and loading fitted detectors: one file header, one registry, one entry point.

``vsadyn.load_detector(path)`` reads the header of a detector file and hands
the file to the class that wrote it::

    det.save("mob.json")                       # any fitted detector of the library
    det = vsadyn.load_detector("mob.json")     # the same scores, decisions and stream

File formats
------------
Every file names its **format** and **version** in its header; a reader
refuses another format or version with a `CheckpointError` that says what it
expected and what it found.

- **JSON detector files** (the model-based detectors of `observers`): one
  JSON object::

      {"format": "observers.MomentumObserverDetector", "version": 1,
       "vsadyn_version": "0.1.0",
       "params": {...},     # the constructor's parameters
       "fitted": {...}}     # the learned attributes (thresholds, envelopes, ...)

  Numbers are written with ``repr`` precision, so arrays and floats come
  back bit for bit. Values that JSON lacks are tagged objects (`to_jsonable`):
  ``{"__ndarray__": [...], "dtype": "float64", "shape": [...]}``,
  ``{"__tuple__": [...]}``, ``{"__float__": "nan"}`` and ``{"__object__":
  "<format>", "version": v, "state": {...}}`` for a model or a threshold.
  A model is a `vsadyn.ArmModel` description (`ArmModel.to_dict`, plus the
  links' inertias as Pinocchio holds them, ``"link_inertias"``, which the
  inertial-parameter vector does not reproduce to the last bit), a
  `vsadyn.TorqueMap` description (`TorqueMap.to_dict`), or, for a plain
  ``pinocchio.Model``, Pinocchio's own text serialisation
  (``"pinocchio.Model"``, read back with ``Model.loadFromString``); an
  `ArmModel` without URDF text (built from a Pinocchio model) is that
  serialisation plus its actuators (``"vsadyn.ArmModel.pinocchio"``).
  A detector that carries a learned part (a `learned.TorqueEstimator`
  correction) writes that part's own checkpoint next to the JSON file and
  records its name and SHA-256 there (see `observers.AdaptiveResidualDetector`).
- **torch checkpoints** (the learned detectors of `learned`): a ``torch.save``
  file of a dict with ``"format"`` and ``"version"`` keys, read with
  ``torch.load(weights_only=True)`` (torch is imported only to read one).

Registry
--------
`FORMATS` maps a format name to ``("module:attribute", is_detector)``; the
attribute is imported only when a file of that format is read (``import vsadyn`` imports neither `observers`
nor `learned` nor torch). The attribute is a class with a ``load(path)``
classmethod or a function ``load(path)``. Other packages add their detectors
with `register_format`. Objects nested in a JSON file (thresholds, an
estimator's settings) are registered too, as components (``detector=False``).

JSON detectors implement the file through `JsonDetectorIO`: a class states its
``FORMAT``, ``FORMAT_VERSION``, the learned attributes it writes
(``_SAVED``) and rebuilds the rest in ``_rebuild`` (an observer from its
model and the sampling rate).

Older versions
--------------
A file is always written in the class's current version. A class whose
layout changed by renames only reads its older files too: its
``FORMAT_HISTORY`` maps each older version ``v`` to a `Renamed` (the names
version ``v`` used for parameters, parameter values and learned attributes
that version ``v + 1`` calls otherwise); `upgrade_state` applies them one
version after the other before the state reaches the constructor, so an old
file loads into the detector of today and scores bit for bit as it did. A
format that was itself renamed keeps its old name in `RENAMED_FORMATS`
(old name -> current name): `load_detector` and the class's ``load`` read a
header with the old name as the current format, at the version it carries.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from .detector import Detector, check_is_fitted
from .errors import CheckpointError, ConfigError, DataFileError
from .fileio import atomic_write_json, read_json
from .model import MODEL_FORMAT, TORQUE_MAP_FORMAT, ArmModel, Friction, TorqueMap

__all__ = [
    "load_detector",
    "register_format",
    "known_formats",
    "resolve_format",
    "read_header",
    "read_torch_file",
    "JsonDetectorIO",
    "to_jsonable",
    "from_jsonable",
    "init_params",
    "file_sha256",
    "Renamed",
    "upgrade_state",
    "readable_versions",
    "FORMATS",
    "RENAMED_FORMATS",
    "PINOCCHIO_FORMAT",
    "ARM_PINOCCHIO_FORMAT",
    "TORCH_ZIP_MAGIC",
]

#: the format of a plain ``pinocchio.Model`` nested in a detector file (Pinocchio's text serialisation)
PINOCCHIO_FORMAT = "pinocchio.Model"
#: an `ArmModel` without URDF text: its Pinocchio model's serialisation and its actuators
ARM_PINOCCHIO_FORMAT = "vsadyn.ArmModel.pinocchio"
#: the first bytes of a ``torch.save`` file (a zip archive)
TORCH_ZIP_MAGIC = b"PK\x03\x04"

#: format name -> ("module:attribute", is a detector)
FORMATS: dict[str, tuple[str, bool]] = {
    "observers.MomentumObserverDetector": ("observers.detectors:MomentumObserverDetector", True),
    "observers.KalmanObserverDetector": ("observers.detectors:KalmanObserverDetector", True),
    "observers.TorqueMapResidualDetector": ("observers.torque_map:TorqueMapResidualDetector", True),
    "observers.AdaptiveResidualDetector": ("observers.adaptive:AdaptiveResidualDetector", True),
    "observers.BiasKalmanDetector": ("observers.bias_kalman:BiasKalmanDetector", True),
    "learned.checkpoint": ("learned.detector:load_learned_detector", True),
    "vsadyn.OracleDetector": ("vsadyn.reference:OracleDetector", True),
    "vsadyn.ConstantDetector": ("vsadyn.reference:ConstantDetector", True),
    "vsadyn.AlwaysOn": ("vsadyn.reference:AlwaysOn", True),
    "vsadyn.Never": ("vsadyn.reference:Never", True),
    "vsadyn.SwitchGuard": ("vsadyn.guard:SwitchGuard", True),
    "observers.ConstantThreshold": ("observers.thresholds:ConstantThreshold", False),
    "observers.DynamicThreshold": ("observers.thresholds:DynamicThreshold", False),
    "learned.estimator": ("learned.estimator:TorqueEstimator", False),
}

#: a format's former name -> its current name (files with the former name in their header are read as the current
#: format, at the version they carry)
RENAMED_FORMATS: dict[str, str] = {
    "observers.ResidualDetector": "observers.TorqueMapResidualDetector",
}


@dataclass(frozen=True)
class Renamed:
    """How one version of a file format names what its next version calls otherwise (see the module docstring).

    Attributes
    ----------
    params : mapping of str to str
        A constructor parameter's name in this version -> its name in the next one.
    values : mapping of str to mapping
        A parameter (by its name in the next version) -> ``{value in this version: value in the next one}``
        (values that are not listed are kept).
    fitted : mapping of str to str
        A learned attribute's name in this version -> its name in the next one.
    """

    params: Mapping[str, str] = field(default_factory=dict)
    values: Mapping[str, Mapping[Any, Any]] = field(default_factory=dict)
    fitted: Mapping[str, str] = field(default_factory=dict)


def readable_versions(cls: Any) -> tuple[int, ...]:
    """The versions of ``cls``'s format that it reads: its ``FORMAT_VERSION`` and every older one that its
    ``FORMAT_HISTORY`` maps all the way to it, ascending."""
    current = int(getattr(cls, "FORMAT_VERSION", 1))
    history = getattr(cls, "FORMAT_HISTORY", {})
    out = [current]
    v = current - 1
    while v in history:
        out.append(v)
        v -= 1
    return tuple(sorted(out))


def _expected_versions(cls: Any) -> str:
    vs = readable_versions(cls)
    current = int(getattr(cls, "FORMAT_VERSION", 1))
    older = [v for v in vs if v != current]
    return f"version {current}" + (f" (or {', '.join(map(str, older))}, read through its renames)" if older else "")


def upgrade_state(cls: Any, state: Any, version: int) -> Any:
    """A ``{"params", "fitted", ...}`` state of version ``version`` of ``cls``'s format, in its current layout.

    Parameters
    ----------
    cls : type
        The class that reads the state (its ``FORMAT_VERSION`` and ``FORMAT_HISTORY``).
    state : mapping
        The decoded state of the file (`from_jsonable`), with ``"params"`` and ``"fitted"`` entries.
    version : int
        The version the file's header (or the nested object) carries; one of `readable_versions`.

    Returns
    -------
    dict
        The state with every older name and value replaced, version after version; other entries as they were
        (the state itself when ``version`` is the current one).

    Raises
    ------
    CheckpointError
        A version that ``cls`` does not read, or a state without ``"params"`` and ``"fitted"`` mappings where a
        rename applies.
    """
    fmt = getattr(cls, "FORMAT", cls.__name__)
    if version not in readable_versions(cls):
        raise CheckpointError(f"expected {fmt} {_expected_versions(cls)}, got version {version!r}")
    current = int(getattr(cls, "FORMAT_VERSION", 1))
    if version == current:
        return state
    out = dict(state)
    history = getattr(cls, "FORMAT_HISTORY", {})
    for v in range(int(version), current):
        ren = history[v]
        try:
            params, fitted = dict(out["params"]), dict(out["fitted"])
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{fmt} version {v}: expected 'params' and 'fitted' entries: {exc}") from exc
        params = {ren.params.get(k, k): p for k, p in params.items()}
        for name, mapping in ren.values.items():
            p = params.get(name)
            if isinstance(p, str) and p in mapping:
                params[name] = mapping[p]
        out["params"] = params
        out["fitted"] = {ren.fitted.get(k, k): a for k, a in fitted.items()}
    return out


# ------------------------------------------------------------------ registry
def register_format(name: str, target: str | type, *, detector: bool = True) -> None:
    """Register a file format: ``name`` is read by ``target``.

    Parameters
    ----------
    name : str
        The format name that the files' headers carry.
    target : str or class
        ``"module:attribute"`` (imported when a file is read) or the class
        itself; a class has a ``load(path)`` classmethod (a detector) or, for
        a component nested in a JSON file, ``_from_json_state``.
    detector : bool
        False for a component that `load_detector` does not return (a
        threshold, an estimator).
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"register_format: expected a non-empty format name, got {name!r}")
    if isinstance(target, type):
        target = f"{target.__module__}:{target.__qualname__}"
    if not isinstance(target, str) or target.count(":") != 1:
        raise ConfigError(f"register_format: expected 'module:attribute' or a class, got {target!r}")
    FORMATS[name] = (target, bool(detector))


def known_formats(detectors_only: bool = True) -> tuple[str, ...]:
    """The registered format names (of detectors only, by default), sorted."""
    return tuple(sorted(n for n, (_, d) in FORMATS.items() if d or not detectors_only))


def resolve_format(name: str) -> Any:
    """The class or function registered for the format ``name`` (its module is imported now)."""
    if name not in FORMATS:
        raise CheckpointError(f"unknown format {name!r}; known formats: {list(known_formats(False))}")
    target = FORMATS[name][0]
    module, attr = target.split(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


# ------------------------------------------------------------------ headers
def read_torch_file(path: str | Path) -> Any:
    """What a torch checkpoint holds, read with ``torch.load(weights_only=True)`` (torch imported here).

    Raises `CheckpointError` for a missing, truncated, corrupted or unsafe file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        import torch
    except ImportError as exc:  # pragma: no cover - torch ships with the learned package
        raise CheckpointError(f"{path}: a torch checkpoint; reading it needs torch") from exc
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for foreign or damaged files
        first = str(exc).strip().split("\n")[0].split(". ")[0][:120]
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated, corrupted or unsafe): "
                              f"{type(exc).__name__}: {first}") from exc


def read_header(path: str | Path) -> dict[str, Any]:
    """``{"format", "version", "container"}`` of a detector file (``"json"`` or ``"torch"``).

    Raises `CheckpointError` for a missing, empty, truncated or unknown file.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such detector file")
    with open(path, "rb") as fh:
        head = fh.read(len(TORCH_ZIP_MAGIC))
    if head == TORCH_ZIP_MAGIC:
        container, d = "torch", read_torch_file(path)
    elif head.lstrip()[:1] == b"{":
        d = _read_json(path)
        container = "json"
    else:
        raise CheckpointError(f"{path}: not a detector file: expected a JSON detector file or a torch checkpoint "
                              f"(known formats: {list(known_formats())})")
    if not isinstance(d, dict) or "format" not in d:
        raise CheckpointError(f"{path}: expected a header with a 'format' entry, got "
                              f"{sorted(d) if isinstance(d, dict) else type(d).__name__}")
    return {"format": d.get("format"), "version": d.get("version"), "container": container}


def _read_json(path: Path) -> Any:
    return read_json(path, "detector file", CheckpointError)


def load_detector(path: str | Path) -> Detector:
    """The fitted detector a file written by its ``save`` holds.

    Reads the file's header (`read_header`), looks its format up in the
    registry (`FORMATS`) and calls the registered loader.

    Parameters
    ----------
    path : str or Path
        A detector file (``.json`` of `observers`, a checkpoint of `learned`).

    Returns
    -------
    Detector
        The fitted detector, of the class the file names.

    Raises
    ------
    CheckpointError
        A missing, truncated or corrupted file, a format that is not
        registered (the message lists the known ones), a component that is
        not a detector, or another version than the class reads.
    """
    path = Path(path)
    header = read_header(path)
    name = RENAMED_FORMATS.get(header["format"], header["format"])
    if name not in FORMATS:
        raise CheckpointError(f"{path}: unknown detector format {name!r}; known formats: {list(known_formats())}")
    target, is_detector = FORMATS[name]
    if not is_detector:
        raise CheckpointError(f"{path}: holds a {name!r} ({target}), which is not a detector; load it with "
                              f"{target.split(':')[1]}.load(path)")
    obj = resolve_format(name)
    loader = obj.load if isinstance(obj, type) else obj
    det = loader(path)
    if not isinstance(det, Detector):
        raise CheckpointError(f"{path}: the loader of {name!r} returned a {type(det).__name__}, not a Detector")
    return det


# ------------------------------------------------------------------ values
def _model_state(model: ArmModel) -> dict[str, Any]:
    d = model.to_dict()
    pm = model.pin_model
    d["link_inertias"] = [
        {"mass": float(pm.inertias[j].mass), "lever": np.asarray(pm.inertias[j].lever).tolist(),
         "inertia": np.asarray(pm.inertias[j].inertia).tolist()}
        for j in range(1, pm.njoints)
    ]
    return d


def _model_from_state(d: Mapping[str, Any]) -> ArmModel:
    try:
        arm = ArmModel.from_dict(d)
    except DataFileError as exc:
        raise CheckpointError(f"model: {exc}") from exc
    links = d.get("link_inertias")
    if links is not None:
        pm = arm.pin_model
        if not isinstance(links, list) or len(links) != pm.njoints - 1:
            raise CheckpointError(f"model: expected {pm.njoints - 1} link inertias, got "
                                  f"{len(links) if isinstance(links, list) else type(links).__name__}")
        try:
            for j, li in enumerate(links, start=1):
                pm.inertias[j] = pin.Inertia(float(li["mass"]), np.asarray(li["lever"], dtype=np.float64),
                                             np.asarray(li["inertia"], dtype=np.float64))
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"model: invalid link inertia: {exc}") from exc
        arm._data = pm.createData()
    return arm


def _pinocchio_state(model: Any) -> dict[str, Any]:
    return {"serialization": "boost-text", "pinocchio_version": pin.__version__, "text": model.saveToString()}


def _arm_pinocchio_state(model: ArmModel) -> dict[str, Any]:
    return {"name": model.name, "pinocchio": _pinocchio_state(model.pin_model), "rotor_inertia": model.rotor_inertia,
            "stiffness_table": model.stiffness_table, "motor_friction": model.motor_friction.to_dict(),
            "link_friction": model.link_friction.to_dict(), "switch_time": model.switch_time, "info": model.info}


def _arm_pinocchio_from_state(d: Mapping[str, Any]) -> ArmModel:
    try:
        pm = _pinocchio_from_state(d["pinocchio"])
        return ArmModel(pin_model=pm, rotor_inertia=d["rotor_inertia"], stiffness_table=d["stiffness_table"],
                        motor_friction=Friction.from_dict(d["motor_friction"], pm.nv),
                        link_friction=Friction.from_dict(d["link_friction"], pm.nv), name=d["name"],
                        switch_time=float(d["switch_time"]), info=dict(d["info"]))
    except KeyError as exc:
        raise CheckpointError(f"model: the description lacks the entry {exc}") from exc


def _pinocchio_from_state(d: Mapping[str, Any]) -> Any:
    model = pin.Model()
    try:
        model.loadFromString(d["text"])
    except (KeyError, TypeError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"pinocchio model: not a model Pinocchio {pin.__version__} can read (written by "
                              f"{d.get('pinocchio_version')!r}): {exc}") from exc
    return model


def _object(fmt: str, version: int, state: Any) -> dict[str, Any]:
    return {"__object__": fmt, "version": version, "state": state}


def to_jsonable(value: Any, where: str = "value", path: Path | None = None) -> Any:
    """``value`` as plain JSON values, tagged where JSON lacks the type (see the module docstring).

    Handles None, bool, int, float (NaN and infinities tagged), str, tuples,
    lists, dicts with string keys, numpy arrays and scalars, `vsadyn.ArmModel`,
    `vsadyn.TorqueMap`, ``pinocchio.Model`` and any object with ``FORMAT``,
    ``FORMAT_VERSION`` and ``_json_state(path)`` (a threshold, an estimator's
    settings). Anything else raises `ConfigError` naming ``where``.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else {"__float__": repr(v)}
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ConfigError(f"{where}: cannot save an array of dtype {value.dtype}")
        data = value.tolist()
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            data = np.where(np.isfinite(value), value.astype(object), value.astype(str)).tolist()
        return {"__ndarray__": data, "dtype": value.dtype.str, "shape": list(value.shape)}
    if isinstance(value, tuple):
        return {"__tuple__": [to_jsonable(v, f"{where}[{i}]", path) for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [to_jsonable(v, f"{where}[{i}]", path) for i, v in enumerate(value)]
    if isinstance(value, dict):
        bad = [k for k in value if not isinstance(k, str)]
        if bad:
            raise ConfigError(f"{where}: cannot save a dict with non-string keys {bad[:3]}")
        if any(k.startswith("__") and k.endswith("__") for k in value):
            raise ConfigError(f"{where}: keys of the form '__name__' are reserved for tagged values")
        return {k: to_jsonable(v, f"{where}.{k}", path) for k, v in value.items()}
    if isinstance(value, ArmModel):
        if not value.urdf:
            return _object(ARM_PINOCCHIO_FORMAT, 1, to_jsonable(_arm_pinocchio_state(value), where, path))
        return _object(MODEL_FORMAT, 1, to_jsonable(_model_state(value), where, path))
    if isinstance(value, TorqueMap):
        return _object(TORQUE_MAP_FORMAT, 1, to_jsonable(value.to_dict(), where, path))
    if isinstance(value, pin.Model):
        return _object(PINOCCHIO_FORMAT, 1, _pinocchio_state(value))
    fmt = getattr(type(value), "FORMAT", None)
    if isinstance(fmt, str) and hasattr(value, "_json_state"):
        state = value._json_state(path)
        return _object(fmt, int(type(value).FORMAT_VERSION), to_jsonable(state, where, path))
    raise ConfigError(f"{where}: cannot save a {type(value).__module__}.{type(value).__qualname__} in a detector "
                      "file (expected plain values, arrays, an ArmModel, a TorqueMap, a pinocchio.Model or an "
                      "object with a registered FORMAT)")


def from_jsonable(value: Any, path: Path | None = None) -> Any:
    """The inverse of `to_jsonable`; raises `CheckpointError` for a malformed or unknown tagged value."""
    if isinstance(value, list):
        return [from_jsonable(v, path) for v in value]
    if not isinstance(value, dict):
        return value
    if "__ndarray__" in value:
        try:
            return np.array(value["__ndarray__"], dtype=np.dtype(value["dtype"])).reshape(value["shape"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"invalid array entry: {exc}") from exc
    if "__tuple__" in value:
        return tuple(from_jsonable(v, path) for v in value["__tuple__"])
    if "__float__" in value:
        try:
            return float(value["__float__"])
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"invalid float entry {value['__float__']!r}") from exc
    if "__object__" in value:
        return _decode_object(value, path)
    return {k: from_jsonable(v, path) for k, v in value.items()}


def _decode_object(value: Mapping[str, Any], path: Path | None) -> Any:
    fmt, version, state = value.get("__object__"), value.get("version"), value.get("state")
    if fmt == MODEL_FORMAT:
        _check_version(fmt, version, 1)
        return _model_from_state(from_jsonable(state, path))
    if fmt == TORQUE_MAP_FORMAT:
        _check_version(fmt, version, 1)
        try:
            return TorqueMap.from_dict(from_jsonable(state, path))
        except DataFileError as exc:
            raise CheckpointError(f"torque map: {exc}") from exc
    if fmt == PINOCCHIO_FORMAT:
        _check_version(fmt, version, 1)
        return _pinocchio_from_state(state)
    if fmt == ARM_PINOCCHIO_FORMAT:
        _check_version(fmt, version, 1)
        return _arm_pinocchio_from_state(from_jsonable(state, path))
    fmt = RENAMED_FORMATS.get(fmt, fmt)
    cls = resolve_format(fmt)
    if version not in readable_versions(cls):  # before decoding what the state holds
        raise CheckpointError(f"expected {fmt} {_expected_versions(cls)}, got version {version!r}")
    return cls._from_json_state(upgrade_state(cls, from_jsonable(state, path), version), path)


def _check_version(fmt: str, found: Any, expected: int) -> None:
    if found != expected:
        raise CheckpointError(f"expected {fmt} version {expected}, got version {found!r}")


def init_params(obj: Any) -> dict[str, Any]:
    """The constructor's parameters of ``obj`` as attributes of the same name (scikit-learn's convention)."""
    sig = inspect.signature(type(obj).__init__)
    names = [p.name for p in sig.parameters.values()
             if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return {n: getattr(obj, n) for n in names}


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ------------------------------------------------------------------ JSON detectors
class JsonDetectorIO:
    """``save(path)`` and ``load(path)`` of a detector as one JSON file (see the module docstring).

    A subclass sets

    - ``FORMAT`` (str) and ``FORMAT_VERSION`` (int): the file's header;
    - ``FORMAT_HISTORY`` (``{older version: Renamed}``): how its older files name its parameters, their
      values and its learned attributes (see the module docstring; empty: only the current version is read);
    - ``_FITTED_ATTR``: the learned attribute that says the detector is fitted;
    - ``_SAVED``: the learned attributes written under ``"fitted"``;

    and rebuilds whatever else ``fit`` sets (an observer, a residual source)
    from the parameters and those attributes in ``_rebuild(path)``. The
    parameters are the constructor's (`init_params`).
    """

    FORMAT: str = ""
    FORMAT_VERSION: int = 1
    FORMAT_HISTORY: Mapping[int, Renamed] = {}
    _FITTED_ATTR: str = ""
    _SAVED: tuple[str, ...] = ()

    # ---------------------------------------------------------------- state
    def _json_state(self, path: Path | None) -> dict[str, Any]:
        check_is_fitted(self, self._FITTED_ATTR)
        return {"params": init_params(self), "fitted": {k: getattr(self, k) for k in self._SAVED}}

    @classmethod
    def _from_json_state(cls, state: Mapping[str, Any], path: Path | None) -> Any:
        try:
            params, fitted = dict(state["params"]), dict(state["fitted"])
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{path}: expected 'params' and 'fitted' entries: {exc}") from exc
        missing = [k for k in cls._SAVED if k not in fitted]
        if missing:
            raise CheckpointError(f"{path}: the fitted state lacks {missing}")
        try:
            det = cls(**params)
        except TypeError as exc:
            raise CheckpointError(f"{path}: parameters do not fit {cls.__name__}: {exc}") from exc
        for k in cls._SAVED:
            setattr(det, k, fitted[k])
        det._rebuild(state, path)
        return det

    def _rebuild(self, state: Mapping[str, Any], path: Path | None) -> None:
        """Recreate what ``fit`` sets besides ``_SAVED`` (nothing by default)."""

    # ---------------------------------------------------------------- files
    def save(self, path: str | Path) -> Path:
        """Write the fitted detector as JSON, atomically; returns the path (see `vsadyn.detector_io`)."""
        path = Path(path)
        if path.is_dir():
            raise ConfigError(f"{path}: is a folder; expected a file name such as detector.json")
        check_is_fitted(self, self._FITTED_ATTR)
        own = f"{type(self).__module__}:{type(self).__qualname__}"
        if FORMATS.get(self.FORMAT, ("", True))[0] != own:
            raise ConfigError(f"{type(self).__name__}: no file format of its own is registered (FORMAT="
                              f"{self.FORMAT!r}); set FORMAT and call vsadyn.register_format(FORMAT, {own!r})")
        body = to_jsonable(self._json_state(path), type(self).__name__, path)
        from . import __version__

        return atomic_write_json(path, {"format": self.FORMAT, "version": self.FORMAT_VERSION,
                                        "vsadyn_version": __version__, **body})

    @classmethod
    def load(cls, path: str | Path) -> Any:
        """The detector a file written by `save` holds; it scores, predicts and streams identically.

        A file of an older version (or under the format's former name,
        `RENAMED_FORMATS`) is read through ``FORMAT_HISTORY`` (`upgrade_state`).

        Raises `CheckpointError` for a missing or truncated file, another
        format or a version the class does not read, or an invalid entry.
        """
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"{path}: no such detector file")
        d = _read_json(path)
        found = d.get("format") if isinstance(d, dict) else type(d).__name__
        if not isinstance(d, dict) or RENAMED_FORMATS.get(found, found) != cls.FORMAT:
            raise CheckpointError(f"{path}: expected format {cls.FORMAT!r}, got format {found!r}")
        version = d.get("version")
        if version not in readable_versions(cls):
            raise CheckpointError(f"{path}: expected {cls.FORMAT} {_expected_versions(cls)}, "
                                  f"got version {version!r}")
        try:
            state = from_jsonable({k: v for k, v in d.items() if k not in ("format", "version", "vsadyn_version")},
                                  path)
            return cls._from_json_state(upgrade_state(cls, state, version), path)
        except CheckpointError as exc:
            msg = str(exc)
            raise CheckpointError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from exc
        except (ConfigError, DataFileError, ValueError, TypeError) as exc:
            raise CheckpointError(f"{path}: invalid {cls.FORMAT} file: {type(exc).__name__}: {exc}") from exc
