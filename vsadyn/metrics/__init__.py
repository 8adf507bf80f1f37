"""The common evaluation of every collision detector, for any detector, method name and level.

One evaluation scores every detector of this library, and any of yours, the
way a robot reacts to it. It works on plain arrays and `vsadyn.Recording`
objects; it never asks where a detector or a recording came from, and
accepts any method name (``"Mine"``) and any level key (``"1"``, ``"real"``,
``"payload-2kg"``).

Two entry points
----------------
- **a detector and recordings in**: `evaluate_detector`, the common case in
  one call::

      from vsadyn.metrics import evaluate_detector
      ev = evaluate_detector(detector, {"1": level_1_recordings, "real": robot_log})
      ev.rows, ev.operating_point, ev.curve
      ev.write("runs/mine")                      # a valid results.json

- **decisions and labels in**: `evaluate`, one recording's raw decisions
  against its labels (``evaluate(label, decision, fs, cf_ms=15.0)``), an
  `Evaluation`; `Evaluation.merge` pools several.

The steps between them live in their submodules: the sweep over filters and
the pooling of several recordings (`vsadyn.metrics.evaluation.evaluate_sweep`,
`vsadyn.metrics.evaluation.evaluate_many`), the grid over levels and its rows
(`vsadyn.metrics.grid.evaluate_grid`, `vsadyn.metrics.grid.method_rows`) and
the scoring of a detector (`vsadyn.metrics.detector.decide`). Their old names
in this package (``evaluate_sweep``, ``evaluate_many``, ``evaluate_grid``,
``evaluate_method``, ``decide``) are deprecated aliases for one release: they
warn ``DeprecationWarning`` naming the new home.

and on the robot, the same filter and alarm sample by sample::

    from vsadyn.metrics import AlarmFilter
    alarm = AlarmFilter(fs=1000.0, cf_ms=5.0, reset_s=1.0)
    if alarm.step(stream.step(sample)):        # True when an alarm starts: react
        ...

Definitions
-----------
All counted in samples and converted to milliseconds at the recording's rate ``fs``.

- **collision event**: a maximal run of ``label == 1``; its *onset* is its
  first sample, its *end* the first sample after it (exclusive). A recording
  whose split says ``"free"``, or with no label, or a label that is all zeros,
  is collision-free motion (`is_free`).
- **continuous filter** (CF) of ``n`` samples, two modes:

  * ``"causal"`` (the default): the filtered decision at sample k is 1 only
    if the raw decision was 1 at samples k-n+1 .. k. It needs nothing after
    k, and it delays every detection by n-1 samples.
  * ``"paper"``: the authors' after-the-fact removal of positive runs shorter
    than n samples; a run that survives keeps its first sample, so the
    detection time is the run's start. **This mode is acausal**: whether the
    sample at k is positive depends on up to n-1 later samples, and the
    filter's delay does not appear in DD. It exists only to reproduce the
    paper's numbers and to measure what that protocol hides.

  Both modes keep exactly the same positive runs (those of at least n raw
  positives); they differ only in where a kept run starts. ``n <= 1`` is
  the identity. A filter of ``cf_ms`` milliseconds at ``fs`` Hz uses
  ``n = ceil(cf_ms * fs / 1000)`` samples (`cf_samples`), so the filter never
  asks for less than ``cf_ms`` of consecutive positives.

**The robot's evaluation** (``cf_mode="causal"``, the default; what every report leads with):

- **alarm**: a filtered positive raises an alarm, which triggers the robot's
  reaction and holds for the reset time (``reset_s``, default 1 s); if the
  filtered decision is still, or again, positive when the reset has passed,
  that is a new alarm (`alarm_starts`; streamed, `AlarmFilter`). A detector
  that is always on raises one alarm per reset time; staying on after a
  detection buys nothing.
- **event window**: where an alarm detects the event. It opens at the true
  contact start (the contact run, e.g. ``contact_force > 0``, that holds the
  onset) where the data know it, else ``pre_onset_ms`` (default 50 ms) before
  the onset (also where a contact signal is given but never on at the onset),
  and closes at the event's end. A **release tolerance** of ``release_ms``
  (default 300 ms) after the end holds the arm's ringing after the release:
  alarms that start there are *release alarms*, counted apart.
- **detection delay** (DD): the first alarm in the window minus the label
  onset (the paper's reference); DD <= 0 is an early detection (the contact
  had begun, the limit switch had not closed yet). No alarm in the window is
  a **detection failure** (DF). An alarm raised before the window and still
  held does not detect the event: it started as a false alarm.
- **false alarms** (FA): alarms that start outside every window and every
  release tolerance; in a collision-free recording every alarm. Reported per
  hour of motion, for free-motion and collision recordings apart and together.
- **delay with misses**: the share of events detected within 5, 10, 15, 20
  and 50 ms, and the median and 95th percentile of DD over all events with
  misses counted as infinite (None when the quantile falls on a miss), beside
  the mean DD over the detected events.
- **operating point**: the shortest causal filter (0-20 ms by default) with at
  most 10 false alarms per 45 min of free motion (`MAX_FA_PER_HOUR_FREE` per
  hour; on a robot's stream without free-motion recordings, 10 per hour of
  motion, `MAX_FA_PER_HOUR_STREAM`). An always-on detector can never reach it.
- **trade-off curve**: the detected share against the false alarms per hour
  as the detector's decision threshold (`vsadyn.Detector.decision_threshold`)
  is scaled 0.5-3x at its operating filter (`vsadyn.metrics.tradeoff`).
- **detection at the budget** (a CEILING, not a result): for any score (a
  residual ratio, a raw residual, a probability), the lowest of its own values
  on the test free motion whose false alarms stay within the budget, chosen in
  hindsight, and the events detected there (`detection_at_budget`).

**The paper's evaluation** (``cf_mode="paper"``; reproduces its tables):

- **detection delay**: the first sample at or after the onset, and before the
  event's end, where the filtered decision is 1, minus the onset; none is a
  detection failure. A positive run that began before the onset and
  continues into the event detects it *at the onset* (DD = 0).
- **false positives** (FPn): rising edges of the filtered decision (starts of
  its maximal positive runs; a run that is positive at sample 0 counts as
  one). In a collision-free recording every rising edge is a false positive
  (``FPn_free``, the paper's count). In a collision recording the rising
  edges that start outside every event are counted apart
  (``FPn_collision``). With ``merge_ms > 0``, positive runs separated by a
  gap shorter than ``merge_ms`` are merged and count once (the paper's
  "successive FPs within the time step are considered as one FP"). The
  rising-edge counts are also given beside the alarms in causal rows.

- **oracle**: the earliest sample at which the true external torque exceeds
  ``k`` times the measured joint torque's noise floor on any joint
  (`vsadyn.reference.oracle_decision`); evaluated like any detector, it is the
  lower bound on DD that no causal detector can beat by much.

Modules
-------
- `vsadyn.metrics.alarms`: runs, events, the continuous filter, alarms, windows, `AlarmFilter`;
- `vsadyn.metrics.evaluation`: `Evaluation`, `evaluate`, its sweep (``evaluate_sweep``) and pooling
  (``evaluate_many``), event strength, the oracle's delays;
- `vsadyn.metrics.grid`: the evaluation grid over levels (``evaluate_grid``), result rows (``method_rows``),
  the mean over seeds, operating points, winners;
- `vsadyn.metrics.tradeoff`: trade-off curves;
- `vsadyn.metrics.budget`: detection at the false-alarm budget, for any score (a ceiling);
- `vsadyn.metrics.stats`: bootstrap intervals and paired differences over seeds or events;
- `vsadyn.metrics.results`: ``results.json``, its schema, validation and statistics;
- `vsadyn.metrics.detector`: `evaluate_detector`, the common case in one call, and its scoring (``decide``);
- `vsadyn.metrics.hindsight`: the hindsight bound per event (an acausal, smoothed residual against its
  free-motion quantile), a floor for the delays where the label's onset is not the contact's.

Everything is vectorised over runs, not samples: one evaluation of a 4.5
M-sample test set takes milliseconds once the raw decision's runs are known.
"""

