"""`check_detector`: the one conformance suite of the detector protocol.

Every detector the library ships passes it, in one parametrized test; a new
detector joins that test in the same commit. Like scikit-learn's
``check_estimator``, it takes an **unfitted** detector and training data and
runs, on copies of the detector:

=====================  ==========================================================================
check                  what must hold
=====================  ==========================================================================
``kind``               ``kind`` is one of `KINDS`
``not_fitted``         ``score``, ``predict`` and ``stream`` before ``fit`` raise `NotFittedError`
``fit_returns_self``   ``fit(train)`` returns the detector itself, which gains attributes ending in ``_``
``output``             ``score`` is float of shape (N,), ``predict`` bool of shape (N,), on every test recording,
                       and ``predict`` is ``score > decision_threshold`` where that is not None
``stream``             ``stream().step(sample)`` gives ``predict``'s decisions, sample for sample
``causality``          cut at random points k (and perturbed after k), the decisions up to k do not change
``refit``              a second copy fitted on the same data gives bit-identical scores
``bad_input``          the documented errors: no recordings (`TrainingDataError`), a non-recording
                       (``TypeError``), a wrong joint count (`DimensionError`), a recording that lacks
                       the signals it reads (`SignalError`, or it does not need them)
``dropped_samples``    a dropped (``valid=False``) or non-finite sample neither crashes the stream
                       nor answers anything but a bool, and raises ``fault``
``round_trip``         ``pickle`` (and ``save``/``load_checkpoint`` where the detector has them)
                       give the same scores
``save_load``          where the detector has ``save`` and ``load``: the fitted detector saved to a
                       temporary folder and read back by `vsadyn.load_detector` is of the same
                       class, scores and predicts bit for bit as before on every test recording,
                       and its stream decides as the saved one's on the first samples; a
                       detector without them reports ``"skipped: no save/load"``
=====================  ==========================================================================

A failing check raises `ConformanceError` naming the detector, the check and
what differed.
"""

from __future__ import annotations

import copy
import pickle
import tempfile
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .detector import KINDS, as_recording_list
from .detector_io import load_detector
from .errors import ConformanceError, DimensionError, NotFittedError, SignalError, TrainingDataError
from .recording import MEASURED_JOINT_FIELDS, PAYLOAD_FIELDS, Recording, Sample

__all__ = ["check_detector", "CHECKS", "KINDS", "SKIPPED_NO_SAVE"]

CHECKS = ("kind", "not_fitted", "fit_returns_self", "output", "stream", "causality", "refit", "bad_input",
          "dropped_samples", "round_trip", "save_load")
#: what `check_detector` reports for ``save_load`` on a detector without ``save`` and ``load``
SKIPPED_NO_SAVE = "skipped: no save/load"
#: samples on which ``save_load`` compares the streams of the saved and the loaded detector
SAVE_LOAD_STREAM_SAMPLES = 300


