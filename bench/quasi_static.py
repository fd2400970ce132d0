"""Quasi-static check of the blade speed: F_max at v and at v/2 on the same model must agree within 3 %.

    python bench/quasi_static.py [--spec campaigns/zheng2021.toml] [--speed 0.1] [--set KEY=VALUE ...]

Runs both speeds in parallel through the runner (cached in the store) and prints F_max, displacement at F_max,
whether the cut completed and the relative difference.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from calib import simulate, spec
from calib.run import run_jobs
from calib.stages.run import default_store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/zheng2021.toml")
    ap.add_argument("--speed", type=float, default=None, help="v (default: the spec's speed_m_s)")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    args = ap.parse_args()
    s = spec.load(Path(args.spec))
    if args.sets:
        s = s.with_values(spec.parse_set(args.sets))
    v = args.speed or s.params["speed_m_s"]
    jobs = [simulate.build_job(s.with_values({"speed_m_s": u}), stage="quasi-static", label={"speed_m_s": u})
            for u in (v, v / 2)]
    rep = run_jobs(jobs, default_store(), n_jobs=2)
    rows = []
    for u, summ in zip((v, v / 2), rep.summaries):
        if summ is None:
            raise SystemExit(f"run at {u} m/s failed: {rep.rows['reason'].tolist()}")
        rows.append((u, summ["f_max_N"], summ["displacement_at_f_max_mm"], summ["cut_complete"], summ["steps"]))
        print(f"v = {u:<8g} m/s  F_max = {summ['f_max_N']:.4g} N at {summ['displacement_at_f_max_mm']:.3g} mm  "
              f"cut {'complete' if summ['cut_complete'] else 'incomplete'}  steps {summ['steps']}")
    diff = abs(rows[0][1] - rows[1][1]) / rows[1][1]
    print(f"relative difference |F(v) - F(v/2)| / F(v/2) = {100 * diff:.2f} %  "
          f"({'quasi-static (<= 3 %)' if diff <= 0.03 else 'NOT quasi-static at this speed (> 3 %)'})")


if __name__ == "__main__":
    main()
