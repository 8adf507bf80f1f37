"""The registry of methods: each detector's name, family, factory and training data, written once.

Every study (`studies.compare`, `studies.real`, `studies.madcnn_data`,
`studies.robustness`, `studies.safety`, `studies.learning`) reads this one
table instead of its own ``if name == ...`` chain. A method is built from a
`Context`: what the study knows of its robot (an identified dynamic model, or
a torque map of the robot's own model torque), what the robot reports
(``reported_stiffness``), and how the learned detectors are trained (seed,
epochs, channels, window spacing, threads).

=================  ==============  ==========================================================================
name               family          what it is
=================  ==============  ==========================================================================
MOB-const          model-based     link-side momentum observer (K_O = 50/s), constant threshold
MOB-dyn            model-based     the same, CasADi-tuned dynamic threshold
MOB-motor          model-based     motor-side (total momentum) observer from tau_m, dynamic threshold
KF                 model-based     Kalman disturbance observer, dynamic threshold
Res-const/-dyn     model-based     residual of a torque map of the robot's own model torque, constant / dynamic
MAD-CNN ...        learned         MAD-CNN as published, its ablations, MNN, 1D-CNN
M-CNN+cond, ...    learned         M-CNN or MAD-CNN conditioned on what the robot logs (`CONDITION`)
Hybrid             hybrid          MAD-CNN with the identified observer's (or torque map's) residual as a channel
Hybrid+cond        hybrid          the same, conditioned on what the robot logs (`CONDITION`)
Adaptive, ...      model-based     detectors that follow what the model misses (`observers.adaptive`)
FM-Net             learned         a free-motion torque estimator's prediction error
PI-Hybrid          hybrid          identified observer + learned residual correction + online compensation
Oracle, ...        reference       the reference rows (true external torque, always on, never)
MOB-true           reference       MOB-const on the world's true model and the true payload (`needs_truth`)
NAME+blank100ms    NAME's          NAME's detector, its alarm blanked 100 ms after each logged level switch
NAME+raise3x100ms  NAME's          NAME's detector, its threshold raised 3 times for 100 ms after a switch
module:Class       its ``kind``    a detector class of your own, imported by name (`external_method`)
=================  ==============  ==========================================================================

A guarded name (`guard_name`, `parse_guarded`) wraps its base method's
detector in `vsadyn.SwitchGuard`: for ``WINDOW`` ms (at most 150) after each
logged stiffness-level switch the alarm is blanked (``+blankWINDOWms``) or the
threshold raised ``FACTOR`` times (``+raiseFACTORxWINDOWms``). Its family,
training data and note are its base's; every method but ``Always-on`` and
``Never`` (constant decisions, `UNGUARDED`) can be guarded, the reference
rows (the ``Oracle``: its own rule, no threshold to raise; ``MOB-true``)
blanked only.
Collisions inside a guard window still count as events, so the guard's cost
shows up as misses.

A method that reads what only a simulation knows (``Method.needs_truth``: the
Oracle's true external torque, MOB-true's true model and true payload) runs
only where a study has it; the studies of real recordings (`studies.real`,
`studies.madcnn_data`) leave such methods out (`needs_truth`). ``MOB-true`` is
MOB-const (the same gain, constant threshold tuned on the same calibration
free motion, the same ``observer_options``) built on `Context.true_model` and
reading each recording's true payload (``payload="true"``,
`observers.inputs`): what exact rigid-body, actuator and payload parameters
buy. It is no ceiling: the true model holds none of the unmodelled effects'
terms.

`identify_arm` is the one identification of a study's arm (the DVSA arm with
its springs, or a rigid arm); in a world with unmodelled effects it fits the
identification blocks (`REALISTIC_BLOCKS`, `identification.blocks`) and the
springs of every level its free motion holds (`other_level_stretches`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from vsadyn import AlwaysOn, ArmModel, ConfigError, Never, OracleDetector, Recording, TorqueMap

__all__ = [
    "ADAPT_DYNAMIC",
    "CONDITION",
    "CONDITIONED",
    "ESTIMATOR_CHANNELS",
    "ESTIMATOR_EPOCHS",
    "ESTIMATOR_WINDOWS",
    "KINDS_OF",
    "LEARNED_ARCHITECTURES",
    "FAMILY_ORDER",
    "default_methods",
    "style",
    "NAMES",
    "REALISTIC_BLOCKS",
    "REGISTRY",
    "ROBUST",
    "UNGUARDED",
    "Context",
    "Method",
    "build",
    "external_method",
    "guard_name",
    "guardable",
    "identify_arm",
    "is_external",
    "kinds",
    "method",
    "needs_model",
    "needs_truth",
    "other_level_stretches",
    "parse_guarded",
]

#: what the free-motion estimator of FM-Net and PI-Hybrid reads (per joint, over its causal window)
ESTIMATOR_CHANNELS = ("q", "dq", "dq_ref", "ddq_ref")
#: the estimator's training epochs
ESTIMATOR_EPOCHS = 15
#: at most this many training windows of the estimator (an even stride through the free motion)
ESTIMATOR_WINDOWS = 100_000
#: the identification blocks of a world with unmodelled effects (`identification.blocks`; none in the ideal world)
REALISTIC_BLOCKS = ("position", "spring", "hysteresis", "payload")
#: the "+cond" methods' conditioning (`learned.condition`): the switch age as a channel, the declared payload's
#: gravity torque (on the identified model) taken off the torque channels. The declared payload is not an input
#: channel: the calibration session declares none, so such a channel is constant in training (its weights stay as
#: initialised) and only the compensation carries a declaration made at test time.
CONDITION = {"condition": ("switch",), "payload_compensation": True}
#: the conditioned methods, each beside the plain one of the same architecture
CONDITIONED = ("M-CNN+cond", "MAD-CNN+cond", "Hybrid+cond")
#: what the online compensation follows on an arm with a dynamic model (every link's gravity columns)
ADAPT_DYNAMIC = ("offset", "coulomb", "viscous", "spring", "gravity")


@dataclass
class Context:
    """What a study passes to a method's factory: its robot and its training settings.

    Attributes
    ----------
    model : ArmModel or None
        The identified dynamic model (the model-based detectors, the hybrids).
    torque_map : TorqueMap or None
        A map of the robot's own model torque (a robot without a dynamic model of
        its own); where given, the residual detectors and the hybrids use it.
    observer_options : mapping
        What the observers need of the robot, e.g. ``reported_stiffness`` (the
        table the robot reports ``tau_J`` with); empty for a rigid robot. The
        payload the robot declares needs no option: every observer built on
        ``model`` reads it from each recording (``payload_mass``,
        ``payload_com``; `observers.inputs`), so the operation session's
        declared payloads reach the model-based detectors and the hybrids.
    noise_std : float, array or None
        The oracle's joint-torque noise floor [N m].
    true_model : ArmModel or None
        The world's true model (a simulation knows it: `vsadyn.sim.true_arm`), for
        ``MOB-true``; None where no one knows it (a real robot).
    seed : int
        Training seed of the learned detectors.
    epochs : int or None
        The learned detectors' epochs (None: the published 30).
    estimator_epochs : int
        The free-motion estimator's epochs (FM-Net, PI-Hybrid).
    learned_options : mapping
        Further options of the learned detectors (``channels``, ``spacing_s``).
    estimator_options : mapping
        The estimator's ``spacing_s``, ``torque_signal`` (the torque it predicts,
        FM-Net) and ``channels``.
    adapt : tuple of str
        What the online compensation follows.
    adaptive_threshold : str
        The threshold of ``Adaptive``, ``KF-bias``, ``FM-Net`` and ``PI-Hybrid``.
    residual_options : mapping
        The torque-map residual detectors' options (the collision-free margins).
    progress : bool
        Training progress bars.
    threads : int or None
        Torch threads of the learned detectors (None: their default).
    """

    model: ArmModel | None = None
    torque_map: TorqueMap | None = None
    observer_options: Mapping[str, Any] = field(default_factory=dict)
    noise_std: Any = None
    true_model: ArmModel | None = None
    seed: int = 0
    epochs: int | None = None
    estimator_epochs: int = ESTIMATOR_EPOCHS
    learned_options: Mapping[str, Any] = field(default_factory=dict)
    estimator_options: Mapping[str, Any] = field(default_factory=dict)
    adapt: tuple[str, ...] = ADAPT_DYNAMIC
    adaptive_threshold: str = "constant"
    residual_options: Mapping[str, Any] = field(default_factory=dict)
    progress: bool = False
    threads: int | None = None

    def with_(self, **changes: Any) -> Context:
        """A copy with ``changes``."""
        return replace(self, **changes)

    # -------------------------------------------------------------- what the factories read
    def need_model(self, name: str) -> ArmModel:
        if self.model is None:
            raise ConfigError(f"{name}: needs the identified dynamic model of the arm")
        return self.model

    def need_map(self, name: str) -> TorqueMap:
        if self.torque_map is None:
            raise ConfigError(f"{name}: needs the identified torque map of the robot's model torque")
        return self.torque_map

    def source(self, name: str) -> ArmModel | TorqueMap:
        """The residual's source: the torque map where given, else the dynamic model."""
        if self.torque_map is not None:
            return self.torque_map
        return self.need_model(name)

    def learned_kw(self) -> dict[str, Any]:
        kw: dict[str, Any] = {"seed": self.seed, "progress": self.progress, "threads": self.threads,
                              **dict(self.learned_options)}
        if self.epochs is not None:
            kw["epochs"] = self.epochs
        return kw