from __future__ import annotations

import importlib as _importlib
import warnings as _warnings
from typing import Any as _Any

from .alarms import (
    CF_MODES,
    PRE_ONSET_MS,
    RELEASE_MS,
    RESET_S,
    AlarmFilter,
    alarm_starts,
    cf_samples,
    continuous_filter,
    event_windows,
    events_from_labels,
    filtered_runs,
    reset_samples,
    runs_from_decision,
)
from .budget import CEILING_NOTE, detection_at_budget, detector_at_budget
from .detector import SWEEP_MS, DetectorEvaluation, evaluate_detector, recordings_by_level
from .evaluation import (
    STRENGTH_EDGES,
    WITHIN_MS,
    Evaluation,
    dd_vs_oracle,
    detection_by_strength,
    estimate_noise_std,
    evaluate,
    event_peaks,
    fp_per_hour,
    oracle_detection_times,
    unpack_trace,
)
from .grid import (
    ALARM_FIELDS,
    MAX_FA_PER_HOUR_FREE,
    MAX_FA_PER_HOUR_STREAM,
    NUMERIC_FIELDS,
    OPTIONAL_ROW_FIELDS,
    REFERENCE_METHODS,
    ROW_FIELDS,
    TOTAL,
    check_level,
    default_operating_points,
    event_peaks_by_level,
    is_free,
    level_order,
    mean_over_seeds,
    operating_point,
    operating_points,
    rank,
    row_from_evaluation,
    rows_from_grid,
    trace,
    winners,
)
from .hindsight import (
    BOUND_QUANTILE,
    BOUND_SMOOTH,
    BOUND_WITHIN_MS,
    centred_mean,
    dd_against_bound,
    hindsight_bound,
    hindsight_threshold,
)
from .results import (
    KINDS,
    SCHEMA,
    STAT_FIELDS,
    build_results,
    index_rows,
    jsonable,
    load_results,
    results_statistics,
    validate_results,
    write_results,
)
from .stats import (
    LEVEL,
    N_BOOT,
    bootstrap_columns_ci,
    bootstrap_events_ci,
    bootstrap_mean_ci,
    paired_difference,
    paired_events_difference,
)
from .tradeoff import SCALES, curve, decision_threshold, point

