"""Residuals of the calibrated model at every measured condition, and tests of their structure.

Covariates map to spec keys (``CovariateMap``) by default: diameter_mm -> diameter_mm, moisture_pct -> moisture_pct,
blade_speed_mm_min -> loading_rate_mm_min (the measured loading rate, which the rate effect uses), and a measured
rind_thickness_mm -> rind_thickness_mm (the rind effect's shell, which its candidate then leaves to the data);
blade_speed_mm_min -> speed_m_s (x 1/60000) only when the user asks, because the DEM blade speed is not the test
speed (it is raised to keep runs short, within the quasi-static range). A covariate that varies below its resolution
(calib.loop.measured) is simulated at its mean over the conditions and is not tested.

Per condition i and feature: residual r_i = ybar_i - sbar_i (measured mean minus the mean of the simulation
replicates, one per seed). The yardstick is its noise variance

    v_i = cv_m^2 ybar_i^2 / n_i + cv_s^2 sbar_i^2 / m_i

with cv_m^2 the specimen-to-specimen and cv_s^2 the seed-to-seed variance, each pooled over conditions on the
relative scale (df_m = sum(n_i - 1), df_s = sum(m_i - 1)); its degrees of freedom by Satterthwaite,
nu = (sum v_i)^2 / ((sum vm_i)^2 / df_m + (sum vs_i)^2 / df_s).

Structure tests, per covariate: OLS of r on [1, x] (numeric) or on [1, level dummies] (categorical: a one-way ANOVA
of the condition residuals); beta = X^+ r, Cov(beta) = X^+ V X^+' with V = diag(v); Wald F = b' C^-1 b / q on
(q, nu) degrees of freedom for the q non-intercept coefficients. Without any noise estimate the test falls back to
the OLS residual scatter (statsmodels F, df = L - p). p-values are Holm-corrected over the covariates of a feature
(statsmodels ``multipletests``). The yardstick test: Cochran's Q = sum w_i (r_i - rbar_w)^2, w = 1/v, as
F = Q/(L-1) on (L-1, nu): is the spread of the residuals larger than replicate noise + measurement error?
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError, SpecError
from .measured import LABELS, Measured

DEFAULT_MAP = {"diameter_mm": ("diameter_mm", 1.0), "moisture_pct": ("moisture_pct", 1.0),
               "blade_speed_mm_min": ("loading_rate_mm_min", 1.0), "rind_thickness_mm": ("rind_thickness_mm", 1.0)}
KNOWN_FACTORS = {("blade_speed_mm_min", "speed_m_s"): 1.0 / 60000.0}


@dataclass(frozen=True)
class CovariateMap:
    """covariate -> (spec key, factor): the spec value is factor x the covariate value."""

    mapping: Mapping[str, tuple[str, float]] = field(default_factory=lambda: dict(DEFAULT_MAP))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, where: str = "[loop.covariates]") -> "CovariateMap":
        """``{covariate = "spec_key"}`` or ``{covariate = {key = "spec_key", factor = 1e-3}}``, added to the
        defaults; ``covariate = ""`` removes a default mapping."""
        from ..model.spec import FLAT

        out = dict(DEFAULT_MAP)
        for cov, val in (data or {}).items():
            if val == "":
                out.pop(cov, None)
                continue
            if isinstance(val, str):
                key, factor = val, KNOWN_FACTORS.get((cov, val), 1.0)
            elif isinstance(val, Mapping) and isinstance(val.get("key"), str):
                key = val["key"]
                factor = val.get("factor", KNOWN_FACTORS.get((cov, key), 1.0))
                if isinstance(factor, bool) or not isinstance(factor, (int, float)) or factor == 0:
                    raise SpecError(f"{where}.{cov}: factor must be a non-zero number")
            else:
                raise SpecError(f"{where}.{cov} must be a spec key (string) or {{key = ..., factor = ...}}")
            if key not in FLAT:
                raise SpecError(f"{where}.{cov}: {key!r} is not a spec key")
            out[cov] = (key, float(factor))
        return cls(out)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        return {c: {"key": k, "factor": f} for c, (k, f) in self.mapping.items()}


def condition_values(measured: Measured, cmap: CovariateMap,
                     validate: Callable[[Mapping[str, Any]], Any] | None = None,
                     model: Mapping[str, Any] | None = None) -> tuple[list[dict[str, float]], list[str]]:
    """Spec values of every measured condition, and statements about what the model cannot represent.

    ``validate(values)`` (e.g. RunSpec.with_values) is called per condition; a SpecError becomes an InputError
    naming the condition.
    """
    c = measured.conditions
    statements: list[str] = []
    mapped = [k for k in measured.covariates if k in cmap.mapping]
    for k in measured.covariates:
        levels = c[k].nunique()
        if k in cmap.mapping:
            if measured.kinds[k] != "numeric":
                raise InputError(f"{measured.source}: covariate {k!r} maps to spec key {cmap.mapping[k][0]!r} but "
                                 f"has non-numeric values ({', '.join(map(str, c[k].unique()[:3]))})")
        elif k in measured.unresolved:
            continue
        elif levels > 1:
            statements.append(f"covariate {k!r} varies between conditions ({levels} values) but has no spec mapping: "
                              f"the model simulates those conditions alike, so a structure along {k!r} can be "
                              f"tested but not represented (map it in [loop.covariates] if a spec key stands for it)")
        elif k == "blade_speed_mm_min" and model is not None:
            statements.append(f"blade_speed_mm_min = {c[k].iloc[0]} mm/min (test) is not mapped: the DEM blade "
                              f"speed stays speed_m_s = {model.get('speed_m_s')} m/s (DEM speed is not test speed)")
    if cmap.mapping.get("blade_speed_mm_min", ("",))[0] == "loading_rate_mm_min" and "blade_speed_mm_min" in mapped \
            and model is not None:
        speeds = ", ".join(f"{v:g}" for v in sorted(set(c["blade_speed_mm_min"].astype(float))))
        statements.append(f"blade_speed_mm_min ({speeds} mm/min, the test) is the loading rate loading_rate_mm_min "
                          f"of the rate effect; the DEM blade speed stays speed_m_s = {model.get('speed_m_s')} m/s "
                          f"(DEM speed is not test speed)")
    keys = [cmap.mapping[k][0] for k in mapped]
    if len(set(keys)) != len(keys):
        raise SpecError(f"[loop.covariates]: two covariates map to the same spec key ({', '.join(keys)})")
    common = {k: measured.unresolved[k]["mean"] for k in mapped if k in measured.unresolved}
    out = []
    for _, row in c.iterrows():
        vals = {cmap.mapping[k][0]: float(common.get(k, row[k])) * cmap.mapping[k][1] for k in mapped}
        if validate is not None:
            try:
                validate(vals)
            except SpecError as exc:
                raise InputError(f"{measured.source}: condition {row['condition']!r} cannot be simulated: {exc}") \
                    from None
        out.append(vals)
    if "blade_speed_mm_min" in mapped and cmap.mapping["blade_speed_mm_min"][0] == "speed_m_s":
        statements.append("blade_speed_mm_min is mapped to the DEM blade speed speed_m_s: the DEM runs at the test "
                          "speed (slow and costly; DEM speed is normally raised within the quasi-static range)")
    return out, statements


@dataclass(frozen=True)
class NoiseModel:
    """Per-condition noise of the residual: measurement (vm) and simulation-replicate (vs) variances."""

    vm: np.ndarray
    vs: np.ndarray
    df_m: float
    df_s: float
    cv_m: float
    cv_s: float

    @property
    def v(self) -> np.ndarray:
        return self.vm + self.vs

    @property
    def known(self) -> bool:
        return bool(np.all(self.v > 0) and math.isfinite(self.df))

    @property
    def df(self) -> float:
        """Satterthwaite degrees of freedom of the total variance."""
        sm, ss = float(np.nansum(self.vm)), float(np.nansum(self.vs))
        den = 0.0
        for part, df in ((sm, self.df_m), (ss, self.df_s)):
            if part > 0:
                den += part ** 2 / df if df > 0 else math.inf
        return (sm + ss) ** 2 / den if 0 < den < math.inf else math.nan

    def to_dict(self) -> dict[str, Any]:
        return {"cv_measured": self.cv_m, "df_measured": self.df_m, "cv_simulated": self.cv_s,
                "df_simulated": self.df_s, "df": self.df}


def pooled_cv(mean: np.ndarray, sd: np.ndarray, n: np.ndarray) -> tuple[float, float]:
    """sqrt(sum (n_i - 1)(sd_i/mean_i)^2 / sum (n_i - 1)) over conditions with n_i >= 2; (cv, df)."""
    ok = np.isfinite(sd) & np.isfinite(n) & (n >= 2) & np.isfinite(mean) & (mean != 0)
    df = float(np.sum(n[ok] - 1))
    if df <= 0:
        return math.nan, 0.0
    return float(np.sqrt(np.sum((n[ok] - 1) * (sd[ok] / mean[ok]) ** 2) / df)), df


def noise_model(ym: np.ndarray, ysd: np.ndarray, yn: np.ndarray, sm: np.ndarray, ssd: np.ndarray,
                sn: np.ndarray) -> NoiseModel:
    """The yardstick: pooled relative scatter of the specimens and of the seeds, as standard errors squared."""
    cv_m, df_m = pooled_cv(ym, ysd, yn)
    cv_s, df_s = pooled_cv(sm, ssd, sn)
    with np.errstate(invalid="ignore", divide="ignore"):
        vm = np.where(np.isfinite(yn) & (yn >= 1), (cv_m * ym) ** 2 / yn, 0.0) if math.isfinite(cv_m) \
            else np.zeros(len(ym))
        vs = (cv_s * sm) ** 2 / sn if math.isfinite(cv_s) else np.zeros(len(sm))
    return NoiseModel(np.nan_to_num(vm), np.nan_to_num(vs), df_m, df_s, cv_m, cv_s)


@dataclass(frozen=True)
class Residuals:
    """One feature's residuals at every condition, with their noise."""

    feature: str
    conditions: tuple[str, ...]
    covariates: pd.DataFrame
    measured: np.ndarray
    measured_sd: np.ndarray
    measured_n: np.ndarray
    simulated: np.ndarray
    simulated_sd: np.ndarray
    simulated_n: np.ndarray
    noise: NoiseModel

    @property
    def r(self) -> np.ndarray:
        return self.measured - self.simulated

    @property
    def relative_error(self) -> np.ndarray:
        return (self.simulated - self.measured) / self.measured

    def to_frame(self) -> pd.DataFrame:
        df = pd.DataFrame({"feature": self.feature, "condition": list(self.conditions)})
        for k in self.covariates.columns:
            df[k] = self.covariates[k].to_numpy()
        df = df.assign(measured_mean=self.measured, measured_sd=self.measured_sd, measured_n=self.measured_n,
                       simulated_mean=self.simulated, simulated_sd=self.simulated_sd, simulated_n=self.simulated_n,
                       residual=self.r, relative_error=self.relative_error, se_measured=np.sqrt(self.noise.vm),
                       se_simulated=np.sqrt(self.noise.vs), se=np.sqrt(self.noise.v))
        return df

    def plot(self, ax, covariate: str | None = None):
        """Residual +- 2 se against one covariate (categorical covariates as categories), or per condition."""
        x = self.covariates[covariate] if covariate else pd.Series(list(self.conditions))
        numeric = pd.to_numeric(x, errors="coerce").notna().all()
        xs = x.astype(float).to_numpy() if numeric else np.arange(len(x))
        ax.errorbar(xs, self.r, yerr=2 * np.sqrt(self.noise.v), fmt="o", capsize=3)
        ax.axhline(0, c="k", lw=0.8, ls="--")
        if not numeric:
            ax.set_xticks(xs, list(x))
        ax.set_xlabel(covariate or "condition")
        ax.set_ylabel(f"residual {LABELS.get(self.feature, self.feature)}")
        return ax