class _Suite:
    def __init__(self, detector: Any, train: list[Recording], test: list[Recording], seed: int, n_cuts: int,
                 stream_samples: int | None) -> None:
        self.template = detector
        self.name = type(detector).__name__
        self.train = train
        self.test = test
        self.rng = np.random.default_rng(seed)
        self.n_cuts = n_cuts
        self.stream_samples = stream_samples
        self.fitted: Any = None

    def fail(self, check: str, msg: str) -> None:
        raise ConformanceError(f"check_detector({self.name}): {check}: {msg}")

    def expect(self, check: str, exc: type | tuple, what: str, fn: Callable[[], Any]) -> None:
        try:
            fn()
        except exc:
            return
        except Exception as other:  # noqa: BLE001 - any other type is the failure being reported
            names = exc.__name__ if isinstance(exc, type) else " or ".join(e.__name__ for e in exc)
            self.fail(check, f"{what}: expected {names}, got {type(other).__name__}: {other}")
        names = exc.__name__ if isinstance(exc, type) else " or ".join(e.__name__ for e in exc)
        self.fail(check, f"{what}: expected {names}, nothing was raised")

    def fresh(self) -> Any:
        return copy.deepcopy(self.template)

    # ------------------------------------------------------------------ checks
    def kind(self) -> None:
        k = getattr(self.template, "kind", None)
        if k not in KINDS:
            self.fail("kind", f"expected kind in {KINDS}, got {k!r}")

    def not_fitted(self) -> None:
        det = self.fresh()
        rec = self.test[0]
        self.expect("not_fitted", NotFittedError, "score before fit", lambda: det.score(rec))
        self.expect("not_fitted", NotFittedError, "predict before fit", lambda: det.predict(rec))
        self.expect("not_fitted", NotFittedError, "stream before fit", lambda: det.stream())

    def fit_returns_self(self) -> None:
        det = self.fresh()
        before = set(vars(det))
        out = det.fit(self.train)
        if out is not det:
            self.fail("fit_returns_self", f"fit returned {type(out).__name__} object {id(out)}, not the detector")
        learned = [a for a in set(vars(det)) - before if a.endswith("_") and not a.startswith("_")]
        learned += [a for a in before if a.endswith("_") and not a.startswith("_") and getattr(det, a) is not None]
        if not learned:
            self.fail("fit_returns_self", "fit set no learned attribute (a public name ending in '_')")
        self.fitted = det

    def output(self) -> None:
        for rec in self.test:
            s = self.fitted.score(rec)
            p = self.fitted.predict(rec)
            n = rec.n_samples
            if not isinstance(s, np.ndarray) or s.shape != (n,) or s.dtype.kind != "f":
                self.fail("output", f"score: expected a float ndarray of shape ({n},), got "
                                    f"{type(s).__name__} {getattr(s, 'dtype', '')} {np.shape(s)}")
            if not isinstance(p, np.ndarray) or p.shape != (n,) or p.dtype != bool:
                self.fail("output", f"predict: expected a bool ndarray of shape ({n},), got "
                                    f"{type(p).__name__} {getattr(p, 'dtype', '')} {np.shape(p)}")
            thr = getattr(self.fitted, "decision_threshold", None)
            if thr is not None:
                diff = np.flatnonzero(p != (s > thr))
                if diff.size:
                    self.fail("output", f"predict differs from score > decision_threshold ({thr!r}) at "
                                        f"{diff.size} samples (first {int(diff[0])}); set decision_threshold to "
                                        "the threshold predict applies, or to None")

    def stream(self) -> None:
        for rec in self.test:
            if self.stream_samples is not None and rec.n_samples > self.stream_samples:
                rec = rec.slice(0, self.stream_samples)
            batch = self.fitted.predict(rec)
            st = self.fitted.stream()
            out = np.empty(rec.n_samples, dtype=bool)
            for k, smp in enumerate(rec.samples(self.fitted.needs_truth)):
                d = st.step(smp)
                if not isinstance(d, (bool, np.bool_)):
                    self.fail("stream", f"step returned {type(d).__name__}, expected bool")
                out[k] = d
            diff = np.flatnonzero(out != batch)
            if diff.size:
                self.fail("stream", f"step() differs from predict() at {diff.size} of {rec.n_samples} samples of "
                                    f"{rec.meta.get('name', '?')!r}, first at sample {diff[0]}")

    def causality(self) -> None:
        rec = max(self.test, key=lambda r: r.n_samples)
        n = rec.n_samples
        full = self.fitted.predict(rec)
        lo = max(2, n // 3)
        cuts = np.unique(self.rng.integers(lo, n, size=self.n_cuts)) if n > lo else np.array([], dtype=int)
        for k in cuts.tolist():
            cut = self.fitted.predict(rec.slice(0, k))
            diff = np.flatnonzero(cut != full[:k])
            if diff.size:
                self.fail("causality", f"cut at sample {k}: the decisions before it changed at {diff.size} samples, "
                                       f"first at sample {diff[0]}")
            pert = _perturbed_after(rec, k)
            p = self.fitted.predict(pert)
            diff = np.flatnonzero(p[:k] != full[:k])
            if diff.size:
                self.fail("causality", f"changing the samples from {k} on changed the decisions before {k} at "
                                       f"{diff.size} samples, first at sample {diff[0]}")

    def refit(self) -> None:
        other = self.fresh().fit(self.train)
        for rec in self.test:
            a, b = self.fitted.score(rec), other.score(rec)
            if not np.array_equal(a, b, equal_nan=True):
                k = int(np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))))[0])
                self.fail("refit", f"a second fit on the same data scores {b[k]!r} instead of {a[k]!r} at sample {k} "
                                   f"of {rec.meta.get('name', '?')!r}")

    def bad_input(self) -> None:
        det = self.fresh()
        self.expect("bad_input", TrainingDataError, "fit([])", lambda: det.fit([]))
        self.expect("bad_input", TypeError, "fit(['a string'])", lambda: self.fresh().fit(["not a recording"]))
        f = self.fitted
        rec = self.test[0]
        self.expect("bad_input", TypeError, "score of a non-recording", lambda: f.score("not a recording"))
        self.expect("bad_input", DimensionError, "score of a recording with one joint more",
                    lambda: f.score(_one_more_joint(rec)))
        bare = Recording(t=rec.t, q=rec.q, dq=rec.dq, meta={"name": "bare"}, fs=rec.fs)
        try:
            s = f.score(bare)
        except SignalError:
            return
        except Exception as exc:  # noqa: BLE001
            self.fail("bad_input", f"score of a recording with only t, q, dq: expected SignalError or a result, got "
                                   f"{type(exc).__name__}: {exc}")
        if np.shape(s) != (bare.n_samples,):
            self.fail("bad_input", f"score of a recording with only t, q, dq: shape {np.shape(s)}")

    def dropped_samples(self) -> None:
        rec = self.test[0]
        m = min(rec.n_samples, 400)
        st = self.fitted.stream()
        truth = self.fitted.needs_truth
        for k in range(m // 2):
            st.step(rec.sample(k, truth))
        good = rec.sample(m // 2, truth)
        dropped = Sample(**{**vars(good), "valid": False})
        nan = copy.deepcopy(good)
        for name in MEASURED_JOINT_FIELDS + ("tau_ext",):
            v = getattr(nan, name)
            if v is not None:
                setattr(nan, name, np.full_like(np.asarray(v, dtype=np.float64), np.nan))
        for what, smp in (("a dropped sample (valid=False)", dropped), ("a non-finite sample", nan)):
            try:
                d = st.step(smp)
            except Exception as exc:  # noqa: BLE001
                self.fail("dropped_samples", f"{what} raised {type(exc).__name__}: {exc}")
            if not isinstance(d, (bool, np.bool_)):
                self.fail("dropped_samples", f"{what}: step returned {type(d).__name__}, expected bool")
            if not getattr(st, "fault", False):
                self.fail("dropped_samples", f"{what}: the stream's fault flag is not raised")
        for k in range(m // 2 + 1, m):
            d = st.step(rec.sample(k, truth))
            if not isinstance(d, (bool, np.bool_)):
                self.fail("dropped_samples", "after the fault: step returned a non-bool")

    def round_trip(self) -> None:
        rec = self.test[0]
        ref = self.fitted.score(rec)
        try:
            back = pickle.loads(pickle.dumps(self.fitted))
        except Exception as exc:  # noqa: BLE001
            self.fail("round_trip", f"pickling the fitted detector failed: {type(exc).__name__}: {exc}")
        if not np.array_equal(back.score(rec), ref, equal_nan=True):
            self.fail("round_trip", "a pickled and unpickled detector scores differently")
        if hasattr(self.fitted, "save") and hasattr(self.fitted, "load_checkpoint"):
            with tempfile.TemporaryDirectory(prefix="check-detector-") as tmp:
                path = self.fitted.save(Path(tmp) / "detector.ckpt")
                loaded = self.fresh().load_checkpoint(path)
                if not np.array_equal(loaded.score(rec), ref, equal_nan=True):
                    self.fail("round_trip", "a detector loaded from its checkpoint scores differently")


    def save_load(self) -> str | None:
        det = self.fitted
        if not (callable(getattr(det, "save", None)) and callable(getattr(type(det), "load", None))):
            return SKIPPED_NO_SAVE
        with tempfile.TemporaryDirectory(prefix="check-detector-") as tmp:
            try:
                path = det.save(Path(tmp) / "detector")
                loaded = load_detector(path)
            except Exception as exc:  # noqa: BLE001 - any error is the failure being reported
                self.fail("save_load", f"saving and loading the fitted detector failed: {type(exc).__name__}: {exc}")
        if type(loaded) is not type(det):
            self.fail("save_load", f"load_detector returned a {type(loaded).__name__}, not a {self.name}")
        for rec in self.test:
            name = rec.meta.get("name", "?")
            a, b = det.score(rec), loaded.score(rec)
            if not np.array_equal(a, b, equal_nan=True):
                k = int(np.flatnonzero(~((a == b) | (np.isnan(a) & np.isnan(b))))[0])
                self.fail("save_load", f"the loaded detector scores {b[k]!r} instead of {a[k]!r} at sample {k} of "
                                       f"{name!r}")
            diff = np.flatnonzero(det.predict(rec) != loaded.predict(rec))
            if diff.size:
                self.fail("save_load", f"the loaded detector's predict differs at {diff.size} samples of {name!r}, "
                                       f"first at sample {diff[0]}")
        rec = self.test[0]
        m = min(rec.n_samples, SAVE_LOAD_STREAM_SAMPLES)
        s1, s2 = det.stream(), loaded.stream()
        for k in range(m):
            smp = rec.sample(k, det.needs_truth)
            if s1.step(smp) != s2.step(smp):
                self.fail("save_load", f"the loaded detector's stream decides otherwise at sample {k}")
        return None


def _perturbed_after(rec: Recording, k: int) -> Recording:
    """A copy of ``rec`` whose measured signals (and truth) from sample ``k`` on are those of other times."""
    out = copy.deepcopy(rec)
    n = rec.n_samples
    src = np.arange(k, n)[::-1]  # the tail played backwards: other, but plausible, values
    for name in MEASURED_JOINT_FIELDS + ("tau_ext",):
        v = getattr(out, name)
        if v is not None:
            v[k:] = v[src] * 1.5 + 0.1
    for key, v in out.extras.items():
        if v.dtype.kind == "f":
            v[k:] = v[src] * 1.5 + 0.1
    for name in (n for pair in PAYLOAD_FIELDS for n in pair):  # declared (measured) and true (masses stay >= 0)
        v = getattr(out, name)
        if v is not None:
            v[k:] = v[src] * 1.5 + 0.1
    if out.label is not None:
        out.label[k:] = 1 - out.label[k:]
    return out


def _one_more_joint(rec: Recording) -> Recording:
    """``rec`` with its last joint duplicated (nj + 1 joints)."""
    kw: dict[str, Any] = {}
    for name in MEASURED_JOINT_FIELDS + ("tau_ext", "q_true", "dq_true"):
        v = getattr(rec, name)
        if v is not None:
            kw[name] = np.concatenate([v, v[:, -1:]], axis=1)
    if rec.stiffness_level is not None:
        kw["stiffness_level"] = np.concatenate([rec.stiffness_level, rec.stiffness_level[:, -1:]], axis=1)
    extras = {k: (np.concatenate([v, v[:, -1:]], axis=1) if v.ndim == 2 else v) for k, v in rec.extras.items()}
    return Recording(t=rec.t, label=rec.label, extras=extras, meta={"name": "one-more-joint"}, fs=rec.fs, **kw)


def check_detector(
    detector: Any,
    train: Recording | Sequence[Recording],
    test: Recording | Sequence[Recording] | None = None,
    *,
    seed: int = 0,
    n_cuts: int = 3,
    stream_samples: int | None = None,
    checks: Sequence[str] = CHECKS,
) -> dict[str, str]:
    """Run the conformance suite (module docstring) on an **unfitted** detector.

    Parameters
    ----------
    detector : Detector
        Unfitted; it is copied, never fitted in place.
    train : Recording or list of Recording
        What ``fit`` receives (collisions for a learned detector, free motion
        for an observer, or both).
    test : Recording or list of Recording, optional
        Where the outputs are checked (default: the training recordings).
    seed : int
        Draws the cut points of the causality check.
    n_cuts : int
        Cut points per causality check.
    stream_samples : int, optional
        Compare ``stream`` with ``predict`` on the first samples of each test
        recording only (all by default).
    checks : sequence of str
        A subset of `CHECKS`, run in that order (``fit_returns_self`` is always
        run when a later check needs the fitted detector).

    Returns
    -------
    dict
        ``{check: "passed"}`` for every check run (``"skipped: no save/load"``
        for ``save_load`` on a detector without ``save`` and ``load``).

    Raises
    ------
    ConformanceError
        The first check that fails, with what was expected and what was found.
    """
    unknown = [c for c in checks if c not in CHECKS]
    if unknown:
        raise ValueError(f"checks: unknown {unknown}; expected some of {list(CHECKS)}")
    train_l = as_recording_list(train)
    test_l = train_l if test is None else as_recording_list(test)
    suite = _Suite(detector, train_l, test_l, seed, n_cuts, stream_samples)
    needs_fit = {"output", "stream", "causality", "refit", "bad_input", "dropped_samples", "round_trip", "save_load"}
    todo = [c for c in CHECKS if c in checks]
    if needs_fit & set(todo) and "fit_returns_self" not in todo:
        todo.insert(todo.index(next(c for c in todo if c in needs_fit)), "fit_returns_self")
    done: dict[str, str] = {}
    for c in todo:
        done[c] = getattr(suite, c)() or "passed"
    return done
