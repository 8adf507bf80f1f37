"""PNG figures of a comparison (matplotlib, Agg backend; nothing is shown on screen).

- `filter_sweep`: DFn, mean DD and FPn against the continuous filter's length
  (the paper's CF figure), one line per detector, causal solid and paper mode
  dashed.
- `per_level_bars`: DFn, mean DD and FPn per stiffness level and detector
  (grouped bars, like the paper's comparison figure).
- `dd_distributions`: each detector's detection delays (box plot, mean marked).
- `detection_by_strength`: the share of events each detector detects per
  band of the events' peak external torque (where the light touches go missing).
- `example_trace`: the signals around one collision: torque, each detector's
  score with its threshold, and the label with the decisions.

Every function takes plain rows (`studies.report` schema) or arrays, writes
one PNG atomically and returns its path.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402

from vsadyn.errors import ConfigError, DimensionError  # noqa: E402
from vsadyn.events import event_runs  # noqa: E402
from vsadyn.fileio import atomic_write  # noqa: E402

from .report import LEVELS, METHOD_NAMES  # noqa: E402

__all__ = ["filter_sweep", "per_level_bars", "dd_distributions", "detection_by_strength", "example_trace"]

_LEVEL_TITLES = {"4": "level 4", "3": "level 3", "2": "level 2", "total": "total", "real": "real"}


#: one fixed, distinct colour per detector (the same in every figure)
_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
            "#bcbd22", "#17becf", "#000000", "#aec7e8", "#ffbb78", "#98df8a")


def _colors(methods: Sequence[str]) -> dict[str, Any]:
    out = {}
    for i, m in enumerate(methods):
        k = METHOD_NAMES.index(m) if m in METHOD_NAMES else len(METHOD_NAMES) + i
        out[m] = _PALETTE[k % len(_PALETTE)]
    return out


def _save(fig: "plt.Figure", path: str | Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    data = buf.getvalue()
    return atomic_write(path, lambda fh: fh.write(data))


def _methods_in(rows: Sequence[Mapping[str, Any]], methods: Sequence[str] | None) -> list[str]:
    present = {r["method"] for r in rows}
    if methods is None:
        return [m for m in METHOD_NAMES if m in present] + sorted(present - set(METHOD_NAMES))
    missing = [m for m in methods if m not in present]
    if missing:
        raise ConfigError(f"methods: {missing} have no rows; rows hold {sorted(present)}")
    return list(methods)


def filter_sweep(
    rows: Sequence[Mapping[str, Any]],
    path: str | Path,
    methods: Sequence[str] | None = None,
    level: str = "total",
    modes: Sequence[str] = ("causal", "paper"),
    fp_key: str = "FPn_free",
    title: str | None = None,
) -> Path:
    """DFn, mean DD [ms] and false positives against the filter length [ms].

    Parameters
    ----------
    rows : sequence of result rows
    path : output PNG
    methods : detectors to draw (default: all in ``rows``)
    level : level of the rows to draw ("total")
    modes : filter modes; causal is drawn solid, paper dashed
    fp_key : the false-positive field ("FPn_free", or "FPn_collision" for a real stream)
    """
    methods = _methods_in(rows, methods)
    col = _colors(methods)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    style = {"causal": "-", "paper": "--"}
    drawn = False
    for m in methods:
        for mode in modes:
            sel = sorted((r for r in rows if r["method"] == m and str(r["level"]) == level and r["cf_mode"] == mode),
                         key=lambda r: float(r["cf_ms"]))
            if not sel:
                continue
            drawn = True
            x = [float(r["cf_ms"]) for r in sel]
            dd = [np.nan if r["DD_mean_ms"] is None else r["DD_mean_ms"] for r in sel]
            kw = dict(color=col[m], ls=style.get(mode, ":"), marker="o" if mode == "causal" else "x", ms=3.5,
                      mfc=col[m], label="_nolegend_")
            axes[0].plot(x, [r["DFn"] for r in sel], **kw)
            axes[1].plot(x, dd, **kw)
            axes[2].plot(x, [r[fp_key] for r in sel], **kw)
    if not drawn:
        plt.close(fig)
        raise ConfigError(f"filter_sweep: no rows at level {level!r} in modes {list(modes)}")
    fp_title = {"FPn_free": "FPn (free motion)", "FPn_collision": "FPn (outside events)",
                "FP_per_hour_collision": "FP per hour (outside events)", "FP_per_hour_free": "FP per hour (free)"}
    for ax, lab in zip(axes, ("DFn", "mean DD (ms)", fp_title.get(fp_key, fp_key))):
        ax.set_xlabel("continuous filter (ms)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    fp_vals = [r[fp_key] for r in rows if str(r["level"]) == level and r.get(fp_key)]
    if fp_vals and max(fp_vals) > 50 * max(1, min(fp_vals)):
        axes[2].set_yscale("symlog", linthresh=1)
    dfn_max = max([r["DFn"] for r in rows if str(r["level"]) == level] + [0])
    axes[0].set_ylim(0, max(1.0, 1.1 * dfn_max))
    axes[0].yaxis.set_major_locator(MaxNLocator(integer=True))
    handles = [Line2D([], [], color=col[m], lw=2, label=m) for m in methods]
    handles += [Line2D([], [], color="0.3", ls=style[md], marker="o" if md == "causal" else "x",
                       label=f"{md} filter" + (" (acausal)" if md == "paper" else "")) for md in modes if md in style]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 8), fontsize=8,
               bbox_to_anchor=(0.5, -0.08 - 0.04 * (len(handles) // 9)))
    fig.suptitle(title or f"Continuous filter sweep ({_LEVEL_TITLES.get(level, level)})")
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
    """Grouped bars of DFn, mean DD [ms] and FPn (free and in collision recordings) per level and method."""
    methods = _methods_in(rows, methods)
    sel = [r for r in rows if float(r["cf_ms"]) == float(cf_ms) and r["cf_mode"] == cf_mode]
    if not sel:
        raise ConfigError(f"per_level_bars: no rows with cf_ms={cf_ms} and cf_mode={cf_mode!r}")
    if levels is None:
        levels = [lv for lv in LEVELS if any(str(r["level"]) == lv for r in sel)]
    idx = {(r["method"], str(r["level"])): r for r in sel}
    col = _colors(methods)
    has_free = any(r["free_minutes"] for r in sel)
    panels = [("DFn", "DFn"), ("DD_mean_ms", "mean DD (ms)")]
    panels += [("FPn_free", "FPn (free motion)")] if has_free else []
    panels += [("FPn_collision", "FPn (in collision recordings)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.2))
    w = 0.8 / max(1, len(methods))
    x = np.arange(len(levels))
    for ax, (key, lab) in zip(axes, panels):
        for i, m in enumerate(methods):
            v = [idx.get((m, lv), {}).get(key) for lv in levels]
            v = [np.nan if a is None else float(a) for a in v]
            ax.bar(x - 0.4 + w * (i + 0.5), v, w, color=col[m], label=m)
        ax.set_xticks(x, [_LEVEL_TITLES.get(lv, lv) for lv in levels])
        ax.set_ylabel(lab)
        if key != "DD_mean_ms":
            top = max([float(r[key]) for r in sel if r.get(key) is not None] + [0.0])
            ax.set_ylim(0, max(1.0, 1.1 * top))
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(axis="y", alpha=0.3)
    axes[-1].legend(fontsize=7, ncol=1 + len(methods) // 8)
    cf = "no filter" if float(cf_ms) == 0 else f"{cf_ms:g} ms filter, {cf_mode}"
    fig.suptitle(title or f"Per level and detector ({cf})")
    return _save(fig, path)


def dd_distributions(
    dd_by_method: Mapping[str, Any],
    path: str | Path,
    title: str = "Detection delay distributions",
) -> Path:
    """Box plot of each detector's detection delays [ms] (whiskers at 5 % and 95 %, mean as a dot).

    Parameters
    ----------
    dd_by_method : mapping name -> array_like, shape (n_detected,)
        Delays of the detected events [ms] (`studies.metrics.Evaluation.dd_ms`).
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
        ax.legend(fontsize=8)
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
    methods : detectors to draw (default: all, Oracle excluded)
    """
    per = by_strength.get("methods", {}) if isinstance(by_strength, Mapping) else {}
    names = [m for m in (methods or [m for m in METHOD_NAMES if m in per and m != "Oracle"]) if m in per]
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
        ax.plot(x, y, "o-", color=col[m], label=m, lw=1.5, ms=4)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_xlabel("peak external joint torque of the event (N m)")
    ax.set_ylabel("events detected (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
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
    fig, axes = plt.subplots(n_panels, 1, figsize=(9, 1.9 * n_panels + 0.6), sharex=True)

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
    ax.legend(fontsize=7, ncol=4, loc="upper left")
    for ax, (name, v) in zip(axes[1:-1], scores.items()):
        a = np.asarray(v, dtype=np.float64)
        if a.shape != (n,):
            raise DimensionError(f"scores[{name!r}]: expected shape ({n},), got {a.shape}")
        shade(ax)
        ax.plot(x, a[sl], lw=1, color="tab:blue", label=name)
        if name in thresholds:
            ax.axhline(thresholds[name], color="tab:red", ls="--", lw=1, label="threshold")
        ax.set_ylabel(name, fontsize=8)
        ax.legend(fontsize=7, loc="upper left")
    ax = axes[-1]
    shade(ax)
    ax.step(x, lab[sl].astype(float), where="mid", color="k", lw=1.2, label="label")
    for i, (name, v) in enumerate(decisions.items()):
        a = np.asarray(v).astype(bool)
        if a.shape != (n,):
            raise DimensionError(f"decisions[{name!r}]: expected shape ({n},), got {a.shape}")
        ax.step(x, a[sl] * 0.8 - 1.2 * (i + 1), where="mid", lw=1, label=name)
    ax.set_yticks([])
    ax.set_ylabel("label / decisions", fontsize=8)
    ax.legend(fontsize=7, ncol=4, loc="lower left")
    ax.set_xlabel("time from onset (ms)")
    fig.suptitle(title or "Around one collision")
    return _save(fig, path)
