"""The studies' Markdown: one way to write a number, a share and a table.

Every report (``results.md`` of `studies.report`, the robustness, safety and
learning studies) writes its numbers through these, so an undefined value
(None, NaN or infinite) reads ``-`` everywhere.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

__all__ = ["defined", "fmt", "num", "pct", "table"]


def defined(v: Any) -> bool:
    """Whether ``v`` is a finite number (not None, NaN or infinite; booleans are not numbers)."""
    if v is None or isinstance(v, bool):
        return False
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def fmt(v: Any, nd: int = 1) -> str:
    """A number with ``nd`` decimals (an integer as it is); ``-`` where it is undefined."""
    if not defined(v):
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{float(v):.{nd}f}"


def num(v: Any) -> str:
    """A count or a mean count: without decimals where it is a whole number, else with one; ``-`` where undefined."""
    if not defined(v):
        return "-"
    f = float(v)
    return str(int(f)) if f.is_integer() else f"{f:.1f}"


def pct(v: Any, nd: int = 0) -> str:
    """A share (0-1) as a percentage; ``-`` where undefined."""
    return "-" if not defined(v) else f"{100.0 * float(v):.{nd}f} %"


def table(header: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table's lines (and a blank line after it)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return lines + [""]
