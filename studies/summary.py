"""The headline across the three worlds, from results files: a shipped summary and the tables rendered from it.

What it shows
-------------
`build_summary` reads the results files that ``python -m studies.compare``
writes for the ideal and the realistic world (``runs/compare/ideal/results.json``,
``runs/compare/realistic/results.json``) and the one ``python -m studies.real``
writes for the real cobot's stream (the Doosan 6-DoF arm), and keeps what the
headline needs, a few kB: per world and per family (model-based, learned,
hybrid, other: the registry's family, `studies.methods.kinds`) the best
detector at its operating point (fewest detection failures, then the lowest mean
detection delay), its misses of the N collisions, mean detection delay and false
alarms per hour; the references (each family's detection at the false-alarm
budget, a ceiling whose threshold is chosen in hindsight; the Oracle; MOB-true);
each run's wall time; and the command, commit and date of the runs.

`render_headline`, `render_ceiling`, `render_walltimes` and `render_worlds` turn
a summary into Markdown (or reStructuredText) tables. `render_files` rewrites the
marked blocks of the README and the documentation's pages, between
``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` in Markdown (``.. NAME:start``
and ``.. NAME:end`` in reStructuredText), or with ``check=True`` says which
differ: a table or a wall time in the guide is rendered from the summary, never
typed. The documentation's build (``docs/conf.py``) runs that check, and
``tests/test_docs_summary.py`` fails on a hand-edited table.

Run
---
::

    python -m studies.summary build --ideal runs/compare/ideal --realistic runs/compare/realistic \\
        --real runs/real --out docs/_data/summary.json [--commit HASH] [--date YYYY-MM-DD]
    python -m studies.summary render             # rewrite the marked blocks of README.md and docs/
    python -m studies.summary render --check     # exit 1 if a block differs from the summary
"""

from __future__ import annotations

import datetime as _dt
import json
import re
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vsadyn.cli import ArgumentParser, run_command
from vsadyn.errors import ConfigError, DataFileError
from vsadyn.fileio import atomic_write_text, read_json

from .markdown import fmt

__all__ = [
    "BLOCKS",
    "DEFAULT_FILES",
    "FAMILIES",
    "SCHEMA",
    "WORLDS",
    "blocks_of",
    "build_summary",
    "load_summary",
    "main",
    "render_block",
    "render_ceiling",
    "render_files",
    "render_headline",
    "render_walltimes",
    "render_worlds",
]

#: the summary file's schema version
SCHEMA = 1
#: the worlds of the headline, in its column order: (key, column title)
WORLDS = (("ideal", "Ideal world (simulated)"), ("realistic", "Realistic world (simulated)"),
          ("real", "Real cobot (Doosan 6-DoF)"))
#: the families of the headline, in its row order (the registry's kinds but the reference rows)
FAMILIES = ("model-based", "learned", "hybrid", "other")
#: the reference rows kept beside the families (a simulation knows their truth; a real stream has none)
REFERENCES = ("Oracle", "MOB-true")
#: the family of a method the registry does not know, where its results file gives none
FAMILY_OF = {"Res-const": "model-based", "Res-dyn": "model-based"}
#: where the renderer looks for marked blocks (relative to the repository root)
DEFAULT_FILES = ("README.md", "docs/index.rst", "docs/guide/*.md")
#: the user-facing commands of the shipped runs (never a path of the machine they ran on)
COMPARE_COMMAND = "make compare"
REAL_COMMAND = "python -m studies.real --data PATH/TO/doosan-6dof --out runs/real"


# ----------------------------------------------------------------------------- reading the results
def _results(folder: str | Path, what: str) -> dict[str, Any]:
    p = Path(folder)
    f = p / "results.json" if p.is_dir() else p
    if not f.is_file():
        raise DataFileError(f"{folder}: no results.json; expected the output folder of {what}")
    res = read_json(f)
    if not isinstance(res, dict) or not {"config", "methods", "operating_points"} <= set(res):
        raise DataFileError(f"{f}: not a results file of {what} (no config, methods or operating_points)")
    return res


def _mtime_date(folder: str | Path) -> str:
    p = Path(folder)
    f = p / "results.json" if p.is_dir() else p
    return _dt.datetime.fromtimestamp(f.stat().st_mtime, tz=_dt.timezone.utc).date().isoformat()


