"""Packings on demand: replicate seeds added per condition, in batches, until se_sim <= power_ratio x se_meas,
the packing budget is spent or max_packings is reached (the rule and the report are calib.loop.power's)."""
from __future__ import annotations

import logging
from typing import Sequence

import numpy as np
import pandas as pd

from ..errors import SpecError
from . import power as _power, residuals as _residuals
from .config import LoopConfig
from .measured import Measured
from .power import Packings
from .runner import Runner

log = logging.getLogger(__name__)


def add_packings(run: Runner, table: pd.DataFrame, meas: Measured, cfg: LoopConfig, labels: Sequence[str],
                 seeds: Sequence[int]) -> tuple[pd.DataFrame, Packings]:
    """``table`` with the packings added (one simulate call per batch, every condition that needs more in it) and
    the report of what was added and why it stopped."""
    if cfg.max_packings < len(seeds):
        raise SpecError(f"[loop].max_packings = {cfg.max_packings} is below the {len(seeds)} seeds; give at least "
                        f"{len(seeds)}")
    ybar, _, n = meas.values(cfg.feature)
    used = [set(table.loc[table["condition"] == c, "seed"].astype(int)) for c in labels]
    attempted = np.array([len(u) for u in used])
    se_m, se_s0, m0 = _standard_errors(table, meas, cfg.feature, ybar, n)
    se_s, m = se_s0, m0
    runs = batches = 0
    while True:
        left = None if cfg.packing_budget is None else cfg.packing_budget - runs
        k = _power.next_batch(se_m, se_s, m, attempted, cfg.power_ratio, cfg.max_packings, left)
        if not k.any():
            break
        batches += 1
        new = {i: _new_seeds(seeds, used[i], int(k[i])) for i in range(len(labels)) if k[i]}
        log.info("packings batch %d: %d run(s) at %d condition(s)", batches, int(k.sum()), len(new))
        table = pd.concat([table, run("packings", [({}, {})], new, name=f"packings/{batches}")], ignore_index=True)
        attempted += k
        runs += int(k.sum())
        se_m, se_s, m = _standard_errors(table, meas, cfg.feature, ybar, n)
    return table, _power.packings_report(labels, n, se_m, se_s0, m0, se_s, m, cfg.power_ratio, cfg.max_packings,
                                         cfg.packing_budget, runs, batches, attempted)


def _standard_errors(table: pd.DataFrame, meas: Measured, feature: str, ybar, n):
    """(se_meas, se_sim, packings) per condition of the runs in ``table``."""
    res = _residuals.residuals(feature, meas, table)
    se = _power.standard_errors(ybar, n, res.simulated, res.simulated_n, res.noise.cv_m, res.noise.cv_s)
    return (*se, res.simulated_n)


def _new_seeds(seeds: Sequence[int], used: set[int], k: int) -> list[int]:
    """The next k replicate seeds (calib.model.seeds.replicate_seed) not yet used at a condition; ``used`` is updated."""
    from ..model.seeds import replicate_seed

    out: list[int]
    out, j = [], 0
    while len(out) < k:
        s = replicate_seed(seeds, j)
        if s not in used:
            used.add(s)
            out.append(s)
        j += 1
    return out
