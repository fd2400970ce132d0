"""The paper-size cut, today's settings against cheaper ones, on the same packings, with the quasi-static check.

    python bench/bench_run.py [--spec campaigns/bench_paper.toml] [--set KEY=VALUE ...] [--seeds 1,2,3,4,5]
                              [--new speed_m_s=0.4 --new facet_shear_damping=0] [--diameters 13,15,17] [--out DIR]

At the spec's diameter and at every diameter of --diameters, every packing (seed) is cut with the spec's settings
(today, after --set), with the --new settings and with the --new settings at half the blade speed (the
quasi-static check: F_max must not change when the loading rate halves). All runs of one call share the machine
(--jobs engines at once, one core each), so their wall times compare side by side. Prints per diameter the mean
F_max of each setting and the paired relative differences (95 % t intervals): new vs half speed (quasi-static),
new at half speed vs today (the scheme's physics at one speed, when --new doubles today's speed) and new vs today,
and the median wall time per run; the last line is `speedup <ratio> at quasi-static error <pct>` at the spec's
diameter (ratio of median wall times, today / new; error = |mean F(new) - mean F(new, v/2)| / mean F(v/2)).

    python bench/bench_run.py --spec campaigns/tiny.toml --diameters 5,6,8 --seeds 1,2,3,4,5 \
                              --variant "exact:pb_dashpot=exact" --variant "cheap:pb_dashpot=exact,beta_s=0.25" ...

With --variant NAME:KEY=VALUE,... (repeatable) the settings compared with today are those variants instead of --new
and its half-speed check: per diameter and setting the mean F_max, its paired relative difference from today (95 %
t interval), the median paired difference and the packings that agree within 1 % (one packing that cuts along
another path moves the mean, not the median), the mean broken-bond count and its difference from today, the median steps and wall per run and their
ratios today / setting, and the mean share of a run's steps before the blade's first contact and after the straw
is first severed (from each run's series.csv), the runs whose cut stayed incomplete (`uncut`: their F_max is the
squeeze at full stroke, not a cut) and the complete cuts whose F_max comes after the straw was first severed (`late`:
the blade pressing a fragment onto the anvil or a support, not the cut's peak); the last line is `speedup <ratio> at F_max error <pct>` for the last variant, the smallest
wall ratio and the largest |mean F_max difference| over the diameters. --out DIR writes the runs (bench_run.csv) and
the table (bench_run.json).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.quasi_static import mean_ci  # noqa: E402
from calib.io import write_csv_atomic, write_json  # noqa: E402
from calib.model import simulate, spec  # noqa: E402
from calib.run import run_jobs  # noqa: E402
from calib.run.execution import default_store  # noqa: E402
from calib.stages.run import load_with_overrides, peak_after_sever  # noqa: E402


def cases(s: spec.RunSpec, new: dict, seeds: list[int], diameters: list[float]) -> list[tuple[str, float, int, dict]]:
    """(setting, diameter, seed, values) of every run: today, new and new at half speed at every diameter, the
    spec's first."""
    d0 = float(s.params["diameter_mm"])
    half = {**new, "speed_m_s": new.get("speed_m_s", s.params["speed_m_s"]) / 2}
    out = []
    for d in [d0, *sorted(set(diameters) - {d0})]:
        for seed in seeds:
            base = {"diameter_mm": d, "seed": seed}
            out += [("today", d, seed, base), ("new", d, seed, {**base, **new}),
                    ("new_half_speed", d, seed, {**base, **half})]
    return out


def step_shares(run_dir: str | None) -> tuple[float, float]:
    """Steps of one run before the blade's first contact (the last series row with zero blade force) and after the
    straw is first severed (no bonded path joins its ends), from its series.csv; nan when it has none."""
    path = Path(run_dir) / "series.csv" if run_dir else None
    if path is None or not path.exists():
        return float("nan"), float("nan")
    ser = pd.read_csv(path)
    touched = ser.index[(ser[["fx", "fy", "fz"]] != 0).any(axis=1)]
    before = float(ser["step"].iloc[touched[0] - 1]) if len(touched) and touched[0] > 0 else 0.0
    cut = ser.index[ser["connected"] == 0]
    after = float(ser["step"].iloc[-1] - ser["step"].iloc[cut[0]]) if len(cut) else 0.0
    return before, after


def variant_cases(s: spec.RunSpec, variants: dict[str, dict], seeds: list[int],
                  diameters: list[float]) -> list[tuple[str, float, int, dict]]:
    """(setting, diameter, seed, values): today and every variant at every diameter (the spec's if none given)."""
    out = []
    for d in sorted(set(diameters)) or [float(s.params["diameter_mm"])]:
        for seed in seeds:
            base = {"diameter_mm": d, "seed": seed}
            out += [("today", d, seed, base)] + [(k, d, seed, {**base, **v}) for k, v in variants.items()]
    return out