def _family(name: str, methods: Mapping[str, Any]) -> str:
    """The registry's family of ``name``; else its results file's ``kind`` (a class of your own: the one its run
    recorded, whether or not it is importable here); else `FAMILY_OF`; else ``other``."""
    from .methods import is_external, kinds

    kind = "other" if is_external(name) else kinds([name])[name]
    if kind == "other":
        kind = str((methods.get(name) or {}).get("kind") or FAMILY_OF.get(name, "other"))
    return kind


def _level(ops: Sequence[Mapping[str, Any]]) -> str:
    """The level the headline reads: ``total`` where the run pools several, else its one level."""
    levels = {o["level"] for o in ops}
    if "total" in levels:
        return "total"
    if len(levels) != 1:
        raise DataFileError(f"operating points: expected a 'total' level or a single one, got {sorted(levels)}")
    return levels.pop()


def _point(op: Mapping[str, Any], fa_key: str) -> dict[str, Any]:
    return {"method": op["method"], "cf_ms": op["cf_ms"], "DFn": op["DFn"], "events": op["events"],
            "DD_mean_ms": op["DD_mean_ms"], "FA_per_hour": op.get(fa_key)}


def _rank(p: Mapping[str, Any]) -> tuple[float, float]:
    dd = p.get("DD_mean_ms")
    return (float(p["DFn"]), float(dd) if dd is not None else float("inf"))


def _budget_entries(res: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, dict[str, Any]]]]:
    """The detection at the budget (a ceiling) of a results file: its header and (method, entry) pairs."""
    block = res.get("detection_at_budget") or res.get("detection_at_budget_stream") or {}
    pairs = [(m, e) for m, entries in (block.get("methods") or {}).items() for e in (entries or [])]
    return block, pairs


