"""Measured data: universal-testing-machine exports (or a summary table) -> per-specimen features -> conditions.

A specimen folder holds ``specimens.csv`` (one row per specimen: its id, covariates such as diameter_mm,
moisture_pct, blade_speed_mm_min, internode, variety; optionally ``condition`` and ``file``) and one
force-displacement CSV per specimen (displacement in mm, force in N; column names configurable). Per curve:

    F_max          max_k F_k                                   (N)
    x at F_max     x_argmax                                    (mm)
    stiffness      least-squares slope of F(x) over the initial rise, from the last point below lo*F_max
                   before the peak to the first point above hi*F_max (lo, hi = 0.1, 0.6)   (N/mm)
    energy         trapezoid rule of the integral of F dx over the record (N mm = mJ)

A curve has a peak when its maximum is positive and the force falls by at least ``peak_drop`` x F_max after it;
otherwise (still rising at the end of the record: not cut) it is an error, or excluded with a statement.
Per condition: mean, sd, n and the t-based confidence interval mean +- t_{(1+c)/2, n-1} sd / sqrt(n).

Each numeric covariate has a resolution (``DEFAULT_RESOLUTION``: diameter 0.1 mm, moisture 1 %; any other
covariate: any change; [loop.resolution] overrides). Specimens fall into levels of a covariate: sorted, a new level
starts wherever the gap to the next smaller value reaches the resolution (``levels``), so caliper jitter about a
nominal diameter is one level and splits no condition. A covariate whose spread over the conditions' means is above
0 but below its resolution does not vary: it is not tested for structure and is simulated at its mean over the
conditions (``Measured.unresolved``).

A summary table (one row per condition: covariates, mean F_max, optional sd and n, like the paper's Table 8) is
accepted too; it carries F_max only.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError, SpecError
from ..model.schema import Field, validate_table

FEATURES = ("f_max_N", "displacement_at_f_max_mm", "stiffness_N_mm", "energy_mJ")
LABELS = {"f_max_N": "F_max (N)", "displacement_at_f_max_mm": "displacement at F_max (mm)",
          "stiffness_N_mm": "initial stiffness (N/mm)", "energy_mJ": "cutting energy (mJ)"}
SPECIMENS = "specimens.csv"
DEFAULT_RESOLUTION = {"diameter_mm": 0.1, "moisture_pct": 1.0}


class NoPeakError(InputError):
    """A force-displacement curve without a peak (force still rising at the end of the record)."""


@dataclass(frozen=True)
class MeasuredConfig:
    """How to read the measured data (``[loop.measured]`` in the campaign)."""

    specimen_col: str = "specimen"
    condition_col: str = "condition"
    file_col: str = "file"
    curve_pattern: str = "{specimen}.csv"
    displacement_col: str = "displacement_mm"
    force_col: str = "force_N"
    skiprows: int = 0
    stiffness_window: tuple[float, float] = (0.1, 0.6)
    peak_drop: float = 0.05
    on_no_peak: str = "error"
    mean_col: str = "f_max_N"
    sd_col: str = ""
    n_col: str = ""
    covariates: tuple[str, ...] = ()
    assumed_cv: float | None = None
    assumed_n: int | None = None
    confidence: float = 0.95
    resolution: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_RESOLUTION))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, where: str = "[loop.measured]") -> "MeasuredConfig":
        """The parsed ``[loop.measured]`` table (its path dropped: LoopConfig's), validated; ``where`` starts every
        error message."""
        kw = validate_table(dict(data or {}), MEASURED_FIELDS, where)
        kw.pop("path", None)
        if "stiffness_window" in kw:
            val = kw["stiffness_window"]
            if (len(val) != 2 or not all(isinstance(v, (int, float)) for v in val)
                    or not 0 <= val[0] < val[1] <= 1):
                raise SpecError(f"{where}.stiffness_window must be [lo, hi] with 0 <= lo < hi <= 1")
            kw["stiffness_window"] = (float(val[0]), float(val[1]))
        if "assumed_cv" in kw and not kw["assumed_cv"] > 0:
            raise SpecError(f"{where}.assumed_cv must be a positive number (e.g. 0.1 for 10 %)")
        if "assumed_n" in kw and not kw["assumed_n"] >= 2:
            raise SpecError(f"{where}.assumed_n must be a whole number >= 2 (specimens per condition)")
        cfg = cls(**kw)
        if cfg.on_no_peak not in ("error", "exclude"):
            raise SpecError(f"{where}.on_no_peak must be 'error' or 'exclude', got {cfg.on_no_peak!r}")
        if not 0 < cfg.peak_drop < 1:
            raise SpecError(f"{where}.peak_drop must be between 0 and 1")
        if not 0 < cfg.confidence < 1:
            raise SpecError(f"{where}.confidence must be between 0 and 1")
        return cfg


def _measured_fields() -> dict[str, Field]:
    """The keys of [loop.measured] (path, then MeasuredConfig's fields but resolution: [loop.resolution]), at
    MeasuredConfig's defaults; the checks across keys and of ranges are from_mapping's."""
    default = {f.name: f.default for f in fields(MeasuredConfig)}
    return {key: Field(default.get(key, ""), kind, doc) for key, kind, doc in (
        ("path", "str", "the specimen folder or summary table (LoopConfig.measured_path)"),
        ("specimen_col", "str", "specimens.csv: the specimen id column"),
        ("condition_col", "str", "specimens.csv: the optional condition column"),
        ("file_col", "str", "specimens.csv: the optional curve file column"),
        ("curve_pattern", "str", "the curve file of a specimen without a file column"),
        ("displacement_col", "str", "a curve's displacement column (mm)"),
        ("force_col", "str", "a curve's force column (N)"),
        ("skiprows", "int0", "lines skipped before a curve's header"),
        ("stiffness_window", "list", "[lo, hi]: the initial rise, as fractions of F_max (0 <= lo < hi <= 1)"),
        ("peak_drop", "real", "the fall after F_max that makes a peak, as a fraction of F_max (0..1)"),
        ("on_no_peak", "str", "a curve without a peak: error or exclude"),
        ("mean_col", "str", "summary table: the mean F_max column"),
        ("sd_col", "str", "summary table: the optional sd column"),
        ("n_col", "str", "summary table: the optional n column"),
        ("covariates", "names", "summary table: the covariate columns (default: every other column)"),
        ("assumed_cv", "real", "the coefficient of variation assumed where no sd is given (> 0)"),
        ("assumed_n", "int0", "the specimens per condition assumed where no n is given (>= 2; needed with "
                              "assumed_cv unless the table has n)"),
        ("confidence", "real", "the confidence level of the intervals (0..1)"),
    )}


MEASURED_FIELDS = _measured_fields()


@dataclass(frozen=True)
class CurveFeatures:
    f_max_N: float
    displacement_at_f_max_mm: float
    stiffness_N_mm: float
    energy_mJ: float
    has_peak: bool = True

    def to_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in FEATURES}


def curve_features(x: Sequence[float] | np.ndarray, f: Sequence[float] | np.ndarray, where: str = "curve",
                   window: tuple[float, float] = (0.1, 0.6), peak_drop: float = 0.05,
                   require_peak: bool = True) -> CurveFeatures:
    """F_max, x at F_max, initial stiffness and energy of one force-displacement curve (see module docstring)."""
    x = np.asarray(x, dtype=float)
    f = np.asarray(f, dtype=float)
    if x.shape != f.shape or x.ndim != 1 or len(x) < 3:
        raise InputError(f"{where}: a curve needs at least 3 points (got {len(x)})")
    i = int(np.argmax(f))
    fmax = float(f[i])
    after = f[i + 1:]
    peak = fmax > 0 and len(after) > 0 and float(after.min()) <= (1 - peak_drop) * fmax
    if not peak and require_peak:
        why = ("no positive force" if fmax <= 0 else
               "the force is highest at the last point (still rising: was the specimen cut?)" if len(after) == 0
               else f"the force never falls by {100 * peak_drop:g} % after its maximum")
        raise NoPeakError(f"{where}: no peak: {why}")
    lo, hi = window
    below = np.nonzero(f[:i + 1] <= lo * fmax)[0]
    i0 = int(below[-1]) if len(below) else 0
    above = np.nonzero(f[i0:i + 1] >= hi * fmax)[0]
    i1 = i0 + int(above[0]) if len(above) else i
    stiff = math.nan
    if i1 - i0 >= 1 and x[i1] > x[i0]:
        stiff = float(np.polyfit(x[i0:i1 + 1], f[i0:i1 + 1], 1)[0])
    energy = float(np.trapezoid(f, x)) if hasattr(np, "trapezoid") else \
        float(np.trapz(f, x))  # type: ignore[attr-defined]  # numpy < 2 fallback, gone from numpy 2 stubs
    return CurveFeatures(fmax, float(x[i]), stiff, energy, bool(peak))


def _numeric(col: pd.Series, path: Path, name: str, first_line: int) -> np.ndarray:
    """Column as floats; InputError naming the file, the line and the value at the first bad cell."""
    vals = pd.to_numeric(col.str.strip() if col.dtype == object else col, errors="coerce")
    bad = np.nonzero(~np.isfinite(vals.to_numpy(dtype=float)))[0]
    if len(bad):
        k = int(bad[0])
        raise InputError(f"{path}: line {first_line + k}: {name} value {col.iloc[k]!r} is not a finite number; "
                         "fix the cell")
    return vals.to_numpy(dtype=float)


def _read_csv(path: Path, skiprows: int = 0) -> pd.DataFrame:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, dtype=str, skiprows=skiprows, keep_default_na=False, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: empty file") from None
    except Exception as exc:  # pandas parser errors carry the line
        raise InputError(f"{path}: not a readable CSV ({str(exc).strip().splitlines()[-1]})") from None
    df.columns = [str(c).strip() for c in df.columns]
    return df


def read_curve(path: Path, cfg: MeasuredConfig = MeasuredConfig()) -> tuple[np.ndarray, np.ndarray]:
    """(displacement mm, force N) of one exported curve; InputError naming the file and line of a bad cell."""
    path = Path(path)
    df = _read_csv(path, cfg.skiprows)
    missing = [c for c in (cfg.displacement_col, cfg.force_col) if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}; columns are {', '.join(df.columns)} "
                         f"(set [loop.measured] displacement_col / force_col)")
    if len(df) < 3:
        raise InputError(f"{path}: only {len(df)} data row(s); a curve needs at least 3")
    first = cfg.skiprows + 2
    x = _numeric(df[cfg.displacement_col], path, cfg.displacement_col, first)
    f = _numeric(df[cfg.force_col], path, cfg.force_col, first)
    back = np.nonzero(np.diff(x) < 0)[0]
    if len(back):
        k = int(back[0]) + 1
        raise InputError(f"{path}: line {first + k}: displacement {x[k]:g} mm is below the previous row's "
                         f"{x[k - 1]:g} mm (the displacement must not decrease)")
    return x, f


def _covariate_kind(values: pd.Series) -> str:
    return "numeric" if pd.to_numeric(values, errors="coerce").notna().all() else "categorical"


def ci_t(mean: float, sd: float, n: float, confidence: float = 0.95) -> tuple[float, float]:
    """t-based confidence interval mean +- t_{(1+c)/2, n-1} sd/sqrt(n); NaN when n < 2 or sd unknown."""
    from scipy import stats

    if not (n >= 2 and math.isfinite(sd)):
        return math.nan, math.nan
    h = float(stats.t.ppf((1 + confidence) / 2, n - 1)) * sd / math.sqrt(n)
    return mean - h, mean + h


@dataclass(frozen=True)
class Measured:
    """Measured data by condition: ``conditions`` (condition, covariates, n, <feature>_mean/_sd/_ci_low/_ci_high)
    and, for specimen folders, ``specimens`` (one row per specimen with its features)."""

    kind: str
    source: str
    conditions: pd.DataFrame
    covariates: tuple[str, ...]
    kinds: Mapping[str, str]
    features: tuple[str, ...]
    specimens: pd.DataFrame | None = None
    statements: tuple[str, ...] = ()
    confidence: float = 0.95
    unresolved: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    def untested_note(self, covariate: str) -> str:
        """'' or why a covariate that varies below its resolution is not tested."""
        u = self.unresolved.get(covariate)
        if not u:
            return ""
        unit = unit_of(covariate)
        return (f"not tested: {covariate} varies by {u['spread']:.2g}{unit} < resolution {u['resolution']:g}{unit}; "
                f"simulated at its mean {u['mean']:.4g}{unit} at every condition")

    def to_frame(self) -> pd.DataFrame:
        return self.conditions.copy()

    def values(self, feature: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean, sd, n) per condition for one feature (sd, n NaN where unknown)."""
        c = self.conditions
        n = c[f"{feature}_n"] if f"{feature}_n" in c else c["n"]
        return (c[f"{feature}_mean"].to_numpy(float), c[f"{feature}_sd"].to_numpy(float), n.to_numpy(float))

    def plot(self, ax, feature: str = "f_max_N", covariate: str | None = None):
        """Condition means with their confidence intervals (specimens as dots) against a covariate."""
        c = self.conditions
        cov = covariate or next((k for k in self.covariates if self.kinds[k] == "numeric"
                                 and c[k].nunique() > 1 and k not in self.unresolved), None)
        xs = c[cov].to_numpy(float) if cov else np.arange(len(c))
        m = c[f"{feature}_mean"].to_numpy(float)
        lo, hi = c[f"{feature}_ci_low"].to_numpy(float), c[f"{feature}_ci_high"].to_numpy(float)
        err = np.vstack([np.nan_to_num(m - lo), np.nan_to_num(hi - m)])
        ax.errorbar(xs, m, yerr=err, fmt="o", capsize=3, label=f"measured mean ({100 * self.confidence:g} % CI)")
        if self.specimens is not None and cov:
            ax.plot(self.specimens[cov].astype(float), self.specimens[feature], ".", c="gray", alpha=0.6)
        ax.set_xlabel(cov or "condition")
        if not cov:
            ax.set_xticks(xs, c["condition"])
        ax.set_ylabel(LABELS.get(feature, feature))
        return ax


def unit_of(covariate: str) -> str:
    """' mm', ' %', ' mm/min' from a covariate's name suffix ('' when unknown)."""
    for suffix, unit in (("_mm_min", " mm/min"), ("_mm", " mm"), ("_pct", " %")):
        if covariate.endswith(suffix):
            return unit
    return ""


def spread_below_resolution(values: pd.DataFrame, covariates: Sequence[str], kinds: Mapping[str, str],
                            resolution: Mapping[str, float]) -> dict[str, dict[str, float]]:
    """Numeric covariates whose spread max - min over the rows is above 0 but below their resolution:
    covariate -> {spread, resolution, mean}. A covariate without a resolution resolves any change."""
    out = {}
    for k in covariates:
        res = float(resolution.get(k, 0.0))
        if kinds[k] != "numeric" or res <= 0:
            continue
        x = values[k].astype(float)
        spread = float(x.max() - x.min())
        if 0 < spread < res:
            out[k] = {"spread": spread, "resolution": res, "mean": float(x.mean())}
    return out


def levels(x: pd.Series, resolution: float) -> pd.Series:
    """Each value's level, labelled by the level's mean: the values sorted, a new level wherever the gap to the next
    smaller value reaches the resolution (single linkage; 1e-9 relative slack for rounding). Caliper readings
    5.95 .. 6.06 mm at 0.1 mm, no two neighbours 0.1 mm apart, are one level; 5.9, 6.0, 6.1 mm are three."""
    v = x.astype(float)
    if resolution <= 0:
        return v
    order = v.sort_values()
    level = (order.diff() >= resolution * (1 - 1e-9)).cumsum()
    return order.groupby(level).transform("mean").reindex(v.index)


def _condition_labels(df: pd.DataFrame, by: Sequence[str]) -> list[str]:
    def fmt(v: Any) -> str:
        return f"{v:g}" if isinstance(v, (float, np.floating)) else str(v).strip()

    return [", ".join(f"{k}={fmt(v)}" for k, v in zip(by, row)) for row in df[list(by)].itertuples(index=False)]


def aggregate(specimens: pd.DataFrame, covariates: Sequence[str], kinds: Mapping[str, str],
              features: Sequence[str], confidence: float = 0.95, source: str = "") -> pd.DataFrame:
    """Per condition: covariates (numeric: mean; categorical: the one value), n and mean/sd/CI of every feature."""
    rows = []
    for cond, g in specimens.groupby("condition", sort=False):
        row: dict[str, Any] = {"condition": cond}
        for k in covariates:
            if kinds[k] == "numeric":
                row[k] = float(g[k].astype(float).mean())
            else:
                vals = sorted(set(g[k]))
                if len(vals) > 1:
                    raise InputError(f"{source}: condition {cond!r} mixes values of the categorical covariate {k!r} "
                                     f"({', '.join(map(str, vals))}); give one value per condition")
                row[k] = vals[0]
        row["n"] = int(len(g))
        for feat in features:
            v = g[feat].to_numpy(float)
            v = v[np.isfinite(v)]
            mean = float(v.mean()) if len(v) else math.nan
            sd = float(v.std(ddof=1)) if len(v) > 1 else math.nan
            lo, hi = ci_t(mean, sd, len(v), confidence)
            row.update({f"{feat}_mean": mean, f"{feat}_sd": sd, f"{feat}_n": len(v), f"{feat}_ci_low": lo,
                        f"{feat}_ci_high": hi})
        rows.append(row)
    return pd.DataFrame(rows)


def read_specimens(folder: Path, cfg: MeasuredConfig = MeasuredConfig()) -> Measured:
    """A testing-machine export folder: specimens.csv + one curve per specimen -> Measured."""
    folder = Path(folder)
    spath = folder / SPECIMENS
    df = _read_csv(spath)
    if cfg.specimen_col not in df.columns:
        raise InputError(f"{spath}: no {cfg.specimen_col!r} column (the specimen id); columns are "
                         f"{', '.join(df.columns)}")
    if df.empty:
        raise InputError(f"{spath}: no specimens")
    ids = df[cfg.specimen_col].str.strip()
    for k, sid in enumerate(ids):
        if not sid:
            raise InputError(f"{spath}: line {k + 2}: empty {cfg.specimen_col}")
    dup = ids[ids.duplicated()]
    if len(dup):
        raise InputError(f"{spath}: line {int(dup.index[0]) + 2}: specimen {dup.iloc[0]!r} appears twice")
    reserved = {cfg.specimen_col, cfg.condition_col, cfg.file_col}
    covariates = [c for c in df.columns if c not in reserved]
    for c in covariates:
        empty = np.nonzero((df[c].str.strip() == "").to_numpy())[0]
        if len(empty):
            raise InputError(f"{spath}: line {int(empty[0]) + 2}: {c} is empty (every specimen needs every "
                             f"covariate; drop the column if it is not recorded)")
    kinds = {c: _covariate_kind(df[c]) for c in covariates}
    statements: list[str] = []
    rows = []
    for k, r in df.iterrows():
        sid = ids.iloc[k]
        fname = r[cfg.file_col].strip() if cfg.file_col in df.columns and r[cfg.file_col].strip() else \
            cfg.curve_pattern.format(specimen=sid)
        cpath = folder / fname
        if not cpath.is_file():
            raise InputError(f"{spath}: line {k + 2}: specimen {sid!r}: curve file {cpath} not found")
        x, f = read_curve(cpath, cfg)
        try:
            feats = curve_features(x, f, where=str(cpath), window=cfg.stiffness_window, peak_drop=cfg.peak_drop)
        except NoPeakError as exc:
            if cfg.on_no_peak == "error":
                raise NoPeakError(f"{exc} (specimen {sid!r}; set [loop.measured] on_no_peak = \"exclude\" to "
                                  f"leave such specimens out)") from None
            statements.append(f"specimen {sid} excluded: {exc}")
            continue
        row = {"specimen": sid, "file": str(cpath)}
        for c in covariates:
            row[c] = float(r[c]) if kinds[c] == "numeric" else r[c].strip()
        row.update(feats.to_dict())
        if cfg.condition_col in df.columns and r[cfg.condition_col].strip():
            row["condition"] = r[cfg.condition_col].strip()
        rows.append(row)
    if not rows:
        raise InputError(f"{spath}: every specimen was excluded (no peak); nothing to compare")
    sp = pd.DataFrame(rows)
    keyed = sp.assign(**{c: levels(sp[c], cfg.resolution.get(c, 0.0)) for c in covariates if kinds[c] == "numeric"})
    by = [c for c in covariates if keyed[c].nunique() > 1 or sp[c].nunique() == 1]  # one level: does not split
    labels = pd.Series(_condition_labels(keyed, by) if by else ["all"] * len(sp), index=sp.index)
    sp["condition"] = sp["condition"].where(sp["condition"].notna(), labels) if "condition" in sp else labels
    cond = aggregate(sp, covariates, kinds, FEATURES, cfg.confidence, str(spath))
    unresolved = spread_below_resolution(cond, covariates, kinds, cfg.resolution)
    for c in covariates:
        if kinds[c] == "numeric" and c not in unresolved and sp.groupby("condition")[c].nunique().max() > 1:
            statements.append(f"{c} varies within conditions: each condition is simulated at its mean {c}")
    if (cond["n"] < 2).all():
        statements.append("every condition has a single specimen: no specimen-to-specimen scatter, so the "
                          "measurement standard error is unknown (give a condition column to group specimens)")
    elif (cond["n"] < 2).any():
        few = ", ".join(cond.loc[cond["n"] < 2, "condition"])
        statements.append(f"condition(s) {few} have a single specimen: no confidence interval; their standard error "
                          f"uses the scatter pooled over the other conditions")
    for feat in FEATURES[1:]:
        if sp[feat].isna().any():
            statements.append(f"{int(sp[feat].isna().sum())} specimen(s) without {feat} (too few points on the "
                              f"initial rise)")
    m = Measured("specimens", str(folder), cond, tuple(covariates), kinds, FEATURES, sp, tuple(statements),
                 cfg.confidence, unresolved)
    return dataclasses.replace(m, statements=(*m.statements, *(m.untested_note(c) for c in unresolved)))


def read_summary(path: Path, cfg: MeasuredConfig = MeasuredConfig()) -> Measured:
    """A summary table (condition covariates, mean F_max, optional sd and n per row) -> Measured (F_max only)."""
    path = Path(path)
    df = _read_csv(path)
    if df.empty:
        raise InputError(f"{path}: no rows")
    if cfg.mean_col not in df.columns:
        raise InputError(f"{path}: no {cfg.mean_col!r} column (the mean F_max); columns are {', '.join(df.columns)}"
                         f" (set [loop.measured] mean_col)")
    for col in (cfg.sd_col, cfg.n_col):
        if col and col not in df.columns:
            raise InputError(f"{path}: no {col!r} column; columns are {', '.join(df.columns)}")
    statements: list[str] = []
    stat_cols = {cfg.mean_col, cfg.sd_col, cfg.n_col, cfg.condition_col} - {""}
    if cfg.covariates:
        missing = [c for c in cfg.covariates if c not in df.columns]
        if missing:
            raise InputError(f"{path}: covariate column(s) {', '.join(missing)} not found; columns are "
                             f"{', '.join(df.columns)}")
        covariates = list(cfg.covariates)
    else:
        covariates = [c for c in df.columns if c not in stat_cols]
        statements.append(f"{path.name}: covariates taken as every other column: {', '.join(covariates)} (set "
                          f"[loop.measured] covariates to choose)")
    mean = _numeric(df[cfg.mean_col], path, cfg.mean_col, 2)
    sd = np.full(len(df), math.nan)
    n = np.full(len(df), math.nan)
    for k in range(len(df)):
        for col, arr, kind in ((cfg.sd_col, sd, "sd"), (cfg.n_col, n, "n")):
            if not col or not df[col].iloc[k].strip():
                continue
            try:
                v = float(df[col].iloc[k])
            except ValueError:
                raise InputError(f"{path}: line {k + 2}: {col} value {df[col].iloc[k]!r} is not a number; "
                                 "fix the cell") from None
            if kind == "n" and (v < 1 or v != int(v)):
                raise InputError(f"{path}: line {k + 2}: {col} must be a positive whole number, got {v:g}")
            if kind == "sd" and not v >= 0:
                raise InputError(f"{path}: line {k + 2}: {col} must be >= 0, got {v:g}")
            arr[k] = v
    kinds = {c: _covariate_kind(df[c]) for c in covariates}
    if cfg.assumed_cv is not None and not np.isfinite(sd).all():
        sd = np.where(np.isfinite(sd), sd, cfg.assumed_cv * mean)
        statements.append(f"ASSUMPTION: measured sd not given for every condition; taken as {100 * cfg.assumed_cv:g}"
                          f" % of the mean ([loop.measured] assumed_cv)")
        if not np.isfinite(n).all():
            if cfg.assumed_n is None:
                raise SpecError(f"{path}: [loop.measured] assumed_cv needs the number of specimens: set "
                                f"[loop.measured] assumed_n (or give an n column with n_col)")
            n = np.where(np.isfinite(n), n, float(cfg.assumed_n))
            statements.append(f"ASSUMPTION: measured n not given for every condition; taken as {cfg.assumed_n} "
                              f"specimens ([loop.measured] assumed_n)")
    if not np.isfinite(sd).any():
        statements.append("the summary table gives no sd: the measurement standard error is unknown")
    if not np.isfinite(n).all():
        statements.append("the summary table does not give n for every condition: those conditions have no "
                          "measurement standard error")
    cond = pd.DataFrame({"condition": df[cfg.condition_col].str.strip() if cfg.condition_col in df.columns
                         else _condition_labels(df, covariates)})
    for c in covariates:
        cond[c] = df[c].astype(float).to_numpy() if kinds[c] == "numeric" else df[c].str.strip().to_numpy()
    dup = cond["condition"][cond["condition"].duplicated()]
    if len(dup):
        raise InputError(f"{path}: line {int(dup.index[0]) + 2}: condition {dup.iloc[0]!r} appears twice")
    cond["n"] = n
    cond["f_max_N_mean"] = mean
    cond["f_max_N_sd"] = sd
    cond["f_max_N_n"] = n
    ci = [ci_t(m, s, k, cfg.confidence) for m, s, k in zip(mean, sd, n)]
    cond["f_max_N_ci_low"] = [c[0] for c in ci]
    cond["f_max_N_ci_high"] = [c[1] for c in ci]
    m = Measured("summary", str(path), cond, tuple(covariates), kinds, ("f_max_N",), None, tuple(statements),
                 cfg.confidence, spread_below_resolution(cond, covariates, kinds, cfg.resolution))
    return dataclasses.replace(m, statements=(*m.statements, *(m.untested_note(c) for c in m.unresolved)))


def load_measured(path: Path, cfg: MeasuredConfig = MeasuredConfig()) -> Measured:
    """A specimen folder (specimens.csv + curves) or a summary CSV."""
    path = Path(path)
    if path.is_dir():
        return read_specimens(path, cfg)
    if path.is_file():
        return read_summary(path, cfg)
    raise InputError(f"{path}: measured data not found (give a folder with {SPECIMENS} and one curve CSV per "
                     f"specimen, or a summary CSV)")


def write_specimens(folder: Path, specimens: pd.DataFrame, curves: Mapping[str, pd.DataFrame],
                    cfg: MeasuredConfig = MeasuredConfig()) -> Path:
    """Write a testing-machine-like export: specimens.csv plus one curve CSV per specimen (the inverse of
    read_specimens; used to make synthetic measured data)."""
    from ..io import atomic_write_text, write_csv_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(specimens, folder / SPECIMENS)
    for sid, c in curves.items():
        out = c.rename(columns={"displacement_mm": cfg.displacement_col, "force_N": cfg.force_col})
        atomic_write_text(folder / cfg.curve_pattern.format(specimen=sid), out.to_csv(index=False))
    return folder


__all__ = ["FEATURES", "LABELS", "DEFAULT_RESOLUTION", "levels", "spread_below_resolution", "unit_of",
           "MeasuredConfig", "CurveFeatures", "curve_features", "read_curve", "read_specimens",
           "read_summary", "load_measured", "Measured", "aggregate", "ci_t", "NoPeakError", "write_specimens"]