def parse_variant(text: str) -> tuple[str, dict]:
    """NAME:KEY=VALUE,KEY=VALUE -> (NAME, values)."""
    name, _, body = text.partition(":")
    if not name or not body:
        raise SystemExit(f"--variant {text!r}: expected NAME:KEY=VALUE[,KEY=VALUE...]")
    return name, spec.parse_set(body.split(","))


def late_peak(summary: dict | None) -> bool | None:
    """calib.stages.run.peak_after_sever of a run's summary; None for a run without one (failed)."""
    return None if not summary else peak_after_sever(summary)


def compare(runs: pd.DataFrame, names: list[str]) -> list[dict]:
    """Per diameter and setting: F_max mean and paired difference from today, bonds broken, steps, wall."""
    rows = []
    for d, grp in runs.groupby("diameter_mm"):
        wide = {c: grp.pivot(index="seed", columns="setting", values=c) for c in ("f_max_N", "bonds_broken")}
        med = grp.groupby("setting")[["steps", "wall_s"]].median()
        share = grp.assign(pre=grp["steps_before_contact"] / grp["steps"],
                           post=grp["steps_after_sever"] / grp["steps"]).groupby("setting")[["pre", "post"]].mean()
        for k in ["today", *names]:
            pair = wide["f_max_N"][["today", k]].dropna() if k != "today" else \
                pd.DataFrame({"today": wide["f_max_N"]["today"]}).dropna()
            rel = ((pair[k] - pair["today"]) / pair["today"]).to_numpy()
            m, _, lo, hi = mean_ci(rel)
            bonds = wide["bonds_broken"][k].mean()
            rows.append({"diameter_mm": d, "setting": k, "n": int(len(pair)), "f_max_mean_N": float(pair[k].mean()),
                         "f_max_diff_pct": float(100 * (pair[k].mean() / pair["today"].mean() - 1)),
                         "paired_pct": float(100 * m), "ci_lo_pct": float(100 * lo), "ci_hi_pct": float(100 * hi),
                         "paired_median_pct": float(100 * np.median(rel)) if len(rel) else float("nan"),
                         "within_1pct": int(np.sum(np.abs(rel) <= 0.01)),
                         "incomplete": int((grp.loc[grp["setting"] == k, "cut_complete"] == False).sum()),  # noqa: E712
                         "late": int(grp.loc[grp["setting"] == k].get("peak_after_sever", pd.Series(dtype=bool))
                                     .fillna(False).astype(bool).sum()),
                         "bonds_broken_mean": float(bonds),
                         "bonds_diff_pct": float(100 * (bonds / wide["bonds_broken"]["today"].mean() - 1)),
                         "steps_median": float(med.loc[k, "steps"]), "wall_median_s": float(med.loc[k, "wall_s"]),
                         "step_ratio": float(med.loc["today", "steps"] / med.loc[k, "steps"]),
                         "wall_ratio": float(med.loc["today", "wall_s"] / med.loc[k, "wall_s"]),
                         "share_before_contact": float(share.loc[k, "pre"]),
                         "share_after_sever": float(share.loc[k, "post"])})
    return rows


def print_compare(rows: list[dict]) -> None:
    print(f"\n{'d mm':>5} {'setting':<10} {'n':>2} {'F_max N':>8} {'diff %':>7} {'paired % (95 % CI)':>26} "
          f"{'med %':>6} {'<=1%':>4} {'bonds':>7} {'diff %':>7} {'steps':>8} {'wall s':>7} {'steps x':>8} "
          f"{'wall x':>7} {'pre %':>6} {'post %':>6} {'uncut':>5} {'late':>4}")
    for r in rows:
        ci = "" if r["setting"] == "today" else \
            f"{r['paired_pct']:+.2f} ({r['ci_lo_pct']:+.2f} .. {r['ci_hi_pct']:+.2f})"
        print(f"{r['diameter_mm']:>5g} {r['setting']:<10} {r['n']:>2} {r['f_max_mean_N']:>8.4g} "
              f"{r['f_max_diff_pct']:>+7.2f} {ci:>26} {r['paired_median_pct']:>+6.2f} {r['within_1pct']:>4d} "
              f"{r['bonds_broken_mean']:>7.1f} {r['bonds_diff_pct']:>+7.2f} "
              f"{r['steps_median']:>8.0f} {r['wall_median_s']:>7.1f} {r['step_ratio']:>8.2f} {r['wall_ratio']:>7.2f} "
              f"{100 * r['share_before_contact']:>6.1f} {100 * r['share_after_sever']:>6.1f} {r['incomplete']:>5d} "
              f"{r['late']:>4d}")


def paired(wide: pd.DataFrame, a: str, b: str) -> str:
    pair = wide[[a, b]].dropna()
    rel = ((pair[a] - pair[b]) / pair[b]).to_numpy()
    m, _, lo, hi = mean_ci(rel)
    diff = abs(pair[a].mean() - pair[b].mean()) / pair[b].mean()
    return (f"{a} vs {b}: means {pair[a].mean():.4g} vs {pair[b].mean():.4g} N ({100 * diff:.2f} %), paired "
            f"{100 * m:+.2f} % (95 % CI {100 * lo:+.2f} .. {100 * hi:+.2f} %), n {len(pair)}")


