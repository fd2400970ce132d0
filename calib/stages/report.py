"""`calib report DIR`: every stage's manifest, tables and figures as one document, report.html and report.md.

The stages' files are read into a plain document (sections of a decision sentence, facts, tables of formatted
cells, figures and warnings); report.html is rendered from a Jinja2 template (calib/templates/report.html.j2),
report.md from the same document (for diffs). Numbers have 4 significant digits, p-values 4 decimals; figures are
relative links into the stage folders, so the report stays whole when OUT is moved.
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any, Callable, Sequence, cast

import pandas as pd

from ..errors import InputError
from ..io import atomic_write_text
from .document import (NA, Document, Figure, Section, Table, _csv, _figures, _finite, _interval, _names,
                       _read_json, _response, _setting, _warnings, num, pct, plain, pval, table, text)
from .figures import unit_of
from .report_calibrate import calibrate_section
from .report_loop import loop_section

TEMPLATE_DIR = Path(__file__).resolve().parents[1] / "templates"
TEMPLATE = "report.html.j2"

STAGES = [("single_factor", "Single-factor screening (one-way ANOVA)"),
          ("steepest", "Steepest ascent"),
          ("ccd", "Central composite design and response surface"),
          ("verify", "Verification against measurements")]


# the stages after the workflow, each with its own section builder, in this order
OWN: dict[str, Callable[[Path, dict], Section]] = {"calibrate": calibrate_section, "loop": loop_section}


# ------------------------------------------------------------------ helpers
def _term(label: str) -> str:
    return str(label).replace("^2", "²").replace("^3", "³")


def _significance(p, alpha: float) -> str:
    if not _finite(p):
        return NA
    if p < min(alpha, 0.01):
        return "significant (p < 0.01)"
    return f"significant (p < {alpha:g})" if p < alpha else "not significant"


# ------------------------------------------------------------------ stages
def _single_factor(out: Path, man: dict) -> Section:
    alpha = float(man.get("alpha", 0.05))
    resp = man.get("response", "f_max_N")
    sig = list(man.get("significant", []))
    fixed = man.get("fixed", {}) or {}
    rows, levels = man.get("table", []), []
    one = len(sig) == 1
    if sig:
        decision = (f"At α = {alpha:g}, {_names(sig)} {'is' if one else 'are'} significant for {_response(resp)} "
                    f"(one-way ANOVA) and {'goes' if one else 'go'} on to the steepest ascent")
    else:
        decision = f"No factor is significant for {_response(resp)} at α = {alpha:g} (one-way ANOVA)"
    if not sig:
        decision += "; name the factors to climb in [steepest].factors."
    elif fixed:
        held = "stays at its base value" if len(fixed) == 1 else "stay at their base values"
        decision += f"; {_names(list(fixed))} {held}."
    else:
        decision += "."
    anova = table("One-way ANOVA of each factor's sweep",
                  [("Factor", ""), ("Unit", ""), ("df between", ""), ("df within", ""), ("F-value", ""),
                   ("p-value", ""), ("Significance", "")],
                  [[r["factor"], unit_of(r["factor"]) or "–", r["df_between"], r["df_within"], r["F"], pval(r["p"]),
                    _significance(r["p"], alpha)] for r in rows],
                  numeric=[False, False, True, True, True, True, False],
                  highlight=[r["factor"] in sig for r in rows])
    for r in rows:
        for lv in r.get("levels", []):
            n = lv.get("n") or 0
            se = lv["sd"] / math.sqrt(n) if _finite(lv.get("sd")) and n > 1 else None
            levels.append([r["factor"], lv["value"], unit_of(r["factor"]) or "–", lv["mean"], lv["sd"], se, n,
                           pct(lv["frac_cut"]) if _finite(lv.get("frac_cut")) else "–"])
    runit = unit_of(resp)
    cols = [("Factor", ""), ("Level", ""), ("Unit", ""), ("Mean", runit), ("SD", runit), ("SE", runit), ("n", ""),
            ("Cut through", "%")]
    if all(r[-1] == "–" for r in levels):  # no cut column in the results
        cols, levels = cols[:-1], [r[:-1] for r in levels]
    level_t = table(f"Mean {_response(resp)} per level", cols, levels,
                    numeric=[False, True, False, True, True, True, True, True][:len(cols)])
    sec = Section("single_factor", "", decision, tables=[anova, level_t])
    if man.get("factors"):
        sec.tables.insert(0, table("Factors screened", [("Factor", ""), ("Unit", ""), ("Scale", ""), ("Low", ""),
                                                        ("High", ""), ("Base", "")],
                                   [[f["name"], unit_of(f["name"]) or "–", f.get("scale", "–"), f.get("low"),
                                     f.get("high"), f.get("base") if _finite(f.get("base")) else "–"]
                                    for f in man["factors"]],
                                   numeric=[False, False, False, True, True, True]))
    if fixed:
        sec.tables.append(table("Base values held by the factors that are not significant",
                                [("Parameter", ""), ("Value", ""), ("Unit", "")],
                                [[k, v, unit_of(k) or "–"] for k, v in fixed.items()], numeric=[False, True, False]))
    sec.figures = _figures(out, "single_factor", [("main_effects.png", "Main effects: mean ± SD per level.")])
    return sec


def _steepest(out: Path, man: dict) -> Section:
    resp, target = man.get("response", "f_max_N"), man.get("target")
    runit = unit_of(resp)
    levels = man.get("ccd_levels", {}) or {}
    names = list(levels)
    rows = man.get("table", [])
    best = man.get("best_step")
    steps = man.get("ccd_steps", [])
    brow: dict[str, Any] = next((r for r in rows if r.get("step") == best), {})
    decision = (f"Step {best} ({_setting({n: brow.get(n) for n in names})}) comes closest to the target "
                f"{num(target)} {runit} (mean {num(brow.get('mean'))} {runit}, relative error "
                f"{num(brow.get('rel_error_pct'))} %)")
    if len(steps) == 3:
        decision += f"; steps {steps[0]} and {steps[2]} set the CCD's −1 and +1 levels."
    else:
        decision += "."
    path = table("Steepest-ascent path",
                 [("Step", ""), *[(n, unit_of(n)) for n in names], (f"Mean {_response(resp)}", runit),
                  ("SD", runit), ("n", ""), ("Relative error", "%")],
                 [[r.get("step"), *[r.get(n) for n in names], r.get("mean"),
                   r.get("sd") if _finite(r.get("sd")) else "–", r.get("n"), r.get("rel_error_pct")] for r in rows],
                 highlight=[r.get("step") == best for r in rows],
                 note=f"Relative error = |mean − target| / target, target {num(target)} {runit}.")
    lv = table("Levels of the central composite design",
               [("Factor", ""), ("Unit", ""), ("−1 (low)", ""), ("0 (centre)", ""), ("+1 (high)", "")],
               [[n, unit_of(n) or "–", v["low"], v["center"], v["high"]] for n, v in levels.items()],
               numeric=[False, False, True, True, True])
    sec = Section("steepest", "", decision, tables=[path, lv])
    d = man.get("direction")
    if d:
        sec.tables.append(table(f"Direction ({d.get('source', 'spec')}), coded units per step",
                                [("Factor", ""), ("Unit vector", ""), ("Increment per step", "coded")],
                                [[k, v, (d.get("increments") or {}).get(k)] for k, v in d.get("unit", {}).items()],
                                numeric=[False, True, True]))
    if man.get("fixed"):
        sec.tables.append(table("Held fixed", [("Parameter", ""), ("Value", ""), ("Unit", "")],
                                [[k, v, unit_of(k) or "–"] for k, v in man["fixed"].items()],
                                numeric=[False, True, False]))
    sec.figures = _figures(out, "steepest")
    return sec


_BLANK = {"Residual": ("F", "p"), "Pure Error": ("F", "p"), "Cor Total": ("mean_sq", "F", "p")}


def _anova_rows(out: Path, model: dict) -> tuple[list[dict], str]:
    """Design-Expert's ANOVA rows: ccd_anova.csv, else the model's ``anova``, else Type II + lack of fit."""
    a = _csv(out / "ccd" / "ccd_anova.csv")
    if a is not None:
        return a.to_dict(orient="records"), "Type III (partial) sums of squares"
    if model.get("anova"):
        return [{**r, "p": r.get("p", r.get("PR(>F)"))} for r in model["anova"]], "Type III (partial) sums of squares"
    rows: list[dict[str, Any]] = [{"source": "Model", "sum_sq": None, "df": model.get("df_model"), "mean_sq": None,
                                   "F": model.get("model_F"), "p": model.get("model_p")}]
    resid = None
    for r in model.get("anova_type2", []):
        ms = r["sum_sq"] / r["df"] if _finite(r.get("sum_sq")) and r.get("df") else None
        row = {"source": r["source"], "sum_sq": r.get("sum_sq"), "df": r.get("df"), "mean_sq": ms,
               "F": r.get("F"), "p": r.get("PR(>F)")}
        if r["source"] == "Residual":
            resid = row
        else:
            rows.append(row)
    lof = model.get("lack_of_fit") or {}
    if resid is not None:
        rows.append(resid)
        if _finite(model.get("model_F")) and _finite(resid["mean_sq"]):
            rows[0]["mean_sq"] = model["model_F"] * resid["mean_sq"]
            rows[0]["sum_sq"] = rows[0]["mean_sq"] * (model.get("df_model") or 0)
    if lof:
        rows.append({"source": "Lack of Fit", "sum_sq": lof.get("ss_lof"), "df": lof.get("df_lof"),
                     "mean_sq": lof["ss_lof"] / lof["df_lof"] if lof.get("df_lof") else None,
                     "F": lof.get("F"), "p": lof.get("p")})
        rows.append({"source": "Pure Error", "sum_sq": lof.get("ss_pe"), "df": lof.get("df_pe"),
                     "mean_sq": lof["ss_pe"] / lof["df_pe"] if lof.get("df_pe") else None, "F": None, "p": None})
    if resid is not None and _finite(rows[0]["sum_sq"]):
        rows.append({"source": "Cor Total", "sum_sq": rows[0]["sum_sq"] + resid["sum_sq"],
                     "df": model.get("n_runs", 0) - 1, "mean_sq": None, "F": None, "p": None})
    return rows, "Type II sums of squares"


def _coding(design: pd.DataFrame | None, model: dict) -> list | None:
    """Factors of the coded columns (inferred from the design's actual-value columns), or None."""
    if design is None:
        return None
    from ..stats import infer_factors

    try:
        return infer_factors(design, list(model.get("factor_cols", [])), model.get("response", "f_max_N"))
    except (KeyError, ValueError, TypeError):
        return None


def _ccd_decision(model: dict, opt: dict | None, adequacy: Sequence[str]) -> str:
    """The CCD's decision sentence: the model's and lack of fit's significance, where the target is met, and
    whether the model passes the adequacy check."""
    resp = model.get("response", "f_max_N")
    runit = unit_of(resp)
    mp: Any  # p-values or None: _finite() guards the comparisons
    lp: Any
    mp, lp = model.get("model_p"), model.get("lack_of_fit_p")
    dec = [f"The quadratic model of {_response(resp)} is "
           + (("significant" if mp < 0.05 else "not significant") + f" (F = {num(model.get('model_F'))}, "
              f"p = {pval(mp)})" if _finite(mp) else "without an F test")]
    dec.append("lack of fit is " + (("significant" if lp < 0.05 else "not significant") + f" (p = {pval(lp)})"
                                    if _finite(lp) else "not tested"))
    if opt and opt.get("actual"):
        dec.append(f"{_response(resp)} = {num(opt['target'])} {runit} is met nearest the design centre at "
                   f"{_setting(opt['actual'])}")
    elif opt:
        dec.append(f"{_response(resp)} = {num(opt['target'])} {runit} is met nearest the centre at coded "
                   + ", ".join(f"{k} = {num(v)}" for k, v in opt.get("coded", {}).items()))
    decision = "; ".join(dec)
    if adequacy:
        return decision + " — but the model fails the adequacy check (warnings below)" + (
            ", so test this point before trusting it." if opt else ".")
    return decision + "."


def _ccd_facts(model: dict) -> list[tuple[str, str]]:
    """The model's equation, its runs and degrees of freedom, and the backward elimination."""
    resp = model.get("response", "f_max_N")
    facts = [("Model", f"{_response(resp)} ({unit_of(resp)}) = " + _equation(model) if model.get("terms") else NA),
             ("Runs", f"{model.get('n_runs', NA)} ({model.get('df_model', NA)} model df, "
                      f"{model.get('df_resid', NA)} residual df)")]
    el = model.get("elimination") or {}
    if el:
        facts.append(("Backward elimination", f"on, α out {num(el.get('alpha_out'))}" if el.get("on") else "off"))
    if model.get("eliminated"):
        facts.append(("Eliminated (backward, hierarchical)",
                      ", ".join(f"{e['term']} (p = {pval(e.get('p'))})" for e in model["eliminated"])))
    return facts


def _coding_table(design: pd.DataFrame, facs: Sequence, model: dict) -> Table:
    """Each factor's actual values at the coded levels −α, −1, 0, +1 and +α (α: the design's largest |coded|)."""
    from ..design.factors import coded_to_actual

    alpha = max(float(design[c].abs().max()) for c in model.get("factor_cols", []))
    return table(
        "Factors and their coding",
        [("Factor", ""), ("Name", ""), ("Unit", ""), ("Scale", ""), (f"−α ({num(alpha)})", ""), ("−1", ""),
         ("0", ""), ("+1", ""), (f"+α ({num(alpha)})", "")],
        [[L, f.name, unit_of(f.name) or "–", f.scale, *[coded_to_actual(c, f) for c in (-alpha, -1, 0, 1, alpha)]]
         for L, f in zip(model.get("letters", {}), facs)],
        numeric=[False, False, False, False, True, True, True, True, True])


def _anova_table(out: Path, model: dict) -> Table:
    """Design-Expert's ANOVA table (:func:`_anova_rows`), the model's and lack of fit's significance noted."""
    resp = model.get("response", "f_max_N")
    runit = unit_of(resp)
    sq = f"{runit}²" if runit else ""
    rows, kind = _anova_rows(out, model)
    cells, hl = [], []
    for r in rows:
        src = str(r.get("source"))
        blank = _BLANK.get(src, ())
        note = ""
        if src in ("Model", "Lack of Fit") and _finite(r.get("p")):
            note = "significant" if r["p"] < 0.05 else "not significant"
        cells.append([_term(src), r.get("sum_sq"), num(r.get("df")) if _finite(r.get("df")) else "",
                      "" if "mean_sq" in blank else r.get("mean_sq"), "" if "F" in blank else r.get("F"),
                      "" if "p" in blank else pval(r.get("p")), note])
        hl.append(src == "Model")
    return table(f"ANOVA for the quadratic model of {_response(resp)} ({kind})",
                 [("Source", ""), ("Sum of squares", sq), ("df", ""), ("Mean square", sq),
                  ("F-value", ""), ("p-value", ""), ("", "")], cells,
                 numeric=[False, True, True, True, True, True, False], highlight=hl)


def _fit_table(model: dict) -> Table:
    """Std. Dev., mean, C.V., PRESS and the R² family, from ``fit_statistics`` or the model's own keys."""
    runit = unit_of(model.get("response", "f_max_N"))
    sq = f"{runit}²" if runit else ""
    fs = dict(model.get("fit_statistics") or {})
    for k in ("r2", "adj_r2", "pred_r2", "press"):
        fs.setdefault(k, model.get(k))
    labels = [("std_dev", "Std. Dev.", runit), ("mean", "Mean", runit), ("cv_pct", "C.V.", "%"),
              ("press", "PRESS", sq), ("r2", "R²", ""), ("adj_r2", "Adjusted R²", ""),
              ("pred_r2", "Predicted R²", ""), ("adeq_precision", "Adeq Precision", "")]
    return table("Fit statistics", [("Statistic", ""), ("Value", ""), ("Unit", "")],
                 [[lab, fs.get(k), u or "–"] for k, lab, u in labels if k in fs], numeric=[False, True, False])


def _coefficient_table(model: dict) -> Table:
    """The coded coefficients with their standard errors, 95 % confidence intervals (t on the residual df), t and p."""
    from scipy import stats

    runit = unit_of(model.get("response", "f_max_N"))
    df_r = model.get("df_resid") or 0
    t975 = float(stats.t.ppf(0.975, df_r)) if df_r > 0 else float("nan")
    crow = []
    for t in model.get("terms", []):
        se = t.get("std_err")
        lo = t["coef"] - t975 * se if _finite(se) and _finite(t975) else None
        hi = t["coef"] + t975 * se if _finite(se) and _finite(t975) else None
        crow.append([_term(t["term"]), t["coef"], se, lo, hi, t.get("t"), pval(t.get("p"))])
    return table("Coefficients in terms of coded factors",
                 [("Term", ""), ("Estimate", runit), ("Std. error", runit), ("95 % CI low", runit),
                  ("95 % CI high", runit), ("t-value", ""), ("p-value", "")], crow)


def _optimum_tables(model: dict, opt: dict) -> list[Table]:
    """The chosen point in coded and actual units, and the prediction there (intervals, region, verification)."""
    runit = unit_of(model.get("response", "f_max_N"))
    coded, actual = opt.get("coded") or {}, opt.get("actual") or {}
    letter = {col: L for L, col in model.get("letters", {}).items()}
    names = list(actual) or list(coded)
    orow = [[letter.get(col, col), name, unit_of(name) or "–", c, actual.get(name, NA)]
            for (col, c), name in zip(coded.items(), names)]
    point = table(f"Chosen point ({str(opt.get('rule', '')).replace('_', ' ')})",
                  [("Factor", ""), ("Name", ""), ("Unit", ""), ("Coded", ""), ("Actual", "")], orow,
                  numeric=[False, False, False, True, True])
    q = [["Target", opt.get("target"), runit], ["Predicted", opt.get("predicted"), runit]]
    for key, lab in (("ci95", "95 % confidence interval"), ("pi95", "95 % prediction interval")):
        iv = _interval(opt.get(key))
        if iv:
            q.append([lab, f"{num(iv[0])} – {num(iv[1])}", runit])
    q.append(["Distance from the centre", opt.get("distance_coded"), "coded"])
    region = opt.get("region") or {}
    if region.get("label") or region.get("name"):
        q.append(["Search region", str(region.get("label") or region.get("name")), "coded"])
    if "outside_factorial_range" in opt:
        q.append(["Outside the factorial range (±1)", "yes" if opt["outside_factorial_range"] else "no", "–"])
    q.append(["Optimiser converged", "yes" if opt.get("success") else "no", "–"])
    v = model.get("verification")
    if v:
        q.append([f"Verification runs (n = {v.get('n')}), mean", v.get("mean"), runit])
        q.append(["Verification relative error", pct(v.get("relative_error")), "%"])
    return [point, table("Prediction at the chosen point", [("Quantity", ""), ("Value", ""), ("Unit", "")],
                         q, numeric=[False, True, False])]


def _runs_table(diag: pd.DataFrame | None, design: pd.DataFrame | None, model: dict) -> Table | None:
    """The design runs with their diagnostics (ccd_diagnostics.csv), else the bare design; None without either."""
    runit = unit_of(model.get("response", "f_max_N"))
    if diag is not None:
        fcols = list(model.get("factor_cols", []))
        acols = [c for c in diag.columns if c not in fcols and c not in (
            "run", "actual", "predicted", "residual", "leverage", "studentized_internal", "studentized_external",
            "cooks_distance")]
        cols = [("Run", ""), *[(f"{L} (coded)", "") for L in model.get("letters", {})],
                *[(c, unit_of(c)) for c in acols], ("Actual", runit), ("Predicted", runit), ("Residual", runit),
                ("Leverage", ""), ("Ext. studentized residual", ""), ("Cook's distance", "")]
        rows_ = [[r["run"], *[r[c] for c in fcols], *[r[c] for c in acols], r["actual"], r["predicted"],
                  r["residual"], r["leverage"], r["studentized_external"], r["cooks_distance"]]
                 for r in diag.to_dict(orient="records")]
        return table("Design runs and diagnostics", cols, rows_)
    if design is not None:
        return table("Design runs", [(c, unit_of(c)) for c in design.columns],
                     design.astype(object).where(design.notna(), "–").values.tolist(),
                     numeric=[pd.api.types.is_numeric_dtype(design[c]) for c in design.columns])
    return None


def _ccd_figures(out: Path, opt: dict | None) -> list[Figure]:
    """The CCD's figures; without a target the actual-units contour shows the surface and design points only."""
    figs = _figures(out, "ccd", [("ccd_contour.png", "Target contour (coded units).")])
    if not opt:
        for f in figs:
            if f.src.endswith("ccd_contour_actual.png"):
                f.caption = ("Contours of the predicted response over the two factors in actual units (labelled "
                             "levels); dots: the design points (numbers: replicates).")
    return figs


def _ccd(out: Path, man: dict) -> Section:
    """The CCD section from ccd_model.json (else the manifest's model), ccd_design.csv and ccd_diagnostics.csv."""
    d = out / "ccd"
    model = _read_json(d / "ccd_model.json") if (d / "ccd_model.json").is_file() else dict(man.get("model") or {})
    design = _csv(d / "ccd_design.csv")
    facs = _coding(design, model)
    opt = model.get("optimum") or man.get("model", {}).get("optimum")
    adequacy = _warnings(man.get("adequacy_warnings"), model.get("adequacy_warnings"))
    sec = Section("ccd", "", _ccd_decision(model, opt, adequacy), facts=_ccd_facts(model))
    if facs:
        sec.tables.append(_coding_table(cast(pd.DataFrame, design), facs, model))  # facs: design is set
    sec.tables += [_anova_table(out, model), _fit_table(model), _coefficient_table(model)]
    if opt:
        sec.tables += _optimum_tables(model, opt)
    runs = _runs_table(_csv(d / "ccd_diagnostics.csv"), design, model)
    if runs is not None:
        sec.tables.append(runs)
    sec.figures = _ccd_figures(out, opt)
    sec.warnings = _warnings(adequacy, man.get("warnings"), model.get("warnings"), (opt or {}).get("warnings"))
    return sec


def _equation(model: dict) -> str:
    terms = model.get("terms", [])
    s = ""
    for t in terms:
        c = t.get("coef")
        name = "" if t["term"] == "Intercept" else " " + _term(t["term"])
        if not s:
            s = f"{num(c)}{name}"
        else:
            s += f" {'−' if _finite(c) and c < 0 else '+'} {num(abs(c)) if _finite(c) else NA}{name}"
    letters = model.get("letters", {})
    return s + (" (coded: " + ", ".join(f"{k} = {v}" for k, v in letters.items()) + ")" if letters else "")


def _verify(out: Path, man: dict) -> Section:
    t = _csv(out / "verify" / "verify.csv")
    rows = t.to_dict(orient="records") if t is not None else man.get("table", [])
    cond = next((k for k in (rows[0] if rows else {}) if k not in (
        "measured_N", "simulated_N", "simulated_sd", "n", "relative_error")), "condition")
    worst = max((r for r in rows if _finite(r.get("relative_error"))), key=lambda r: r["relative_error"],
                default=None)
    decision = f"With the calibrated parameters the simulation gives an RMSE of {num(man.get('rmse_N'))} N"
    if worst is not None:
        decision += (f"; the largest relative error is {pct(worst['relative_error'])} % at {cond} = "
                     f"{plain(worst[cond])}{(' ' + unit_of(cond)) if unit_of(cond) else ''}.")
    else:
        decision += "."
    sec = Section("verify", "", decision)
    sec.tables.append(table("Measured vs simulated peak cutting force",
                            [(cond, unit_of(cond)), ("Measured F_max", "N"), ("Simulated F_max", "N"), ("SD", "N"),
                             ("n", ""), ("Relative error", "%")],
                            [[r.get(cond), r.get("measured_N"), r.get("simulated_N"),
                              r.get("simulated_sd") if _finite(r.get("simulated_sd")) else "–",
                              r.get("n") if _finite(r.get("n")) else "–", pct(r.get("relative_error"))]
                             for r in rows], numeric=[True] * 6))
    cal = man.get("calibrated") or {}
    if cal:
        sec.tables.append(table("Calibrated parameters", [("Parameter", ""), ("Value", ""), ("Unit", "")],
                                [[k, v, unit_of(k) or "–"] for k, v in cal.items()], numeric=[False, True, False]))
    sec.facts.append(("Measurements", str(man.get("measured", NA))))
    sec.figures = _figures(out, "verify", [("parity.png", "Simulated vs measured F_max (error bars: ± one SD of "
                                                          "the seeds); the dashed line is simulated = measured.")])
    return sec


def _extra(d: Path, man: dict) -> Section:
    """Any other stage that describes itself: title, summary lines as plain text, its figures."""
    sec = Section(d.name, str(man.get("title", d.name)), "; ".join(map(text, man["summary_lines"][:1])) or "–")
    sec.facts = [("", text(ln)) for ln in man["summary_lines"][1:]]
    sec.figures = [Figure(f"{d.name}/{f.name}", f"{f.stem.replace('_', ' ').capitalize()}.")
                   for f in sorted(d.glob("*.png"))]
    sec.warnings = _warnings([text(w) for w in man.get("warnings") or []])
    return sec


def _identity(rows: list[tuple[str, dict]], template_id: str) -> Table:
    from .. import __version__

    out = []
    for title, man in rows:
        eng = man.get("engine")
        if not eng:
            engine = "none: stored results analysed"
        elif "error" in eng:
            engine = f"not available ({eng['error']})"
        else:
            engine = ", ".join(f"{k} {v}" for k, v in eng.items())
        out.append([title, engine, str(man.get("template_hash") or "–"), str(man.get("results") or "–")])
    return table(f"Engine and templates (calib {__version__}; report template {template_id})",
                 [("Stage", ""), ("Engine", ""), ("Deck templates (hash)", ""), ("Results analysed", "")], out,
                 numeric=[False] * 4)


def _template_id() -> str:
    data = (TEMPLATE_DIR / TEMPLATE).read_bytes()
    return f"{TEMPLATE} sha256:{hashlib.sha256(data).hexdigest()[:16]}"


def build_document(out: Path) -> Document:
    """Read every stage found in OUT into a :class:`Document`; InputError when OUT has none."""
    out = Path(out)
    known = {s for s, _ in STAGES}
    found = [(s, t) for s, t in STAGES if (out / s / "manifest.json").is_file()]
    extra = []
    if out.is_dir():
        for d in sorted((p for p in out.iterdir() if p.is_dir() and p.name not in known),
                        key=lambda p: (list(OWN).index(p.name) if p.name in OWN else len(OWN), p.name)):
            if (d / "manifest.json").is_file():
                man = _read_json(d / "manifest.json")
                if d.name in OWN or "summary_lines" in man:
                    extra.append((d, man))
    if not found and not extra:
        raise InputError(f"{out}: no stage manifests found (run calib single-factor/steepest/ccd/verify, "
                         f"calibrate or loop with --out {out} first)")
    builders = {"single_factor": _single_factor, "steepest": _steepest, "ccd": _ccd, "verify": _verify}
    sections, ident = [], []
    for stage, title in found:
        man = _read_json(out / stage / "manifest.json")
        sec = builders[stage](out, man)
        sec.title = title
        if stage != "ccd":
            sec.warnings = _warnings(sec.warnings, man.get("warnings"), man.get("adequacy_warnings"))
        src = man.get("results")
        if src and stage != "verify":
            sec.facts.insert(0, ("Results analysed", str(src)))
        if man.get("campaign"):
            seeds = ", ".join(map(str, man.get("seeds") or [])) or "–"
            sec.facts[:0] = [("Campaign", str(man["campaign"])), ("Seeds (packings)", seeds)]
        sections.append(sec)
        ident.append((title, man))
    for d, man in extra:
        sec = OWN[d.name](out, man) if d.name in OWN else _extra(d, man)
        if d.name in OWN and man.get("campaign"):
            sec.facts[:0] = [("Campaign", str(man["campaign"])),
                             ("Seeds (packings)", ", ".join(map(str, man.get("seeds") or [])) or "–")]
        sections.append(sec)
        ident.append((sec.title, man))
    n = 0
    for sec in sections:
        for f in sec.figures:
            n += 1
            f.number = n
    tid = _template_id()
    return Document(f"calib report: {out.resolve().name}", sections, _identity(ident, tid), tid)


# ------------------------------------------------------------------ rendering
def render_html(doc: Document) -> str:
    """report.html from the Jinja2 template."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATE_DIR)), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    return env.get_template(TEMPLATE).render(doc=doc)


def _md_cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def _md_table(t: Table) -> list[str]:
    head = [f"{lab} ({u})" if u else lab for lab, u in t.columns]
    lines = [f"*{t.caption}*", "",
             "| " + " | ".join(map(_md_cell, head)) + " |",
             "|" + "|".join("---:" if n else ":---" for n in t.numeric) + "|"]
    lines += ["| " + " | ".join(map(_md_cell, r)) + " |" for r in t.rows]
    if t.note:
        lines += ["", t.note]
    return lines + [""]


def render_markdown(doc: Document) -> str:
    """report.md: the same document as plain Markdown (for diffs)."""
    lines = [f"# {doc.title}", "", "## Summary", ""]
    lines += [f"- {s.title}: {s.decision}" for s in doc.sections] + [""]
    for s in doc.sections:
        lines += [f"## {s.title}", "", f"Decision: {s.decision}", ""]
        if s.warnings:
            lines += ["> Warnings:"] + [f"> - {w}" for w in s.warnings] + [""]
        lines += [f"- {k}: {v}" if k else f"- {v}" for k, v in s.facts]
        lines += [""] if s.facts else []
        for t in s.tables:
            lines += _md_table(t)
        for f in s.figures:
            lines += [f"![Figure {f.number}]({f.src})", "", f"Figure {f.number}. {f.caption}", ""]
    lines += ["## Engine and templates", ""] + _md_table(doc.identity)
    return "\n".join(lines).rstrip() + "\n"


def write_report(out: Path) -> Path:
    """Write OUT/report.md and OUT/report.html (atomically); returns the Markdown path."""
    out = Path(out)
    doc = build_document(out)
    html_text = render_html(doc)
    path = atomic_write_text(out / "report.md", render_markdown(doc))
    atomic_write_text(out / "report.html", html_text)
    return path