@dataclass(frozen=True)
class Method:
    """One method of the registry.

    Attributes
    ----------
    name : str
        Its name in every table.
    kind : str
        Its family: ``"model-based"``, ``"learned"``, ``"hybrid"`` or ``"reference"``.
    train : tuple of str
        The protocol's splits it fits on (simulated data): ``"train_free"`` (collision-free
        motion) and/or ``"train_collision"``.
    note : str
        What it is, in one line (the reports' method table).
    build : callable Context -> detector
        Its factory: a fresh, unfitted detector.
    uses_model : bool
        Whether it needs the identified dynamic model though it is learned (a conditioning on the declared
        payload); every model-based and hybrid method needs it anyway (`needs_model`).
    needs_truth : bool
        Whether it reads what only a simulation knows (ground-truth signals, the true model, the true payload):
        it cannot run on a real robot's recordings (`needs_truth`).
    color, marker : str or None
        How the figures draw it (a matplotlib colour and marker; shades of one family stay apart by their
        markers); None: a neutral colour of the user's own methods, a circle (`style`).
    studies : tuple of str
        The studies that run it by default (`default_methods`): ``"compare"``, ``"real"``, ``"safety"``,
        ``"robustness-quick"``.
    """

    name: str
    kind: str
    train: tuple[str, ...]
    note: str
    build: Callable[[Context], Any]
    uses_model: bool = False
    needs_truth: bool = False
    color: str | None = None
    marker: str | None = None
    studies: tuple[str, ...] = ()


