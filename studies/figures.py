"""PNG figures of a comparison (matplotlib, Agg backend; nothing is shown on screen).

- `tradeoff`: detected share against false alarms per hour, each detector's
  curve traced by scaling its tuned threshold at its operating filter; the
  reference rows as points. The figure a reader compares detectors on.
- `filter_sweep`: DFn, mean DD and false alarms (per hour) against the
  continuous filter's length (the paper's CF figure), one line per detector,
  the robot's evaluation solid and the paper's dashed.
- `per_level_bars`: DFn, mean DD and false alarms per stiffness level and
  detector (grouped bars, like the paper's comparison figure).
- `dd_distributions`: each detector's detection delays (box plot, mean marked).
- `detection_by_strength`: the share of events each detector detects per
  band of the events' peak external torque (where the light touches go missing).
- `example_trace`: the signals around one collision: torque, each detector's
  score with its threshold, and the label with the decisions.
- `robustness_heatmap`: detectors against worlds (``studies.robustness``), the
  colour the false alarms per hour (log scale, capped), each cell annotated
  with its DFn; one panel per column of the study (tuned, retuned).

Every function takes plain rows (`vsadyn.metrics` schema) or arrays, writes
one PNG atomically and returns its path. Each detector has one colour in every
figure: one hue per family (model-based blues, learned greens, the hybrid
purple, the reference rows greys and black) in distinct shades, and one marker.
Legends sit beside the axes, never over the data.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from vsadyn.errors import ConfigError, DimensionError  # noqa: E402
from vsadyn.events import event_runs  # noqa: E402
from vsadyn.fileio import atomic_write  # noqa: E402
from vsadyn.metrics import level_order  # noqa: E402

from . import methods as registry  # noqa: E402
from .methods import KINDS_OF, NAMES  # noqa: E402

__all__ = ["tradeoff", "filter_sweep", "per_level_bars", "dd_distributions", "detection_by_strength",
           "example_trace", "robustness_heatmap", "worlds_operating_points", "COLORS", "MARKERS"]

_LEVEL_TITLES = {"total": "total", "real": "real"}


#: one fixed colour per detector of the library: a hue per family (model-based blue, learned green, hybrid
#: purple, reference grey/black), distinct shades within it
COLORS = {n: m.color for n, m in registry.REGISTRY.items() if m.color}
#: one marker per detector, so that shades of one family stay apart (`studies.methods.Method.marker`)
MARKERS = {n: m.marker for n, m in registry.REGISTRY.items() if m.marker}
#: a user's own methods (names the library does not know): one neutral family, orange, in distinct shades
_OTHER = ("#a63603", "#e6550d", "#fd8d3c", "#fdae6b", "#7f2704", "#f16913")


def _colors(methods: Sequence[str]) -> dict[str, Any]:
    other = iter(_OTHER * (len(methods) // len(_OTHER) + 1))
    return {m: COLORS[m] if m in COLORS else next(other) for m in methods}


def _level_title(lv: str) -> str:
    return _LEVEL_TITLES.get(str(lv), f"level {lv}" if str(lv).isdigit() else str(lv))


def _legend_beside(ax_or_fig: Any, handles: Any = None, **kw: Any) -> None:
    """A legend to the right of the axes (never over the data)."""
    kw = dict(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)
    if handles is None:
        ax_or_fig.legend(**kw)
    else:
        ax_or_fig.legend(handles=handles, **kw)


def _save(fig: "plt.Figure", path: str | Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    data = buf.getvalue()
    return atomic_write(path, lambda fh: fh.write(data))


def _methods_in(rows: Sequence[Mapping[str, Any]], methods: Sequence[str] | None) -> list[str]:
    present = {r["method"] for r in rows}
    if methods is None:
        return [m for m in NAMES if m in present] + sorted(present - set(NAMES))
    missing = [m for m in methods if m not in present]
    if missing:
        raise ConfigError(f"methods: {missing} have no rows; rows hold {sorted(present)}")
    return list(methods)


#: the false-alarm field drawn for each filter mode: alarms (causal) and the paper's rising edges, both per hour
FP_KEYS_FREE = {"causal": "FA_per_hour_free", "paper": "FP_per_hour_free"}
FP_KEYS_STREAM = {"causal": "FA_per_hour_collision", "paper": "FP_per_hour_collision"}


def filter_sweep(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    methods: Sequence[str] | None = None,
    level: str = "total",
    modes: Sequence[str] = ("causal", "paper"),
    fp_keys: Mapping[str, str] | None = None,
    title: str | None = None,
) -> Path:
    """DFn, mean DD [ms] and false alarms per hour against the filter length [ms].

    Parameters
    ----------
    rows : sequence of result rows
    path : output PNG
    methods : detectors to draw (default: all in ``rows``)
    level : level of the rows to draw ("total")
    modes : filter modes; the robot's (causal) is drawn solid, the paper's dashed
    fp_keys : mode -> the false-alarm field (default `FP_KEYS_FREE`; `FP_KEYS_STREAM` for a real stream)
    """
    methods = _methods_in(rows, methods)
    fp_keys = dict(FP_KEYS_FREE if fp_keys is None else fp_keys)
    col = _colors(methods)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), constrained_layout=True)
    style = {"causal": "-", "paper": "--"}
    drawn = False
    fp_vals = []
    for m in methods:
        for mode in modes:
            sel = sorted((r for r in rows if r["method"] == m and str(r["level"]) == level and r["cf_mode"] == mode),
                         key=lambda r: float(r["cf_ms"]))
            if not sel:
                continue
            drawn = True
            x = [float(r["cf_ms"]) for r in sel]
            dd = [np.nan if r["DD_mean_ms"] is None else r["DD_mean_ms"] for r in sel]
            fp = [np.nan if r.get(fp_keys.get(mode, "")) is None else float(r[fp_keys[mode]]) for r in sel]
            fp_vals += [v for v in fp if np.isfinite(v)]
            kw = dict(color=col[m], ls=style.get(mode, ":"), marker=MARKERS.get(m, "o"), ms=3.5,
                      mfc=col[m] if mode == "causal" else "none", label="_nolegend_")
            axes[0].plot(x, [r["DFn"] for r in sel], **kw)
            axes[1].plot(x, dd, **kw)
            axes[2].plot(x, fp, **kw)
    if not drawn:
        plt.close(fig)
        raise ConfigError(f"filter_sweep: no rows at level {level!r} in modes {list(modes)}")
    for ax, lab in zip(axes, ("DFn (missed events)", "mean DD over detected events (ms)",
                              "false alarms per hour\n(paper: false positives per hour)")):
        ax.set_xlabel("continuous filter (ms)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    if fp_vals and max(fp_vals) > 50 * max(1.0, min(fp_vals)):
        axes[2].set_yscale("symlog", linthresh=1)
    dfn_max = max([r["DFn"] for r in rows if str(r["level"]) == level] + [0])
    axes[0].set_ylim(0, max(1.0, 1.1 * dfn_max))
    axes[0].yaxis.set_major_locator(MaxNLocator(integer=True))
    handles = [Line2D([], [], color=col[m], lw=2, marker=MARKERS.get(m, "o"), label=m) for m in methods]
    handles += [Line2D([], [], color="0.3", ls=style[md], label="robot: causal filter, alarms" if md == "causal"
                       else "paper: after-the-fact filter, rising edges") for md in modes if md in style]
    _legend_beside(axes[2], handles)
    fig.suptitle(title or f"Continuous filter sweep ({_level_title(level)})")
    return _save(fig, path)


def per_level_bars(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    cf_ms: float = 0.0,
    cf_mode: str = "causal",
    methods: Sequence[str] | None = None,
    levels: Sequence[str] | None = None,
    title: str | None = None,
) -> Path:
    """Grouped bars of DFn, mean DD [ms] and false alarms per level and method.

    A detector that detected nothing has no mean DD: it gets an "x" at the foot
    of its bar's place, while a true zero is drawn as a thin bar on the axis.
    """
    methods = _methods_in(rows, methods)
    sel = [r for r in rows if float(r["cf_ms"]) == float(cf_ms) and r["cf_mode"] == cf_mode]
    if not sel:
        raise ConfigError(f"per_level_bars: no rows with cf_ms={cf_ms} and cf_mode={cf_mode!r}")
    if levels is None:
        levels = level_order(str(r["level"]) for r in sel)
    idx = {(r["method"], str(r["level"])): r for r in sel}
    col = _colors(methods)
    has_free = any(r["free_minutes"] for r in sel)
    panels = [("DFn", "DFn (missed events)"), ("DD_mean_ms", "mean DD (ms)")]
    if cf_mode == "causal":
        panels += [("FA_per_hour_free", "false alarms per hour\n(free motion)")] if has_free else []
        panels += [("FA_per_hour_collision", "false alarms per hour\n(collision recordings)")]
    else:
        panels += [("FPn_free", "FPn (free motion)")] if has_free else []
        panels += [("FPn_collision", "FPn (in collision recordings)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.2), constrained_layout=True)
    w = 0.8 / max(1, len(methods))
    x = np.arange(len(levels))
    for ax, (key, lab) in zip(axes, panels):
        top = max([float(r[key]) for r in sel if r.get(key) is not None] + [0.0])
        for i, m in enumerate(methods):
            v = [idx.get((m, lv), {}).get(key) for lv in levels]
            xs = x - 0.4 + w * (i + 0.5)
            vals = np.array([np.nan if a is None else float(a) for a in v])
            ax.bar(xs, vals, w, color=col[m], label=m)
            zero = vals == 0
            if zero.any():  # a true zero: a visible sliver on the axis
                ax.bar(xs[zero], np.full(zero.sum(), 0.012 * max(top, 1.0)), w, color=col[m], alpha=0.8)
            none = np.isnan(vals)
            if none.any():  # undefined (e.g. no event detected): marked, not a zero
                ax.plot(xs[none], np.zeros(none.sum()), "x", color=col[m], ms=5, mew=1.5, clip_on=False)
        ax.set_xticks(x, [_level_title(lv) for lv in levels])
        ax.set_ylabel(lab)
        if key == "DFn":
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        if key != "DD_mean_ms":
            ax.set_ylim(0, max(1.0, 1.1 * top))
        ax.grid(axis="y", alpha=0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, color=col[m], label=m) for m in methods]
    handles.append(Line2D([], [], ls="none", marker="x", color="0.3", label="undefined (no detection)"))
    _legend_beside(axes[-1], handles, ncol=1 + len(methods) // 14)
    cf = "no filter" if float(cf_ms) == 0 else f"{cf_ms:g} ms filter"
    who = "robot's evaluation" if cf_mode == "causal" else "paper's evaluation"
    fig.suptitle(title or f"Per level and detector ({cf}, {who})")
    return _save(fig, path)


def delay_tradeoff(
    curves: Mapping[str, Sequence[Mapping[str, Any]]],
    path: str | Path,
    fa_key: str = "FA_per_hour_free",
    budget: float | None = None,
    title: str = "Detection delay against false alarms",
) -> Path:
    """Mean detection delay [ms] of the detected events against false alarms per hour, one curve per detector.

    ``curves`` as for `tradeoff` (each point with ``DD_mean_ms``). The tuned
    threshold is circled and labelled with the events it misses there.
    """
    if not curves:
        raise ConfigError("delay_tradeoff: expected at least one curve")
    col = _colors(list(curves))
    fig, ax = plt.subplots(figsize=(8.5, 5.0))
    floor = 0.5
    for m, pts in curves.items():
        pts = sorted(pts, key=lambda p: p["scale"])
        fa = np.array([max(float(p[fa_key]), floor) if p.get(fa_key) is not None else np.nan for p in pts])
        dd = np.array([np.nan if p.get("DD_mean_ms") is None else float(p["DD_mean_ms"]) for p in pts])
        cf = pts[0].get("cf_ms", 0.0) if pts else 0.0
        ax.plot(fa, dd, "-", color=col[m], lw=1.4, marker=MARKERS.get(m, "o"), ms=4, label=f"{m} ({_num_ms(cf)})")
        for i, p in enumerate(pts):
            if p["scale"] == 1.0 and np.isfinite(dd[i]):
                ax.plot(fa[i], dd[i], marker=MARKERS.get(m, "o"), ms=9, mfc="none", mec=col[m], mew=1.5, ls="none")
                ax.annotate(f"{p['events'] - p['detected']} missed", (fa[i], dd[i]), textcoords="offset points",
                            xytext=(5, 4), fontsize=7, color=col[m])
    if budget is not None:
        ax.axvline(budget, color="0.4", ls="--", lw=1.0, label=f"budget ({budget:g} per hour)")
    ax.set_xscale("log")
    ax.set_xlabel(f"false alarms per hour ({fa_key}; none drawn at {floor})")
    ax.set_ylabel("mean detection delay of the detected events [ms]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best", ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def tradeoff(
    curves: Mapping[str, Sequence[Mapping[str, Any]]],
    path: str | Path,
    points: Mapping[str, Mapping[str, Any]] | None = None,
    fa_key: str = "FA_per_hour_free",
    budget: float | None = None,
    title: str = "Detected share against false alarms",
) -> Path:
    """Detected share [%] against false alarms per hour: one curve per detector, the references as points.

    Parameters
    ----------
    curves : mapping name -> sequence of {"scale", "detected", "events", fa_key, "cf_ms"}
        Each detector's evaluation with its tuned threshold scaled by ``scale``,
        at its operating filter ``cf_ms``.
    points : mapping name -> {"detected", "events", fa_key}, optional
        Single points (the Oracle, Always-on, Never).
    fa_key : str
        The false-alarm field on the x axis.
    budget : float, optional
        The operating point's false-alarm budget: a vertical line.
    """
    if not curves and not points:
        raise ConfigError("tradeoff: expected at least one curve or point")
    names = list(curves) + [m for m in (points or {}) if m not in curves]
    col = _colors(names)
    fig, ax = plt.subplots(figsize=(8.5, 5.0))
    floor = 0.5  # false alarms per hour drawn at the axis' foot when there are none (log axis)
    for m, pts in curves.items():
        pts = sorted(pts, key=lambda p: p["scale"])
        fa = np.array([max(float(p[fa_key]), floor) if p.get(fa_key) is not None else np.nan for p in pts])
        det = np.array([100.0 * p["detected"] / p["events"] if p["events"] else np.nan for p in pts])
        cf = pts[0].get("cf_ms", 0.0) if pts else 0.0
        ax.plot(fa, det, "-", color=col[m], lw=1.4, marker=MARKERS.get(m, "o"), ms=4,
                label=f"{m} ({_num_ms(cf)})")
        tuned = [i for i, p in enumerate(pts) if p["scale"] == 1.0]
        if tuned:
            ax.plot(fa[tuned], det[tuned], marker=MARKERS.get(m, "o"), ms=9, mfc="none", mec=col[m], mew=1.5,
                    ls="none", label="_nolegend_")
    for m, p in (points or {}).items():
        if p.get(fa_key) is None:
            continue
        ax.plot(max(float(p[fa_key]), floor), 100.0 * p["detected"] / p["events"] if p["events"] else np.nan,
                MARKERS.get(m, "o"), color=col[m], ms=8, ls="none", label=f"{m} (reference)")
    if budget is not None:
        ax.axvline(budget, color="tab:red", ls=":", lw=1, label=f"budget: {budget:.1f} per hour")
    ax.set_xscale("log")
    ax.set_xlabel(f"false alarms per hour ({'free motion' if fa_key.endswith('free') else 'of motion'}; "
                  f"none drawn at {floor:g})")
    ax.set_ylabel("events detected (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3, which="both")
    _legend_beside(ax)
    ax.set_title(title + "\n(each curve: threshold x 0.5 ... 3 at the detector's operating filter; ring: as tuned)",
                 fontsize=10)
    return _save(fig, path)


def _num_ms(cf: float) -> str:
    return "no filter" if float(cf) == 0 else f"{float(cf):g} ms filter"


def dd_distributions(
    dd_by_method: Mapping[str, Any],
    path: str | Path,
    title: str = "Detection delay distributions",
) -> Path:
    """Box plot of each detector's detection delays [ms] (whiskers at 5 % and 95 %, mean as a dot).

    Parameters
    ----------
    dd_by_method : mapping name -> array_like, shape (n_detected,)
        Delays of the detected events [ms] (`vsadyn.metrics.Evaluation.dd_ms`).
    path : output PNG
    """
    names = list(dd_by_method)
    if not names:
        raise ConfigError("dd_distributions: expected at least one method")
    data = []
    for m in names:
        a = np.asarray(dd_by_method[m], dtype=np.float64)
        if a.ndim != 1:
            raise DimensionError(f"dd_by_method[{m!r}]: expected shape (n,), got {a.shape}")
        data.append(a[np.isfinite(a)])
    fig, ax = plt.subplots(figsize=(max(5.0, 0.8 * len(names) + 2), 4.2))
    pos = np.arange(1, len(names) + 1)
    ok = [i for i, a in enumerate(data) if a.size]
    if ok:
        ax.boxplot([data[i] for i in ok], positions=pos[ok], whis=(5, 95), showfliers=True,
                   flierprops=dict(ms=2, alpha=0.4))
        ax.plot(pos[ok], [data[i].mean() for i in ok], "o", color="tab:red", ms=4, label="mean")
        _legend_beside(ax)
    ax.set_xticks(pos, [f"{m}\n(n={a.size})" for m, a in zip(names, data)], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("detection delay (ms)")
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(title)
    return _save(fig, path)


def detection_by_strength(
    by_strength: Mapping[str, Any],
    path: str | Path,
    methods: Sequence[str] | None = None,
    title: str = "Detected share by collision strength",
) -> Path:
    """Detected share [%] per band of peak external torque, one line per detector.

    Parameters
    ----------
    by_strength : mapping
        The ``by_strength`` entry of a results object (`studies.compare`):
        ``{"signal", "methods": {name: [{"lo", "hi", "events", "detected"}, ...]}, ...}``.
    path : output PNG
    methods : detectors to draw (default: all, the reference rows excluded)
    """
    per = by_strength.get("methods", {}) if isinstance(by_strength, Mapping) else {}
    default = [m for m in NAMES if m in per] + sorted(set(per) - set(NAMES))
    names = [m for m in (methods or [m for m in default if KINDS_OF.get(m) != "reference"]) if m in per]
    if not names:
        raise ConfigError("detection_by_strength: expected at least one method with strength bands")
    bands = per[names[0]]
    labels = [(f">= {b['lo']:g}" if b["hi"] is None else f"{b['lo']:g}-{b['hi']:g}") + f"\n(n={b['events']})"
              for b in bands]
    x = np.arange(len(bands))
    col = _colors(names)
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for m in names:
        if len(per[m]) != len(bands):
            raise DimensionError(f"by_strength[{m!r}]: expected {len(bands)} bands, got {len(per[m])}")
        y = np.array([100.0 * b["detected"] / b["events"] if b["events"] else np.nan for b in per[m]])
        ax.plot(x, y, "-", marker=MARKERS.get(m, "o"), color=col[m], label=m, lw=1.5, ms=4)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_xlabel("peak external joint torque of the event (N m)")
    ax.set_ylabel("events detected (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    _legend_beside(ax)
    ax.set_title(title)
    return _save(fig, path)


def example_trace(
    t: Any,
    label: Any,
    path: str | Path,
    torque: Mapping[str, Any],
    scores: Mapping[str, Any] | None = None,
    thresholds: Mapping[str, float] | None = None,
    decisions: Mapping[str, Any] | None = None,
    onset: int | None = None,
    units: Mapping[str, str] | None = None,
    window_ms: tuple[float, float] = (-150.0, 350.0),
    title: str | None = None,
) -> Path:
    """The signals around one collision.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time [s].
    label : array_like of 0/1, shape (N,)
        Ground-truth label (shaded in every panel).
    path : output PNG
    torque : mapping name -> array_like, shape (N,) or (N, nj)
        Torque signals of the first panel [N m] (e.g. measured ``tau_J`` and true ``tau_ext``).
    scores : mapping name -> array_like, shape (N,), optional
        One panel each: a residual, a residual-to-threshold ratio or a probability.
    thresholds : mapping name -> float, optional
        A horizontal line in the panel of the score of the same name.
    decisions : mapping name -> array_like of bool, shape (N,), optional
        Drawn as offset steps in the last panel, under the label.
    units : mapping name -> str, optional
        The y label of each score panel (e.g. "|r| / threshold" or "probability").
    onset : int, optional
        Sample index to centre on (default: the first event's onset).
    window_ms : (float, float)
        Window around the onset [ms].
    """
    t = np.asarray(t, dtype=np.float64)
    lab = np.asarray(label).astype(bool)
    n = t.shape[0]
    if t.ndim != 1 or lab.shape != (n,):
        raise DimensionError(f"t, label: expected shapes (N,) and (N,), got {t.shape} and {lab.shape}")
    if onset is None:
        on, _ = event_runs(lab)
        if on.size == 0:
            raise ConfigError("example_trace: the label holds no collision event; give onset explicitly")
        onset = int(on[0])
    if not 0 <= onset < n:
        raise DimensionError(f"onset: expected 0 <= onset < {n}, got {onset}")
    t0 = t[onset]
    sl = (t >= t0 + window_ms[0] / 1000.0) & (t <= t0 + window_ms[1] / 1000.0)
    x = (t[sl] - t0) * 1000.0
    scores = dict(scores or {})
    thresholds = dict(thresholds or {})
    decisions = dict(decisions or {})
    n_panels = 1 + len(scores) + 1
    fig, axes = plt.subplots(n_panels, 1, figsize=(9, 1.9 * n_panels + 0.6), sharex=True, constrained_layout=True)

    def shade(ax):
        ax.fill_between(x, 0, 1, where=lab[sl], color="0.85", transform=ax.get_xaxis_transform(),
                        step="mid", label="_nolegend_")

    ax = axes[0]
    shade(ax)
    for name, v in torque.items():
        a = np.asarray(v, dtype=np.float64)
        if a.shape[0] != n or a.ndim > 2:
            raise DimensionError(f"torque[{name!r}]: expected shape ({n},) or ({n}, nj), got {a.shape}")
        a = a.reshape(n, -1)
        for j in range(a.shape[1]):
            ax.plot(x, a[sl, j], lw=1, label=f"{name} j{j}" if a.shape[1] > 1 else name)
    ax.set_ylabel("torque (N m)")
    _legend_beside(ax)
    col = _colors(list(scores))
    units = dict(units or {})
    for ax, (name, v) in zip(axes[1:-1], scores.items()):
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (n,):
            raise DimensionError(f"scores[{name!r}]: expected shape ({n},), got {a.shape}")
        shade(ax)
        ax.plot(x, a[sl], lw=1, color=col[name], label=f"{name} score")
        if name in thresholds:
            ax.axhline(thresholds[name], color="tab:red", ls="--", lw=1, label=f"threshold {thresholds[name]:g}")
        ax.set_ylabel(f"{name}\n{units.get(name, 'score')}", fontsize=8)
        _legend_beside(ax)
    ax = axes[-1]
    shade(ax)
    ax.step(x, lab[sl].astype(float), where="mid", color="k", lw=1.2, label="label")
    for i, (name, v) in enumerate(decisions.items()):
        a = np.asarray(v).astype(bool)
        if a.shape != (n,):
            raise DimensionError(f"decisions[{name!r}]: expected shape ({n},), got {a.shape}")
        ax.step(x, a[sl] * 0.8 - 1.2 * (i + 1), where="mid", lw=1, color=_colors([name])[name], label=name)
    ax.set_yticks([])
    ax.set_ylabel("label / decisions", fontsize=8)
    _legend_beside(ax)
    ax.set_xlabel("time from onset (ms)")
    fig.suptitle(title or "Around one collision")
    return _save(fig, path)


def robustness_heatmap(
    panels: Mapping[str, Mapping[str, Mapping[str, Mapping[str, Any] | None]]],
    path: str | Path,
    methods: Sequence[str],
    columns: Sequence[str],
    fa_key: str = "FA_per_hour_free",
    cap: float = 1000.0,
    floor: float = 1.0,
    budget: float | None = None,
    title: str | None = None,
    note: str | None = None,
) -> Path:
    """Detectors (rows) against worlds (columns): colour the false alarms per hour, text the DFn.

    Parameters
    ----------
    panels : mapping panel title -> method -> column -> result row or None
        One panel per mapping entry, side by side; a row needs ``fa_key``,
        ``DFn`` and ``events``. A missing or None cell is drawn blank ("n/a").
    path : output PNG
    methods : the rows, top to bottom
    columns : the columns, left to right (keys of the inner mappings)
    fa_key : the false-alarm field coloured
    cap, floor : the colour scale's ends [per hour] (log scale); values above
        ``cap`` take its colour (their cell says ">cap"), values below ``floor``
        (zero included) the floor's
    budget : a false-alarm budget marked on the colour bar
    note : a line under the panels (e.g. which detectors are not shown)
    """
    from matplotlib.colors import LogNorm

    if not panels or not methods or not columns:
        raise ConfigError("robustness_heatmap: expected at least one panel, one method and one column")
    if not (0 < floor < cap):
        raise ConfigError(f"robustness_heatmap: expected 0 < floor < cap, got {floor}, {cap}")
    n_p = len(panels)
    w = max(4.0, 0.75 * len(columns) + 2.0)
    h = max(2.5, 0.42 * len(methods) + 1.6)
    fig, axes = plt.subplots(1, n_p, figsize=(w * n_p + 1.2, h), squeeze=False, constrained_layout=True)
    norm = LogNorm(vmin=floor, vmax=cap)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.92")
    image = None
    for ax, (ptitle, cells) in zip(axes[0], panels.items()):
        val = np.full((len(methods), len(columns)), np.nan)
        text = [["n/a"] * len(columns) for _ in methods]
        for i, m in enumerate(methods):
            for j, c in enumerate(columns):
                r = (cells.get(m) or {}).get(c)
                if r is None or r.get(fa_key) is None:
                    continue
                fa = float(r[fa_key])
                val[i, j] = min(max(fa, floor), cap)
                dfn = f"{int(r['DFn'])}/{int(r['events'])}" if r.get("events") else str(int(r["DFn"]))
                text[i][j] = f"{dfn}\n>{cap:g}/h" if fa > cap else dfn
        image = ax.imshow(np.ma.masked_invalid(val), cmap=cmap, norm=norm, aspect="auto")
        for i in range(len(methods)):
            for j in range(len(columns)):
                v = val[i, j]
                dark = np.isfinite(v) and norm(v) < 0.6
                ax.text(j, i, text[i][j], ha="center", va="center", fontsize=7,
                        color="white" if dark else "black")
        ax.set_xticks(np.arange(len(columns)), list(columns), rotation=45, ha="right", fontsize=8)
        ax.set_yticks(np.arange(len(methods)), list(methods), fontsize=8)
        ax.set_title(ptitle, fontsize=10)
    cb = fig.colorbar(image, ax=list(axes[0]), shrink=0.9)
    marked = budget is not None and floor < budget < cap
    cb.set_label(f"false alarms per hour ({'free motion' if fa_key.endswith('free') else 'of motion'}), "
                 f"{floor:g}-{cap:g}, log" + ("; red: budget" if marked else ""), fontsize=8)
    if marked:
        cb.ax.axhline(budget, color="tab:red", lw=2)
    fig.suptitle((title or "False alarms per hour (colour) and detection failures (text: DFn/events)")
                 + ("" if note is None else f"\n{note}"), fontsize=10)
    return _save(fig, path)


def worlds_operating_points(points: Mapping[str, Mapping[str, Mapping[str, Any]]], path: str | Path,
                            budget: float | None = None, title: str | None = None) -> Path:
    """Each detector's operating point in several worlds: missed share and false alarms per hour side by side.

    ``points[world][method]`` is a `vsadyn.metrics` operating point; a point whose
    budget is never met is drawn as a hatched bar at the top ("not reached").
    """
    worlds = list(points)
    methods = [m for m in NAMES if any(m in points[w] for w in worlds)]
    methods += sorted({m for w in worlds for m in points[w]} - set(methods))
    if not worlds or not methods:
        raise ConfigError("worlds_operating_points: expected at least one world and one method")
    fig, axes = plt.subplots(1, 2, figsize=(max(8.0, 0.75 * len(methods) + 3), 4.2), sharex=True)
    x = np.arange(len(methods))
    width = 0.8 / len(worlds)
    shades = plt.get_cmap("viridis")(np.linspace(0.15, 0.85, len(worlds)))
    for wi, w in enumerate(worlds):
        miss, fa, hatch = [], [], []
        for m in methods:
            p = points[w].get(m)
            ok = p is not None and p.get("reached") and p.get("events")
            miss.append(100.0 * float(p["DFn"]) / float(p["events"]) if ok else 100.0)
            fa.append(float(p["FA_per_hour_free"]) if ok and p.get("FA_per_hour_free") is not None else np.nan)
            hatch.append(not ok)
        for ax, vals in ((axes[0], miss), (axes[1], fa)):
            bars = ax.bar(x + (wi - (len(worlds) - 1) / 2) * width, vals, width, color=shades[wi], label=w)
            for b, h in zip(bars, hatch):
                if h:
                    b.set_hatch("//")
                    b.set_alpha(0.45)
    axes[0].set_ylabel("missed collisions at the operating point [%]\n(hatched: budget not reached)", fontsize=8)
    axes[1].set_ylabel("false alarms per hour of free motion", fontsize=8)
    if budget is not None:
        axes[1].axhline(budget, color="tab:red", lw=1, ls="--", label=f"budget {budget:.1f}/h")
    for ax in axes:
        ax.set_xticks(x, methods, rotation=60, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    _legend_beside(axes[1])
    fig.suptitle(title or "Operating points (shortest causal filter within the false-alarm budget) per world",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