def _world(res: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """What the headline keeps of one results file (``kind``: ``"compare"`` or ``"real"``)."""
    cfg, methods = res["config"], res["methods"]
    ops = [o for o in res["operating_points"] if o.get("cf_mode", "causal") == "causal"]
    level = _level(ops)
    ops = [o for o in ops if o["level"] == level]
    if not ops:
        raise DataFileError("operating points: none in the causal mode")
    fa_key = ops[0]["fp_key"]
    events = next((o["events"] for o in ops if o.get("events") is not None), None)
    families: dict[str, Any] = {}
    for fam in FAMILIES:
        names = [o["method"] for o in ops if _family(o["method"], methods) == fam]
        if not names:
            continue
        reached = sorted((_point(o, fa_key) for o in ops if o["method"] in names and o["reached"]), key=_rank)
        families[fam] = {"best": reached[0] if reached else None, "methods": names}
    refs = {o["method"]: _point(o, fa_key) if o["reached"] else None for o in ops if o["method"] in REFERENCES}
    block, pairs = _budget_entries(res)
    ceilings: dict[str, Any] = {}
    for fam in FAMILIES:
        cands = []
        for m, e in pairs:
            tot = (e.get("levels") or {}).get(level) or (e.get("levels") or {}).get("total")
            if tot is None or _family(m, methods) != fam:
                continue
            cands.append({"method": m, "cf_ms": e["cf_ms"], "DFn": tot["DFn"], "events": tot["events"],
                          "DD_mean_ms": tot["DD_mean_ms"], "FA_per_hour": tot.get(block.get("fa_key", fa_key))})
        if cands:
            ceilings[fam] = min(cands, key=_rank)
    out: dict[str, Any] = {
        "source": kind,
        "level": level,
        "events": events,
        "budget": {"fa_key": fa_key, "max_fa_per_hour": ops[0]["max_fp"], "cf_max_ms": ops[0]["cf_max_ms"]},
        "families": families,
        "ceiling": ceilings,
        "references": refs,
        "wall_s": cfg.get("wall_s"),
        "methods": len(methods),
    }
    if kind == "compare":
        summ = cfg.get("data_summary") or []
        out.update({
            "scenario": cfg.get("scenario"),
            "effects": sorted((cfg.get("effects") or {}).get("operation") or {}),
            "seeds": cfg.get("seeds"), "scale": cfg.get("scale"), "quick": cfg.get("quick"),
            "free_minutes": sum(s["minutes"] for s in summ if s["split"] == "test_free"),
            "collision_minutes": sum(s["minutes"] for s in summ if s["split"] == "test_collision"),
            "fits_from_cache": len(cfg.get("fits_from_cache") or []),
            "workers": (cfg.get("backend") or {}).get("workers"),
        })
    else:
        out.update({
            "dataset": cfg.get("dataset"), "fs": cfg.get("fs"), "eval_minutes": cfg.get("eval_minutes"),
            "train_fraction": cfg.get("train_fraction"), "train_events": cfg.get("train_events"),
            "workers": (cfg.get("backend") or {}).get("workers"),
        })
    return out


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def build_summary(ideal_dir: str | Path, realistic_dir: str | Path, real_dir: str | Path, *,
                  commit: str | None = None, date: str | None = None, real_commit: str | None = None,
                  real_date: str | None = None, command: str = COMPARE_COMMAND,
                  real_command: str = REAL_COMMAND) -> dict[str, Any]:
    """The headline's summary of a comparison's two worlds and the real stream's study.

    Parameters
    ----------
    ideal_dir, realistic_dir : path-like
        The output folders (or ``results.json`` files) of ``python -m studies.compare`` in the
        ideal and the realistic world (``make compare`` writes ``runs/compare/ideal`` and
        ``runs/compare/realistic``).
    real_dir : path-like
        The output folder (or ``results.json``) of ``python -m studies.real`` on the Doosan stream.
    commit, date : str, optional
        The commit the comparison ran at (default: this checkout's ``git rev-parse --short HEAD``) and
        its date, ``YYYY-MM-DD`` (default: the ideal results file's modification date, UTC).
    real_commit, real_date : str, optional
        The same for the real stream's run (default: ``commit``; the real results file's date).
    command, real_command : str
        The user-facing commands of the two runs (never a path of the machine they ran on).

    Returns
    -------
    dict
        The summary (``schema``, ``runs``, ``worlds``), a few kB of JSON.

    Raises
    ------
    DataFileError
        A folder holds no results file of the study expected.
    """
    ideal, realistic = _results(ideal_dir, "python -m studies.compare"), _results(realistic_dir,
                                                                                     "python -m studies.compare")
    real = _results(real_dir, "python -m studies.real")
    for name, res in (("ideal", ideal), ("realistic", realistic)):
        if "scenario" not in res["config"]:
            raise DataFileError(f"--{name}: not a results file of python -m studies.compare (no scenario)")
    if "dataset" not in real["config"]:
        raise DataFileError("--real: not a results file of python -m studies.real (no dataset)")
    commit = commit or _git_commit()
    runs = {
        "compare": {"command": command, "commit": commit, "date": date or _mtime_date(ideal_dir),
                    "library_version": ideal["config"].get("library_version")},
        "real": {"command": real_command, "commit": real_commit or commit, "date": real_date or _mtime_date(real_dir),
                 "library_version": real["config"].get("library_version")},
    }
    return {"schema": SCHEMA,
            "what": "each family's best detector at its operating point, per world, with its references "
                    "(python -m studies.summary; rendered into README.md and docs/)",
            "runs": runs,
            "worlds": {"ideal": _world(ideal, "compare"), "realistic": _world(realistic, "compare"),
                       "real": _world(real, "real")}}


def load_summary(path: str | Path) -> dict[str, Any]:
    """A summary file written by ``python -m studies.summary build``.

    Parameters
    ----------
    path : path-like
        The summary file (``docs/_data/summary.json``).

    Returns
    -------
    dict
    """
    p = Path(path)
    if not p.is_file():
        raise DataFileError(f"{path}: no such summary file; write it with python -m studies.summary build")
    s = read_json(p)
    if not isinstance(s, dict) or s.get("schema") != SCHEMA or not {"runs", "worlds"} <= set(s):
        raise DataFileError(f"{path}: not a summary of schema {SCHEMA} (python -m studies.summary build)")
    return s


# ----------------------------------------------------------------------------- rendering
def _duration(s: Any) -> str:
    if s is None:
        return "-"
    s = round(float(s))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h} h {m:02d} min" if h else (f"{m} min {sec:02d} s" if m else f"{sec} s")