def sim_stats(table: pd.DataFrame, feature: str, conditions: Sequence[str]) -> tuple[np.ndarray, ...]:
    """(mean, sd, m) of one feature over the successful replicates of each condition."""
    ok = table[table["status"] != "failed"] if "status" in table else table
    g = ok.groupby("condition")[feature]
    agg = g.agg(["mean", "std", "count"]).reindex(list(conditions))
    return (agg["mean"].to_numpy(float), agg["std"].to_numpy(float), agg["count"].fillna(0).to_numpy(float))


def residuals(feature: str, measured: Measured, sim: pd.DataFrame) -> Residuals:
    """Residuals of one feature: measured condition means minus the mean of the simulated replicates."""
    conds = tuple(measured.conditions["condition"])
    ym, ysd, yn = measured.values(feature)
    sm, ssd, sn = sim_stats(sim, feature, conds)
    return Residuals(feature, conds, measured.conditions[list(measured.covariates)].reset_index(drop=True), ym, ysd,
                     yn, sm, ssd, sn, noise_model(ym, ysd, yn, sm, ssd, sn))


@dataclass(frozen=True)
class CovariateTest:
    feature: str
    covariate: str
    kind: str
    method: str
    levels: int
    statistic: float = math.nan
    df1: float = math.nan
    df2: float = math.nan
    p_value: float = math.nan
    p_holm: float = math.nan
    significant: bool = False
    slope: float = math.nan
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


