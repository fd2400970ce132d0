"""The calibration's section of `calib report`: OUT/calibrate/calibrate.json as a decision, tables and a figure."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Mapping

import pandas as pd

from .document import (Section, Table, _csv, _figures, _finite, _read_json, _setting, _warnings, num, pct, plain,
                       sentence, table, text)
from .figures import unit_of

TITLE = "Calibration to the target (Gaussian-process search)"


def decision(c: Mapping[str, Any]) -> str:
    """Why it stopped, the chosen point, its prediction with its sd and P(within tol), and the check runs."""
    ch = c.get("chosen") or {}
    tol = pct(c.get("tol"))
    met = c.get("stopped_because") == "target met"
    head = (f"the target {plain(c.get('target_f_max_N'))} N is met" if met
            else f"the target {plain(c.get('target_f_max_N'))} N is not met ({c.get('stopped_because', 'n/a')})")
    s = (f"{head} after {plain(c.get('runs_used'))} of {plain(c.get('budget'))} runs at {_setting(ch.get('actual') or {})}"
         f": predicted {plain(ch.get('predicted_f_max_N'))} ± {plain(ch.get('predicted_sd_N'))} N (one sd), "
         f"P(within ± {tol} %) = {plain(ch.get('probability_within_tol'))}")
    if _finite(ch.get("simulated_mean_N")):
        s += (f"; simulated {plain(ch['simulated_mean_N'])} N over {plain(ch.get('simulated_n'))} run(s), "
              f"relative error {pct(ch.get('relative_error'))} %")
    return sentence(s)


def factors_table(c: Mapping[str, Any]) -> Table | None:
    """Each factor's range, the chosen value and the extent of the consistent set."""
    facs = [f for f in c.get("factors") or [] if isinstance(f, Mapping)]
    if not facs:
        return None
    chosen = (c.get("chosen") or {}).get("actual") or {}
    ext = (c.get("consistent_set") or {}).get("extent") or {}
    rows = [[f["name"], unit_of(f["name"]) or "–", f.get("scale", "–"), f.get("low"), f.get("high"),
             chosen.get(f["name"], "–"), (ext.get(f["name"]) or {}).get("min", "–"),
             (ext.get(f["name"]) or {}).get("max", "–"), pct((ext.get(f["name"]) or {}).get("coverage"))]
            for f in facs]
    return table("Factors searched, the chosen point and the consistent set",
                 [("Factor", ""), ("Unit", ""), ("Scale", ""), ("Low", ""), ("High", ""), ("Chosen", ""),
                  ("Consistent min", ""), ("Consistent max", ""), ("Share of the range", "%")], rows,
                 numeric=[False, False, False] + [True] * 6,
                 note="Consistent: the parameter values whose predicted F_max agrees with the target within the "
                      "surrogate's, the seeds' and the measurement's uncertainty.")


def chosen_table(c: Mapping[str, Any]) -> Table:
    """The prediction and the check runs at the chosen point, and the noise the search assumed."""
    ch = c.get("chosen") or {}
    cs = c.get("consistent_set") or {}
    rows: list[list[Any]] = [["Target", c.get("target_f_max_N"), "N"], ["Tolerance", pct(c.get("tol")), "%"],
            ["Confidence asked", pct(c.get("confidence")), "%"],
            ["Predicted F_max", ch.get("predicted_f_max_N"), "N"], ["Predicted SD", ch.get("predicted_sd_N"), "N"],
            ["P(within tolerance)", ch.get("probability_within_tol"), "–"],
            ["Simulated mean at the chosen point", ch.get("simulated_mean_N"), "N"],
            ["Simulated runs there", ch.get("simulated_n"), "–"],
            ["Relative error of the simulated mean", pct(ch.get("relative_error")), "%"],
            ["Seed noise (relative SD)", pct(c.get("noise_sd_relative")), "%"],
            ["Measurement SD", c.get("measured_sd_N") if _finite(c.get("measured_sd_N")) else "not given", "N"],
            ["Consistent share of the region", pct(cs.get("fraction_of_region")), "%"]]
    rows = [[a, b if isinstance(b, str) else num(b), c] for a, b, c in rows]
    return table("Prediction at the chosen point", [("Quantity", ""), ("Value", ""), ("Unit", "")], rows,
                 numeric=[False, True, False],
                 note=f"Surrogate: {_kernel(c.get('kernel'))}, on {c.get('response', 'n/a')} F_max."
                 + (f" Consistent: {text(cs['criterion'])}." if cs.get("criterion") else ""))