# --------------------------------------------------------------------------- factories
def _observer(threshold: str, side: str = "link") -> Callable[[Context], Any]:
    def build(ctx: Context) -> Any:
        from observers import MomentumObserverDetector

        opts = {} if side == "motor" else dict(ctx.observer_options)
        return MomentumObserverDetector(ctx.need_model("momentum observer"), threshold=threshold, side=side, **opts)
    return build


def _kalman(ctx: Context) -> Any:
    from observers import KalmanObserverDetector

    return KalmanObserverDetector(ctx.need_model("KF"), threshold="dynamic", **dict(ctx.observer_options))


def _residual(threshold: str) -> Callable[[Context], Any]:
    def build(ctx: Context) -> Any:
        from observers import TorqueMapResidualDetector

        return TorqueMapResidualDetector(ctx.need_map("Res"), threshold=threshold, **dict(ctx.residual_options))
    return build


def _learned(name: str) -> Callable[[Context], Any]:
    def build(ctx: Context) -> Any:
        from learned import LearnedDetector

        return LearnedDetector(model=name, **ctx.learned_kw())
    return build


def _conditioned(ctx: Context, name: str) -> dict[str, Any]:
    """The learned detectors' keyword arguments of the conditioning `CONDITION` (the identified model for the
    payload's gravity torque)."""
    return {**CONDITION, "payload_model": ctx.need_model(name)}


def _learned_cond(name: str) -> Callable[[Context], Any]:
    def build(ctx: Context) -> Any:
        from learned import LearnedDetector

        return LearnedDetector(model=name, **ctx.learned_kw(), **_conditioned(ctx, f"{name}+cond"))
    return build


def _hybrid(ctx: Context, cond: bool = False) -> Any:
    from learned import HybridDetector

    kw = {**ctx.learned_kw(), **(_conditioned(ctx, "Hybrid+cond") if cond else {})}
    if ctx.torque_map is not None:
        from observers import TorqueMapResidual

        return HybridDetector(residual=TorqueMapResidual(ctx.torque_map), **kw)
    return HybridDetector(arm_model=ctx.need_model("Hybrid"), observer_options=dict(ctx.observer_options), **kw)


def _adaptive(threshold: str | None) -> Callable[[Context], Any]:
    def build(ctx: Context) -> Any:
        from observers import AdaptiveResidualDetector

        return AdaptiveResidualDetector(ctx.source("Adaptive"), adapt=ctx.adapt,
                                        threshold=ctx.adaptive_threshold if threshold is None else threshold,
                                        **dict(ctx.observer_options))
    return build