def report_rows(todo: list, rep: Any) -> list[dict[str, Any]]:
    """One row per run: its setting, diameter, seed, results and step shares (read while its folder exists), and
    whether it was not run for this row (`reused`: stored by an earlier call, or the same run as an earlier row)."""
    rows = []
    for (k, d, seed, _), summ, reason, run_dir, status in zip(todo, rep.summaries, rep.rows["reason"],
                                                              rep.rows["run_dir"], rep.rows["status"]):
        rows.append({"setting": k, "diameter_mm": d, "seed": seed, "f_max_N": summ and summ["f_max_N"],
                     "bonds_broken": summ and summ["bonds_broken"], "dt_s": summ and summ["dt_s"],
                     "steps": summ and summ["steps"], "wall_s": summ and summ["wall_s"], "reason": reason,
                     "cut_complete": summ and bool(summ["cut_complete"]), "peak_after_sever": late_peak(summ),
                     **dict(zip(("steps_before_contact", "steps_after_sever"), step_shares(run_dir))),
                     "reused": status == "reused"})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/bench_paper.toml")
    ap.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE",
                    help="today's settings: the spec with these values")
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--new", action="append", default=None, metavar="KEY=VALUE",
                    help="the cheaper settings (default speed_m_s=0.4, facet_shear_damping=0)")
    ap.add_argument("--diameters", default="", help="comma-separated diameters (mm) for the quasi-static check")
    ap.add_argument("--variant", action="append", default=None, metavar="NAME:KEY=VALUE,...",
                    help="compare these settings with today instead of --new and its half-speed check")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--fresh", action="store_true",
                    help="make every run in this call (a new store in a temporary folder), so that every wall time "
                         "is measured side by side; by default runs stored by earlier calls are reused")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    s = load_with_overrides(Path(args.spec), args.sets)
    new = spec.parse_set(args.new or ["speed_m_s=0.4", "facet_shear_damping=0"])
    try:
        seeds = [int(x) for x in args.seeds.split(",")]
        diameters = [float(x) for x in args.diameters.split(",") if x]
    except ValueError:
        ap.error("--seeds and --diameters are comma-separated numbers")
    variants = dict(parse_variant(v) for v in args.variant or [])
    todo = variant_cases(s, variants, seeds, diameters) if variants else cases(s, new, seeds, diameters)
    jobs = [simulate.build_job(s.with_values(v), stage="bench-run", label={"setting": k, "diameter_mm": d})
            for k, d, _, v in todo]
    with tempfile.TemporaryDirectory(prefix="calib-bench-run-") as tmp:
        rep = run_jobs(jobs, Path(tmp) if args.fresh else default_store(), n_jobs=args.jobs)
        rows = report_rows(todo, rep)
    runs = pd.DataFrame(rows)
    print(runs.to_string(index=False))
    if runs["reused"].any():
        print(f"{int(runs['reused'].sum())} of {len(runs)} rows reuse a run (stored by an earlier call, whose wall "
              "time was measured then, or the same run as an earlier row; --fresh makes every run in this call)")
    if args.out:
        write_csv_atomic(runs, args.out / "bench_run.csv")
    if variants:
        rows = compare(runs, list(variants))
        print_compare(rows)
        last = [r for r in rows if r["setting"] == list(variants)[-1]]
        speedup, err = min(r["wall_ratio"] for r in last), max(abs(r["f_max_diff_pct"]) for r in last)
        if args.out:
            write_json(args.out / "bench_run.json", {"spec": args.spec, "sets": args.sets, "seeds": seeds,
                                                     "variants": variants, "table": rows,
                                                     "speedup": speedup, "f_max_error_pct": err})
        print(f"speedup {speedup:.2f} at F_max error {err:.2f} %")
        return 0
    d0 = float(s.params["diameter_mm"])
    for d, grp in runs.groupby("diameter_mm"):
        wide = grp.pivot(index="seed", columns="setting", values="f_max_N")
        wall = grp.groupby("setting")["wall_s"].median()
        print(f"\n{d:g} mm: median wall per run " + ", ".join(f"{k} {v:.1f} s" for k, v in wall.items()))
        for a, b in (("new", "new_half_speed"), ("new_half_speed", "today"), ("new", "today")):
            print("  " + paired(wide, a, b))
    at = runs[runs["diameter_mm"] == d0]
    wall = at.groupby("setting")["wall_s"].median()
    means = at.groupby("setting")["f_max_N"].mean()
    err = abs(means["new"] - means["new_half_speed"]) / means["new_half_speed"]
    steps = at.groupby("setting")["steps"].median()
    print(f"median steps per run at {d0:g} mm: today {steps['today']:.0f}, new {steps['new']:.0f} "
          f"(ratio {steps['today'] / steps['new']:.2f})")
    print(f"speedup {wall['today'] / wall['new']:.2f} at quasi-static error {100 * err:.2f} %")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
