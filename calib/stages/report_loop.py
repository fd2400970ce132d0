"""The loop's section of `calib report`: OUT/loop/loop.json as a decision, facts, tables and captioned figures.

Reads the keys of the model comparison (``decision``, ``level``, ``structure``, ``comparison``, ``noise``,
``validation``) when loop.json has them, the covariate tests and the errors (``covariate_tests``,
``error_before``/``error_after``) in any case; docs/loop.md describes every key.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from .document import (NA, Figure, Section, Table, _finite, _names, _read_json, _response, _warnings, num, pct,
                       plain, pval, sentence, table, text)
from .figures import FIGURES, unit_of

TITLE = "Closing the loop: residuals, the missing effect and re-calibration"
BASELINES = {"line": "a straight line", "power_law": "a power law"}
FIT_LABELS = {"loop": "Loop (nested)", "recalibration": "Re-calibration alone", "line": "Straight line",
              "power_law": "Power law"}


def _m(d: Any, *keys: str) -> Any:
    """``d[k1][k2]...``, None where a level is missing or not a mapping."""
    for k in keys:
        if not isinstance(d, Mapping):
            return None
        d = d.get(k)
    return d


def _rows(v: Any) -> list[Mapping[str, Any]]:
    return [r for r in v if isinstance(r, Mapping)] if isinstance(v, list) else []


def _ci(v: Any, scale=num) -> str:
    """``lo – hi`` of a two-number interval, else "–"."""
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(_finite(x) for x in v):
        return f"{scale(v[0])} – {scale(v[1])}"
    return "–"


def _percent(v: Any) -> str:
    """A fraction as a percentage without trailing zeros (an interval's ends): -7, 11.5."""
    return plain(100 * float(v)) if _finite(v) else NA


def _or_dash(v: Any) -> Any:
    return v if _finite(v) else "–"


def _yes(v: Any) -> str:
    return "–" if v is None else ("yes" if v else "no")


# ------------------------------------------------------------------ the decision
def _structured(lj: Mapping) -> bool | None:
    s = _m(lj, "structure", "structured")
    return bool(s) if s is not None else (None if lj.get("structured") is None else bool(lj["structured"]))


def _model(lj: Mapping, name: str | None) -> Mapping[str, Any]:
    return next((r for r in _rows(_m(lj, "comparison", "models")) if r.get("name") == name), {})


def _strength(lj: Mapping, name: str | None) -> tuple[str | None, Any, Any]:
    """(key, value, 95 % interval) of an effect's re-calibrated strength: the comparison's, else the parameters'."""
    mod = _model(lj, name)
    if mod.get("strength_key"):
        return mod["strength_key"], mod.get("strength"), mod.get("ci95")
    key = _m(lj, "parameters", "effect", "strength")
    return key, _m(lj, "parameters", "after", key) if key else None, None


def _setting(key: str | None, value: Any, ci: Any) -> str:
    if not key:
        return ""
    iv = _ci(ci, plain)
    return f"{key} = {plain(value)}" + (f" (95 % CI {iv})" if iv != "–" else " (no interval in loop.json)")


def _what(lj: Mapping) -> str:
    """What the loop added, or why it added nothing."""
    comp = lj.get("comparison") or {}
    chosen, best = lj.get("chosen"), comp.get("best")
    if chosen:
        kind = lj.get("chosen_kind") or _model(lj, chosen).get("kind")
        what = f"the loop adds {chosen}" + (" (an empirical trend: it describes, it explains nothing)"
                                            if kind == "empirical" else "")
        s = _setting(*_strength(lj, chosen))
        amb = [str(a) for a in comp.get("ambiguous_with") or []]
        return what + (f", re-calibrated to {s}" if s else "") + (
            f", not decisively ahead of {_names(amb)}" if amb else "")
    amb = [str(a) for a in comp.get("ambiguous_with") or []]
    if amb:
        sep = text(comp["separate"]) if comp.get("separate") else ""
        return f"the loop adds no effect: the data are ambiguous between {_names([str(best), *amb])}" + (
            f" ({sep})" if sep else "")
    if best and _model(lj, best).get("kind") == "recalibration":
        s = _setting(*_strength(lj, best))
        return "the loop adds no effect: re-calibration alone accounts for the data" + (f" ({s})" if s else "")
    if _structured(lj) is False:
        lv = lj.get("level") or {}
        off = (f", but the model is off by {_percent(lv.get('relative_level'))} % at every condition (95 % CI "
               f"{_ci(lv.get('ci95'), _percent)} %)") if lv.get("off") else ""
        return "the loop adds no effect: the residual is not structured beyond the noise" + off
    untested = [str(u) for u in comp.get("untested") or []]
    if untested:
        return f"the loop adds no effect: the residual is structured, but {_names(untested)} could not be tested"
    return "the loop adds no effect: the residual is structured, but no candidate explains it"


def _errors(lj: Mapping, u: str) -> str:
    """RMSE before → after (leave-one-condition-out too when it is not nested)."""
    eb, ea = lj.get("error_before") or {}, lj.get("error_after") or {}
    if not _finite(eb.get("rmse")):
        return ""
    if not _finite(ea.get("rmse")):
        return f"RMSE of the calibrated model {plain(eb['rmse'])} {u}"
    s = f"RMSE {plain(eb['rmse'])} → {plain(ea['rmse'])} {u}"
    cvb, cva = _m(eb, "cv", "rmse"), _m(ea, "cv", "rmse")
    if not lj.get("validation") and _finite(cvb) and _finite(cva):
        s += f" (leave-one-condition-out, not nested: {plain(cvb)} → {plain(cva)} {u})"
    return s


def _validation(lj: Mapping, u: str) -> str:
    """The nested leave-one-condition-out of the loop against the best data-only baseline."""
    rmse = _m(lj, "validation", "rmse") or {}
    base = [(rmse[k], k) for k in BASELINES if _finite(rmse.get(k))]
    if not base:
        return ""
    bv, bk = min(base)
    own = next(((rmse[k], k) for k in ("loop", "recalibration") if _finite(rmse.get(k))), None)
    tail = f"{plain(bv)} {u} for {BASELINES[bk]} through the measured means"
    if own is None:
        return f"nested leave-one-condition-out RMSE {tail}"
    who = "the loop's model" if own[1] == "loop" else "re-calibration alone"
    return f"nested leave-one-condition-out RMSE {plain(own[0])} {u} for {who} against {tail}"


def decision(lj: Mapping, u: str) -> str:
    """loop.json's own ``decision``, else one composed from what was added, the errors and the validation."""
    if isinstance(lj.get("decision"), str) and lj["decision"].strip():
        return sentence(text(lj["decision"]))
    return sentence("; ".join(p for p in (_what(lj), _errors(lj, u), _validation(lj, u)) if p))


# ------------------------------------------------------------------ facts
def _level(lv: Mapping) -> str:
    s = f"{_percent(lv.get('relative_level'))} % (95 % CI {_ci(lv.get('ci95'), _percent)} %)"
    s += f", t = {plain(lv.get('t_level'))} on {plain(lv.get('df'))} df, p = {pval(lv.get('p_value'))}"
    return s + (": the model is off at every condition" if lv.get("off") else ": within the noise")


def facts(lj: Mapping, man: Mapping) -> list[tuple[str, str]]:
    """Measured data, structure, level, the comparison's answer, the validation headline, runs, untested covariates."""
    m = lj.get("measured") or {}
    out = [("Measured", f"{len(m.get('conditions') or [])} conditions ({m.get('kind', NA)}) from "
                        f"{m.get('source') or man.get('measured') or NA}; feature {_response(lj.get('feature', ''))}")]
    st = _structured(lj)
    if st is not None:
        out.append(("Residual structured", "yes" if st else "no"))
    if isinstance(lj.get("level"), Mapping):
        out.append(("Level (simulated vs measured, all conditions)", _level(lj["level"])))
    out.append(("Chosen effect", f"{lj['chosen']} ({lj.get('chosen_kind') or 'kind n/a'})" if lj.get("chosen")
                else "none"))
    comp = lj.get("comparison") or {}
    if comp.get("ambiguous_with"):
        out.append(("Ambiguous with", _names([str(a) for a in comp["ambiguous_with"]])))
    if comp.get("separate"):
        out.append(("What would separate them", text(comp["separate"])))
    if comp.get("untested"):
        out.append(("Could not be tested", _names([str(a) for a in comp["untested"]])))
    if _m(lj, "validation", "headline"):
        out.append(("Validation", text(lj["validation"]["headline"])))
    runs = {k: v for k, v in (lj.get("runs") or man.get("runs") or {}).items() if _finite(v)}
    if runs:
        out.append(("Engine runs", ", ".join(f"{k} {int(v)}" for k, v in runs.items())
                    + f" ({int(sum(runs.values()))} in all)"))
    for c in _rows(lj.get("untested_covariates")):
        out.append(("Not tested", f"{c.get('covariate')}: {text(c.get('reason', ''))}"))
    return out


# ------------------------------------------------------------------ tables
def residual_table(lj: Mapping, u: str) -> Table | None:
    """Measured and simulated mean per condition with their scatter and counts, the residual and its se."""
    rows = _rows(lj.get("residuals"))
    if not rows:
        return None

    def se_m(r):
        unknown = not _finite(r.get("measured_sd")) and not (r.get("se_measured") or 0)
        return "unknown" if unknown else r.get("se_measured")

    body = [[str(r.get("condition")), r.get("measured_mean"), _or_dash(r.get("measured_sd")),
             _or_dash(r.get("measured_n")), r.get("simulated_mean"), _or_dash(r.get("simulated_sd")),
             _or_dash(r.get("simulated_n")), r.get("residual"), pct(r.get("relative_error")), se_m(r),
             r.get("se_simulated"), r.get("se")] for r in rows]
    return table(f"Residual of {_response(lj.get('feature', ''))} per condition, with its noise",
                 [("Condition", ""), ("Measured mean", u), ("SD", u), ("n", ""), ("Simulated mean", u), ("SD", u),
                  ("m (packings)", ""), ("Residual", u), ("Relative error", "%"), ("se measured", u),
                  ("se simulated", u), ("se total", u)], body,
                 note="Residual = measured − simulated; relative error = (simulated − measured) / measured; "
                      "se total = √(se measured² + se simulated²).")


def tests_table(lj: Mapping) -> Table | None:
    """The structure family (omnibus and covariate tests under one Holm), else the covariate trend tests."""
    fam = _rows(_m(lj, "structure", "family"))
    if fam:
        return table("Structure tests of the residual beyond re-calibration (Holm over the family)",
                     [("Test", ""), ("Statistic", ""), ("df1", ""), ("df2", ""), ("p-value", ""), ("p (Holm)", ""),
                      ("Significant", "")],
                     [[text(r.get("test", "")), r.get("statistic"), r.get("df1"), r.get("df2"), pval(r.get("p_value")),
                       pval(r.get("p_holm")), _yes(r.get("significant"))] for r in fam],
                     highlight=[bool(r.get("significant")) for r in fam])
    cov = _rows(lj.get("covariate_tests"))
    if not cov:
        return None
    feats = list(dict.fromkeys(str(r.get("feature", "")) for r in cov))
    lead = [("Feature", "")] if len(feats) > 1 else []
    notes = list(dict.fromkeys(text(r["note"]) for r in cov if r.get("note")))
    return table("Trend tests of the residual along each covariate (Holm within each feature)",
                 [*lead, ("Covariate", ""), ("Method", ""), ("Levels", ""), ("Statistic", ""), ("df1", ""),
                  ("df2", ""), ("p-value", ""), ("p (Holm)", ""), ("Significant", "")],
                 [[*([_response(str(r.get("feature", "")))] if lead else []), str(r.get("covariate")),
                   str(r.get("method", "–")), _or_dash(r.get("levels")), r.get("statistic"), r.get("df1"),
                   r.get("df2"), pval(r.get("p_value")), pval(r.get("p_holm")), _yes(r.get("significant"))]
                  for r in cov],
                 numeric=[False] * (len(lead) + 2) + [True] * 6 + [False],
                 highlight=[bool(r.get("significant")) for r in cov], note="; ".join(notes))


def yardstick_table(lj: Mapping, u: str) -> Table | None:
    """The residual's spread against the noise (Cochran Q)."""
    y = lj.get("yardstick")
    if not isinstance(y, Mapping) or not y:
        return None
    rows: list[list[Any]] = [["Residual SD", y.get("residual_sd"), u], ["Noise SD (the yardstick)", y.get("noise_sd"), u],
            ["Measurement CV", pct(y.get("cv_measured")), "%"], ["Measurement df", y.get("df_measured"), ""],
            ["Simulation CV (pooled over packings)", pct(y.get("cv_simulated")), "%"],
            ["Simulation df", y.get("df_simulated"), ""], ["Cochran Q", y.get("Q"), ""], ["Q df", y.get("df1"), ""],
            ["Residual SD / noise SD", y.get("ratio"), ""], ["p-value", pval(y.get("p_value")), ""]]
    return table("Yardstick: the residual's spread against the noise", [("Quantity", ""), ("Value", ""),
                                                                         ("Unit", "")],
                 [[a, b if isinstance(b, str) else num(b), c or "–"] for a, b, c in rows],
                 numeric=[False, True, False])


def models_table(lj: Mapping) -> Table | None:
    """The models compared with their weights, tests and intervals; why each candidate was chosen or set aside."""
    mods = _rows(_m(lj, "comparison", "models"))
    if not mods:
        return None
    best = _m(lj, "comparison", "best")
    notes = [f"{r.get('name')}: {text(r.get('verdict') or r['note'])}" for r in mods
             if r.get("verdict") or r.get("note")]
    return table("Models compared under the propagated noise (weights sum to 1)",
                 [("Model", ""), ("Kind", ""), ("Sign", ""), ("k", ""), ("NLL", ""), ("AIC", ""), ("Weight", ""),
                  ("Likelihood ratio", ""), ("p (Holm)", ""), ("Strength", ""), ("Value", ""), ("95 % CI", ""),
                  ("Testable", "")],
                 [[str(r.get("name")), str(r.get("kind", "–")), _or_dash(r.get("sign")), _or_dash(r.get("k")),
                   r.get("nll"), r.get("aic"), _or_dash(r.get("weight")), _or_dash(r.get("likelihood_ratio")),
                   pval(r.get("p_holm")) if _finite(r.get("p_holm")) else "–", str(r.get("strength_key") or "–"),
                   _or_dash(r.get("strength")), _ci(r.get("ci95")), _yes(r.get("testable"))] for r in mods],
                 numeric=[False, False, True, True, True, True, True, True, True, False, True, True, False],
                 highlight=[r.get("name") == best for r in mods], note="; ".join(notes))


def _by_condition(e: Any) -> dict[str, Mapping[str, Any]]:
    return {str(r.get("condition")): r for r in _rows(_m(e, "per_condition"))}


def errors_table(lj: Mapping, u: str) -> Table | None:
    """Per condition: measured, and the simulated value and relative error before and after (with intervals)."""
    eb, ea = lj.get("error_before") or {}, lj.get("error_after") or {}
    before = _by_condition(eb)
    if not before:
        return None
    cols: list[tuple[str, Any, str]] = [("Before: simulated", _by_condition(eb), "simulated"),
                                        ("Before: relative error", before, "relative_error")]
    if any("ci95" in r for r in before.values()):
        cols.append(("Before: 95 % CI", before, "ci95"))
    alone = _by_condition(eb.get("recalibrated_without_effect"))
    if alone:
        cols.append(("Re-calibration alone: relative error", alone, "relative_error"))
    after = _by_condition(ea)
    if after:
        cols += [("After: simulated", after, "simulated"), ("After: relative error", after, "relative_error")]
        if any("ci95" in r for r in after.values()):
            cols.append(("After: 95 % CI", after, "ci95"))
    confirm = _by_condition(ea.get("simulated"))
    if confirm:
        cols.append(("Confirmation runs: relative error", confirm, "relative_error"))

    def cell(src: Mapping, c: str, key: str):
        v = (src.get(c) or {}).get(key)
        return _ci(v, _percent) if key == "ci95" else pct(v) if key == "relative_error" else v

    rows = [[c, r.get("measured"), *[cell(src, c, key) for _, src, key in cols]] for c, r in before.items()]
    units = [u if key == "simulated" else "%" for _, _, key in cols]
    src_note = text(ea.get("source", "")) if ea else ""
    return table("Errors per condition before and after", [("Condition", ""), ("Measured", u),
                                                           *[(lab, un) for (lab, _, _), un in zip(cols, units)]],
                 rows, note="Relative error = (simulated − measured) / measured."
                 + (f" After: {src_note}." if src_note else ""))


def rmse_table(lj: Mapping, u: str) -> Table | None:
    """RMSE, mean and largest |relative error| of every variant: before, re-calibration alone, after, cross-validated."""
    eb, ea = lj.get("error_before") or {}, lj.get("error_after") or {}
    variants = [("Calibrated model (before)", eb), ("Re-calibration alone", eb.get("recalibrated_without_effect")),
                ("After (effect and re-calibration)", ea), ("After, confirmation runs", ea.get("simulated")),
                ("Before, leave-one-condition-out", eb.get("cv")), ("After, leave-one-condition-out", ea.get("cv"))]
    rows: list[list[Any]] = [[lab, e.get("rmse"), pct(e.get("mean_abs_relative_error")), pct(e.get("max_abs_relative_error"))]
            for lab, e in variants if isinstance(e, Mapping) and _finite(e.get("rmse"))]
    if not rows:
        return None
    note = ("Leave-one-condition-out: each condition predicted from a fit to the others (the structure gate and the "
            "choice of the effect use every condition: not nested)"
            + ("; the nested one is in the next table." if lj.get("validation") else "."))
    return table("Errors over all conditions", [("Model", ""), ("RMSE", u), ("Mean |relative error|", "%"),
                                                ("Largest |relative error|", "%")], rows,
                 note=note if any("leave" in r[0] for r in rows) else "")


def validation_table(lj: Mapping, u: str) -> Table | None:
    """The nested leave-one-condition-out predictions beside the baselines', and their RMSE."""
    v = lj.get("validation") or {}
    folds = _rows(v.get("folds"))
    if not folds:
        return None
    keys = [k for k in FIT_LABELS if any(_finite(f.get(k)) for f in folds)]
    rows: list[list[Any]] = [[str(f.get("condition")), f.get("measured"), *[_or_dash(f.get(k)) for k in keys],
                              str(f.get("loop_model") or "–")] for f in folds]
    rmse = v.get("rmse") or {}
    rows.append(["RMSE", "–", *[_or_dash(rmse.get(k)) for k in keys], "–"])
    note = [f"Folds along {v['covariate']}." if v.get("covariate") else "",
            f"The noise alone gives an RMSE of {plain(v['noise_rmse'])} {u}." if _finite(v.get("noise_rmse")) else "",
            sentence(text(v["headline"])) if v.get("headline") else ""]
    return table("Nested leave-one-condition-out: each held-out condition predicted from the others",
                 [("Held out", ""), ("Measured", u), *[(FIT_LABELS[k], u) for k in keys], ("Loop's model", "")],
                 rows, numeric=[False, True, *[True] * len(keys), False],
                 highlight=[False] * len(folds) + [True], note=" ".join(n for n in note if n))


def noise_tables(lj: Mapping) -> list[Table]:
    """The noise model of every input, and the answer under assumed measurement scatter."""
    n = lj.get("noise")
    if not isinstance(n, Mapping):
        return []
    me, si, sg = n.get("measurement") or {}, n.get("simulation") or {}, n.get("signatures") or {}
    rows = [["Measurement (specimens)", str(me.get("source", "–")), pct(me.get("cv")), _or_dash(me.get("n")),
             _or_dash(me.get("df"))],
            ["Simulation (packings, pooled)", "measured", pct(si.get("cv")), "–", _or_dash(si.get("df"))],
            ["Signatures and sensitivities", "paired over packings" if sg.get("paired") else "unpaired", "–", "–",
             _or_dash(sg.get("df"))]]
    out = [table("Noise model", [("Input", ""), ("Source", ""), ("CV", "%"), ("n", ""), ("df", "")], rows,
                 numeric=[False, False, True, True, True])]
    sc = _rows(n.get("scenarios"))
    if sc:
        out.append(table("The answer under an assumed measurement scatter",
                         [("Assumed CV", "%"), ("Assumed n", ""), ("Structured", ""), ("Best model", ""),
                          ("Weight", ""), ("Level p-value", "")],
                         [[pct(r.get("assumed_cv")), _or_dash(r.get("assumed_n")), _yes(r.get("structured")),
                           str(r.get("best") or "none"), _or_dash(r.get("weight")), pval(r.get("level_p"))]
                          for r in sc], numeric=[True, True, False, False, True, True]))
    return out


def packings_table(lj: Mapping, u: str) -> Table | None:
    p = lj.get("packings") or {}
    rows = _rows(p.get("per_condition"))
    if not rows:
        return None
    return table(f"Packings per condition (target se simulated ≤ {plain(p.get('ratio_target'))} × se measured)",
                 [("Condition", ""), ("Specimens", ""), ("Packings before", ""), ("Packings", ""),
                  ("se measured", u), ("se simulated before", u), ("se simulated", u), ("Ratio before", ""),
                  ("Ratio", "")],
                 [[str(r.get("condition")), _or_dash(r.get("specimens")), r.get("packings_initial"),
                   r.get("packings"), _or_dash(r.get("se_measured")), r.get("se_simulated_initial"),
                   r.get("se_simulated"), _or_dash(r.get("ratio_initial")), _or_dash(r.get("ratio"))] for r in rows],
                 note=sentence(text(p.get("statement", ""))))


def power_table(lj: Mapping, u: str) -> Table | None:
    p = lj.get("power") or {}
    rows = _rows(p.get("tests"))
    if not rows:
        return None
    given = (f"Given residual {num(p.get('given'))} {u} ({pct(p.get('given_relative'))} %, "
             f"{text(p.get('given_source', ''))}).") if _finite(p.get("given")) else ""
    return table(f"Power: the smallest residual each test detects (power {plain(p.get('power'))})",
                 [("Test", ""), ("Pattern", ""), ("α", ""), ("df", ""), ("Detectable", u), ("Detectable", "%"),
                  ("Power at the given residual", ""), ("Specimens needed", ""), ("Packings needed", "")],
                 [[str(r.get("test")), str(r.get("pattern")), r.get("alpha"), r.get("df"), r.get("detectable"),
                   pct(r.get("detectable_relative")), r.get("power_at_given"),
                   r.get("specimens_needed") if r.get("specimens_needed") is not None else "not reachable",
                   r.get("packings_needed") if r.get("packings_needed") is not None else "not reachable"]
                  for r in rows], numeric=[False, False] + [True] * 7, note=given)


def parameters_table(lj: Mapping, man: Mapping) -> Table | None:
    """The parameters the loop changed: calibrated value (or the effect's off value) and the value after."""
    par = lj.get("parameters") or {}
    after = par.get("after") or {}
    if not after:
        return None
    cal, model = par.get("calibrated") or {}, man.get("model") or {}
    eff = par.get("effect") or {}
    off = {eff["strength"]: eff.get("off")} if eff.get("strength") else {}

    def before(k):
        return next((s[k] for s in (cal, off, model) if _finite(s.get(k))), "–")

    return table("Parameters before and after", [("Parameter", ""), ("Before", ""), ("After", ""), ("Unit", "")],
                 [[k, num(before(k)) if _finite(before(k)) else "–", num(v), unit_of(k) or "–"]
                  for k, v in after.items()],
                 numeric=[False, True, True, False],
                 note=f"Before: {text(par['calibrated_source'])}." if par.get("calibrated_source") else "")


# ------------------------------------------------------------------ figures and the section
def figures(d: Path, lj: Mapping, feature: str) -> list[Figure]:
    """loop.json's figures in its order, then any other PNG in OUT/loop, each with its caption."""
    caps = dict(FIGURES.get("loop", []))
    names = [str(f) for f in lj.get("figures") or []]
    names += sorted(p.name for p in d.glob("*.png") if p.name not in names)
    label = _response(feature)
    return [Figure(f"{d.name}/{f}", caps.get(f, f"{Path(f).stem.replace('_', ' ').capitalize()}, as calib loop "
                                                   f"draws it (no caption known to this calib).")
                   .replace("{feature}", label)) for f in names if (d / f).is_file()]


def warnings(lj: Mapping, man: Mapping) -> list[str]:
    """The loop's statements as plain text, and a missing interval for the chosen strength."""
    ws = [text(w) for w in man.get("warnings") or lj.get("statements") or []]
    key, value, ci = _strength(lj, lj.get("chosen"))
    if lj.get("chosen") and key and _ci(ci) == "–":
        ws.append(f"loop.json gives no 95 % interval for the chosen strength {key}: its uncertainty is not shown")
    return _warnings(ws)


def loop_section(out: Path, man: dict) -> Section:
    """The loop's section from OUT/loop/loop.json (the manifest's summary lines when it is missing)."""
    d = out / "loop"
    path = d / str(man.get("loop") or "loop.json")
    lj = _read_json(path) if path.is_file() else {}
    if not lj:
        return Section("loop", TITLE, sentence(text((man.get("summary_lines") or ["no loop.json"])[0])),
                       facts=[("Note", text(s)) for s in (man.get("summary_lines") or [])[1:]],
                       figures=figures(d, man, ""), warnings=_warnings([text(w) for w in man.get("warnings") or []]))
    feature = str(lj.get("feature") or "f_max_N")
    u = unit_of(feature)
    sec = Section("loop", TITLE, decision(lj, u), facts=facts(lj, man))
    parts: Sequence[Table | None] = [
        residual_table(lj, u), tests_table(lj), yardstick_table(lj, u), models_table(lj), parameters_table(lj, man),
        errors_table(lj, u), rmse_table(lj, u), validation_table(lj, u), *noise_tables(lj), packings_table(lj, u),
        power_table(lj, u)]
    sec.tables = [t for t in parts if t is not None]
    sec.figures = figures(d, lj, feature)
    sec.warnings = warnings(lj, man)
    return sec