def wald_test(r: np.ndarray, X: np.ndarray, v: np.ndarray, df: float) -> tuple[float, float, float, np.ndarray]:
    """OLS of r on X (statsmodels); Wald F of the non-intercept coefficients with Cov = X^+ diag(v) X^+'.

    Returns (F, q, p, beta)."""
    import statsmodels.api as sm
    from scipy import stats

    beta = sm.OLS(r, X).fit().params
    A = np.linalg.pinv(X)
    cov = A @ np.diag(v) @ A.T
    b, C = beta[1:], cov[1:, 1:]
    q = len(b)
    W = float(b @ np.linalg.solve(C, b))
    F = W / q
    return F, q, float(stats.f.sf(F, q, df)) if math.isfinite(df) else float(stats.chi2.sf(W, q)), beta


def design_matrix(x: np.ndarray, kind: str) -> np.ndarray:
    """[1, x] for a numeric covariate, [1, level dummies] (first level the reference) for a categorical one."""
    if kind == "numeric":
        return np.column_stack([np.ones(len(x)), x.astype(float)])
    labs = sorted(set(x.tolist()), key=str)
    return np.column_stack([np.ones(len(x))] + [(x == lab).astype(float) for lab in labs[1:]])


def covariate_test(res: Residuals, covariate: str, kind: str) -> CovariateTest:
    """One covariate: OLS slope (numeric) or one-way ANOVA (categorical) of the condition residuals."""
    import statsmodels.api as sm

    r = res.r
    keep = np.isfinite(r)
    x = res.covariates[covariate].to_numpy()[keep]
    r = r[keep]
    v = res.noise.v[keep]
    levels = len(set(x.tolist()))
    method = "OLS slope" if kind == "numeric" else "one-way ANOVA"
    base: dict[str, Any] = dict(feature=res.feature, covariate=covariate, kind=kind, method=method, levels=levels)
    if levels < 2:
        return CovariateTest(**base, note=f"one value ({x[0] if len(x) else 'none'}): not tested")
    X = design_matrix(x, kind)
    p_cols = X.shape[1]
    if res.noise.known and np.all(v > 0):
        F, q, p, beta = wald_test(r, X, v, res.noise.df)
        note = "" if res.noise.vm.any() else "measurement standard error unknown: the yardstick is the simulation " \
                                              "replicate noise only (overstates significance)"
        return CovariateTest(**base, statistic=F, df1=q, df2=res.noise.df, p_value=p,
                             slope=float(beta[1]) if kind == "numeric" else math.nan, note=note)
    if len(r) - p_cols < 1:
        return CovariateTest(**base, note=f"not testable: no noise estimate and {len(r)} conditions for "
                                          f"{p_cols} coefficients")
    fit = sm.OLS(r, X).fit()
    return CovariateTest(**base, statistic=float(fit.fvalue), df1=p_cols - 1, df2=float(fit.df_resid),
                         p_value=float(fit.f_pvalue), slope=float(fit.params[1]) if kind == "numeric" else math.nan,
                         note="no replicate noise estimate: tested against the residuals' own scatter (OLS F)")


