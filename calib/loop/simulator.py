"""The loop's engine simulator: calib.run.rows.EngineSimulator plus the curve features of every run."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pandas as pd

from ..run.execution import Execution
from ..run.rows import EngineSimulator, Simulate
from .measured import FEATURES, curve_features


def engine_simulator(camp, out: Path, execution: Execution) -> Simulate:
    """simulate(rows, stage) on the engine: calib.run.rows.EngineSimulator (content-addressed, cached), plus the
    curve features of each run's force series (calib.model.simulate.force_table)."""
    engine = EngineSimulator(camp, Path(out), execution)

    def simulate(rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        table = engine(rows, stage)
        feats = [_features(r) for _, r in table.iterrows()]
        for k in (*FEATURES[1:], "has_peak"):
            table[k] = [f[k] for f in feats]
        return table

    return simulate


def _features(run: pd.Series) -> dict[str, Any]:
    """The curve features of one run's force series (NaN, and has_peak None, for a failed run)."""
    from ..model.simulate import force_table

    row: dict[str, Any] = {k: math.nan for k in FEATURES[1:]}
    row["has_peak"] = None
    if run["status"] != "failed" and isinstance(run["run_dir"], str):
        rd = Path(run["run_dir"])
        ft = force_table(rd, json.loads((rd / "params.json").read_text()))
        cf = curve_features(ft["displacement_mm"], ft["force_N"], where=str(rd), require_peak=False)
        row.update({k: getattr(cf, k) for k in FEATURES[1:]})
        row["has_peak"] = cf.has_peak
    return row