def _budget(w: Mapping[str, Any]) -> str:
    b = w["budget"]
    if b["fa_key"] == "FA_per_hour_free" and w.get("free_minutes"):
        n = float(b["max_fa_per_hour"]) * float(w["free_minutes"]) / 60.0
        return f"at most {fmt(n, 0)} false alarms per {fmt(float(w['free_minutes']), 0)} min of free motion"
    return f"at most {fmt(float(b['max_fa_per_hour']), 0)} false alarms per hour of motion"


def _cell(p: Mapping[str, Any] | None, bold: bool = True) -> str:
    if p is None:
        return "none within the budget"
    name = f"**{p['method']}**" if bold else p["method"]
    dd = "no detection" if p["DD_mean_ms"] is None else f"{fmt(p['DD_mean_ms'])} ms"
    return (f"{name}: {p['DFn']}/{p['events']} missed, {dd}, {fmt(p['FA_per_hour'])} FA/h "
            f"({fmt(p['cf_ms'], 0)} ms filter)")


def _present(summary: Mapping[str, Any]) -> list[tuple[str, str]]:
    return [(k, t) for k, t in WORLDS if k in summary["worlds"]]


def _run_line(summary: Mapping[str, Any]) -> str:
    c, r = summary["runs"]["compare"], summary["runs"]["real"]
    return (f"Rendered by `python -m studies.summary` from `docs/_data/summary.json`: the simulated worlds from "
            f"`{c['command']}` at commit {c['commit'] or 'unknown'} ({c['date']}), the real cobot from "
            f"`{r['command']}` at commit {r['commit'] or 'unknown'} ({r['date']}).")


def _winner(title: str, w: Mapping[str, Any]) -> str:
    """One line: which family misses fewest within the budget (else at the budget in hindsight)."""
    best = [(f, v["best"]) for f, v in w["families"].items() if v["best"] is not None]
    if best:
        fam, p = min(best, key=lambda fp: _rank(fp[1]))
        return f"- {title}: the {fam} family misses fewest within the budget ({p['method']})."
    ceil = sorted(w["ceiling"].items(), key=lambda fp: _rank(fp[1]))
    line = f"- {title}: no detector stays within the budget"
    if ceil:
        fam, p = ceil[0]
        line += f"; with the threshold chosen in hindsight (the ceiling) the {fam} family misses fewest ({p['method']})"
    return line + "."


def render_headline(summary: Mapping[str, Any]) -> list[tuple[list[str], list[list[str]]] | str]:
    """The headline: each family's best detector in each world, the references, the winner, the runs.

    Parameters
    ----------
    summary : mapping
        A summary (`build_summary`, `load_summary`).

    Returns
    -------
    list
        The block's parts in order: ``(header, rows)`` tables and paragraphs (str); `render_block` writes them
        as Markdown or reStructuredText.
    """
    worlds = _present(summary)
    ws = [summary["worlds"][k] for k, _ in worlds]
    header = ["Family"] + [t for _, t in worlds]
    rows = [["collisions; false-alarm budget"] + [f"{w['events']}; {_budget(w)}" for w in ws]]
    for fam in FAMILIES:
        if any(fam in w["families"] for w in ws):
            rows.append([fam] + [_cell(w["families"][fam]["best"]) if fam in w["families"] else "n/a" for w in ws])
    rows.append(["reference: the model-based ceiling (threshold chosen in hindsight)"]
                + [_cell(w["ceiling"].get("model-based"), bold=False) if "model-based" in w["ceiling"] else "n/a"
                   for w in ws])
    for ref, what in (("Oracle", "reference: Oracle (reads the true external torque)"),
                      ("MOB-true", "reference: MOB-true (MOB-const on the true model and payload)")):
        if any(ref in w["references"] for w in ws):
            rows.append([what] + [_cell(w["references"][ref], bold=False) if ref in w["references"]
                                  else "n/a (no ground truth)" for w in ws])
    verdict = "\n".join(_winner(t.split(" (")[0], w) for (_, t), w in zip(worlds, ws))
    sim = sorted({fmt(w["budget"]["cf_max_ms"], 0) for w in ws if w["source"] == "compare"})
    real = sorted({fmt(w["budget"]["cf_max_ms"], 0) for w in ws if w["source"] != "compare"})
    longest = ", ".join([f"{'/'.join(sim)} ms in simulation"] * bool(sim)
                        + [f"{'/'.join(real)} ms on the real cobot"] * bool(real))
    notes = (f"Each detector at its operating point: the shortest causal filter (at most {longest}) that keeps "
             "its false alarms (FA) within the budget; missed: detection failures; ms: the mean detection delay "
             "from the label onset, the filter's included. The best of a family: fewest misses, then the "
             "shortest delay. One seed.")
    return [(header, rows), verdict, notes, _run_line(summary)]