@dataclass(frozen=True)
class CovariateTests:
    """The structure tests of one feature, Holm-corrected over its testable covariates."""

    feature: str
    tests: tuple[CovariateTest, ...]
    alpha: float

    @property
    def structured(self) -> bool:
        return any(t.significant for t in self.tests)

    @property
    def testable(self) -> bool:
        return any(math.isfinite(t.p_value) for t in self.tests)

    @property
    def tested(self) -> tuple[CovariateTest, ...]:
        """The tests that gave a p-value (not the single-valued, unresolved or untestable covariates)."""
        return tuple(t for t in self.tests if math.isfinite(t.p_value))

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([t.to_dict() for t in self.tests])

    def to_list(self) -> list[dict[str, Any]]:
        return [t.to_dict() for t in self.tests]

    def plot(self, axes, res: Residuals):
        """Residual against every tested covariate, one axis each, titled with the Holm-adjusted p (per condition
        on one axis when no covariate was tested)."""
        axes = np.atleast_1d(axes)
        if not self.tested:
            res.plot(axes[0])
            axes[0].set_title("no covariate tested", fontsize=9)
            return axes
        for ax, t in zip(axes, self.tested):
            res.plot(ax, t.covariate)
            ax.set_title(f"{t.method}: p_Holm {t.p_holm:.3g}", fontsize=9)
        return axes


