"""Diagnostics figures of the workflow stages, in actual units (the I/O edge: numerics never draw or save).

Each ``plot_*`` draws into a given matplotlib Axes from plain data; each ``write_*`` saves one stage's figures
into its folder (calib.plots.save: atomic, Agg backend) and returns the paths. ``FIGURES``
names every stage's figures with their captions (calib report reads it).
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..io import write_csv_atomic
from ..plots import pyplot, save

FIGURES: dict[str, list[tuple[str, str]]] = {
    "single_factor": [
        ("main_effects_se.png", "Main effects: mean response at each level of each screened factor (error bars: "
                                "± one standard error of the mean), the other factors at their base values; one response "
                                "scale for all panels."),
    ],
    "steepest": [
        ("steepest_path.png", "Response along the steepest-ascent path (error bars: ± one standard deviation "
                              "where steps are replicated); dashed: the target; shaded: the steps that become "
                              "the CCD's −1, 0, +1; star: the best step."),
    ],
    "ccd": [
        ("ccd_pred_vs_actual.png", "Predicted vs actual response of every design run; the line is predicted = "
                                   "actual."),
        ("ccd_normal_plot.png", "Normal probability plot of the externally studentized residuals; points near "
                                "the line mean normally distributed errors."),
        ("ccd_resid_vs_pred.png", "Externally studentized residuals vs predicted response; red lines: the "
                                  "outlier limits (Bonferroni t, α = 0.05)."),
        ("ccd_resid_vs_run.png", "Externally studentized residuals in run order; a trend would point at drift "
                                 "between runs."),
        ("ccd_contour_actual.png", "Contours of the predicted response over the two factors in actual units "
                                   "(labelled levels); red: the target contour; dots: the design points (numbers: "
                                   "replicates); star: the chosen point. More than two factors: the others at "
                                   "their centre."),
        ("ccd_surface.png", "Response surface of the fitted quadratic model in actual units, with the design "
                            "runs."),
    ],
    "calibrate": [
        ("calibrate.png", "The Gaussian-process surrogate of F_max: with one factor, its mean and band against the "
                          "factor; with two or more, its mean contours over the first two (the others at the chosen "
                          "point) with the consistent set shaded. Green: the target ± tol; dots: the runs, coloured "
                          "by batch; star: the chosen point."),
    ],
    "loop": [
        ("residuals.png", "Residual (measured − simulated) of {feature} against each tested covariate (per "
                          "condition when none was tested); error bars: ± 2 se, measurement and simulation noise "
                          "combined; panel titles: the test and its Holm-adjusted p."),
        ("parity.png", "Simulated vs measured {feature} at every condition: before (the calibrated model) and, when "
                       "an effect was added, after re-calibration (interpolant of the simulated strengths) and the "
                       "confirmation runs; crosses: the nested leave-one-condition-out predictions of the loop and "
                       "of the best data-only baseline (no DEM), each from the other conditions; dashed: simulated "
                       "= measured. Error bars: ± one se of the replicate mean; every point's se is in the "
                       "residual table."),
        ("weights.png", "Akaike weight of every model of the residual (the calibrated model as it is, re-calibration "
                        "alone, each candidate effect, the empirical trend, per-level offsets); green: the chosen "
                        "effect. A weight is relative to the models shown; it says nothing of a model not tried."),
    ],
}

_UNIT_SUFFIX = (("_m_s", "m/s"), ("_mm", "mm"), ("_N", "N"), ("_pct", "%"), ("_s", "s"), ("_deg", "°"))


def unit_of(name: str) -> str:
    """Unit of a column or parameter: from its suffix (``f_max_N`` -> N) or calib's spec (``pb_ten`` -> Pa)."""
    for suf, unit in _UNIT_SUFFIX:
        if name.endswith(suf):
            return unit
    from ..model.spec import FLAT, SCHEMA

    sec = FLAT.get(name)
    if sec is None:
        return ""
    m = re.search(r"\(([^(),]{1,8})\)$", SCHEMA[sec][name][2])
    return m.group(1) if m else ""