__all__ = [
    # the two entry points: a detector and recordings in, or decisions and labels in
    "evaluate_detector", "evaluate",
    # what they return and take
    "DetectorEvaluation", "Evaluation", "AlarmFilter", "SWEEP_MS", "recordings_by_level",
    # definitions and their constants
    "CF_MODES", "RESET_S", "RELEASE_MS", "PRE_ONSET_MS", "WITHIN_MS", "STRENGTH_EDGES",
    "MAX_FA_PER_HOUR_FREE", "MAX_FA_PER_HOUR_STREAM", "TOTAL", "REFERENCE_METHODS",
    # runs, filters, alarms, windows
    "runs_from_decision", "events_from_labels", "cf_samples", "filtered_runs", "continuous_filter",
    "alarm_starts", "reset_samples", "event_windows",
    # one evaluation
    "unpack_trace", "fp_per_hour",
    "event_peaks", "detection_by_strength", "estimate_noise_std", "oracle_detection_times", "dd_vs_oracle",
    # the grid, rows, operating points, winners
    "ROW_FIELDS", "ALARM_FIELDS", "OPTIONAL_ROW_FIELDS", "NUMERIC_FIELDS", "check_level", "level_order",
    "is_free", "trace", "event_peaks_by_level", "row_from_evaluation", "rows_from_grid",
    "mean_over_seeds", "operating_point", "operating_points", "default_operating_points",
    "winners", "rank",
    # trade-off curves
    "SCALES", "decision_threshold", "curve", "point",
    # detection at the false-alarm budget (a ceiling)
    "CEILING_NOTE", "detection_at_budget", "detector_at_budget",
    # intervals
    "LEVEL", "N_BOOT", "bootstrap_mean_ci", "bootstrap_columns_ci", "bootstrap_events_ci", "paired_difference",
    "paired_events_difference",
    # the hindsight bound
    "BOUND_QUANTILE", "BOUND_SMOOTH", "BOUND_WITHIN_MS", "centred_mean", "hindsight_threshold", "hindsight_bound",
    "dd_against_bound",
    # the results file
    "SCHEMA", "KINDS", "STAT_FIELDS", "results_statistics", "jsonable", "build_results", "validate_results",
    "write_results", "load_results", "index_rows",
]

#: old public names of this package -> (their home, their name there): deprecated aliases for one release
_MOVED = {
    "evaluate_sweep": ("vsadyn.metrics.evaluation", "evaluate_sweep"),
    "evaluate_many": ("vsadyn.metrics.evaluation", "evaluate_many"),
    "evaluate_grid": ("vsadyn.metrics.grid", "evaluate_grid"),
    "evaluate_method": ("vsadyn.metrics.grid", "method_rows"),
    "decide": ("vsadyn.metrics.detector", "decide"),
}


def __getattr__(name: str) -> _Any:
    if name in _MOVED:
        home, new = _MOVED[name]
        _warnings.warn(f"vsadyn.metrics.{name} is deprecated: use {home}.{new} (the entry points of vsadyn.metrics "
                       "are evaluate_detector and evaluate)", DeprecationWarning, stacklevel=2)
        return getattr(_importlib.import_module(home), new)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
