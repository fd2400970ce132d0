"""The report's document: plain sections of a decision, facts, tables of formatted cells, figures and warnings,
and the number formats every section builder uses (4 significant digits, p-values 4 decimals)."""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import pandas as pd

from ..errors import InputError
from ..stats.rsm import fmt_num, fmt_p
from .figures import FIGURES, unit_of

NA = "n/a"


# ------------------------------------------------------------------ formatting
def _finite(v) -> bool:
    try:
        return v is not None and not isinstance(v, bool) and math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def num(v, digits: int = 4, whole: bool = True) -> str:
    """``digits`` significant digits, whole numbers from 10^digits up to 10^6, an exponent beyond; n/a if undefined.

    ``whole``: a whole number below 10^6 is written without decimals (a count, a step, a level)."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    return fmt_num(float(v), digits, whole=whole, trim=True) if _finite(v) else NA


def plain(v) -> str:
    """:func:`num` without trailing zeros, for a sentence: 6.5, 20869, 0.41."""
    s = num(v)
    return s.rstrip("0").rstrip(".") if "." in s and "e" not in s else s


def pval(p) -> str:
    """A p-value as Design-Expert prints it: 4 decimals, ``< 0.0001`` below that."""
    return fmt_p(float(p)) if _finite(p) else NA


def pct(v) -> str:
    """A fraction as a percentage with 3-4 significant digits."""
    return num(100 * float(v)) if _finite(v) else NA


def _name_unit(name: str) -> str:
    u = unit_of(name)
    return f"{name} = {{}} {u}" if u else f"{name} = {{}}"


def _setting(values: Mapping[str, Any]) -> str:
    """``ball_facet_kn = 20000 N/m, ball_facet_ks = 1e5 N/m``"""
    return ", ".join(_name_unit(k).format(plain(v) if _finite(v) else v) for k, v in values.items())


def _names(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _interval(v) -> tuple[float, float] | None:
    """(low, high) from ``[lo, hi]``, ``{"low"/"lo"/"lower", "high"/"hi"/"upper"}``; None otherwise."""
    if isinstance(v, Mapping):
        lo = next((v[k] for k in ("low", "lo", "lower") if k in v), None)
        hi = next((v[k] for k in ("high", "hi", "upper") if k in v), None)
        v = [lo, hi]
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(_finite(x) for x in v):
        return float(v[0]), float(v[1])
    return None


_MARKDOWN = ((re.compile(r"\*\*(.+?)\*\*"), r"\1"), (re.compile(r"`([^`]*)`"), r"\1"),
             (re.compile(r"(?<![\w*])\*(?=\S)([^*]*?\S)\*(?![\w*])"), r"\1"))
_ARROWS = (("<->", "↔"), ("->", "→"), (">=", "≥"), ("<=", "≤"), ("!=", "≠"))


def text(s) -> str:
    """A stage's statement as plain text: no list bullet, no Markdown emphasis or code marks, ``->`` as →."""
    s = re.sub(r"^\s*[-*]\s+", "", str(s)).strip()
    for pat, rep in _MARKDOWN:
        s = pat.sub(rep, s)
    for a, b in _ARROWS:
        s = s.replace(a, b)
    return s


def sentence(s: str) -> str:
    """``s`` with a capital first letter and one final full stop."""
    s = s.strip().rstrip(".;, ")
    return s[:1].upper() + s[1:] + "." if s else s


def _response(name: str) -> str:
    return "F_max" if name == "f_max_N" else name


# ------------------------------------------------------------------ the document
@dataclass
class Table:
    caption: str
    columns: list[tuple[str, str]]          # (label, unit)
    rows: list[list[str]]
    numeric: list[bool]
    highlight: list[bool] = field(default_factory=list)
    note: str = ""


@dataclass
class Figure:
    src: str
    caption: str
    number: int = 0


@dataclass
class Section:
    key: str
    title: str
    decision: str
    facts: list[tuple[str, str]] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


@dataclass
class Document:
    title: str
    sections: list[Section]
    identity: Table
    template: str


def table(caption: str, columns: Sequence[tuple[str, str]], rows: Sequence[Sequence[Any]],
          numeric: Sequence[bool] | None = None, highlight: Sequence[bool] = (), note: str = "") -> Table:
    """A table of already formatted cells (``str``); other cells are formatted with :func:`num`, a column's whole
    numbers without decimals only when all its numbers are whole."""
    rows = [list(r) for r in rows]
    whole = [all(float(r[j]).is_integer() for r in rows if j < len(r) and _finite(r[j]))
             for j in range(max((len(r) for r in rows), default=0))]
    cells = [[c if isinstance(c, str) else num(c, whole=whole[j]) for j, c in enumerate(r)] for r in rows]
    if numeric is None:
        numeric = [i > 0 for i in range(len(columns))]
    return Table(caption, [cast("tuple[str, str]", tuple(c)) for c in columns], cells, list(numeric),
                 list(highlight), note)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable manifest ({exc}); rerun that stage") from None


def _csv(path: Path) -> pd.DataFrame | None:
    return pd.read_csv(path) if path.is_file() else None


def _figures(out: Path, stage: str, fallback: Sequence[tuple[str, str]] = ()) -> list[Figure]:
    figs = [Figure(f"{stage}/{f}", cap) for f, cap in FIGURES.get(stage, []) if (out / stage / f).is_file()]
    if not figs:
        figs = [Figure(f"{stage}/{f}", cap) for f, cap in fallback if (out / stage / f).is_file()]
    return figs


def _warnings(*lists) -> list[str]:
    """The warnings once each; one that only prefixes another (``model not adequate: <w>``) is left out."""
    seen: list[str] = []
    for ws in lists:
        for w in ws or ():
            if w and str(w) not in seen:
                seen.append(str(w))
    return [w for w in seen if not any(v != w and w.endswith(": " + v) for v in seen)]
