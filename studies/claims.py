"""The MAD-CNN paper's claims as data, and the one rule that judges each against our measurements.

A claim is a row of a table (`CLAIMS`): what it says, the paper's figure,
where the paper says it, which result rows it reads (`Read`: method, field,
stiffness level, continuous filter, training minutes), how the reads combine
into one number (``measure``: the value itself, a difference, a relative
change in %), which direction is better, and the rule that compares (``point``
or ``sign``). Nothing here knows one claim from another: `measure_value`
computes any claim from the rows of one replicate, `judge` applies the rule.

The rule (`judge`)
------------------
Ours is a mean with a 95 % interval ``[low, high]`` (over seeds, or over
events where there is one seed; `studies.paper`).

- ``point``: **reproduced** when the paper's value lies inside our interval,
  or when the whole interval is better than it (lower where lower is better);
  **not reproduced** when the whole interval is worse, with the gap
  ``ours - paper``.
- ``sign``: an ordering ("A misses fewer than B", the measure ``B - A``):
  **reproduced** when the whole interval lies on the paper's side of zero;
  otherwise **not reproduced**, with the gap (an interval that holds zero
  leaves the ordering unresolved).
- a claim whose figure the paper does not give in numbers (``paper`` None with
  the ``point`` rule), or which this study cannot measure, is **not testable
  here**, with the reason.

Normalisation
-------------
Counts are compared on the paper's scale: detection failures per the paper's
number of events (172 per level, 516 in total, or the claim's own), false
positives per the paper's minutes of free motion (15 per level, 45 in total).
``FPn`` is the paper's count in its own mode (rising edges of the filtered
decision on the free-motion recordings) and the robot's in the causal mode
(false alarms in the free-motion recordings, each holding 1 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from vsadyn.errors import ConfigError

__all__ = ["Read", "Claim", "Factor", "PAPER_EVENTS", "PAPER_FREE_MINUTES", "PAPER_MINUTES", "PAPER_ABLATION",
           "ABLATION", "BASELINES", "FIELDS", "MEASURES", "RULES", "OUTCOMES", "VERDICTS", "FACTORS", "FACTOR_NAMES",
           "CLAIMS", "claim_by_id", "check_claims", "judge", "read_value", "measure_value", "gap_share"]

#: the paper's test set: events per stiffness level and in total
PAPER_EVENTS = {"4": 172, "3": 172, "2": 172, "total": 516}
#: the paper's free motion [min] per stiffness level and in total
PAPER_FREE_MINUTES = {"4": 15.0, "3": 15.0, "2": 15.0, "total": 45.0}
#: the paper's training collisions [min] (level 4)
PAPER_MINUTES = 4.0
#: the architectures of the paper's ablation table, in its order
ABLATION = ("MAD-CNN", "M-CNN", "MD-CNN", "MA-CNN", "AD-CNN")
#: the baselines of the paper's comparison
BASELINES = ("MNN", "1D-CNN")
#: what a read may take from a row: detection failures, mean detection delay [ms], false positives
FIELDS = ("DFn", "DD", "FPn")
#: how a claim's reads combine
MEASURES = ("value", "diff", "rel_change")
#: how a claim is judged
RULES = ("point", "sign")
#: what the rule says of a measurement
OUTCOMES = ("reproduced", "not reproduced", "not testable here")
#: every verdict a claims table may show: the rule's outcomes, and a run too small to decide
VERDICTS = OUTCOMES + ("needs a full run",)

_LEVELS = ("4", "3", "2", "total")

#: the paper's ablation table (no continuous filter): DFn, DD [ms] and FPn at the levels 4, 3, 2 and in total
PAPER_ABLATION: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "MAD-CNN": {"DFn": (0, 0, 0, 0), "DD": (11.3095, 12.4093, 12.4319, 12.0502), "FPn": (183, 261, 137, 581)},
    "M-CNN": {"DFn": (0, 2, 24, 26), "DD": (15.3491, 17.6, 18.6283, 17.1924), "FPn": (42, 102, 78, 222)},
    "MD-CNN": {"DFn": (0, 1, 1, 2), "DD": (15.1065, 16.3508, 16.7894, 16.0822), "FPn": (74, 116, 94, 284)},
    "MA-CNN": {"DFn": (4, 10, 30, 44), "DD": (18.1818, 19.7592, 21.4647, 19.8019), "FPn": (543, 135, 120, 798)},
    "AD-CNN": {"DFn": (0, 0, 6, 6), "DD": (13.6488, 14.4011, 16.0304, 14.6934), "FPn": (158, 167, 123, 448)},
}


@dataclass(frozen=True)
class Read:
    """What a claim reads from the rows of one replicate.

    Attributes
    ----------
    method : str or tuple of str
        The method; several: the mean of their values.
    field : str
        One of `FIELDS`: ``"DFn"`` (normalised to ``per_events``), ``"DD"``
        (mean detection delay of the detected events [ms]) or ``"FPn"``
        (normalised to the paper's free-motion minutes of the level).
    level : str
        ``"4"``, ``"3"``, ``"2"`` or ``"total"``.
    cf_ms : float or tuple of float
        The continuous filter [ms]; several: the largest value over them.
    minutes : float or "longest"
        Training collisions [min, at paper scale]: the paper's 4, or a point of
        the learning curve (``"longest"``: its longest).
    per_events : int, optional
        The number of events ``DFn`` is normalised to (default: the paper's, `PAPER_EVENTS`).
    """

    method: str | tuple[str, ...]
    field: str
    level: str = "total"
    cf_ms: float | tuple[float, ...] = 0.0
    minutes: float | str = PAPER_MINUTES
    per_events: int | None = None

    @property
    def methods(self) -> tuple[str, ...]:
        """The methods read (one or several)."""
        return (self.method,) if isinstance(self.method, str) else tuple(self.method)

    @property
    def cfs(self) -> tuple[float, ...]:
        """The filters read [ms]."""
        return (float(self.cf_ms),) if isinstance(self.cf_ms, (int, float)) else tuple(float(c) for c in self.cf_ms)

    @property
    def simple(self) -> bool:
        """One method at one filter (its value has an interval over events)."""
        return len(self.methods) == 1 and len(self.cfs) == 1

    def describe(self) -> dict[str, Any]:
        """The read as plain values."""
        return {"methods": list(self.methods), "field": self.field, "level": self.level, "cf_ms": list(self.cfs),
                "minutes": self.minutes, "per_events": self.per_events}


@dataclass(frozen=True)
class Claim:
    """One claim of the paper.

    Attributes
    ----------
    id : str
        A stable key.
    group : str
        The paper's part it comes from (``ablation``, ``ranking``, ``filter``, ``comparison``, ``robustness``,
        ``data``).
    text : str
        The claim, in a line.
    paper : float or None
        The paper's figure on the measure's scale; None where the paper gives no number.
    measure : str
        One of `MEASURES`: ``value`` (the first read), ``diff`` (first minus second), ``rel_change``
        (first over second, minus 1, in %).
    reads : tuple of Read
    unit : str
        The measure's unit, for the tables.
    source : str
        Where the paper says it.
    better : {"lower", "higher"}
        Which direction of the measure is better.
    rule : str
        One of `RULES`.
    paper_text : str, optional
        How the paper puts it, where that is not a number.
    untestable : str, optional
        Why this study cannot test it (the verdict is then ``not testable here``).
    explain : tuple of str
        The factors (`FACTORS`) whose effect explains a gap.
    """

    id: str
    group: str
    text: str
    paper: float | None
    measure: str
    reads: tuple[Read, ...]
    unit: str
    source: str
    better: str = "lower"
    rule: str = "point"
    paper_text: str | None = None
    untestable: str | None = None
    explain: tuple[str, ...] = ()

    @property
    def methods(self) -> tuple[str, ...]:
        """Every method the claim reads, in order."""
        return tuple(dict.fromkeys(m for r in self.reads for m in r.methods))

    @property
    def target(self) -> float:
        """The value the gap is measured from: the paper's figure, or zero for an ordering without one."""
        return 0.0 if self.paper is None else float(self.paper)


@dataclass(frozen=True)
class Factor:
    """One factor an explanation varies, all else held.

    Attributes
    ----------
    name : str
    title : str
        Its column in the tables.
    varied : str
        What is varied, in words.
    kind : {"world", "variant", "spread"}
        ``world``: the other world of the study (same seeds); ``variant``: cells
        trained and evaluated with one option changed (``variant``);
        ``spread``: several training seeds on the same data.
    variant : str, optional
        The cells' variant key (``variant`` factors).
    """

    name: str
    title: str
    varied: str
    kind: str
    variant: str | None = None


#: the factors an explanation may vary (`studies.paper` runs them; the label's switch force is its `LABEL_FORCE_N`)
FACTORS: tuple[Factor, ...] = (
    Factor("light_touches", "light touches",
           "the world's collisions: firm hits only (8-40 N) against the default world, where 20 % are light touches "
           "of 3-8 N (same seeds)", "world"),
    Factor("training_length", "training length",
           "the training collisions: the learning curve's longest (4x the paper's 4 min at 16 min) instead of 4 min",
           "variant", "minutes=longest"),
    Factor("seed", "training seed", "the training seed, with the data of the first replicate held", "spread"),
    Factor("preprocessing", "preprocessing",
           "the authors' preprocessing (centred Savitzky-Golay velocity, per-file min-max normalisation, "
           "paper_faithful=True) instead of the causal one", "variant", "paper_faithful"),
    Factor("label", "label", "the label's definition: the limit switch closes at a higher contact force "
           "(training and test relabelled from the recorded force)", "variant", "label"),
    Factor("recipe", "training recipe", "the training recipe chosen by the validation search (learning rate x "
           "epochs) instead of the published one", "variant", "recipe"),
)
FACTOR_NAMES = tuple(f.name for f in FACTORS)
_ALL = FACTOR_NAMES
#: a claim about the training length itself is explained by the world's light touches only (its other factors
#: would need a learning curve of their own)
_WORLD_ONLY = ("light_touches",)

_FIGURE_ONLY = ("the paper gives the baselines' DFn, DD and FPn only in its comparison figure, whose numbers are "
                "not in the text and whose image is not in the source; ours is reported for the reader")


def _events_unit(level: str, per: int | None = None) -> str:
    return f"per {per or PAPER_EVENTS[level]} events"


def _unit(fld: str, level: str) -> str:
    return {"DFn": _events_unit(level), "DD": "ms", "FPn": f"per {PAPER_FREE_MINUTES[level]:g} min"}[fld]


def _level_name(level: str) -> str:
    return "in total" if level == "total" else f"at level {level}"


def _ablation() -> list[Claim]:
    out = []
    for m, table in PAPER_ABLATION.items():
        for fld, values in table.items():
            for lv, v in zip(_LEVELS, values):
                what = {"DFn": "detection failures", "DD": "mean detection delay", "FPn": "free-motion false "
                        "positives"}[fld]
                out.append(Claim(f"ablation:{m}:{fld}:{lv}", "ablation", f"{m} {what} {_level_name(lv)}, no filter",
                                 float(v), "value", (Read(m, fld, lv),), _unit(fld, lv), "Table: ablation study",
                                 explain=_ALL))
    return out


def _ranking() -> list[Claim]:
    """The ablation's orderings as the paper states them (differences read off its table)."""
    pairs = (("MAD-CNN", "MD-CNN", "attention: MAD-CNN misses fewer than MD-CNN"),
             ("MAD-CNN", "MA-CNN", "dilation: MAD-CNN misses fewer than MA-CNN"),
             ("MD-CNN", "M-CNN", "dilation: MD-CNN misses fewer than M-CNN"),
             ("MAD-CNN", "AD-CNN", "modularisation: MAD-CNN misses fewer than AD-CNN"),
             ("M-CNN", "MA-CNN", "attention without dilation: MA-CNN misses more than M-CNN"))
    out = []
    for better, worse, text in pairs:
        d = PAPER_ABLATION[worse]["DFn"][3] - PAPER_ABLATION[better]["DFn"][3]
        out.append(Claim(f"ranking:{worse}-{better}:DFn", "ranking", f"{text} (DFn {worse} - {better}, no filter)",
                         float(d), "diff", (Read(worse, "DFn"), Read(better, "DFn")), _events_unit("total"),
                         "Section: ablation study (text) and its table", better="higher", rule="sign",
                         explain=_ALL))
    for better, worse, text in pairs[:4]:
        d = PAPER_ABLATION[worse]["DD"][3] - PAPER_ABLATION[better]["DD"][3]
        out.append(Claim(f"ranking:{worse}-{better}:DD", "ranking",
                         f"{text.split(':')[0]}: {better} detects sooner than {worse} (DD {worse} - {better})",
                         round(d, 4), "diff", (Read(worse, "DD"), Read(better, "DD")), "ms",
                         "Section: ablation study (text) and its table", better="higher", rule="sign", explain=_ALL))
    return out


def _filter() -> list[Claim]:
    """The continuous-filter study of MAD-CNN (0-20 ms, all levels)."""
    src = "Section: false positive handling with CF"
    upto15 = tuple(float(c) for c in range(16))
    return [
        Claim("filter:DFn_upto_15ms", "filter", "MAD-CNN misses nothing with any filter up to 15 ms (the most "
              "failures over 0-15 ms)", 0.0, "value", (Read("MAD-CNN", "DFn", cf_ms=upto15),), _events_unit("total"),
              src, explain=_ALL),
        Claim("filter:DFn_20ms", "filter", "MAD-CNN with a 20 ms filter: 3 failures of 512 collisions", 3.0, "value",
              (Read("MAD-CNN", "DFn", cf_ms=20.0, per_events=512),), _events_unit("total", 512), src, explain=_ALL),
        Claim("filter:DD_max_increase", "filter", "MAD-CNN's delay grows by at most 6.5 % over filters of 1-20 ms",
              6.5, "rel_change", (Read("MAD-CNN", "DD", cf_ms=tuple(float(c) for c in range(1, 21))),
                                  Read("MAD-CNN", "DD")), "%", src, explain=_ALL),
        Claim("filter:DD_20ms", "filter", "MAD-CNN's delay with a 20 ms filter: about 12.8 ms", 12.8, "value",
              (Read("MAD-CNN", "DD", cf_ms=20.0),), "ms", src, explain=_ALL),
        Claim("filter:FPn_20ms", "filter", "MAD-CNN with a 20 ms filter: only 6 false positives", 6.0, "value",
              (Read("MAD-CNN", "FPn", cf_ms=20.0),), _unit("FPn", "total"), src, explain=_ALL),
    ]


def _comparison() -> list[Claim]:
    """The comparison with MNN and 1D-CNN, without and with the 15 ms filter."""
    src = "Section: performance comparison (figure)"
    out = []
    for m in BASELINES:
        for cf in (0.0, 15.0):
            for fld in FIELDS:
                out.append(Claim(f"comparison:{m}:{fld}:{cf:g}ms", "comparison",
                                 f"{m} {fld} in total, {'no filter' if cf == 0 else f'{cf:g} ms filter'}", None,
                                 "value", (Read(m, fld, cf_ms=cf),), _unit(fld, "total"), src, untestable=_FIGURE_ONLY))
    for m, how in (("MNN", "MNN falls behind"), ("1D-CNN", "MAD-CNN stands out; the 1D CNN demonstrates good "
                                                          "sensitivity")):
        for cf in (0.0, 15.0):
            out.append(Claim(f"comparison:{m}-MAD-CNN:DFn:{cf:g}ms", "comparison",
                             f"MAD-CNN misses fewer than {m} ({'no filter' if cf == 0 else f'{cf:g} ms filter'}; "
                             f"DFn {m} - MAD-CNN)", None, "diff", (Read(m, "DFn", cf_ms=cf), Read("MAD-CNN", "DFn",
                                                                                                    cf_ms=cf)),
                             _events_unit("total"), src, better="higher", rule="sign", paper_text=f"> 0 ({how})",
                             explain=_ALL))
    out.append(Claim("comparison:MAD-CNN:DD_increase_15ms", "comparison", "MAD-CNN's delay grows by only 6.4 % with "
                     "the 15 ms filter", 6.4, "rel_change", (Read("MAD-CNN", "DD", cf_ms=15.0), Read("MAD-CNN", "DD")),
                     "%", src, explain=_ALL))
    out.append(Claim("comparison:MAD-CNN:FPn_vs_baselines", "comparison", "MAD-CNN has 20 % fewer false positives "
                     "than the baselines (against their mean, no filter)", -20.0, "rel_change",
                     (Read("MAD-CNN", "FPn"), Read(BASELINES, "FPn")), "%", "Abstract", explain=_ALL))
    return out


def _robustness() -> list[Claim]:
    """Robustness across stiffness of MAD-CNN trained on 4 min at the highest level."""
    src = "Sections: ablation table and performance comparison (trained on 4 min at level 4)"
    dd = PAPER_ABLATION["MAD-CNN"]["DD"]
    out = []
    for lv in ("3", "2"):
        out.append(Claim(f"robustness:DFn_level{lv}-level4", "robustness", f"MAD-CNN misses no more at level {lv} "
                         f"than at level 4 (DFn level {lv} - level 4, no filter)", 0.0, "diff",
                         (Read("MAD-CNN", "DFn", lv), Read("MAD-CNN", "DFn", "4")), _events_unit(lv), src,
                         explain=_ALL))
    for lv, i in (("3", 1), ("2", 2)):
        rel = round(100.0 * (dd[i] / dd[0] - 1.0), 2)
        out.append(Claim(f"robustness:DD_level{lv}_vs_level4", "robustness", f"MAD-CNN's delay at level {lv} only "
                         f"slightly above level 4's (relative increase, no filter)", rel, "rel_change",
                         (Read("MAD-CNN", "DD", lv), Read("MAD-CNN", "DD", "4")), "%", src, explain=_ALL))
    out.append(Claim("robustness:DFn_level2_15ms", "robustness", "MAD-CNN keeps 100 % detection at the softest level "
                     "(2) with the 15 ms filter", 0.0, "value", (Read("MAD-CNN", "DFn", "2", cf_ms=15.0),),
                     _events_unit("2"), src, explain=_ALL))
    return out


def _data() -> list[Claim]:
    """Data efficiency: 4 minutes of level-4 collisions suffice (the learning curve)."""
    return [Claim("data:DFn_gain_of_more_data", "data", "4 min of level-4 collisions suffice: 4x more training data "
                  "gains no detection (DFn at 4 min - at the learning curve's longest)", 0.0, "diff",
                  (Read("MAD-CNN", "DFn"), Read("MAD-CNN", "DFn", minutes="longest")), _events_unit("total"),
                  "Abstract and contributions (4 min of collision data)", explain=_WORLD_ONLY)]


#: every claim, in report order
CLAIMS: tuple[Claim, ...] = tuple(_ablation() + _ranking() + _filter() + _comparison() + _robustness() + _data())


def claim_by_id(claim_id: str) -> Claim:
    """The claim of `CLAIMS` with this id; `ConfigError` naming the choices for another."""
    for c in CLAIMS:
        if c.id == claim_id:
            return c
    raise ConfigError(f"claim: expected one of {[c.id for c in CLAIMS]}, got {claim_id!r}")


def check_claims(claims: Sequence[Claim] = CLAIMS) -> None:
    """Refuse a claims table that the measures cannot read (`ConfigError` saying what is expected)."""
    seen = set()
    arity = {"value": 1, "diff": 2, "rel_change": 2}
    for c in claims:
        if c.id in seen:
            raise ConfigError(f"claims: expected distinct ids, got {c.id!r} twice")
        seen.add(c.id)
        if c.measure not in MEASURES or len(c.reads) != arity[c.measure]:
            raise ConfigError(f"claim {c.id!r}: expected a measure of {list(MEASURES)} with its number of reads "
                              f"({arity}), got {c.measure!r} with {len(c.reads)}")
        if c.rule not in RULES or c.better not in ("lower", "higher"):
            raise ConfigError(f"claim {c.id!r}: expected a rule of {list(RULES)} and better 'lower' or 'higher', "
                              f"got {c.rule!r}, {c.better!r}")
        if c.rule == "point" and c.paper is None and c.untestable is None:
            raise ConfigError(f"claim {c.id!r}: a point claim without the paper's figure needs the reason it is "
                              f"not testable")
        bad = [f for f in c.explain if f not in FACTOR_NAMES]
        if bad:
            raise ConfigError(f"claim {c.id!r}: unknown factors {bad}; expected some of {list(FACTOR_NAMES)}")
        for r in c.reads:
            if r.field not in FIELDS or r.level not in _LEVELS:
                raise ConfigError(f"claim {c.id!r}: expected a field of {list(FIELDS)} at a level of "
                                  f"{list(_LEVELS)}, got {r.field!r} at {r.level!r}")


# --------------------------------------------------------------------------- the rule
def judge(claim: Claim, ours: float | None, low: float | None = None,
          high: float | None = None) -> tuple[str, float | None, str]:
    """The rule's outcome for our measurement of ``claim``.

    Parameters
    ----------
    claim : Claim
    ours : float or None
        Our value (the mean over seeds); None where it could not be measured.
    low, high : float, optional
        Our 95 % interval; absent, the value alone (a zero-width interval).

    Returns
    -------
    outcome : str
        One of `OUTCOMES`.
    gap : float or None
        ``ours - paper`` (``ours`` for an ordering without a number); None where untested.
    detail : str
        Why, in words.
    """
    if claim.untestable is not None:
        return "not testable here", None, claim.untestable
    if ours is None or not math.isfinite(float(ours)):
        return "not testable here", None, "not measured in this run"
    lo = float(ours) if low is None or not math.isfinite(float(low)) else float(low)
    hi = float(ours) if high is None or not math.isfinite(float(high)) else float(high)
    if lo > hi:
        raise ConfigError(f"claim {claim.id!r}: expected an interval low <= high, got [{lo}, {hi}]")
    gap = float(ours) - claim.target
    if claim.rule == "sign":
        sign = 1.0 if claim.better == "higher" else -1.0
        if (sign > 0 and lo > 0.0) or (sign < 0 and hi < 0.0):
            return "reproduced", gap, "the same ordering as the paper's, the whole interval on its side of zero"
        if lo <= 0.0 <= hi:
            return "not reproduced", gap, "the ordering is not resolved: our interval holds zero"
        return "not reproduced", gap, "the opposite ordering: the whole interval on the other side of zero"
    p = float(claim.paper)
    if lo <= p <= hi:
        return "reproduced", gap, "the paper's value lies inside our interval"
    better = hi < p if claim.better == "lower" else lo > p
    if better:
        return "reproduced", gap, "better than the paper's value: the whole interval on the better side"
    return "not reproduced", gap, "the whole interval on the worse side of the paper's value"


# --------------------------------------------------------------------------- measures
def _normalised(row: Mapping[str, Any], read: Read, mode: str) -> float | None:
    """One row's value of ``read.field`` on the paper's scale (None where undefined)."""
    if read.field == "DFn":
        ev = row.get("events") or 0
        return None if ev <= 0 else float(row["DFn"]) * (read.per_events or PAPER_EVENTS[read.level]) / ev
    if read.field == "DD":
        v = row.get("DD_mean_ms")
        return None if v is None else float(v)
    minutes = row.get("free_minutes") or 0.0
    count = row.get("FPn_free") if mode == "paper" else row.get("FA_free")
    if minutes <= 0 or count is None:
        return None
    return float(count) * PAPER_FREE_MINUTES[read.level] / float(minutes)


def read_value(rows: Callable[[str], Mapping[tuple[str, float, str], Mapping[str, Any]] | None], read: Read,
               mode: str) -> float | None:
    """The value of one read: ``rows(method)`` gives a method's rows by ``(level, cf_ms, mode)`` (None: not run).

    Several filters: the largest value; several methods: their mean. None where a row is missing or undefined.
    """
    per_method = []
    for m in read.methods:
        index = rows(m)
        if index is None:
            return None
        vals = []
        for cf in read.cfs:
            row = index.get((read.level, float(cf), mode))
            if row is None:
                return None
            v = _normalised(row, read, mode)
            if v is not None:
                vals.append(v)
        if not vals:
            return None
        per_method.append(max(vals))
    return float(sum(per_method) / len(per_method))


def measure_value(claim: Claim, rows_of: Callable[[Read], Callable[[str], Any]], mode: str) -> float | None:
    """The claim's measure on one replicate: ``rows_of(read)`` is the ``rows`` lookup of `read_value` for that read
    (a read at another training length reads other cells). None where a read is undefined."""
    vals = [read_value(rows_of(r), r, mode) for r in claim.reads]
    if any(v is None for v in vals):
        return None
    if claim.measure == "value":
        return vals[0]
    if claim.measure == "diff":
        return vals[0] - vals[1]
    if vals[1] == 0.0:
        return None
    return 100.0 * (vals[0] / vals[1] - 1.0)


def gap_share(claim: Claim, base: float | None, variant: float | None) -> float | None:
    """The share of the gap ``base - target`` that a factor closes when it moves our value to ``variant``
    (1: all of it, negative: it widens the gap); None where there is no gap or no value."""
    if base is None or variant is None:
        return None
    gap = base - claim.target
    if gap == 0.0 or not math.isfinite(gap):
        return None
    return float((base - variant) / gap)


check_claims()
