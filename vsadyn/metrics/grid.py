"""The evaluation grid of a detector, its result rows, the mean over seeds, operating points and winners.

A detector's raw decisions on recordings grouped by level (any level key: a
stiffness level ``"4"``, a robot's ``"real"``, a condition ``"payload-2kg"``)
become one `Evaluation` per (level, filter length, filter mode)
(`evaluate_grid`), pooled over the levels as ``"total"`` when there are
several. Each becomes one plain result row (`rows_from_grid`); the operating
point is the shortest causal filter within a false-alarm budget
(`operating_point`); `method_rows` is both steps for one detector. Nothing
here knows a method's name: a user's detector, named anything, gets the same
rows as the library's.

``evaluate_method``, this module's old name of `method_rows`, is a deprecated
alias for one release (it warns ``DeprecationWarning``): the studies'
``studies.robustness.evaluate_method`` is another function.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..recording import Recording
from .alarms import CF_MODES, PRE_ONSET_MS, RELEASE_MS, RESET_S, _check_mode
from .evaluation import WITHIN_MS, Evaluation, evaluate_sweep, event_peaks, unpack_trace
from .stats import LEVEL, N_BOOT, bootstrap_columns_ci

__all__ = [
    "TOTAL",
    "ROW_FIELDS",
    "ALARM_FIELDS",
    "OPTIONAL_ROW_FIELDS",
    "NUMERIC_FIELDS",
    "MAX_FA_PER_HOUR_FREE",
    "MAX_FA_PER_HOUR_STREAM",
    "REFERENCE_METHODS",
    "check_level",
    "level_order",
    "is_free",
    "trace",
    "event_peaks_by_level",
    "evaluate_grid",
    "row_from_evaluation",
    "rows_from_grid",
    "method_rows",
    "mean_over_seeds",
    "operating_point",
    "operating_points",
    "default_operating_points",
    "winners",
    "rank",
]

#: the level key under which `evaluate_grid` pools every level
TOTAL = "total"

#: the fields every result row has
ROW_FIELDS = (
    "method", "level", "cf_ms", "cf_mode", "events", "DFn",
    "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms",
    "FPn_free", "FPn_collision", "free_minutes",
)
#: the robot's evaluation (alarms, false alarms, delays with misses): causal rows only, null in paper rows
ALARM_FIELDS = ("alarms_free", "alarms_collision", "FA_free", "FA_collision", "release_alarms", "FA_per_hour_free",
                "FA_per_hour_collision", "FA_per_hour", "early", "DD_p50_all_ms", "DD_p95_all_ms") \
    + tuple(f"within_{ms:g}ms" for ms in WITHIN_MS)
#: the fields a row may have besides `ROW_FIELDS` (and each numeric field's ``_std``, ``_ci_low``, ``_ci_high``)
OPTIONAL_ROW_FIELDS = ("collision_minutes", "FP_per_hour_free", "FP_per_hour_collision", "seed", "n_seeds") \
    + ALARM_FIELDS
#: a row's numeric fields (averaged over seeds by `mean_over_seeds`)
NUMERIC_FIELDS = (
    "events", "DFn", "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", "FPn_free", "FPn_collision",
    "free_minutes", "collision_minutes", "FP_per_hour_free", "FP_per_hour_collision",
) + ALARM_FIELDS

#: the operating point's false-alarm budget: 10 false alarms per 45 minutes of free motion [per hour] ...
MAX_FA_PER_HOUR_FREE = 10.0 / 0.75
#: ... and 10 per hour of motion on a robot's stream without collision-free recordings [per hour]
MAX_FA_PER_HOUR_STREAM = 10.0

#: the names of this library's reference detectors (`vsadyn.reference`): they bound the detectors, never win
REFERENCE_METHODS = ("Oracle", "Always-on", "Never")


# --------------------------------------------------------------------------- levels
def check_level(level: Any, where: str = "level") -> str:
    """A level key as a string: any non-empty name but the reserved `TOTAL` (the pool of all levels).

    Integers are allowed and become their decimal string (``4`` is ``"4"``).

    Parameters
    ----------
    level : str or int
        A level key.
    where : str
        What it is, for the error message.

    Returns
    -------
    str

    Examples
    --------
    >>> from vsadyn.metrics import check_level
    >>> check_level(4), check_level("payload-2kg")
    ('4', 'payload-2kg')
    """
    if isinstance(level, bool) or not isinstance(level, (str, int, np.integer)):
        raise ConfigError(f"{where}: expected a level name (a string such as '4', 'real' or 'payload-2kg'), "
                          f"got {level!r}")
    s = str(level)
    if not s.strip():
        raise ConfigError(f"{where}: expected a non-empty level name, got {level!r}")
    if s == TOTAL:
        raise ConfigError(f"{where}: {TOTAL!r} is reserved for the pool of all levels; name the level otherwise")
    return s


def level_order(levels: Iterable[Any]) -> list[str]:
    """The distinct level keys in the order first seen, `TOTAL` last.

    Parameters
    ----------
    levels : iterable of str or int
        Level keys, repeated as they come (e.g. the rows' ``level`` fields).

    Returns
    -------
    list of str
    """
    seen: dict[str, None] = {}
    for lv in levels:
        seen.setdefault(str(lv), None)
    out = [lv for lv in seen if lv != TOTAL]
    return out + ([TOTAL] if TOTAL in seen else [])


# --------------------------------------------------------------------------- the evaluation grid
def is_free(recording: Recording) -> bool:
    """Whether a recording is collision-free motion: its split says so (``"test_free"``), or it holds no event.

    A recording without a label, or whose label is all zeros, holds no collision
    event: every alarm in it is a false alarm of free motion.

    Parameters
    ----------
    recording : Recording

    Returns
    -------
    bool
    """
    split = str(recording.meta.get("split", ""))
    return split.endswith("free") or recording.label is None or not np.any(recording.label)


def trace(recording: Recording, decision: Any, free: bool | None = None
          ) -> tuple[np.ndarray | None, np.ndarray, bool, np.ndarray | None]:
    """The ``(label, decision, free, contact)`` of a recording and a detector's raw decision.

    Parameters
    ----------
    recording : Recording
    decision : array_like of bool, shape (N,)
        The detector's raw decision per sample.
    free : bool, optional
        Whether the recording is collision-free; default `is_free` (its split
        ends in ``"free"``, or it has no label, or its label is all zeros).

    Returns
    -------
    tuple
        ``label`` (or None), ``decision``, ``free`` and ``contact``:
        ``contact_force > 0`` where the recording has the ground truth (the
        event windows open there), else None.
    """
    if not isinstance(recording, Recording):
        raise TypeError(f"trace: expected a vsadyn.Recording, got {type(recording).__name__}")
    if free is None:
        free = is_free(recording)
    contact = None if recording.contact_force is None else recording.contact_force > 0.0
    return recording.label, np.asarray(decision), bool(free), contact


def event_peaks_by_level(recordings_by_level: Mapping[Any, Sequence[Recording]], field: str) -> dict[str, np.ndarray]:
    """Each event's peak ``|recording.<field>|`` per level, in the order `evaluate_grid` counts the events.

    Collision-free recordings (`is_free`) contribute nothing, as in the evaluation.

    Parameters
    ----------
    recordings_by_level : mapping level -> sequence of Recording
    field : str
        A per-sample field of the recordings, e.g. ``"tau_ext"`` [N m] or ``"contact_force"`` [N].

    Returns
    -------
    dict level -> ndarray, shape (E,)
    """
    out = {}
    for lv, recs in recordings_by_level.items():
        parts = [np.zeros(0)]
        for r in recs:
            if not is_free(r):
                x = getattr(r, field, None)
                if x is None:
                    raise ConfigError(f"recording {r.meta.get('name', '?')!r}: has no field {field!r} "
                                      "to take event peaks of")
                parts.append(event_peaks(r.label, x))
        out[check_level(lv)] = np.concatenate(parts)
    return out


def evaluate_grid(
    decisions_by_level: Mapping[Any, Sequence[tuple[Any, ...]]],
    fs: float,
    cf_ms_list: Sequence[float] = (0.0, 15.0),
    modes: Sequence[str] = CF_MODES,
    total: bool | None = None,
    merge_ms: float = 0.0,
    reset_s: float = RESET_S,
    release_ms: float = RELEASE_MS,
    pre_onset_ms: float = PRE_ONSET_MS,
) -> dict[tuple[str, float, str], Evaluation]:
    """Evaluate one detector's decisions on every level, filter length and mode.

    Parameters
    ----------
    decisions_by_level : mapping level -> sequence of (label, decision, free[, contact])
        Any level keys (`check_level`: ``"4"``, ``"real"``, ``"payload-2kg"``;
        not ``"total"``); each tuple is one recording (see `trace`): label
        (N,) 0/1 or None for a free recording, raw decision (N,) bool,
        whether the recording is collision-free, and where the contact is on
        (or None).
    fs : float
        Sampling rate [Hz].
    cf_ms_list : sequence of float
        Continuous filter lengths [ms].
    modes : sequence of str
        Filter modes (``"causal"``, ``"paper"``).
    total : bool or None
        Add a ``"total"`` level pooling all levels; default: when there is
        more than one level.
    merge_ms : float
        False-positive merging gap [ms] (`evaluate`).
    reset_s, release_ms, pre_onset_ms : float
        The alarms' reset time [s], the release tolerance [ms] and the window's
        opening before the onset without a contact signal [ms] (`evaluate`).

    Returns
    -------
    dict (level, cf_ms, mode) -> Evaluation
        In the order of the levels given, then ``"total"``.
    """
    levels = {}
    for lv in decisions_by_level:
        key = check_level(lv)
        if key in levels:
            raise ConfigError(f"level: {lv!r} and {levels[key]!r} name the same level {key!r}")
        levels[key] = lv
    for m in modes:
        _check_mode(m)
    grid: dict[tuple[str, float, str], Evaluation] = {}
    per_level: dict[str, list[dict]] = {}
    for key, lv in levels.items():
        per_level[key] = []
        for tr in decisions_by_level[lv]:
            lab, dec, free, contact = unpack_trace(tr)
            per_level[key].append(evaluate_sweep(lab, dec, fs, cf_ms_list, modes, free=free, merge_ms=merge_ms,
                                                 contact=contact, reset_s=reset_s, release_ms=release_ms,
                                                 pre_onset_ms=pre_onset_ms))
    keys = [(float(c), m) for c in cf_ms_list for m in modes]
    for lv, sweeps in per_level.items():
        for c, m in keys:
            grid[(lv, c, m)] = Evaluation.merge(s[(c, m)] for s in sweeps) if sweeps else \
                Evaluation(cf_ms=c, cf_mode=m, has_alarms=m == "causal")
    if total is None:
        total = len(per_level) > 1
    if total:
        for c, m in keys:
            grid[(TOTAL, c, m)] = Evaluation.merge(grid[(lv, c, m)] for lv in per_level)
    return grid


def row_from_evaluation(method: str, level: str, ev: Evaluation, **extra: Any) -> dict[str, Any]:
    """One result row (`ROW_FIELDS`, the false positives per hour and `ALARM_FIELDS`) from an `Evaluation`.

    Parameters
    ----------
    method : str
        The detector's name (any).
    level : str
        The level key.
    ev : Evaluation
    **extra
        Further fields of the row.

    Returns
    -------
    dict
    """
    d = ev.as_dict()
    row = {"method": _check_method(method), "level": str(level)}
    row.update({k: d[k] for k in ROW_FIELDS[2:]})
    row.update({k: d[k] for k in ("collision_minutes", "FP_per_hour_free", "FP_per_hour_collision") + ALARM_FIELDS})
    row.update(extra)
    return row


def rows_from_grid(method: str, grid: Mapping[tuple[str, float, str], Evaluation]) -> list[dict[str, Any]]:
    """Result rows of one detector, ordered by level (as in the grid, ``"total"`` last), filter mode and length.

    Parameters
    ----------
    method : str
        The detector's name (any).
    grid : mapping (level, cf_ms, mode) -> Evaluation
        `evaluate_grid`'s result.

    Returns
    -------
    list of dict
    """
    order = {lv: i for i, lv in enumerate(level_order(k[0] for k in grid))}
    keys = sorted(grid, key=lambda k: (order[str(k[0])], CF_MODES.index(k[2]), k[1]))
    return [row_from_evaluation(method, k[0], grid[k]) for k in keys]


def method_rows(
    name: str,
    decisions_by_level: Mapping[Any, Sequence[tuple[Any, ...]]],
    fs: float,
    cf_ms_list: Sequence[float] = (0.0, 15.0),
    modes: Sequence[str] = CF_MODES,
    total: bool | None = None,
    merge_ms: float = 0.0,
    **windows: Any,
) -> list[dict[str, Any]]:
    """Result rows of one detector over every level, filter length and mode.

    ``rows_from_grid(name, evaluate_grid(...))``; see `evaluate_grid` for the
    parameters (``windows``: ``reset_s``, ``release_ms``, ``pre_onset_ms``).

    Parameters
    ----------
    name : str
        The detector's name in the rows.
    decisions_by_level : mapping level -> sequence of (label, decision, free[, contact])
        One tuple per recording (`evaluate_grid`).
    fs : float
        Sampling rate [Hz].
    cf_ms_list : sequence of float
        Continuous filter lengths [ms].
    modes : sequence of str
        Filter modes (``"causal"``, ``"paper"``).
    total : bool or None
        Add the pooled ``"total"`` level (default: with more than one level).
    merge_ms : float
        The paper's false-positive merging gap [ms].
    **windows
        ``reset_s`` [s], ``release_ms`` [ms], ``pre_onset_ms`` [ms].

    Returns
    -------
    list of dict
    """
    return rows_from_grid(_check_method(name), evaluate_grid(decisions_by_level, fs, cf_ms_list, modes, total,
                                                              merge_ms, **windows))


def __getattr__(name: str) -> Any:
    if name == "evaluate_method":  # renamed for one release: studies.robustness.evaluate_method is another function
        warnings.warn("vsadyn.metrics.grid.evaluate_method is deprecated: use vsadyn.metrics.grid.method_rows",
                      DeprecationWarning, stacklevel=2)
        return method_rows
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _check_method(name: Any) -> str:
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"method: expected a non-empty name, got {name!r}")
    return name


# --------------------------------------------------------------------------- seeds
def mean_over_seeds(
    rows_per_seed: Sequence[Sequence[Mapping[str, Any]]],
    *,
    level: float = LEVEL,
    n_boot: int = N_BOOT,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Average result rows over seeds: each numeric field's mean, spread and interval, and ``n_seeds``.

    Rows are matched by (method, level, cf_ms, cf_mode); a row missing from
    some seed is averaged over the seeds that have it. A delay that is None
    in some seeds is averaged over the others (None if all are None).

    Each numeric field ``f`` gets ``f_std``, the sample standard deviation
    (0 for one seed), and ``f_ci_low``, ``f_ci_high``: the percentile-bootstrap
    interval of the mean over the seeds (`vsadyn.metrics.stats.bootstrap_mean_ci`;
    zero width for one seed, None where ``f`` is None).

    Parameters
    ----------
    rows_per_seed : sequence of sequences of row mappings
        One sequence of rows (`rows_from_grid`) per seed.
    level, n_boot, seed
        The intervals' coverage, resamples and random seed (`vsadyn.metrics.stats`).

    Returns
    -------
    list of dict
        One row per (method, level, cf_ms, cf_mode), in the order first seen.
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for rows in rows_per_seed:
        for r in rows:
            groups.setdefault((r["method"], str(r["level"]), float(r["cf_ms"]), r["cf_mode"]), []).append(r)
    out = []
    for (method, lv, cf, mode), rs in groups.items():
        row: dict[str, Any] = {"method": method, "level": lv, "cf_ms": cf, "cf_mode": mode}
        fields = [f for f in NUMERIC_FIELDS if f in rs[0] or any(r.get(f) is not None for r in rs)]
        table = np.array([[np.nan if r.get(f) is None else float(r[f]) for f in fields] for r in rs]).reshape(
            len(rs), len(fields))
        _, low, high = bootstrap_columns_ci(table, level=level, n_boot=n_boot, seed=seed) if fields else ((), (), ())
        for j, f in enumerate(fields):
            vals = table[~np.isnan(table[:, j]), j]
            row[f] = float(np.mean(vals)) if vals.size else None
            row[f + "_std"] = float(np.std(vals, ddof=1)) if vals.size > 1 else (0.0 if vals.size else None)
            row[f + "_ci_low"] = float(low[j]) if vals.size else None
            row[f + "_ci_high"] = float(high[j]) if vals.size else None
        row["n_seeds"] = len(rs)
        out.append(row)
    return out


# --------------------------------------------------------------------------- operating points
#: further row fields an operating point carries when its row has them (the robot's evaluation)
_OP_EXTRA = ("DD_p50_all_ms", "DD_p95_all_ms", "within_10ms", "within_20ms", "FA_per_hour_free",
             "FA_per_hour_collision", "FA_per_hour", "release_alarms", "early", "FPn_free", "FPn_collision")


def operating_point(
    rows: Sequence[Mapping[str, Any]],
    method: str,
    max_fp: float = MAX_FA_PER_HOUR_FREE,
    fp_key: str = "FA_per_hour_free",
    level: str = TOTAL,
    cf_mode: str = "causal",
    cf_max_ms: float = 20.0,
) -> dict[str, Any]:
    """The shortest causal filter at which a detector's false alarms are at most ``max_fp``.

    A causal N ms filter adds about N - 1 ms of delay, which the paper's
    protocol does not count; this is the fair head-to-head.

    Parameters
    ----------
    rows : sequence of mapping
        Result rows (`rows_from_grid`) of a filter sweep.
    method : str
        The detector's name.
    max_fp : float
        Largest acceptable value of ``fp_key`` (default: 10 false alarms per 45
        min of free motion, `MAX_FA_PER_HOUR_FREE` per hour).
    fp_key : str
        Row field compared with ``max_fp``: ``"FA_per_hour_free"`` (false
        alarms per hour of free motion), ``"FA_per_hour_collision"`` (a stream
        without collision-free recordings), or the paper's ``"FPn_free"``.
    level : str
        Which level's rows (``"total"`` by default; the only level where there is one).
    cf_mode : str
        Filter mode of the sweep (``"causal"``; the paper mode hides the delay).
    cf_max_ms : float
        Longest filter considered [ms].

    Returns
    -------
    dict
        ``method, level, cf_mode, max_fp, fp_key, cf_max_ms, reached`` and,
        when reached, the row's ``cf_ms, events, DFn, DD_mean_ms,
        DD_median_ms, DD_p95_ms, DD_max_ms``, the ``fp_key`` value and the
        robot's evaluation fields of the row; when not reached these are None.
    """
    _check_mode(cf_mode)
    cand = [
        r for r in rows
        if r.get("method") == method and str(r.get("level")) == str(level) and r.get("cf_mode") == cf_mode
        and float(r.get("cf_ms", math.inf)) <= cf_max_ms + 1e-9
    ]
    out: dict[str, Any] = {
        "method": method, "level": str(level), "cf_mode": cf_mode, "max_fp": float(max_fp), "fp_key": fp_key,
        "cf_max_ms": float(cf_max_ms), "reached": False, "cf_ms": None, "events": None, "DFn": None, "DD_mean_ms": None,
        "DD_median_ms": None, "DD_p95_ms": None, "DD_max_ms": None, fp_key: None,
    }
    if cand and any(fp_key not in r for r in cand):
        raise ConfigError(f"operating_point: rows of {method!r} lack the field {fp_key!r}")
    for r in sorted(cand, key=lambda r: float(r["cf_ms"])):
        v = r[fp_key]
        if v is not None and float(v) <= max_fp:
            out.update(reached=True, cf_ms=float(r["cf_ms"]))
            for key in ("events", "DFn", "DD_mean_ms", "DD_median_ms", "DD_p95_ms", "DD_max_ms", fp_key):
                out[key] = r.get(key)
            for key in _OP_EXTRA:
                if key in r:
                    out[key] = r[key]
            break
    return out


def operating_points(
    rows: Sequence[Mapping[str, Any]],
    methods: Iterable[str] | None = None,
    max_fp: float = MAX_FA_PER_HOUR_FREE,
    fp_key: str = "FA_per_hour_free",
    level: str = TOTAL,
    cf_max_ms: float = 20.0,
) -> list[dict[str, Any]]:
    """`operating_point` of each method (default: every method in ``rows``, in the order first seen).

    The default budget is 10 false alarms per 45 minutes of free motion
    (`MAX_FA_PER_HOUR_FREE` per hour); a real stream uses ``FA_per_hour_collision``
    and `MAX_FA_PER_HOUR_STREAM`.

    Parameters
    ----------
    rows : sequence of mapping
        Result rows (`rows_from_grid`) of one or several methods' filter sweeps.
    methods : iterable of str, optional
        The methods (default: all, in the order first seen).
    max_fp : float
        Largest acceptable value of ``fp_key`` [per hour].
    fp_key : str
        Row field compared with ``max_fp`` (`operating_point`).
    level : str
        Which level's rows.
    cf_max_ms : float
        The longest filter considered [ms].

    Returns
    -------
    list of dict
        One `operating_point` per method, of any name: none is dropped.
    """
    if methods is None:
        methods = list(dict.fromkeys(r["method"] for r in rows))
    return [operating_point(rows, m, max_fp, fp_key, level, "causal", cf_max_ms) for m in methods]


def default_operating_points(rows: Sequence[Mapping[str, Any]], cf_max_ms: float = 20.0) -> list[dict[str, Any]]:
    """Every method's operating point at the budget its data call for.

    At level ``"total"`` where the rows have it, else at their only (first)
    level. With collision-free motion in those rows: at most 10 false alarms
    per 45 min of it (`MAX_FA_PER_HOUR_FREE`, ``FA_per_hour_free``); without
    (a robot's stream): at most 10 per hour of motion (`MAX_FA_PER_HOUR_STREAM`,
    ``FA_per_hour_collision``).

    Parameters
    ----------
    rows : sequence of row mappings
    cf_max_ms : float
        Longest filter considered [ms].

    Returns
    -------
    list of dict
        `operating_points`.
    """
    levels = level_order(r["level"] for r in rows)
    lv = TOTAL if TOTAL in levels or not levels else levels[0]
    if any(r.get("free_minutes") for r in rows if str(r["level"]) == lv):
        return operating_points(rows, level=lv, cf_max_ms=cf_max_ms)
    return operating_points(rows, max_fp=MAX_FA_PER_HOUR_STREAM, fp_key="FA_per_hour_collision", level=lv,
                            cf_max_ms=cf_max_ms)


# --------------------------------------------------------------------------- winners
def winners(
    rows: Sequence[Mapping[str, Any]],
    level: str = TOTAL,
    cf_ms: float = 0.0,
    cf_mode: str = "causal",
    columns: Sequence[str] | None = None,
    exclude: Sequence[str] = REFERENCE_METHODS,
) -> list[dict[str, Any]]:
    """Which detector wins each column (lowest value), and by how much over the runner-up.

    Parameters
    ----------
    rows : sequence of row mappings
    level, cf_ms, cf_mode
        Which rows compete.
    columns : sequence of str, optional
        Default: DFn, mean DD and the false alarms per hour (free, and in
        collision recordings) for causal rows; the paper's FPn for paper rows.
    exclude : sequence of str
        Methods that never win (default the reference rows, `REFERENCE_METHODS`:
        Never would win every false-alarm column, Always-on every delay).

    Returns
    -------
    list of dict
        One per column (`rank`). Columns with no defined value are skipped;
        a column that is equal for everyone is a tie of all.
    """
    sel = [
        r for r in rows
        if str(r["level"]) == str(level) and float(r["cf_ms"]) == float(cf_ms) and r["cf_mode"] == cf_mode
        and r["method"] not in exclude
    ]
    if columns is None:
        columns = ("DFn", "DD_mean_ms", "FA_per_hour_free", "FA_per_hour_collision") if cf_mode == "causal" \
            else ("DFn", "DD_mean_ms", "FPn_free", "FPn_collision")
    if all(r.get("free_minutes", 0) == 0 for r in sel):
        columns = [c for c in columns if c not in ("FPn_free", "FA_per_hour_free")]
    return rank(sel, columns)


def rank(sel: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> list[dict[str, Any]]:
    """The lowest value of each column among ``sel`` (rows or operating points), its winners and runner-up.

    Parameters
    ----------
    sel : sequence of mappings with ``"method"`` and the columns
        Ties keep the order of ``sel``.
    columns : sequence of str

    Returns
    -------
    list of dict
        ``column, winners`` (several on a tie), ``value``, ``runner_up``,
        ``runner_up_value``, ``margin`` (runner-up minus winner) and ``ratio``
        (runner-up over winner, None if the winner is 0).
    """
    out = []
    for col in columns:
        vals = [(float(r[col]), r["method"]) for r in sel if r.get(col) is not None]
        if not vals:
            continue
        vals.sort(key=lambda x: x[0])  # stable: a tie keeps the order of sel
        best = vals[0][0]
        win = [m for v, m in vals if v == best]
        rest = [(v, m) for v, m in vals if v != best]
        d: dict[str, Any] = {"column": col, "winners": win, "value": best,
                             "runner_up": None, "runner_up_value": None, "margin": None, "ratio": None}
        if rest:
            d.update(runner_up=rest[0][1], runner_up_value=rest[0][0], margin=rest[0][0] - best,
                     ratio=None if best == 0 else rest[0][0] / best)
        out.append(d)
    return out
