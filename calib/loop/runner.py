"""Runner: every measured condition x seed of a set of variants through one simulate function, with the runs
counted per stage and failures stated in a Journal."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import StatsError
from ..run.rows import Simulate

Variant = tuple[dict[str, Any], dict[str, Any]]  # (tag columns, spec values)


@dataclass
class Journal:
    """What the loop states, in order, and how many runs each stage simulated."""

    statements: list[str] = field(default_factory=list)
    runs: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Runner:
    """Simulates the model (``base`` with the calibrated ``fixed`` values) at every condition; ``conditions`` are
    the spec values of each measured condition, in the order of ``labels``."""

    simulate: Simulate
    feature: str
    base: Mapping[str, Any]
    fixed: Mapping[str, Any]
    labels: Sequence[str]
    conditions: Sequence[Mapping[str, Any]]
    journal: Journal

    def spec_values(self) -> list[dict[str, Any]]:
        """Each condition's full spec values (the model, the calibrated values, the condition's covariates): what an
        effect sees there."""
        return [{**self.base, **self.fixed, **cv} for cv in self.conditions]

    def __call__(self, stage: str, variants: Sequence[Variant],
                 seed_list: Sequence[int] | Mapping[int, Sequence[int]], name: str | None = None) -> pd.DataFrame:
        """Every condition x seed for each variant; one simulate call per variant, so a call only carries the keys
        it changes (some off values, e.g. rind_thickness_mm = 0, cannot be set). ``seed_list`` is one list for
        every condition, or {condition index: its seeds}."""
        L = len(self.labels)
        per = seed_list if isinstance(seed_list, Mapping) else dict.fromkeys(range(L), seed_list)
        parts = []
        for tag, vals in variants:
            recs = [{"condition": self.labels[i], **tag, **self.fixed, **self.conditions[i], **vals, "seed": int(s)}
                    for i in range(L) for s in per.get(i, ())]
            rows = _frame(recs, self.base)
            call = name or (stage if len(variants) == 1 else f"{stage}/{'-'.join(str(t) for t in tag.values())}")
            parts.append(_check_table(self.simulate(rows, call), rows, call, self.feature))
        table = pd.concat(parts, ignore_index=True)
        runs = self.journal.runs
        runs[stage] = runs.get(stage, 0) + len(table)
        nfail = int((table["status"] == "failed").sum())
        if nfail:
            self.journal.statements.append(f"{stage}: {nfail} of {len(table)} run(s) failed and are left out")
        return table


def _frame(records: list[dict[str, Any]], base: Mapping[str, Any]) -> pd.DataFrame:
    """Rows with a common set of columns; a key missing from a row takes the model's value."""
    keys: dict[str, None] = {}
    for r in records:
        keys.update(dict.fromkeys(r))
    rows = [{k: r.get(k, base.get(k)) for k in keys} for r in records]
    return pd.DataFrame(rows, columns=list(keys))


def _check_table(table: pd.DataFrame, rows: pd.DataFrame, stage: str, feature: str) -> pd.DataFrame:
    """The simulate function's table, checked (one row per input row, with the feature), with the rows' condition
    and seed; a missing status is "failed" where the feature is not finite."""
    if len(table) != len(rows) or feature not in table.columns:
        raise StatsError(f"loop {stage}: the simulate function must return one row per input row with a "
                         f"{feature!r} column")
    table = table.reset_index(drop=True).copy()
    for col in ("condition", "seed"):
        table[col] = rows[col].to_numpy()
    if "status" not in table:
        table["status"] = np.where(np.isfinite(table[feature].astype(float)), "ok", "failed")
    return table