def _bias_kalman(ctx: Context) -> Any:
    from observers import BiasKalmanDetector

    if ctx.torque_map is not None:
        raise ConfigError("KF-bias: needs a dynamic model (the momentum); a torque map has none")
    return BiasKalmanDetector(ctx.need_model("KF-bias"), threshold=ctx.adaptive_threshold,
                              **dict(ctx.observer_options))


def _estimator(ctx: Context) -> Any:
    from learned import TorqueEstimator

    opts = dict(ctx.estimator_options)
    return TorqueEstimator(channels=tuple(opts.get("channels", ESTIMATOR_CHANNELS)), n_points=8,
                           spacing_s=float(opts.get("spacing_s", 0.005)), seed=ctx.seed, epochs=ctx.estimator_epochs,
                           max_train_samples=ESTIMATOR_WINDOWS, progress=ctx.progress, threads=ctx.threads)


def _fm_net(ctx: Context) -> Any:
    from observers import AdaptiveResidualDetector

    signal = str(dict(ctx.estimator_options).get("torque_signal", "tau_J"))
    return AdaptiveResidualDetector(signal, correction=_estimator(ctx), adapt=(), threshold=ctx.adaptive_threshold,
                                    kind="learned")


def _pi_hybrid(ctx: Context) -> Any:
    from observers import AdaptiveResidualDetector

    return AdaptiveResidualDetector(ctx.source("PI-Hybrid"), correction=_estimator(ctx), adapt=ctx.adapt,
                                    threshold=ctx.adaptive_threshold, kind="hybrid", **dict(ctx.observer_options))


def _mob_true(ctx: Context) -> Any:
    """MOB-const (`_observer`) on the world's true model, reading each recording's true payload."""
    from observers import MomentumObserverDetector

    if ctx.true_model is None:
        raise ConfigError("MOB-true: needs the world's true model (a simulation knows it)")
    return MomentumObserverDetector(ctx.true_model, threshold="constant", payload="true",
                                    **dict(ctx.observer_options))


def _oracle(ctx: Context) -> Any:
    if ctx.noise_std is None:
        raise ConfigError("Oracle: needs the joint-torque noise floor (noise_std)")
    return OracleDetector(ctx.noise_std)


# --------------------------------------------------------------------------- the registry
_FREE = ("train_free",)
_COLL = ("train_collision",)
#: the learned architectures of `learned.models` that run as methods of their own name
LEARNED_ARCHITECTURES = ("MAD-CNN", "M-CNN", "MD-CNN", "MA-CNN", "AD-CNN", "MNN", "1D-CNN")
_LEARNED_NOTES = {
    "MAD-CNN": "as published (authors' code), causal preprocessing",
    "M-CNN": "ablation: modular only",
    "MD-CNN": "ablation: modular + dilation",
    "MA-CNN": "ablation: modular + attention",
    "AD-CNN": "ablation: joint input (no modularisation)",
    "MNN": "Kim et al. 2021 baseline",
    "1D-CNN": "Park et al. 2020 baseline",
}

_C, _R, _S, _Q = "compare", "real", "safety", "robustness-quick"
#: each learned architecture's colour, marker and default studies
_LEARNED_STYLE = {
    "MAD-CNN": ("#00441b", "o", (_C, _R, _S, _Q)), "M-CNN": ("#1b7837", "s", (_C,)),
    "MD-CNN": ("#41ab5d", "^", (_C,)), "MA-CNN": ("#7fbc41", "v", (_C,)), "AD-CNN": ("#b8e186", "D", (_C,)),
    "MNN": ("#8c6d31", "P", (_C, _R)), "1D-CNN": ("#bd9e39", "X", (_C, _R)),
}