def render_ceiling(summary: Mapping[str, Any]) -> list[tuple[list[str], list[list[str]]] | str]:
    """Each family's detection at the false-alarm budget (a ceiling: the threshold chosen in hindsight).

    Parameters
    ----------
    summary : mapping
        A summary (`build_summary`, `load_summary`).

    Returns
    -------
    list
        ``(header, rows)`` and a paragraph (see `render_headline`).
    """
    worlds = _present(summary)
    ws = [summary["worlds"][k] for k, _ in worlds]
    rows = [[fam] + [_cell(w["ceiling"].get(fam)) if fam in w["ceiling"] else "n/a" for w in ws]
            for fam in FAMILIES if any(fam in w["ceiling"] for w in ws)]
    note = ("The lowest threshold, among the score's own values on the test data, that keeps the false alarms "
            "within the budget, at a 0 ms or the longest filter, and the events detected there "
            "(`vsadyn.metrics.detection_at_budget`). Chosen in hindsight: a ceiling that ranks the families, "
            "never a result.")
    return [(["Family"] + [t for _, t in worlds], rows), note]


def render_walltimes(summary: Mapping[str, Any]) -> list[tuple[list[str], list[list[str]]] | str]:
    """The wall time of each shipped run, with what it reused.

    Parameters
    ----------
    summary : mapping
        A summary (`build_summary`, `load_summary`).

    Returns
    -------
    list
        ``(header, rows)`` and a paragraph (see `render_headline`).
    """
    rows = []
    for key, title in _present(summary):
        w = summary["worlds"][key]
        run = summary["runs"]["compare" if w["source"] == "compare" else "real"]
        if w["source"] == "compare":
            what = (f"{w['methods']} methods, seed {', '.join(str(s) for s in w.get('seeds') or [])}, scale "
                    f"{fmt(w.get('scale'), 2)}; {w.get('fits_from_cache')} of {w['methods']} fits read from the fit "
                    "cache")
        else:
            what = f"{w['methods']} methods, fitted in the run"
        rows.append([title, f"`{run['command']}`", f"{run['commit'] or 'unknown'} ({run['date']})",
                     str(w.get("workers") if w.get("workers") is not None else "-"), what, _duration(w["wall_s"])])
    note = ("The wall time each results file records (`config.wall_s`), data generation and identification "
            "included; a fit read from the cache costs no training.")
    return [(["Run", "Command", "Commit (date)", "Workers", "What ran", "Wall time"], rows), note]


def render_worlds(summary: Mapping[str, Any]) -> list[tuple[list[str], list[list[str]]] | str]:
    """What each world of the headline is: its data, its effects, its budget.

    Parameters
    ----------
    summary : mapping
        A summary (`build_summary`, `load_summary`).

    Returns
    -------
    list
        ``(header, rows)`` (see `render_headline`).
    """
    rows = []
    for key, title in _present(summary):
        w = summary["worlds"][key]
        if w["source"] == "compare":
            eff = ", ".join(w["effects"]) if w["effects"] else "none"
            what = (f"scenario `{w['scenario']}`; test: {fmt(w['collision_minutes'], 0)} min of collisions, "
                    f"{fmt(w['free_minutes'], 0)} min of free motion; effects in operation: {eff}")
        else:
            what = (f"{w['dataset']}; evaluated on the last {fmt(100 * (1 - float(w['train_fraction'])), 0)} % "
                    f"({fmt(w['eval_minutes'])} min), trained and tuned on the first "
                    f"{fmt(100 * float(w['train_fraction']), 0)} % ({w['train_events']} events)")
        rows.append([title, str(w["events"]), what])
    return [(["World", "Collisions", "What it is"], rows)]


