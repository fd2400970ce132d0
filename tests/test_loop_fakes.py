"""Synthetic physics and synthetic measurements for the loop's unit tests (no engine).

fake F_max = 0.3 N x (pb_ten_eff / 3e4) x (D / 6)^2 x rind factor x sqrt(axial strength mul) x (1 + 3 % seed noise
+ path noise), with pb_ten_eff = pb_ten x the strength multiplier of calib.effects (moisture, rate), the rind factor
1 + f_shell (rind_strength_mul - 1) with f_shell the area fraction of the shell, and a seed noise that depends on
(seed, diameter) only -- like a packing, it does not change with moisture or effect strength -- and a path noise
(0 unless asked for) drawn afresh for every (seed, diameter, strength multiplier): a cut that breaks along another
path when the bonds change, which pairing does not cancel.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from calib import effects
from calib.loop.measured import write_specimens
from calib.model import seeds


def fake_f_max(p: Mapping[str, Any], seed: int, noise: float = 0.03, path: float = 0.0) -> float:
    a = effects.combine(p)
    D = float(p["diameter_mm"])
    R = D / 2
    opts = a.bond_options
    shell = 1.0
    if "shell_r" in opts:
        rin = min(opts["shell_r"] * 1e3, R)
        shell = 1 + (1 - (rin / R) ** 2) * (opts["shell_smul"] - 1)
    ax = float(opts.get("axial_smul", 1.0)) ** 0.5
    eps = seeds.rng(int(seed), f"fake-packing:{D:.6g}").standard_normal()
    walk = seeds.rng(int(seed), f"fake-path:{D:.6g}:{a.smul:.9g}:{shell:.9g}:{ax:.9g}").standard_normal() \
        if path else 0.0
    return 0.3 * (p["pb_ten"] * a.smul / 3e4) * (D / 6) ** 2 * shell * ax * (1 + noise * eps + path * walk)


def fake_simulator(model: Mapping[str, Any], noise: float = 0.03, calls: list | None = None,
                   fail: Callable[[Mapping[str, Any]], bool] | None = None, seen: list | None = None,
                   path: float = 0.0):
    """simulate(rows, stage) for run_loop: the fake F_max of each row (model values + the row's keys); ``calls``
    gets (stage, number of rows) per call, ``seen`` (stage, the rows)."""

    def simulate(rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        out = []
        for _, r in rows.iterrows():
            p = {**model, **{k: r[k] for k in rows.columns if k in model}}
            bad = fail is not None and fail(p)
            out.append({"f_max_N": np.nan if bad else fake_f_max(p, int(r["seed"]), noise, path),
                        "status": "failed" if bad else "ok"})
        if calls is not None:
            calls.append((stage, len(rows)))
        if seen is not None:
            seen.append((stage, rows.copy()))
        return pd.concat([rows.reset_index(drop=True), pd.DataFrame(out)], axis=1)

    return simulate


def triangle(f_max: float, x_peak: float = 1.0, n: int = 41) -> pd.DataFrame:
    """A force-displacement curve rising linearly to f_max at x_peak, then falling to 0 at 1.5 x_peak."""
    x1 = np.linspace(0, x_peak, n)
    x2 = np.linspace(x_peak, 1.5 * x_peak, n // 2)[1:]
    x = np.concatenate([x1, x2])
    f = np.concatenate([f_max * x1 / x_peak, f_max * (1 - (x2 - x_peak) / (0.5 * x_peak))])
    return pd.DataFrame({"displacement_mm": x, "force_N": f})


def make_specimens(folder: Path, conditions: Sequence[Mapping[str, Any]], truth: Callable[[Mapping[str, Any]], float],
                   n: int = 4, cv: float = 0.05, seed: int = 11) -> Path:
    """A testing-machine folder: n specimens per condition, F_max = truth(condition) x lognormal(cv) scatter."""
    g = seeds.rng(seed, "loop-test-scatter")
    rows, curves = [], {}
    for ci, cond in enumerate(conditions):
        f = truth(cond)
        for j in range(n):
            sid = f"c{ci}s{j}"
            rows.append({"specimen": sid, **cond})
            curves[sid] = triangle(f * float(np.exp(cv * g.standard_normal())))
    return write_specimens(folder, pd.DataFrame(rows), curves)


def make_lab_specimens(folder: Path, conditions: Sequence[Mapping[str, Any]],
                       truth: Callable[[Mapping[str, Any]], Mapping[str, Any]], n: int = 3, noise: float = 0.1,
                       curve_cv: float = 0.03, first_packing: int = 100_000, seed: int = 11) -> Path:
    """A testing-machine folder made the way a lab makes data: every specimen is its own packing, F_max =
    fake_f_max(truth(condition), a packing seed of its own, noise) x a lognormal curve scatter curve_cv; the
    packing seeds (first_packing + k) are none the loop simulates with."""
    g = seeds.rng(seed, "loop-test-curve")
    rows, curves = [], {}
    for ci, cond in enumerate(conditions):
        p = truth(cond)
        for j in range(n):
            sid = f"c{ci}s{j}"
            rows.append({"specimen": sid, **cond})
            f = fake_f_max(p, first_packing + n * ci + j, noise)
            curves[sid] = triangle(f * float(np.exp(curve_cv * g.standard_normal())))
    return write_specimens(folder, pd.DataFrame(rows), curves)