_METHODS = [
    Method("MOB-const", "model-based", _FREE, "link-side momentum observer (K_O = 50/s), constant threshold",
           _observer("constant"), color="#08306b", marker="o", studies=(_C, _Q)),
    Method("MOB-dyn", "model-based", _FREE, "link-side momentum observer, CasADi-tuned dynamic threshold",
           _observer("dynamic"), color="#2171b5", marker="s", studies=(_C, _S, _Q)),
    Method("MOB-motor", "model-based", _FREE, "motor-side (total momentum) observer from tau_m, dynamic threshold",
           _observer("dynamic", side="motor"), color="#4eb3d3", marker="^", studies=(_C,)),
    Method("KF", "model-based", _FREE, "Kalman disturbance observer, dynamic threshold", _kalman,
           color="#7b9fd4", marker="D", studies=(_C, _S, _Q)),
    *[Method(n, "learned", _COLL, _LEARNED_NOTES[n], _learned(n), color=_LEARNED_STYLE[n][0],
             marker=_LEARNED_STYLE[n][1], studies=_LEARNED_STYLE[n][2]) for n in LEARNED_ARCHITECTURES],
    Method("Hybrid", "hybrid", ("train_collision", "train_free"),
           "MAD-CNN with the identified momentum observer's residual as a third channel; also trained on the "
           "level-4 free motion", _hybrid, color="#6a3d9a", marker="*", studies=(_C, _R, _S, _Q)),
    Method("M-CNN+cond", "learned", _COLL, "M-CNN with the logged switch age as a channel and the declared payload's "
           "gravity torque taken off tau_J", _learned_cond("M-CNN"), uses_model=True),
    Method("MAD-CNN+cond", "learned", _COLL, "MAD-CNN with the logged switch age as a channel and the declared "
           "payload's gravity torque taken off tau_J", _learned_cond("MAD-CNN"), uses_model=True),
    Method("Hybrid+cond", "hybrid", ("train_collision", "train_free"),
           "Hybrid with the logged switch age as a channel and the declared payload's gravity torque taken off tau_J",
           lambda ctx: _hybrid(ctx, cond=True)),
    Method("Res-const", "model-based", _FREE, "residual of the identified map of the robot's model torque, "
           "constant threshold", _residual("constant"), color="#08306b", marker="o", studies=(_R,)),
    Method("Res-dyn", "model-based", _FREE, "residual of the identified map of the robot's model torque, "
           "CasADi-tuned dynamic threshold", _residual("dynamic"), color="#2171b5", marker="s", studies=(_R,)),
    Method("Adaptive", "model-based", _FREE, "momentum observer - online RLS of offset, friction, spring and gravity "
           "terms (frozen around alarms), constant threshold", _adaptive(None), color="#3f007d", marker="h",
           studies=(_C, _R, _Q)),
    Method("Adaptive-state", "model-based", _FREE, "Adaptive with the state-dependent CasADi threshold (|q'|, "
           "|q''_ref|, |tau|, friction reversal)", _adaptive("dynamic"), color="#0570b0", marker="H",
           studies=(_C, _R, _S)),
    Method("KF-bias", "model-based", _FREE, "Kalman observer with an augmented bias state (frozen around alarms), "
           "constant threshold", _bias_kalman, color="#74a9cf", marker="d", studies=(_C,)),
    Method("FM-Net", "learned", _FREE, "causal network predicting tau_J from the state history, trained on free "
           "motion only; alarm on its prediction error", _fm_net, color="#006d2c", marker="p", studies=(_C, _R)),
    Method("PI-Hybrid", "hybrid", _FREE, "identified momentum observer + learned residual correction (free motion "
           "only) + online compensation, constant threshold", _pi_hybrid, color="#9e9ac8", marker="8",
           studies=(_C, _R, _Q)),
    Method("Oracle", "reference", _FREE, "true external torque above 3 sigma of the joint-torque noise (reads "
           "ground truth; learns nothing)", _oracle, needs_truth=True, color="#000000", marker="o",
           studies=(_C, _Q)),
    Method("MOB-true", "reference", _FREE, "MOB-const on the world's true model and the true payload (reads the "
           "simulator's truth; tuned like MOB-const)", _mob_true, needs_truth=True, color="#737373", marker="^",
           studies=(_C,)),
    Method("Always-on", "reference", _FREE, "always positive (a trivial detector)", lambda ctx: AlwaysOn(),
           color="#969696", marker="s", studies=(_C, _R)),
    Method("Never", "reference", _FREE, "never positive (a trivial detector)", lambda ctx: Never(),
           color="#525252", marker="x", studies=(_C, _R)),
]

#: every method by name, in the order tables list them
REGISTRY: dict[str, Method] = {m.name: m for m in _METHODS}
#: every method's name, in report order
NAMES: tuple[str, ...] = tuple(REGISTRY)
#: each method's family
KINDS_OF: dict[str, str] = {m.name: m.kind for m in _METHODS}
#: the detectors built to survive a world that differs from the model: adaptive model-based, free-motion learned
ROBUST = ("Adaptive", "Adaptive-state", "KF-bias", "FM-Net", "PI-Hybrid")
#: the families in the order the tables group them
FAMILY_ORDER = ("model-based", "learned", "hybrid", "reference")


def default_methods(study: str, by_family: bool = False) -> tuple[str, ...]:
    """The methods a study runs by default (each `Method.studies`), in the registry's order, or grouped by family
    (`FAMILY_ORDER`, the registry's order within one) with ``by_family``."""
    names = [m.name for m in _METHODS if study in m.studies]
    if not names:
        raise ConfigError(f"study {study!r}: no method runs in it by default")
    if by_family:
        names.sort(key=lambda n: FAMILY_ORDER.index(REGISTRY[n].kind))  # stable: the registry's order within
    return tuple(names)


