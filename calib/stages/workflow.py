"""The paper's workflow as library functions: screening -> steepest ascent -> CCD + optimisation -> verification.

Each stage writes into OUT/<stage>/: results.csv (one row per run), its tables and figures, and manifest.json
(factors, ranges, seeds, template and engine hash, the decisions taken) which the next stage reads from the same
OUT. Every stage can instead analyse a stored results table (``results=``) without the engine.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np
import pandas as pd

from ..design import ccd as ccdmod
from ..design.factors import Factor, actual_to_coded
from ..design.single_factor import analyse_single_factor, one_at_a_time
from ..design.steepest import analyse_steepest, direction_from_screening, fit_first_order, steepest_path
from ..errors import SpecError, StatsError
from ..io import write_csv_atomic, write_json
from ..model.campaign import Campaign
from ..model.manifest import base_manifest, read_manifest
from ..model.seeds import replicate_seed
from ..plots import pyplot, save
from ..run.execution import Execution
from ..run.results import RESULT_COLUMNS
from ..run.rows import RESPONSE, simulate_rows
from ..stats import Optimum, RSMResult, analyse_ccd_table
from . import figures


# ------------------------------------------------------------------ single factor
def single_factor(camp: Campaign | None, out: Path, results: Path | None = None, execution: Execution = Execution(),
                  factors: Sequence[Factor] | None = None, drop_bad_rows: bool = False):
    """Screening: each factor swept over its levels, the others at base; one-way ANOVA per factor.

    With ``results``, a bad number in the table is an InputError unless ``drop_bad_rows`` (the rows left out are
    listed first in the result's warnings)."""
    out = Path(out)
    notes: list[str] = []
    if results is not None:
        if factors is None:
            if camp is None:
                raise SpecError("--results for single-factor needs the campaign SPEC (for the factors)")
            factors = camp.factors
        names = [f.name for f in factors]
        table, notes = _read_results(results, ["factor", RESPONSE], numeric=[RESPONSE, *names],
                                     rows={n: ("factor", n) for n in names}, drop_bad_rows=drop_bad_rows)
    else:
        if camp is None or not camp.factors:
            raise SpecError("single-factor: the campaign has no [[factor]] tables; add the factors to screen")
        factors = camp.factors
        st = camp.stage("single_factor")
        rows = one_at_a_time(factors, {f.name: cast(float, f.base) for f in factors},  # campaign factors: base set
                             n_levels=st["levels"], seeds=camp.seeds)
        table = simulate_rows(camp, rows, "single_factor", out, {}, execution)
    alpha = camp.stage("single_factor")["alpha"] if camp else 0.05
    res = analyse_single_factor(table, factors, response=RESPONSE,
                                cut_col="cut_complete" if "cut_complete" in table else None, alpha=alpha)
    if notes:
        res = dataclasses.replace(res, warnings=(*notes, *res.warnings))
    d = out / "single_factor"
    d.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(res.to_frame().reset_index(), d / "single_factor.csv")
    write_csv_atomic(res.levels_frame(), d / "single_factor_levels.csv")
    plt = pyplot()
    fig = plt.figure(figsize=(4 * min(len(factors), 4), 3.2 * math.ceil(len(factors) / 4)))
    res.plot(fig)
    save(fig, d / "main_effects.png")
    figures.write_single_factor(d, res)
    man = base_manifest(camp, "single_factor")
    man.update(res.to_manifest())
    man["warnings"] = list(res.warnings) + list(table.attrs.get("warnings", []))
    man["results"] = str(results) if results else str(d / "results.csv")
    write_json(d / "manifest.json", man)
    return res


# ------------------------------------------------------------------ steepest ascent
def steepest(camp: Campaign | None, out: Path, results: Path | None = None, target: float | None = None,
             execution: Execution = Execution(), drop_bad_rows: bool = False):
    """Steepest ascent along the significant factors; best step and the CCD's centre and +-1 levels.

    With ``results``, the factor columns are the table's numeric columns; a bad number in them or in the
    response is an InputError unless ``drop_bad_rows``."""
    out = Path(out)
    target = float(target if target is not None else (camp.target if camp else float("nan")))
    if not math.isfinite(target):
        raise SpecError("steepest: give --target (or target_f_max_N in the campaign)")
    if target <= 0:
        raise SpecError(f"steepest: --target must be a positive F_max in N, got {target:g}; give e.g. --target 199")
    d = out / "steepest"
    fixed: dict[str, Any] = {}
    direction = None
    if results is not None:
        table, notes = _read_results(results, ["step", RESPONSE], numeric=["step", RESPONSE],
                                     numeric_like="strict", drop_bad_rows=drop_bad_rows)
        names = [c for c in table.columns if c not in ("step", RESPONSE, "seed", "run", *RESULT_COLUMNS)
                 and "error" not in c and pd.api.types.is_numeric_dtype(table[c])
                 and not pd.api.types.is_bool_dtype(table[c]) and table[c].notna().any()]
        res = analyse_steepest(table, target, response=RESPONSE, factors=names)
        if notes:
            res = dataclasses.replace(res, warnings=(*notes, *res.warnings))
    else:
        if camp is None:
            raise SpecError("steepest needs the campaign SPEC")
        st = camp.stage("steepest")
        screen = read_manifest(out, "single_factor") if (out / "single_factor" / "manifest.json").exists() else None
        names = st["factors"] or (screen["significant"] if screen else [])
        if not names:
            raise StatsError("steepest: no significant factors from screening and none in [steepest].factors; "
                             "nothing to climb")
        facs = [camp.factor(n) for n in names]
        if screen:
            fixed = {k: v for k, v in screen.get("fixed", {}).items() if k not in names}
        base = {f.name: cast(float, f.base) for f in facs}  # campaign factors always have a base
        if st["direction"]:
            direction = direction_from_screening(direction=st["direction"], step=st["step"])
        else:
            if screen is None:
                raise SpecError("steepest: run single-factor first or give [steepest].direction")
            sf = pd.read_csv(screen["results"])
            sub = sf[sf["factor"].isin(names)]
            coefs = fit_first_order(sub, facs, RESPONSE)  # y = b0 + sum b_i x_i in coded units
            slopes = {f.name: float(coefs[f.name]) for f in facs}
            base_resp = float(coefs["Intercept"]) + sum(slopes[f.name] * actual_to_coded(base[f.name], f)
                                                        for f in facs)
            direction = direction_from_screening(slopes, base_response=base_resp, target=target, step=st["step"])
        path = steepest_path(base, direction, n_steps=st["n_steps"], factors=facs, start=st["start"])
        rows = pd.concat([path.assign(seed=s) for s in camp.seeds], ignore_index=True)
        rows = rows.drop(columns=[c for c in rows.columns if c.endswith("_coded") or c == "offset"])
        table = simulate_rows(camp, rows, "steepest", out, fixed, execution)
        res = analyse_steepest(table, target, response=RESPONSE, factors=names)
    d.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(res.to_frame(), d / "steepest.csv")
    figures.write_steepest(d, res)
    man = base_manifest(camp, "steepest")
    man.update(res.to_dict())
    man.update({"fixed": fixed, "direction": direction.to_dict() if direction else None,
                "results": str(results) if results else str(d / "results.csv")})
    write_json(d / "manifest.json", man)
    return res


# ------------------------------------------------------------------ CCD
@dataclasses.dataclass(frozen=True)
class CcdOutcome:
    """What the CCD stage found: the fitted surface, the chosen point (None without --optimize) and ``info`` (what
    ccd_model.json holds: the fit, elimination, optimum, adequacy, verification, warnings)."""

    model: RSMResult
    opt: Optimum | None
    info: dict[str, Any]

    @property
    def warnings(self) -> list[str]:
        """The table's, the fit's and the optimisation's warnings, then each reason the model is not adequate."""
        return [*self.info.get("warnings", []), *(self.opt.warnings if self.opt is not None else ()),
                *(f"model not adequate: {w}" for w in self.info.get("adequacy_warnings", []))]

    def to_frame(self) -> pd.DataFrame:
        """The model's terms: coefficient, standard error, t and p (what ccd_terms.csv holds)."""
        return self.model.to_frame()

    def summary_lines(self) -> list[str]:
        """Elimination, the ANOVA and fit statistics, adequacy, the chosen point with its intervals, verification."""
        from ..stats.rsm import fmt_num

        info, opt = self.info, self.opt
        lines = []
        if info.get("eliminated"):
            lines.append(f"backward elimination (alpha out {info['elimination']['alpha_out']:g}) removed "
                         + ", ".join(f"{e['term']} (p {e['p']:.3g})" for e in info["eliminated"]))
        lines += [*self.model.summary_lines(), "",
                  "adequate: " + ("yes" if info.get("adequate") else
                                  f"no ({len(info.get('adequacy_warnings', []))} reason(s), see the warnings)")]
        if opt is not None:
            lines.append(f"chosen point ({opt.rule}, {opt.region.label if opt.region else 'region'}): coded "
                         + ", ".join(f"{k} {v:.4g}" for k, v in opt.coded.items())
                         + (("; actual " + ", ".join(f"{k} {fmt_num(v)}" for k, v in opt.actual.items()))
                            if opt.actual else ""))
            iv = "".join(f"  {name} [{fmt_num(b[0])}, {fmt_num(b[1])}]"
                         for name, b in (("95% CI", opt.ci95), ("95% PI", opt.pi95)) if b is not None)
            lines.append(f"predicted {self.model.response} {fmt_num(opt.predicted)}{iv}")
        if info.get("verification"):
            v = info["verification"]
            lines.append(f"verification: mean {v['mean']:.4g} N (n={v['n']}), relative error "
                         f"{100 * v['relative_error']:.2f}%")
        return lines


def _ccd_settings(camp: Campaign | None, optimize: bool, target: float | None, elimination: bool | None,
                  alpha_out: float | None, region: str | None) -> tuple[float | None, bool, float]:
    """Target, elimination and its alpha out from the arguments, else the campaign's [ccd]; SpecError when one is
    out of range (before anything is read or simulated)."""
    target = target if target is not None else (camp.target if camp else None)
    elim = elimination if elimination is not None else (camp.stage("ccd")["elimination"] if camp else False)
    alpha = alpha_out if alpha_out is not None else (camp.stage("ccd")["alpha_out"] if camp else 0.10)
    if not (math.isfinite(float(alpha)) and 0 < float(alpha) < 1):
        raise SpecError(f"ccd: --alpha-out must be between 0 and 1, got {float(alpha):g}; give e.g. --alpha-out "
                        "0.10 (Design-Expert's default for backward elimination)")
    if region is not None and region not in ccdmod.REGIONS:
        raise SpecError(f"ccd: --region {region!r} is unknown; use "
                        + ", ".join(f"{k} ({v})" for k, v in ccdmod.REGIONS.items())
                        + ", or leave it out for the design's own region")
    if optimize and target is None:
        raise SpecError("ccd --optimize needs a target: give --target F (N), or target_f_max_N in the campaign's "
                        "[campaign]")
    if optimize and not (math.isfinite(float(cast(float, target))) and float(cast(float, target)) > 0):  # set: above
        raise SpecError(f"ccd: --target must be a positive, finite F_max in N, got {float(cast(float, target)):g}; "
                        "give e.g. --target 199")
    return target, elim, alpha


def _ccd_factors(camp: Campaign, out: Path) -> tuple[list[Factor], dict[str, Any]]:
    """The CCD's factors and the parameters held fixed: [ccd].factors, else the steepest ascent's levels."""
    st = camp.stage("ccd")
    if st["factors"]:
        return [camp.factor(n) for n in st["factors"]], {}
    sm = read_manifest(out, "steepest")
    facs = [Factor(n, lv["low"], lv["high"], base=lv["center"],
                   scale=camp.factor(n).scale if st["scale"] == "auto" else st["scale"])
            for n, lv in sm["ccd_levels"].items()]
    return facs, dict(sm.get("fixed", {}))


def _ccd_design(camp: Campaign, facs: Sequence[Factor]) -> pd.DataFrame:
    """The rotatable design's rows with their seeds: the first seed, each centre replicate its own."""
    design = ccdmod.ccd_design(facs, n_center=camp.stage("ccd")["n_center"])
    seeds = camp.seeds
    centre = design["point_type"] == "center"
    design["seed"] = seeds[0]
    design.loc[centre, "seed"] = [replicate_seed(seeds, i) for i in range(centre.sum())]
    return design


def _ccd_info(model: RSMResult, opt: Optimum | None, notes: Sequence[str], elim: bool, alpha: float,
              fixed: dict[str, Any]) -> dict[str, Any]:
    """What ccd_model.json holds (before verification): the fit, warnings, elimination, optimum and adequacy."""
    info = model.to_dict()
    info["warnings"] = [*notes, *info["warnings"]]
    info["elimination"] = {"on": bool(elim), "alpha_out": float(alpha)}
    info["optimum"] = opt.to_dict() if opt is not None else None
    info["fixed"] = fixed
    info["adequacy_warnings"] = model.adequacy()
    info["adequate"] = not info["adequacy_warnings"]
    return info


def _ccd_verification(camp: Campaign, point: Mapping[str, float], target: float, out: Path, fixed: dict[str, Any],
                      execution: Execution) -> dict[str, Any]:
    """Simulate [ccd].verify_replicates runs at the chosen point (actual values): their mean, SD, count and
    relative error against the target."""
    reps = camp.stage("ccd")["verify_replicates"]
    rows = pd.DataFrame([{**point, "seed": s} for s in (camp.seeds * reps)[:reps]])
    ver = simulate_rows(camp, rows, "ccd_verify", out, fixed, execution)
    ok = ver[ver["status"] != "failed"][RESPONSE]
    return {"mean": float(ok.mean()), "sd": float(ok.std(ddof=1)) if len(ok) > 1 else None,
            "n": int(len(ok)), "relative_error": float(abs(ok.mean() - target) / target)}


def _write_ccd(d: Path, table: pd.DataFrame, model: RSMResult, opt: Optimum | None) -> None:
    """ccd_design.csv, ccd_terms.csv, ccd_anova.csv and, with a target contour, ccd_contour.png."""
    d.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(table, d / "ccd_design.csv")
    write_csv_atomic(model.to_frame().reset_index(), d / "ccd_terms.csv")
    write_csv_atomic(model.anova().reset_index(), d / "ccd_anova.csv")
    if opt is not None and opt.contour is not None:
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        opt.plot(ax)
        save(fig, d / "ccd_contour.png")


def ccd(camp: Campaign | None, out: Path, results: Path | None = None, optimize: bool = True,
        target: float | None = None, factor_cols: Sequence[str] = ("A_coded", "B_coded"),
        execution: Execution = Execution(), elimination: bool | None = None, drop_bad_rows: bool = False,
        alpha_out: float | None = None, region: str | None = None) -> CcdOutcome:
    """Rotatable CCD, full quadratic (statsmodels formula), Design-Expert's ANOVA and fit statistics, lack of fit,
    target contour, chosen point (with its 95 % confidence and prediction intervals) and the adequacy check.

    ``alpha_out``: elimination's alpha (default [ccd].alpha_out, 0.10); ``region``: ``"cube"``, ``"sphere"`` or
    ``"axial"`` (default the design's own).  With ``results``, a bad number in the factor or response columns (or
    text in another numeric column, the actual values) is an InputError unless ``drop_bad_rows``;
    the outcome's ``info["warnings"]`` lists the rows left out."""
    out = Path(out)
    d = out / "ccd"
    target, elim, alpha = _ccd_settings(camp, optimize, target, elimination, alpha_out, region)
    fixed: dict[str, Any] = {}
    facs: list[Factor] | None = None
    notes: list[str] = []
    if results is not None:
        table, notes = _read_results(results, [*factor_cols, RESPONSE], numeric=[*factor_cols, RESPONSE],
                                     numeric_like="text", drop_bad_rows=drop_bad_rows)
    else:
        if camp is None:
            raise SpecError("ccd needs the campaign SPEC (or --results)")
        facs, fixed = _ccd_factors(camp, out)
        table = simulate_rows(camp, _ccd_design(camp, facs), "ccd", out, fixed, execution)
        factor_cols = [f"{f.name}_coded" for f in facs]
    model, opt = analyse_ccd_table(table, factor_cols=tuple(factor_cols), response=RESPONSE,
                                   target=target if optimize else None, elimination=elim, factors=facs,
                                   alpha=alpha, region=region)
    _write_ccd(d, table, model, opt)
    info = _ccd_info(model, opt, notes, elim, alpha, fixed)
    if optimize and opt is not None and camp is not None and results is None and opt.actual:
        info["verification"] = _ccd_verification(camp, opt.actual, cast(float, target), out, fixed,
                                                  execution)  # optimize: target is set
    figures.write_ccd(d, model, opt, table, facs)
    res = CcdOutcome(model, opt, info)
    man = base_manifest(camp, "ccd")
    man.update({"model": info, "results": str(results) if results else str(d / "results.csv"),
                "calibrated": {**fixed, **(opt.actual or {})} if opt is not None else None,
                "adequate": info["adequate"], "adequacy_warnings": info["adequacy_warnings"],
                "warnings": res.warnings})
    write_json(d / "ccd_model.json", info)
    write_json(d / "manifest.json", man)
    return res


# ------------------------------------------------------------------ verification
def verify(camp: Campaign, out: Path, measured: Path | None = None, results: Path | None = None,
           execution: Execution = Execution(), drop_bad_rows: bool = False):
    """The calibrated parameters at every measured condition: simulated vs measured, relative error, parity.

    A bad number in the measured or results table is an InputError unless ``drop_bad_rows``; the returned
    table's ``attrs["warnings"]`` lists the rows left out."""
    out = Path(out)
    st = camp.stage("verify")
    cond = st["condition"]
    mpath = Path(measured) if measured else (camp.resolve(st["measured"]) if st["measured"] else Path(""))
    if not str(mpath) or not mpath.is_file():
        raise SpecError(f"verify: measured data file {str(mpath)!r} not found: give --measured or "
                        f"[verify].measured")
    meas, notes = _read_results(mpath, [cond, st["measured_column"]], numeric=[cond, st["measured_column"]],
                                drop_bad_rows=drop_bad_rows, what="measured data")
    calibrated: dict[str, Any] = {}
    if (out / "ccd" / "manifest.json").exists():
        calibrated = dict(read_manifest(out, "ccd").get("calibrated") or {})
    if results is not None:
        table, more = _read_results(results, [cond, RESPONSE], numeric=[cond, RESPONSE],
                                    drop_bad_rows=drop_bad_rows)
        notes += more
    else:
        rows = pd.DataFrame([{cond: float(c), "seed": s} for c in meas[cond] for s in
                             (camp.seeds * st["replicates"])[:st["replicates"]]])
        table = simulate_rows(camp, rows, "verify", out, calibrated, execution)
    ok = table[table.get("status", pd.Series(["ok"] * len(table))) != "failed"]
    sim = ok.groupby(cond)[RESPONSE].agg(["mean", "std", "count"]).reset_index()
    t = meas[[cond, st["measured_column"]]].rename(columns={st["measured_column"]: "measured_N"})
    t = t.merge(sim.rename(columns={"mean": "simulated_N", "std": "simulated_sd", "count": "n"}), on=cond,
                how="left")
    t["relative_error"] = (t["simulated_N"] - t["measured_N"]).abs() / t["measured_N"]
    d = out / "verify"
    d.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(t, d / "verify.csv")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.errorbar(t["measured_N"], t["simulated_N"], yerr=t["simulated_sd"].fillna(0), fmt="o", capsize=3)
    lim = [0, 1.1 * float(np.nanmax(t[["measured_N", "simulated_N"]].values))]
    ax.plot(lim, lim, "k--", lw=1)
    for _, r in t.iterrows():
        ax.annotate(f"{r[cond]:g}", (r["measured_N"], r["simulated_N"]), textcoords="offset points", xytext=(5, 5))
    ax.set_xlabel("measured F_max (N)")
    ax.set_ylabel("simulated F_max (N)")
    save(fig, d / "parity.png")
    man = base_manifest(camp, "verify")
    man.update({"calibrated": calibrated, "measured": str(mpath), "table": t.to_dict(orient="records"),
                "rmse_N": float(np.sqrt(np.nanmean((t["simulated_N"] - t["measured_N"]) ** 2)))})
    man["warnings"] = notes
    write_json(d / "manifest.json", man)
    t.attrs["warnings"] = notes
    return t


def _read_results(path: Path, required: Sequence[str], **kw) -> tuple[pd.DataFrame, list[str]]:
    """A stored table, checked (calib.stages.tables.read_table): the table and the notes for the console."""
    from .tables import read_table

    return read_table(path, required, **kw)