#: the blocks a page may mark, and their renderers
BLOCKS = {"headline": render_headline, "ceiling": render_ceiling, "walltimes": render_walltimes,
          "worlds": render_worlds}


def _md(parts: Sequence[Any]) -> str:
    out: list[str] = []
    for part in parts:
        if isinstance(part, str):
            out += [part, ""]
        else:
            header, rows = part
            out += ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
            out += ["| " + " | ".join(r) + " |" for r in rows] + [""]
    return "\n".join(out).rstrip("\n") + "\n"


def _rst_inline(text: str) -> str:
    return re.sub(r"(?<!`)`([^`]+)`(?!`)", r"``\1``", text)


def _rst(parts: Sequence[Any]) -> str:
    out: list[str] = []
    for part in parts:
        if isinstance(part, str):
            out += [_rst_inline(part), ""]
        else:
            header, rows = part
            out += [".. list-table::", "   :header-rows: 1", ""]
            for r in [header] + list(rows):
                out += [f"   {'*' if i == 0 else ' '} - {_rst_inline(c)}" for i, c in enumerate(r)]
            out.append("")
    return "\n".join(out).rstrip("\n") + "\n"


def render_block(name: str, summary: Mapping[str, Any], fmt_: str = "md") -> str:
    """The text of the block ``name`` (one of `BLOCKS`) rendered from ``summary``.

    Parameters
    ----------
    name : str
        The block: ``headline``, ``ceiling``, ``walltimes`` or ``worlds``.
    summary : mapping
        A summary (`build_summary`, `load_summary`).
    fmt_ : {"md", "rst"}
        Markdown or reStructuredText.

    Returns
    -------
    str
    """
    if name not in BLOCKS:
        raise ConfigError(f"block {name!r}: expected one of {sorted(BLOCKS)}")
    parts = BLOCKS[name](summary)
    return _rst(parts) if fmt_ == "rst" else _md(parts)


def _markers(fmt_: str) -> re.Pattern[str]:
    if fmt_ == "rst":
        return re.compile(r"^(?P<start>\.\. (?P<name>[a-z]+):start\n)(?P<body>.*?)(?P<end>^\.\. (?P=name):end$)",
                          re.DOTALL | re.MULTILINE)
    return re.compile(r"^(?P<start><!-- (?P<name>[a-z]+):start -->\n)(?P<body>.*?)(?P<end>^<!-- (?P=name):end -->$)",
                      re.DOTALL | re.MULTILINE)


def blocks_of(text: str, fmt_: str = "md") -> dict[str, str]:
    """The marked blocks of a page: name -> body (the text between its start and end markers).

    Parameters
    ----------
    text : str
        The page.
    fmt_ : {"md", "rst"}
        Its markup (the markers' syntax).

    Returns
    -------
    dict
    """
    starts = re.findall(r"^(?:<!-- |\.\. )([a-z]+):start", text, flags=re.MULTILINE)
    found = {m["name"]: m["body"] for m in _markers(fmt_).finditer(text)}
    unclosed = [s for s in starts if s not in found]
    if unclosed:
        raise ConfigError(f"block {unclosed[0]!r}: a start marker without its end marker")
    return found


def _rendered_body(name: str, summary: Mapping[str, Any], fmt_: str) -> str:
    # a blank line after the start marker and before the end marker: Markdown and reST read the block as such
    return "\n" + render_block(name, summary, fmt_) + "\n"