def style(name: str) -> tuple[str | None, str]:
    """A method's colour and marker in the figures; None and a circle for a name the registry does not know (a
    guarded row, a user's own method) or a method without a colour."""
    m = REGISTRY.get(name)
    return (None, "o") if m is None else (m.color, m.marker or "o")


#: the methods whose decision is a rule, not a threshold on a score: no switch guard
UNGUARDED = ("Always-on", "Never")
_GUARDED = re.compile(r"^(?P<base>.+)\+(?:blank(?P<bw>\d+(?:\.\d+)?)ms|raise(?P<f>\d+(?:\.\d+)?)x"
                      r"(?P<rw>\d+(?:\.\d+)?)ms)$")


def _ms(window_s: float) -> str:
    return format(round(1000.0 * float(window_s), 6), "g")


def guard_name(base: str, window_s: float, factor: float = math.inf) -> str:
    """The name of method ``base`` behind a switch guard: ``base+blank100ms`` or ``base+raise3x100ms``.

    Parameters
    ----------
    base : str
        A registry method with a decision threshold (not in `UNGUARDED`).
    window_s : float
        The guard's window after a logged level switch [s], 0 < window_s <= 0.15.
    factor : float
        The threshold's raise in the window (> 1); ``inf`` blanks the alarm.

    Returns
    -------
    str
        A name `parse_guarded` reads back to ``(base, window_s, factor)``.
    """
    from vsadyn.guard import MAX_WINDOW_S

    w, f = float(window_s), float(factor)
    if not (0.0 < w <= MAX_WINDOW_S):
        raise ConfigError(f"switch guard window: expected 0 < window <= {MAX_WINDOW_S} [s], got {window_s!r}")
    if math.isnan(f) or not f > 1.0:
        raise ConfigError(f"switch guard factor: expected a raise > 1 (inf blanks), got {factor!r}")
    return f"{base}+blank{_ms(w)}ms" if math.isinf(f) else f"{base}+raise{format(f, 'g')}x{_ms(w)}ms"


def parse_guarded(name: str) -> tuple[str, float, float] | None:
    """``(base, window_s [s], factor)`` of a guarded name (`guard_name`), None for any other name."""
    m = _GUARDED.match(name) if isinstance(name, str) else None
    if m is None:
        return None
    if m["bw"] is not None:
        return m["base"], float(m["bw"]) / 1000.0, math.inf
    return m["base"], float(m["rw"]) / 1000.0, float(m["f"])


def guardable(name: str, factor: float = math.inf) -> bool:
    """Whether a registry method can run behind a switch guard of ``factor`` (inf: blanking).

    Not the methods of `UNGUARDED`; a reference method (the oracle, MOB-true) blanked only.
    """
    if name not in REGISTRY or name in UNGUARDED:
        return False
    return math.isinf(float(factor)) or REGISTRY[name].kind != "reference"


def _guarded(base: Method, name: str, window_s: float, factor: float) -> Method:
    def build(ctx: Context) -> Any:
        from vsadyn import SwitchGuard

        return SwitchGuard(base.build(ctx), window_s=window_s, factor=factor)

    what = "alarm blanked" if math.isinf(factor) else f"threshold raised {factor:g}x"
    return Method(name, base.kind, base.train, f"{base.note}; {what} for {_ms(window_s)} ms after each logged "
                  "level switch (vsadyn.SwitchGuard)", build, uses_model=base.uses_model,
                  needs_truth=base.needs_truth)


def method(name: str, among: Sequence[str] | None = None) -> Method:
    """The registry's entry of ``name``; `ConfigError` naming the choices for an unknown one.

    A guarded name (`guard_name`) gives its base's entry behind `vsadyn.SwitchGuard`;
    ``among`` then restricts the base. A name ``"module:Class"`` is a detector class of your own
    (`external_method`), whatever ``among`` says.
    """
    if is_external(name):  # a detector class of the user's own, "module:Class" (`external_method`)
        return external_method(name)
    choices = NAMES if among is None else tuple(among)
    g = parse_guarded(name)
    if g is not None:
        base, window_s, factor = g
        if base not in REGISTRY or base not in choices:
            raise ConfigError(f"method {name!r}: expected a guarded method of one of {list(choices)}, got base "
                              f"{base!r}")
        if not guardable(base):
            raise ConfigError(f"method {name!r}: {base} decides by a constant rule; it cannot be guarded")
        if REGISTRY[base].kind == "reference" and not math.isinf(factor):
            raise ConfigError(f"method {name!r}: {base} decides by its own rule, not a threshold; it can only be "
                              f"blanked ({guard_name(base, window_s)})")
        guard_name(base, window_s, factor)  # the window's and the factor's ranges
        return _guarded(REGISTRY[base], name, window_s, factor)
    if name not in REGISTRY or name not in choices:
        raise ConfigError(f"method: expected one of {list(choices)}, got {name!r}")
    return REGISTRY[name]


