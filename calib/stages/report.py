"""`calib report DIR`: every stage's manifest, tables and figures in one Markdown file and its HTML rendering."""
from __future__ import annotations

import html
import json
from pathlib import Path

import pandas as pd

from ..errors import InputError
from ..io import atomic_write_text

STAGES = [("single_factor", "Single-factor screening (one-way ANOVA)", ["single_factor.csv"], ["main_effects.png"]),
          ("steepest", "Steepest ascent", ["steepest.csv"], []),
          ("ccd", "Central composite design and response surface", ["ccd_terms.csv", "ccd_design.csv"],
           ["ccd_contour.png"]),
          ("verify", "Verification against measurements", ["verify.csv"], ["parity.png"])]


def _table(path: Path) -> str:
    df = pd.read_csv(path, keep_default_na=False, na_values=[""])
    df = df.astype({c: object for c in df.columns if df[c].isna().any()}).fillna("")  # blank, not "nan"
    return df.to_markdown(index=False, floatfmt=".4g") if hasattr(df, "to_markdown") else df.to_string(index=False)


def write_report(out: Path) -> Path:
    out = Path(out)
    found = [s for s in STAGES if (out / s[0] / "manifest.json").exists()]
    known = {s[0] for s in STAGES}
    extra = sorted(d for d in out.iterdir() if d.is_dir() and d.name not in known and (d / "manifest.json").exists()
                   and "summary_lines" in json.loads((d / "manifest.json").read_text())) if out.is_dir() else []
    if not found and not extra:
        raise InputError(f"{out}: no stage manifests found (run calib single-factor/steepest/ccd/verify with "
                         f"--out {out} first)")
    lines = [f"# calib report: {out.name}", ""]
    for stage, title, tables, figs in found:
        man = json.loads((out / stage / "manifest.json").read_text())
        lines += [f"## {title}", ""]
        eng = man.get("engine", {})
        lines.append(f"- seeds: {man.get('seeds')}; target F_max: {man.get('target_f_max_N')} N; engine: "
                     f"{eng.get('calib_lmp', eng)}; templates: {man.get('template_hash')}")
        if stage == "single_factor":
            lines.append(f"- decision: significant factors **{', '.join(man['significant']) or 'none'}**; fixed "
                         f"values of the others: {man['fixed']}")
        if stage == "steepest":
            lines.append(f"- decision: best step **{man['best_step']}**; CCD levels {man['ccd_levels']}")
        if stage == "ccd":
            m = man["model"]
            lines.append(f"- quadratic model: R² {m['r2']:.4f}, adjusted R² {m['adj_r2']:.4f}, predicted R² "
                         f"{m['pred_r2']:.4f}, model F {m['model_F']:.4g} (p {m['model_p']:.3g}), lack-of-fit "
                         f"F {m.get('lack_of_fit_F')} (p {m.get('lack_of_fit_p')})")
            if m.get("optimum"):
                o = m["optimum"]
                lines.append(f"- decision ({o['rule']}): coded {o['coded']}, actual {o['actual']}, predicted "
                             f"{o['predicted']:.4g} N")
            if m.get("verification"):
                v = m["verification"]
                lines.append(f"- verification at the chosen point: {v['mean']:.4g} N (sd {v['sd']}, n {v['n']}), "
                             f"relative error {100 * v['relative_error']:.2f}%")
        if stage == "verify":
            lines.append(f"- calibrated parameters: {man['calibrated']}; RMSE {man['rmse_N']:.4g} N")
        for w in man.get("warnings", []) or []:
            lines.append(f"- warning: {w}")
        lines.append("")
        for t in tables:
            if (out / stage / t).exists():
                lines += [f"### {t}", "", _table(out / stage / t), ""]
        for f in figs:
            if (out / stage / f).exists():
                lines += [f"![{f}]({stage}/{f})", ""]
    for d in extra:  # stages that describe themselves (calibrate, loop): a title, summary lines, figures
        man = json.loads((d / "manifest.json").read_text())
        lines += [f"## {man.get('title', d.name)}", ""] + [f"- {ln}" for ln in man["summary_lines"]] + [""]
        for f in sorted(d.glob("*.png")):
            lines += [f"![{f.name}]({d.name}/{f.name})", ""]
    md = "\n".join(lines) + "\n"
    path = atomic_write_text(out / "report.md", md)
    body = []
    for ln in md.splitlines():
        if ln.startswith("!["):
            src = ln[ln.index("(") + 1:-1]
            body.append(f'<img src="{html.escape(src)}" style="max-width:700px">')
        elif ln.startswith("#"):
            n = len(ln) - len(ln.lstrip("#"))
            body.append(f"<h{n}>{html.escape(ln.lstrip('#').strip())}</h{n}>")
        elif ln.startswith("|"):
            body.append(f"<pre>{html.escape(ln)}</pre>")
        elif ln.strip():
            body.append(f"<p>{html.escape(ln)}</p>")
    atomic_write_text(out / "report.html", "<html><head><meta charset='utf-8'><title>calib report</title></head>"
                      "<body>" + "\n".join(body) + "</body></html>\n")
    return path
