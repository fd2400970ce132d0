"""Quasi-static check of the blade speed: F_max at v and at v/2 on the same model must agree within 3 %.

    python bench/quasi_static.py [--spec campaigns/zheng2021.toml] [--speed 0.1] [--halvings 1]
                                 [--seeds 1,2,3] [--set KEY=VALUE ...] [--out DIR]

Every seed is a replicate packing; each packing is cut at v, v/2, ... v/2^halvings (paired design). A brittle
straw's F_max is the largest of many fracture events, so one run per speed can differ by several per cent for no
physical reason; the replicates separate a rate effect from that scatter. For each halving the script prints the
mean F_max per speed (sd, 95 % CI), the paired relative difference (F(v) - F(v/2)) / F(v/2) with its 95 % t interval,
and the verdict: |mean F(v) - mean F(v/2)| / mean F(v/2) <= 3 % (the criterion), and whether the whole interval lies
inside +-3 % (shown with 95 % confidence). Runs go through the runner and its store, so a repeated call reuses them.
With --out DIR the per-run table and the verdicts are written to DIR/quasi_static.csv and DIR/quasi_static.json.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.io import write_csv_atomic, write_json  # noqa: E402
from calib.model import simulate  # noqa: E402
from calib.run import run_jobs  # noqa: E402
from calib.run.execution import default_store  # noqa: E402
from calib.stages.run import load_with_overrides  # noqa: E402

CRITERION = 0.03


def mean_ci(x: np.ndarray, level: float = 0.95) -> tuple[float, float, float, float]:
    """mean, sd, and the two-sided t interval of the mean (nan half-width for n < 2)."""
    x = np.asarray(x, float)
    m = float(x.mean())
    if len(x) < 2:
        return m, float("nan"), float("nan"), float("nan")
    sd = float(x.std(ddof=1))
    h = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * sd / np.sqrt(len(x)))
    return m, sd, m - h, m + h


def verdicts(runs: pd.DataFrame, criterion: float = CRITERION, col: str = "speed_m_s",
             pairs: list[tuple] | None = None) -> list[dict]:
    """One verdict per pair of `col` values (default: consecutive speeds v, v/2) from per-run rows
    (seed, col, f_max_N); the second of each pair is the reference."""
    wide = runs.pivot(index="seed", columns=col, values="f_max_N")
    speeds = sorted(wide.columns, reverse=True)
    out = []
    for fast, slow in pairs or list(zip(speeds, speeds[1:])):
        pair = wide[[fast, slow]].dropna()
        rel = ((pair[fast] - pair[slow]) / pair[slow]).to_numpy()
        mf, sf, lf, hf = mean_ci(pair[fast].to_numpy())
        ms, ss, ls, hs = mean_ci(pair[slow].to_numpy())
        md, sd, lo, hi = mean_ci(rel)
        diff = abs(mf - ms) / ms
        out.append({
            "v_m_s": fast, "v_half_m_s": slow, "n_pairs": int(len(pair)),
            "f_max_mean_v": mf, "f_max_sd_v": sf, "f_max_ci_v": [lf, hf],
            "f_max_mean_half": ms, "f_max_sd_half": ss, "f_max_ci_half": [ls, hs],
            "rel_diff_of_means": diff, "paired_rel_diff_mean": md, "paired_rel_diff_sd": sd,
            "paired_rel_diff_ci": [lo, hi],
            "within_criterion": bool(diff <= criterion),
            "shown_with_95pct_confidence": bool(np.isfinite(lo) and -criterion <= lo and hi <= criterion),
        })
    return out


def paired_runs(s, key: str, values: list, seeds: list[int], stage: str, n_jobs: int) -> list[tuple]:
    """Every packing seed at every value of `key` (a paired design), through the runner and its store:
    [(seed, value, summary)]; exits with the failure reason when a run failed."""
    cases = [(seed, v) for seed in seeds for v in values]
    jobs = [simulate.build_job(s.with_values({key: v, "seed": seed}), stage=stage,
                               label={key: v, "packing_seed": seed}) for seed, v in cases]
    rep = run_jobs(jobs, default_store(), n_jobs=n_jobs)
    out = []
    for (seed, v), summ, reason in zip(cases, rep.summaries, rep.rows["reason"]):
        if summ is None:
            raise SystemExit(f"run at seed {seed}, {key} = {v:g} failed: {reason}")
        out.append((seed, v, summ))
    return out


def verdict_text(r: dict, what: str, ok: str) -> str:
    """Two printed lines for one verdict of `verdicts`: the means and paired difference, then the verdict."""
    ci = r["paired_rel_diff_ci"]
    return (f"\n{what}, {r['n_pairs']} packing(s): mean F_max {r['f_max_mean_v']:.4g} vs "
            f"{r['f_max_mean_half']:.4g} N, difference of means {100 * r['rel_diff_of_means']:.2f} %; paired "
            f"difference {100 * r['paired_rel_diff_mean']:+.2f} % (95 % CI {100 * ci[0]:+.2f} .. "
            f"{100 * ci[1]:+.2f} %)\n  " + (f"{ok} (<= 3 %)" if r["within_criterion"] else f"NOT {ok} (> 3 %)")
            + ("; the whole 95 % interval is inside +-3 %" if r["shown_with_95pct_confidence"] else
               "; the 95 % interval is not inside +-3 % (more packings would narrow it)"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/zheng2021.toml")
    ap.add_argument("--speed", type=float, default=None, help="v (default: the spec's speed_m_s)")
    ap.add_argument("--halvings", type=int, default=1, help="speeds v, v/2, ..., v/2^N (default 1)")
    ap.add_argument("--seeds", default=None, help="comma-separated packing seeds (default: the spec's seed)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel engine runs (default 2)")
    ap.add_argument("--set", action="append", default=[], dest="sets", metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, default=None, help="write quasi_static.csv and quasi_static.json here")
    args = ap.parse_args(argv)
    if args.halvings < 1:
        ap.error("--halvings must be >= 1")
    s = load_with_overrides(Path(args.spec), args.sets)
    v = args.speed or s.params["speed_m_s"]
    try:
        seeds = [int(x) for x in args.seeds.split(",")] if args.seeds else [int(s.params["seed"])]
    except ValueError:
        ap.error("--seeds must be comma-separated integers, e.g. 1,2,3")
    speeds = [v / 2 ** h for h in range(args.halvings + 1)]
    rows = []
    for seed, u, summ in paired_runs(s, "speed_m_s", speeds, seeds, "quasi-static", args.jobs):
        rows.append({"seed": seed, "speed_m_s": u, "f_max_N": summ["f_max_N"],
                     "displacement_at_f_max_mm": summ["displacement_at_f_max_mm"],
                     "cut_complete": summ["cut_complete"], "steps": summ["steps"], "wall_s": summ["wall_s"]})
    runs = pd.DataFrame(rows)
    print(runs.to_string(index=False))
    res = verdicts(runs)
    for r in res:
        print(verdict_text(r, f"v = {r['v_m_s']:g} vs {r['v_half_m_s']:g} m/s", "quasi-static at v"))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        write_csv_atomic(runs, args.out / "quasi_static.csv")
        write_json(args.out / "quasi_static.json",
                   {"spec": str(args.spec), "set": args.sets, "criterion": CRITERION, "runs": rows,
                    "verdicts": res})
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