def build(name: str, ctx: Context, among: Sequence[str] | None = None) -> Any:
    """A fresh, unfitted detector of method ``name`` built from ``ctx`` (only among ``among`` if given)."""
    return method(name, among).build(ctx)


def needs_model(names: Sequence[str]) -> bool:
    """Whether any of the methods ``names`` needs the identified dynamic model (model-based, hybrid, or
    ``uses_model``)."""
    entries = [method(n) for n in names]  # a guarded name: its base's needs
    return any(m.kind in ("model-based", "hybrid") or m.uses_model for m in entries)


def needs_truth(names: Sequence[str]) -> list[str]:
    """The methods of ``names`` that read what only a simulation knows (`Method.needs_truth`; a guarded name:
    its base's), in the order given: none of them runs on a real robot's recordings."""
    return [n for n in names if method(n).needs_truth]


def kinds(names: Sequence[str]) -> dict[str, str]:
    """The family of each name (a guarded name: its base's); a name the registry does not know is ``"other"``."""
    out = {}
    for n in names:
        if is_external(n):
            out[n] = external_method(n).kind
            continue
        g = parse_guarded(n)
        base = g[0] if g is not None and guardable(g[0]) else n
        out[n] = KINDS_OF.get(base, "other")
    return out


# --------------------------------------------------------------------------- a detector class of your own
#: ``module.path:Class`` (the class may be nested: ``module:Outer.Inner``)
_EXTERNAL = re.compile(r"^(?P<module>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*):(?P<qualname>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)$")
#: the splits an external detector may train on (its ``train_splits``; default: the free motion)
EXTERNAL_SPLITS = ("train_free", "train_collision")


def is_external(name: str) -> bool:
    """Whether ``name`` names a detector class of your own, ``"module:Class"`` (`external_method`)."""
    return isinstance(name, str) and _EXTERNAL.match(name) is not None


def external_method(name: str) -> Method:
    """The registry entry of a detector class of your own, named ``"module:Class"``.

    The class is imported (the module must be importable: installed, or on
    ``PYTHONPATH``, or in the folder the study runs from) and used as any
    registry method, without editing the library, e.g.
    ``python -m studies.compare --methods MOB-const mydetectors:Mine``. What the
    entry reads of the class:

    - ``kind``: its family, one of `vsadyn.detector.KINDS` (any other: ``"other"``);
    - ``train_splits`` (optional): the protocol's splits it fits on, among
      `EXTERNAL_SPLITS` (default ``("train_free",)``, collision-free motion);
    - ``from_context(ctx)`` (optional classmethod): builds the unfitted detector
      from the study's `Context` (the identified model ``ctx.model``, the seed);
      without it the class is called with no arguments;
    - its docstring's first line: the method's note in the reports.

    Parameters
    ----------
    name : str
        ``"module:Class"``, e.g. ``"mydetectors:Mine"``.

    Returns
    -------
    Method
        The entry, named ``name``.

    Raises
    ------
    ConfigError
        ``name`` is not ``module:Class``, the module cannot be imported, it has
        no such class, or the class lacks the detector protocol (``fit``,
        ``score``, ``predict``, ``stream``) or declares unknown splits.
    """
    import importlib

    from vsadyn.detector import KINDS

    m = _EXTERNAL.match(name) if isinstance(name, str) else None
    if m is None:
        raise ConfigError(f"method {name!r}: expected a detector class of your own as 'module:Class'")
    try:
        obj: Any = importlib.import_module(m["module"])
    except ImportError as exc:
        raise ConfigError(f"method {name!r}: cannot import module {m['module']!r} ({exc}); is it on "
                          "PYTHONPATH or in the folder you run from?") from None
    for part in m["qualname"].split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"method {name!r}: module {m['module']!r} has no {m['qualname']!r}")
        obj = getattr(obj, part)
    missing = [f for f in ("fit", "score", "predict", "stream") if not callable(getattr(obj, f, None))]
    if not isinstance(obj, type) or missing:
        what = f"class {obj.__name__} without {missing}" if isinstance(obj, type) else f"a {type(obj).__name__}"
        raise ConfigError(f"method {name!r}: expected a detector class (fit, score, predict, stream; "
                          f"vsadyn.Detector), got {what}")
    splits = tuple(getattr(obj, "train_splits", ("train_free",)))
    if not splits or any(s not in EXTERNAL_SPLITS for s in splits):
        raise ConfigError(f"method {name!r}: train_splits: expected some of {list(EXTERNAL_SPLITS)}, got "
                          f"{list(splits)}")
    kind = getattr(obj, "kind", "other")
    cls = obj

    def build(ctx: Context) -> Any:
        factory = getattr(cls, "from_context", None)
        return factory(ctx) if callable(factory) else cls()

    doc = (cls.__doc__ or "").strip().splitlines()
    note = doc[0].strip() if doc else f"a detector of your own ({name})"
    return Method(name, kind if kind in KINDS else "other", splits, note, build)


