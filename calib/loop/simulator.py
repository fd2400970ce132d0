"""The loop's simulate function: ``Simulate = f(rows, stage) -> table``, and the engine's."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from ..run.execution import Execution
from .measured import FEATURES, curve_features

Simulate = Callable[[pd.DataFrame, str], pd.DataFrame]


def engine_simulator(camp, out: Path, execution: Execution) -> Simulate:
    """simulate(rows, stage) on the engine: calib.run.rows.simulate_rows (content-addressed, cached), plus the
    curve features of each run's force series (calib.model.simulate.force_table)."""
    from ..model.simulate import force_table
    from ..run.rows import simulate_rows

    def simulate(rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        table = simulate_rows(camp, rows, stage, Path(out), {}, execution)
        feats = []
        for _, r in table.iterrows():
            row: dict[str, Any] = {k: math.nan for k in FEATURES[1:]}
            row["has_peak"] = None
            if r["status"] != "failed" and isinstance(r["run_dir"], str):
                rd = Path(r["run_dir"])
                meta = json.loads((rd / "params.json").read_text())
                ft = force_table(rd, meta)
                cf = curve_features(ft["displacement_mm"], ft["force_N"], where=str(rd), require_peak=False)
                row.update({k: getattr(cf, k) for k in FEATURES[1:]})
                row["has_peak"] = cf.has_peak
            feats.append(row)
        for k in (*FEATURES[1:], "has_peak"):
            table[k] = [f[k] for f in feats]
        return table

    return simulate