def _kernel(k: Any) -> str:
    """scikit-learn's kernel text as a formula: 10**2 * Matern(...) reads 10² × Matern(...)."""
    return re.sub(r"\*\*2\b", "²", str(k or "n/a")).replace("**", "^").replace(" * ", " × ")


def history_table(c: Mapping[str, Any]) -> Table | None:
    """The best point after every batch, with its prediction, sd and P(within tol)."""
    hist = [h for h in c.get("history") or [] if isinstance(h, Mapping)]
    if not hist:
        return None
    names = [f["name"] for f in c.get("factors") or [] if isinstance(f, Mapping)]
    rows = [[h.get("batch"), h.get("runs_used"), *[(h.get("best") or {}).get("actual", {}).get(n) for n in names],
             (h.get("best") or {}).get("predicted_f_max_N"), (h.get("best") or {}).get("predicted_sd_N"),
             (h.get("best") or {}).get("probability_within_tol"),
             h.get("best_simulated_mean_N") if _finite(h.get("best_simulated_mean_N")) else "–",
             h.get("best_runs"), pct(h.get("best_relative_error"))] for h in hist]
    return table("The best point after each batch",
                 [("Batch", ""), ("Runs so far", ""), *[(n, unit_of(n)) for n in names], ("Predicted", "N"),
                  ("Predicted SD", "N"), ("P(within tolerance)", ""), ("Simulated mean", "N"), ("Runs there", ""),
                  ("Relative error", "%")], rows)


def runs_table(runs: pd.DataFrame | None) -> Table | None:
    """Runs per batch: count, failed, mean, SD and range of F_max."""
    if runs is None or "batch" not in runs or "f_max_N" not in runs:
        return None
    ok = runs[runs["status"] != "failed"] if "status" in runs else runs
    rows = []
    for b, g in runs.groupby("batch"):
        f = ok[ok["batch"] == b]["f_max_N"]
        rows.append([b, len(g), len(g) - len(f), f.mean(), f.std() if len(f) > 1 else "–", f.min(), f.max()])
    return table("Runs per batch", [("Batch", ""), ("Runs", ""), ("Failed", ""), ("Mean F_max", "N"), ("SD", "N"),
                                    ("Min", "N"), ("Max", "N")], rows)


def correlation_table(c: Mapping[str, Any]) -> Table | None:
    corr = (c.get("consistent_set") or {}).get("correlation") or {}
    if not corr:
        return None
    return table("Correlation of the factors within the consistent set", [("Pair", ""), ("r", "")],
                 [[str(k).replace("~", " ~ "), v] for k, v in corr.items()])


def calibrate_section(out: Path, man: dict) -> Section:
    """The calibration's section from calibrate.json (the manifest's keys when it is missing)."""
    d = out / "calibrate"
    c = _read_json(d / "calibrate.json") if (d / "calibrate.json").is_file() else {
        "chosen": {"actual": man.get("calibrated") or {}, "relative_error": man.get("relative_error")},
        "stopped_because": man.get("stopped_because"), "runs_used": man.get("runs_used"),
        "statement": man.get("statement")}
    sec = Section("calibrate", TITLE, decision(c))
    if c.get("statement"):
        sec.facts.append(("Consistent set", text(c["statement"])))
    if c.get("one_packing"):
        sec.facts.append(("Packings", "one packing for every run (deterministic): the seed noise is not sampled"))
    parts = [factors_table(c), chosen_table(c), correlation_table(c), history_table(c),
             runs_table(_csv(d / "calibrate.csv"))]
    sec.tables = [t for t in parts if t is not None]
    sec.figures = _figures(out, "calibrate")
    sec.warnings = _warnings([text(w) for w in c.get("warnings") or []])
    return sec
