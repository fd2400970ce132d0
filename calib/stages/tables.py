"""Reading a stored table (--results, --measured) for a stage: every number the analysis uses must be a number.

A cell that is empty, NaN or not a number in a column the analysis uses is an InputError naming the file, the line
and the column, unless ``drop_bad_rows`` is set: then the rows with such cells are left out and the returned notes
list them (the CLI prints them as warnings). Rows the runner itself marked ``status = failed`` are always left out,
with a note.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError

DROP_HINT = "pass --drop-bad-rows to leave such rows out"


def _cell(text: str) -> str:
    return "empty" if not text.strip() else repr(text)


def _finite(raw: pd.Series) -> pd.Series:
    num = pd.to_numeric(raw.str.strip(), errors="coerce")
    return pd.Series(np.isfinite(num.to_numpy(dtype=float)), index=raw.index)


def read_table(path: Path, required: Sequence[str], numeric: Sequence[str] = (), *,
               rows: Mapping[str, tuple[str, str]] | None = None, numeric_like: str | None = None,
               drop_bad_rows: bool = False, what: str = "results") -> tuple[pd.DataFrame, list[str]]:
    """Read CSV ``path``; check ``required`` columns exist and ``numeric`` columns hold finite numbers.

    ``rows[col] = (other, value)``: check ``col`` only in the rows where column ``other`` is ``value`` (a screening
    table's factor column matters only in that factor's sweep).  ``numeric_like``: also check every other column whose
    non-empty cells are mostly numbers (``"strict"``: empty cells are bad too, the columns are factors;
    ``"text"``: only non-numeric text is bad).  Returns the table (checked columns as float, bad rows removed
    when ``drop_bad_rows``) and notes for the console.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} file not found")
    try:
        df = pd.read_csv(path)
        raw = pd.read_csv(path, dtype=str, keep_default_na=False)
    except Exception as exc:  # pandas parser errors, undecodable bytes
        raise InputError(f"{path}: not a readable CSV ({exc}); give a UTF-8 comma-separated table with a header "
                         "row") from None
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}; columns are {', '.join(df.columns)} "
                         "(add the column or rename its header)")
    notes: list[str] = []
    keep = pd.Series(True, index=df.index)
    if "status" in raw.columns:
        failed = raw["status"].str.strip() == "failed"
        if failed.any():
            notes.append(f"{path}: {int(failed.sum())} failed run(s) (status failed) left out")
            keep &= ~failed
    checks: dict[str, tuple[pd.Series, bool]] = {}  # column -> (rows to check, empty is bad)
    for col in numeric:
        if col not in raw.columns:  # an optional column (the analysis says if it needs it)
            continue
        if rows and col in rows and rows[col][0] in raw.columns:
            other, value = rows[col]
            checks[col] = (keep & (raw[other].str.strip() == value), True)
        else:
            checks[col] = (keep, True)
    if numeric_like:
        for col in raw.columns:
            if col in checks or col in required:
                continue
            cells = raw.loc[keep, col]
            filled = cells[cells.str.strip() != ""]
            ok = _finite(filled)
            if len(filled) and ok.sum() * 2 >= len(filled) and ok.sum() > 0:
                checks[col] = (keep, numeric_like == "strict")
    bad: dict[int, list[tuple[str, str]]] = {}  # row -> [(column, cell)]
    for col, (mask, empty_bad) in checks.items():
        cells = raw.loc[mask, col]
        ok = _finite(cells)
        if not empty_bad:
            ok |= cells.str.strip() == ""
        for i in cells.index[~ok.to_numpy()]:
            bad.setdefault(int(i), []).append((col, _cell(cells[i])))
    if bad and not drop_bad_rows:
        first = min(bad)
        col, text = bad[first][0]
        more = sum(len(v) for v in bad.values()) - 1
        extra = f" (and {more} more bad cell(s))" if more else ""
        raise InputError(f"{path}: line {first + 2}, column {col}: {text} is not a number{extra}; fix the cell "
                         f"or {DROP_HINT}")
    if bad:
        listed = ", ".join(f"line {i + 2} ({'; '.join(f'{c} {t}' for c, t in v)})" for i, v in sorted(bad.items()))
        notes.append(f"{path}: left out {len(bad)} row(s) with a bad cell (--drop-bad-rows): {listed}")
        keep &= ~df.index.isin(list(bad))
    df = df.loc[keep].copy()
    for col in checks:
        df[col] = pd.to_numeric(df[col], errors="coerce")
    return df.reset_index(drop=True), notes