def holm(p: Sequence[float] | np.ndarray) -> np.ndarray:
    """Holm-adjusted p-values (statsmodels multipletests); NaN entries stay NaN and are not counted."""
    from statsmodels.stats.multitest import multipletests

    p = np.asarray(p, dtype=float)
    out = np.full(len(p), math.nan)
    ok = np.isfinite(p)
    if ok.any():
        out[ok] = multipletests(p[ok], method="holm")[1]
    return out


def covariate_tests(res: Residuals, kinds: Mapping[str, str], alpha: float = 0.05,
                    untested: Mapping[str, str] | None = None) -> CovariateTests:
    """Every covariate of the measured data, tested for structure in the residual of one feature, except those in
    ``untested`` (covariate -> why: e.g. it varies below its resolution), which take no Holm slot."""
    untested = untested or {}
    tests = [CovariateTest(res.feature, k, kinds[k], "none", int(res.covariates[k].nunique()), note=untested[k])
             if k in untested else covariate_test(res, k, kinds[k]) for k in res.covariates.columns]
    adj = holm([t.p_value for t in tests])
    tests = [CovariateTest(**{**t.__dict__, "p_holm": float(a), "significant": bool(a < alpha)})
             if math.isfinite(a) else t for t, a in zip(tests, adj)]
    return CovariateTests(res.feature, tuple(tests), alpha)


def yardstick(res: Residuals) -> dict[str, Any]:
    """Residual spread vs noise: Cochran's Q of the residuals about their weighted mean, F = Q/(L-1) on (L-1, nu)."""
    from scipy import stats

    r, v = res.r, res.noise.v
    keep = np.isfinite(r)
    r, v = r[keep], v[keep]
    out: dict[str, Any] = {"residual_sd": float(np.std(r, ddof=1)) if len(r) > 1 else None,
                           "noise_sd": float(np.sqrt(np.mean(v))) if len(v) else None, **res.noise.to_dict()}
    if len(r) < 2 or not res.noise.known:
        out.update(Q=None, p_value=None, note="no noise estimate or fewer than 2 conditions: not testable")
        return out
    w = 1 / v
    rbar = float(np.sum(w * r) / np.sum(w))
    Q = float(np.sum(w * (r - rbar) ** 2))
    F = Q / (len(r) - 1)
    out.update(Q=Q, df1=len(r) - 1, ratio=out["residual_sd"] / out["noise_sd"] if out["noise_sd"] else None,
               p_value=float(stats.f.sf(F, len(r) - 1, res.noise.df)))
    return out


__all__ = ["CovariateMap", "condition_values", "NoiseModel", "noise_model", "pooled_cv", "Residuals", "residuals",
           "sim_stats", "CovariateTest", "CovariateTests", "design_matrix", "covariate_test", "covariate_tests",
           "wald_test", "holm", "yardstick"]