def render_files(summary: Mapping[str, Any], root: str | Path = ".", files: Sequence[str] = DEFAULT_FILES, *,
                 check: bool = False) -> list[str]:
    """Rewrite the marked blocks of the pages (or, with ``check``, only say which differ).

    Parameters
    ----------
    summary : mapping
        A summary (`build_summary`, `load_summary`).
    root : path-like
        The repository's root; ``files`` are relative to it.
    files : sequence of str
        The pages, glob patterns allowed (`DEFAULT_FILES`); a page without a marked block is left alone.
    check : bool
        Write nothing; return the blocks that differ from the summary.

    Returns
    -------
    list of str
        ``"PAGE: BLOCK"`` for every block that differs (``check``) or was rewritten.
    """
    root = Path(root)
    pages = sorted({p for pat in files for p in root.glob(pat) if p.is_file()})
    changed = []
    for page in pages:
        fmt_ = "rst" if page.suffix == ".rst" else "md"
        text = page.read_text()
        blocks = blocks_of(text, fmt_)
        if not blocks:
            continue
        new = text
        for name, body in blocks.items():
            want = _rendered_body(name, summary, fmt_)
            if body != want:
                changed.append(f"{page.relative_to(root).as_posix()}: {name}")
                new = _markers(fmt_).sub(lambda m, n=name, w=want: (m["start"] + w + m["end"]
                                                                    if m["name"] == n else m.group(0)), new)
        if new != text and not check:
            atomic_write_text(page, new)
    return changed


# ----------------------------------------------------------------------------- the command
def build_parser() -> ArgumentParser:
    p = ArgumentParser("python -m studies.summary", __doc__)
    sub = p.add_subparsers(dest="command", required=True, metavar="{build,render}")
    b = sub.add_parser("build", help="write the summary from the results files")
    b.add_argument("--ideal", required=True, help="the ideal world's output folder of python -m studies.compare")
    b.add_argument("--realistic", required=True,
                   help="the realistic world's output folder of python -m studies.compare")
    b.add_argument("--real", required=True, help="the output folder of python -m studies.real")
    b.add_argument("--out", default="docs/_data/summary.json", help="the summary file")
    b.add_argument("--commit", default=None, help="the comparison's commit (this checkout's HEAD if not given)")
    b.add_argument("--date", default=None,
                   help="the comparison's date, YYYY-MM-DD (the ideal results file's date if not given)")
    b.add_argument("--real-commit", default=None, help="the real stream's run commit (--commit's if not given)")
    b.add_argument("--real-date", default=None, help="its date (the real results file's date if not given)")
    b.add_argument("--command", dest="compare_command", default=COMPARE_COMMAND,
                   help="the comparison's user-facing command")
    b.add_argument("--real-command", default=REAL_COMMAND, help="the real stream's user-facing command")
    r = sub.add_parser("render", help="rewrite (or --check) the marked blocks of README.md and docs/")
    r.add_argument("--summary", default="docs/_data/summary.json", help="the summary file")
    r.add_argument("--root", default=".", help="the repository's root")
    r.add_argument("--check", action="store_true", help="write nothing; exit 1 if a block differs")
    r.add_argument("files", nargs="*", default=list(DEFAULT_FILES), help="pages (glob patterns) to render")
    return p


def _date(p: ArgumentParser, flag: str, value: str | None) -> None:
    if value is not None:
        try:
            _dt.date.fromisoformat(value)
        except ValueError:
            p.error(f"{flag}: expected a date YYYY-MM-DD, got {value!r}")


def run(argv: Sequence[str] | None = None) -> int:
    """The command: ``build`` writes the summary, ``render`` rewrites or checks the pages; returns the status."""
    p = build_parser()
    a = p.parse_args(argv)
    if a.command == "build":
        _date(p, "--date", a.date)
        _date(p, "--real-date", a.real_date)
        for flag, cmd in (("--command", a.compare_command), ("--real-command", a.real_command)):
            if re.search(r"(^|\s)/", cmd):
                p.error(f"{flag}: expected a user-facing command without a path of this machine, got {cmd!r}")
        s = build_summary(a.ideal, a.realistic, a.real, commit=a.commit, date=a.date, real_commit=a.real_commit,
                          real_date=a.real_date, command=a.compare_command, real_command=a.real_command)
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, json.dumps(s, indent=1, allow_nan=False) + "\n")
        print(f"wrote {out} ({out.stat().st_size} bytes)")
        return 0
    summary = load_summary(Path(a.root) / a.summary if not Path(a.summary).is_absolute() else a.summary)
    changed = render_files(summary, a.root, a.files, check=a.check)
    if a.check and changed:
        for c in changed:
            print(f"differs from the summary: {c}")
        print("run python -m studies.summary render to rewrite them")
        return 1
    print("\n".join(f"rewrote {c}" for c in changed) if changed else "every marked block matches the summary")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