def label(name: str) -> str:
    """Axis label with the unit: ``pb_ten (Pa)``; ``f_max_N`` reads ``F_max (N)``."""
    if name == "f_max_N":
        return "F_max (N)"
    u = unit_of(name)
    return f"{name} ({u})" if u else name


def short(v: float) -> str:
    """A tick label of 4 significant digits without exponent below 1e6: 15000, 1.25e7."""
    v = float(v)
    if v != 0 and (abs(v) >= 1e6 or abs(v) < 1e-3):
        m, e = f"{v:.3e}".split("e")
        return f"{float(m):g}e{int(e)}"
    return np.format_float_positional(v, precision=4, unique=True, fractional=False, trim="-")


def plot_main_effect(ax, values: Sequence[float], means: Sequence[float], se: Sequence[float], factor: str,
                     response: str, log_x: bool = False, title: str = "") -> None:
    """Mean ± standard error of the response at each level of one factor."""
    se = [0.0 if s is None or not np.isfinite(s) else s for s in se]
    ax.errorbar(values, means, yerr=se, marker="o", capsize=4, lw=1.5)
    if log_x:
        ax.set_xscale("log")
    from matplotlib.ticker import NullFormatter

    ax.set_xticks(list(values))
    ax.set_xticklabels([short(v) for v in values], fontsize=8)
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(label(factor))
    ax.set_ylabel(label(response))
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)


def write_single_factor(d: Path, res) -> list[Path]:
    """Main-effects plot (mean ± SE per level, one panel per factor) of a screening result."""
    plt = pyplot()
    n = len(res.anovas)
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4 * ncols, 3.3 * nrows), squeeze=False, sharey=True)
    scale = {f.name: f.scale for f in res.factors}
    for ax, a in zip(axes.ravel(), res.anovas):
        se = [lv.sd / math.sqrt(lv.n) if lv.n > 1 and np.isfinite(lv.sd) else float("nan") for lv in a.levels]
        p = "p < 0.0001" if a.p < 1e-4 else f"p = {a.p:.3g}"
        plot_main_effect(ax, [lv.value for lv in a.levels], [lv.mean for lv in a.levels], se, a.factor,
                         res.response, log_x=scale.get(a.factor) == "log", title=f"{a.factor}: F = {a.F:.3g}, {p}")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    return [save(fig, Path(d) / FIGURES["single_factor"][0][0])]