# --------------------------------------------------------------------------- identification
def other_level_stretches(recordings: Sequence[Recording], level: int = 4,
                          n_levels: int = 4) -> dict[int, list[Recording]]:
    """The stretches of ``recordings`` at each level other than ``level`` (`identification.level_stretches`).

    Only stretches at that level on every sample are kept; levels without one are left out.
    """
    from identification import level_stretches

    out: dict[int, list[Recording]] = {}
    for lv in range(1, n_levels + 1):
        if lv == level:
            continue
        got = [r for r in level_stretches(list(recordings), level=lv)
               if r.stiffness_level is not None and np.all(r.stiffness_level == lv)]
        if got:
            out[lv] = got
    return out


def identify_arm(train: Sequence[Recording], nominal: ArmModel, out: str | Path | None = None, *,
                 rigid: bool = False, validation: Sequence[Recording] = (), true_model: ArmModel | None = None,
                 noise_floor: Any = None, blocks: Sequence[str] = (), loaded: Sequence[Recording] = (),
                 uncalibrated: str = "table") -> tuple[ArmModel, dict[str, Any]]:
    """Identify a study's arm from collision-free recordings; validate it on held-out ones; save it.

    Parameters
    ----------
    train : sequence of Recording
        Collision-free motion (free motion and excitation).
    nominal : ArmModel
        The nominal model: the structure (and the initial guess) identification starts from.
    out : path-like, optional
        A folder: the model is saved as ``out/identified_model.json``.
    rigid : bool
        A rigid arm (``identification.identify_rigid``: base parameters by weighted
        least squares with Coulomb + viscous friction) instead of the DVSA arm with
        its springs (``identification.identify``).
    validation : sequence of Recording
        Held-out collision-free recordings.
    true_model, noise_floor
        The simulator's true arm and the torque noise floor [N m], where known (the
        DVSA arm's validation reports the error against them).
    blocks : sequence of str
        The DVSA arm's identification blocks (`identification.blocks.BLOCKS`); with
        ``"spring"`` a bounded hardening of each level's spring. Empty (the ideal world): the plain procedure.
        The springs of every other level the recordings hold (their own excitation, or the stretches of a
        logged level switch) are fitted in either case (`other_level_stretches`).
    loaded : sequence of Recording
        A load identification's recordings (a known test mass, declared): with the ``"payload"`` block their
        level-4 stretches join the link side, and every level's the springs; without it they are left out.
    uncalibrated : {"table", "scaled"}
        The stiffness prior of a level the recordings do not determine (`identification.identify`).

    Returns
    -------
    model : ArmModel
    info : dict
        The DVSA arm's validation (`identification.IdentificationResult.validate`), or for
        a rigid arm the method, the fit's information and the held-out validation.
    """
    if rigid:
        from identification import identify_rigid

        res = identify_rigid(list(train), nominal, method="wls", friction=True)
        info: dict[str, Any] = {"method": "identification.identify_rigid (wls, Coulomb + viscous joint friction)",
                                "fit": res.info, "held_out": res.validate(list(validation)) if validation else None}
    else:
        from identification import identify, level_stretches

        recs = list(train) + (list(loaded) if "payload" in blocks else [])
        # the stretches at the identified level (a world that switches levels during motion logs it), and at the
        # others (their own excitation, or a logged switch's hold)
        main = [r for r in level_stretches(recs) if r.stiffness_level is None or np.all(r.stiffness_level == 4)]
        others = other_level_stretches(recs, 4, nominal.n_levels)
        res = identify(main, nominal, blocks=tuple(blocks), other_levels=others or None, uncalibrated=uncalibrated)
        info = res.validate(level_stretches(list(validation)) if validation else [], true_model=true_model,
                            noise_floor=noise_floor)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        res.model.save_json(Path(out) / "identified_model.json")
    return res.model, info
