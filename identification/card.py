"""The identification card: every identified term with its value, interval, excitation, band, status and domain.

`identification.identify` (and `identification.fit_torque_map`'s callers) put one
row per term in ``report["card"]``:

=========  ================================================================================
entry      meaning
=========  ================================================================================
term       the term's name (``K3_2``: level 3, joint 2; ``c4_1``: level 4's hardening, joint 1)
group      spring, spring hardening, base, link friction, position, hysteresis, motor side, inertia
value      the value the model uses (SI)
interval   its 95 % interval (value +- 1.96 std) where it was fitted, else None
share      the share of its column's variance the other columns leave (its excitation), where defined
band       the admissible band ``[low, high]`` (None: unbounded above), or the rule in words
prior      what it falls back to
status     ``fitted``; ``prior`` (not excited, not determined, out of band, refused); ``bound``
           (clipped to its band)
reason     why it is not ``fitted``, in words
domain     the range of data it was fitted on (the springs: deflection and torque)
=========  ================================================================================

`warn_fallbacks` raises one `vsadyn.IdentificationWarning` naming every term
that is not ``fitted``, so that no fallback is silent; `card_markdown` renders
the card for a report.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Mapping, Sequence

from vsadyn.errors import IdentificationWarning

__all__ = ["prior_row", "rules", "fallbacks", "warn_fallbacks", "card_markdown", "finite", "STATUSES"]

#: the statuses of a card row
STATUSES = ("fitted", "prior", "bound")


def finite(x: Any) -> Any:
    """``x`` with every non-finite float (a std that is infinite, a NaN) as None: what a JSON file can hold."""
    if isinstance(x, Mapping):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if isinstance(x, float) or (hasattr(x, "dtype") and getattr(x, "ndim", 1) == 0):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def prior_row(term: str, group: str, unit: str, value: float, prior: float, band: float, reason: str) -> dict:
    """A row for a term the data do not hold (e.g. a level the calibration never visits): its prior."""
    return {"term": term, "group": group, "unit": unit, "value": float(value), "interval": None, "share": None,
            "band": [prior * (1 - band), prior * (1 + band)], "prior": float(prior), "status": "prior",
            "reason": reason, "domain": None}


def rules(min_share: float, max_condition: float, stiffness_band: float) -> dict[str, Any]:
    """The rules a card was made with, in words and numbers (for the report)."""
    from .springs import HARDENING_BAND, MAX_REL_STD, MIN_SAMPLES

    return {"min_share": float(min_share), "max_condition": float(max_condition),
            "stiffness_band": float(stiffness_band), "hardening_band": list(HARDENING_BAND),
            "max_rel_std": float(MAX_REL_STD), "min_samples": int(MIN_SAMPLES),
            "friction": ">= 0", "inertia": "physically consistent (m > 0, I_c > 0, triangle inequalities)"}


def fallbacks(card: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows that are not ``fitted``."""
    return [r for r in card if r["status"] != "fitted"]


def warn_fallbacks(card: Sequence[Mapping[str, Any]], what: str = "identification", stacklevel: int = 3) -> None:
    """One `vsadyn.IdentificationWarning` that names every term of ``card`` that fell back (none: silent)."""
    fb = fallbacks(card)
    if not fb:
        return
    by_reason: dict[str, list[str]] = {}
    for r in fb:
        key = f"{r['status']}: {r['reason'] or 'see the card'}"
        key = key.split(";")[0] if "not in the calibration" in key else key
        by_reason.setdefault(key, []).append(r["term"])
    shown = "; ".join(f"{', '.join(t)} ({k})" for k, t in list(by_reason.items())[:6])
    more = "" if len(by_reason) <= 6 else f"; and {len(by_reason) - 6} more reasons"
    warnings.warn(f"{what}: {len(fb)} terms are not the data's: {shown}{more}; report['card'] says why",
                  IdentificationWarning, stacklevel=stacklevel)


def _num(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_num(v) if v is not None else "inf" for v in x) + "]"
    return f"{x:.4g}"


def card_markdown(card: Sequence[Mapping[str, Any]], groups: Sequence[str] | None = None) -> str:
    """The card as a Markdown table.

    Parameters
    ----------
    card : sequence of mapping
        The rows (``report["card"]`` of `identification.identify`).
    groups : sequence of str, optional
        Only the rows of these groups (e.g. ``["spring", "spring hardening"]``).

    Returns
    -------
    str
    """
    rows = [r for r in card if groups is None or r["group"] in groups]
    head = "| term | group | value | 95 % interval | excitation share | band | status | reason | domain |\n" \
           "|---|---|---|---|---|---|---|---|---|\n"
    out = []
    for r in rows:
        dom = r.get("domain") or {}
        d = "; ".join(f"{k} {_num(v)}" for k, v in dom.items() if v is not None) or "-"
        share = "-" if r.get("share") is None else f"{100 * r['share']:.3g} %"
        out.append(f"| {r['term']} | {r['group']} | {_num(r['value'])} | {_num(r.get('interval'))} | {share} | "
                   f"{_num(r.get('band'))} | {r['status']} | {r.get('reason') or ''} | {d} |")
    return head + "\n".join(out) + "\n"