# ------------------------------------------------------------------ steepest ascent
def plot_path(ax, table: pd.DataFrame, target: float, response: str, best_step=None, ccd_steps=None,
              factors: Sequence[str] = ()) -> None:
    """Mean response per step (± sd if replicated), the target line, the CCD steps shaded, the best step."""
    x = table["step"].to_numpy(dtype=float)
    y = table["mean"].to_numpy(dtype=float)
    sd = table["sd"].to_numpy(dtype=float) if "sd" in table else np.full_like(y, np.nan)
    if np.isfinite(sd).any():
        ax.errorbar(x, y, yerr=np.where(np.isfinite(sd), sd, 0.0), marker="o", capsize=4, lw=1.5, label="mean")
    else:
        ax.plot(x, y, marker="o", lw=1.5, label="response")
    ax.axhline(target, color="tab:red", ls="--", lw=1.2, label=f"target {target:.4g}")
    if ccd_steps:
        ax.axvspan(min(ccd_steps) - 0.15, max(ccd_steps) + 0.15, color="tab:green", alpha=0.12, label="CCD region")
    if best_step is not None:
        yb = table.loc[table["step"] == best_step, "mean"]
        if len(yb):
            ax.plot([best_step], [float(yb.iloc[0])], marker="*", color="tab:red", ms=15, ls="none",
                    label=f"best step {best_step}")
    ticks = []
    for _, r in table.iterrows():
        vals = [short(r[f]) for f in factors[:3] if f in table.columns]
        ticks.append("\n".join([f"{int(r['step'])}", *vals]))
    ax.set_xticks(x)
    ax.set_xticklabels(ticks, fontsize=8)
    names = [label(f) for f in factors[:3] if f in table.columns]
    ax.set_xlabel("step" + (" / " + ", ".join(names) if names else ""))
    ax.set_ylabel(label(response))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def write_steepest(d: Path, res) -> list[Path]:
    """Response along the steepest-ascent path of a steepest result."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.3))
    names = [c for c in res.ccd_levels]
    plot_path(ax, res.table, res.target, res.response, res.best_step, res.ccd_steps, names)
    fig.tight_layout()
    return [save(fig, Path(d) / FIGURES["steepest"][0][0])]


# ------------------------------------------------------------------ CCD
def ccd_diagnostics(model, run_order: Sequence | None = None) -> pd.DataFrame:
    """Per run: actual, predicted, residual, leverage, internally/externally studentized residual, Cook's D.

    ``run_order`` labels the runs (default 1..n). Columns ``limit`` hold the outlier limit of the externally
    studentized residuals, ``t(1 - 0.05/(2n), n - p - 1)`` (Bonferroni)."""
    from scipy import stats
    from statsmodels.stats.outliers_influence import OLSInfluence

    n = len(model.y)
    pred = model.predict(model.X)
    with np.errstate(all="ignore"):
        infl = OLSInfluence(model.fit)
        ext = np.asarray(infl.resid_studentized_external, dtype=float)
        internal = np.asarray(infl.resid_studentized_internal, dtype=float)
        cooks = np.asarray(infl.cooks_distance[0], dtype=float)
    df_ext = model.df_resid - 1
    limit = float(stats.t.ppf(1 - 0.05 / (2 * n), df_ext)) if df_ext > 0 else float("nan")
    run = list(run_order) if run_order is not None and len(run_order) == n else list(range(1, n + 1))
    out = pd.DataFrame({"run": run})
    for j, c in enumerate(model.factor_cols):
        out[c] = model.X[:, j]
    out["actual"] = model.y
    out["predicted"] = pred
    out["residual"] = model.y - pred
    out["leverage"] = model.leverage
    out["studentized_internal"] = internal
    out["studentized_external"] = ext
    out["cooks_distance"] = cooks
    out["limit"] = limit
    return out


def plot_pred_vs_actual(ax, actual, predicted, response: str) -> None:
    a, p = np.asarray(actual, float), np.asarray(predicted, float)
    lo, hi = float(np.nanmin([a.min(), p.min()])), float(np.nanmax([a.max(), p.max()]))
    pad = 0.05 * (hi - lo or 1.0)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], color="0.4", lw=1)
    ax.scatter(a, p, s=30, c="tab:blue", edgecolor="k", zorder=3)
    ax.set_xlabel(f"actual {label(response)}")
    ax.set_ylabel(f"predicted {label(response)}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def plot_normal_probability(ax, resid) -> None:
    """Sorted residuals against normal quantiles (Blom positions), y axis labelled in % probability."""
    from scipy import stats

    r = np.sort(np.asarray(resid, float)[np.isfinite(resid)])
    n = len(r)
    z = stats.norm.ppf((np.arange(1, n + 1) - 0.375) / (n + 0.25))
    ax.scatter(r, z, s=30, c="tab:blue", edgecolor="k", zorder=3)
    lim = max(3.0, float(np.abs(r).max()) if n else 3.0)
    ax.plot([-lim, lim], [-lim, lim], color="tab:red", lw=1)
    pct = np.array([1, 5, 10, 20, 30, 50, 70, 80, 90, 95, 99])
    ax.set_yticks(stats.norm.ppf(pct / 100))
    ax.set_yticklabels([str(p) for p in pct])
    ax.set_ylim(stats.norm.ppf(0.005), stats.norm.ppf(0.995))
    ax.set_xlabel("externally studentized residual")
    ax.set_ylabel("normal % probability")
    ax.grid(alpha=0.3)


def plot_residuals(ax, x, resid, xlabel: str, limit: float | None = None, line: bool = False) -> None:
    """Residuals against ``x`` with the zero line and ± ``limit``."""
    ax.axhline(0, color="0.4", lw=1)
    if limit is not None and np.isfinite(limit):
        for s in (-1, 1):
            ax.axhline(s * limit, color="tab:red", lw=1.2)
        r = np.asarray(resid, float)
        m = max(limit, float(np.nanmax(np.abs(r))) if np.isfinite(r).any() else limit)
        ax.set_ylim(-1.12 * m, 1.12 * m)
    ax.plot(x, resid, marker="o", ls="-" if line else "none", color="tab:blue", mec="k", lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("externally studentized residual")
    ax.grid(alpha=0.3)


def _axes_grid(model, factors, n: int = 81):
    """Axis coordinates (actual units if ``factors``) of a grid over the first two factors (the others at coded
    0) and the prediction on it."""
    from ..design.factors import coded_to_actual

    a = np.max(np.abs(model.X[:, :2]), axis=0)
    a = np.where(a > 0, a, 1.0)
    cx, cy = np.linspace(-a[0], a[0], n), np.linspace(-a[1], a[1], n)
    XX, YY = np.meshgrid(cx, cy)
    pts = np.zeros((XX.size, model.k))
    pts[:, 0], pts[:, 1] = XX.ravel(), YY.ravel()
    Z = model.predict(pts).reshape(XX.shape)
    if factors:
        ax_x = np.asarray(coded_to_actual(cx, factors[0]))
        ax_y = np.asarray(coded_to_actual(cy, factors[1]))
    else:
        ax_x, ax_y = cx, cy
    return ax_x, ax_y, Z


def _to_axis(coded, factor):
    from ..design.factors import coded_to_actual

    return np.asarray(coded_to_actual(coded, factor)) if factor is not None else np.asarray(coded)


def _axis_label(model, factors, j: int) -> str:
    if factors:
        return f"{model.letters[j]}: {label(factors[j].name)}"
    return f"{model.letters[j]}: {model.factor_cols[j]} (coded)"


def plot_contour(ax, model, factors=None, target: float | None = None, chosen: Sequence[float] | None = None,
                 n_levels: int = 9) -> None:
    """Predicted response over the first two factors (actual units if ``factors``), labelled contour levels,
    the target contour, the design points with their replicate counts and the chosen (coded) point."""
    gx, gy, Z = _axes_grid(model, factors)
    cf = ax.contourf(gx, gy, Z, levels=20, cmap="viridis", alpha=0.85)
    ax.figure.colorbar(cf, ax=ax, label=f"predicted {label(model.response)}")
    cs = ax.contour(gx, gy, Z, levels=n_levels, colors="k", linewidths=0.6)
    ax.clabel(cs, fmt=lambda v: f"{v:.4g}", fontsize=8)
    if target is not None and float(Z.min()) <= target <= float(Z.max()):
        ct = ax.contour(gx, gy, Z, levels=[target], colors="red", linewidths=2.2)
        ax.clabel(ct, fmt=lambda v: f"target {v:.4g}", fontsize=9)
    f0, f1 = (factors[0], factors[1]) if factors else (None, None)
    pts = pd.DataFrame(np.round(model.X[:, :2], 6)).value_counts().reset_index()
    px, py = _to_axis(pts[0].to_numpy(), f0), _to_axis(pts[1].to_numpy(), f1)
    ax.scatter(px, py, s=36, c="white", edgecolor="k", zorder=4, label="design points", clip_on=False)
    for x, y, c in zip(px, py, pts["count"]):
        if c > 1:
            ax.annotate(str(int(c)), (x, y), textcoords="offset points", xytext=(6, 5), fontsize=9,
                        fontweight="bold", bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none"})
    if chosen is not None:
        ax.plot(_to_axis(chosen[0], f0), _to_axis(chosen[1], f1), marker="*", color="red", ms=16, ls="none",
                mec="k", zorder=5, label="chosen point", clip_on=False)
    if f0 is not None and f0.scale == "log":
        ax.set_xscale("log")
    if f1 is not None and f1.scale == "log":
        ax.set_yscale("log")
    ax.set_xlabel(_axis_label(model, factors, 0))
    ax.set_ylabel(_axis_label(model, factors, 1))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8, frameon=False)


def plot_surface(ax, model, factors=None) -> None:
    """3-D surface of the prediction over the first two factors (``ax`` a 3-D Axes), design runs as dots."""
    gx, gy, Z = _axes_grid(model, factors, n=41)
    GX, GY = np.meshgrid(gx, gy)
    ax.plot_surface(GX, GY, Z, cmap="viridis", alpha=0.8, linewidth=0, antialiased=True)
    f0, f1 = (factors[0], factors[1]) if factors else (None, None)
    ax.scatter(_to_axis(model.X[:, 0], f0), _to_axis(model.X[:, 1], f1), model.y, c="red", s=25,
               depthshade=False)
    ax.set_xlabel(_axis_label(model, factors, 0), fontsize=8)
    ax.set_ylabel(_axis_label(model, factors, 1), fontsize=8)
    ax.set_zlabel(label(model.response), fontsize=8)
    ax.tick_params(labelsize=7)
    ax.view_init(elev=25, azim=-130)


def write_ccd(d: Path, model, opt=None, table: pd.DataFrame | None = None, factors=None) -> list[Path]:
    """The CCD's diagnostics (ccd_diagnostics.csv) and figures; ``factors`` (aligned with the coded columns)
    give actual units, else they are inferred from ``table``'s actual-value columns (coded axes if none)."""
    d = Path(d)
    run_order = None
    if table is not None and model.response in table.columns:
        used = table[pd.to_numeric(table[model.response], errors="coerce").notna()]
        if "run" in used.columns and len(used) == model.n_runs:
            run_order = used["run"].tolist()
        if factors is None:
            from ..stats import infer_factors

            factors = infer_factors(table, list(model.factor_cols), model.response)
    factors = list(factors) if factors else None
    diag = ccd_diagnostics(model, run_order)
    table_out = diag.drop(columns=["limit"])
    if factors:
        from ..design.factors import coded_to_actual

        for j, f in enumerate(factors):
            table_out.insert(1 + model.k + j, f.name, coded_to_actual(model.X[:, j], f))
    write_csv_atomic(table_out, d / "ccd_diagnostics.csv")
    plt = pyplot()
    names = [f for f, _ in FIGURES["ccd"]]
    paths = []
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    plot_pred_vs_actual(ax, diag["actual"], diag["predicted"], model.response)
    paths.append(save(fig, d / names[0]))
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    plot_normal_probability(ax, diag["studentized_external"])
    paths.append(save(fig, d / names[1]))
    limit = float(diag["limit"].iloc[0]) if len(diag) else None
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    plot_residuals(ax, diag["predicted"], diag["studentized_external"], f"predicted {label(model.response)}",
                   limit)
    paths.append(save(fig, d / names[2]))
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    order = diag.sort_values("run")
    plot_residuals(ax, order["run"], order["studentized_external"], "run order", limit, line=True)
    paths.append(save(fig, d / names[3]))
    if model.k >= 2:
        target = chosen = None
        if opt is not None:
            target = float(opt.target)
            chosen = list(opt.coded.values())[:2]
        fig, ax = plt.subplots(figsize=(6.2, 4.8))
        plot_contour(ax, model, factors, target, chosen)
        paths.append(save(fig, d / names[4]))
        fig = plt.figure(figsize=(6.2, 4.8))
        plot_surface(fig.add_subplot(projection="3d"), model, factors)
        paths.append(save(fig, d / names[5]))
    return paths
