"""Calibration benchmark: DEM runs needed to bring F_max within 2 % of the target, three ways, on one engine.

    python bench/bench_calibrate.py                                   # tiny campaign, 2 engines, budget 20
    python bench/bench_calibrate.py --spec campaigns/zheng2021.toml \\
        --factor ball_facet_kn:5e3:5e4 --factor ball_facet_ks:1.5e4:1.5e5 --target 199
    python bench/bench_calibrate.py --response analytic               # no engine: a power law with 2 % seed noise

(a) calib calibrate   Gaussian process + batch acquisition (calib.calibrate), stops by its own rule or the budget;
(b) paper workflow    calib's single factor (levels x seeds) -> steepest ascent -> CCD + optimisation -> verification
                      runs at the optimum, the stages of calib.stages.workflow with the campaign's settings; every run
                      of every stage counts, the error is the verification runs' mean at the CCD optimum;
(c) GrainLearning     grainlearning 2.0.5's iterative Bayesian filter (BayesianCalibration + DynamicSystem, SMC +
                      Gaussian-mixture resampling) over the same coded box (log factors in log space); its callback
                      runs the same simulate function as (a); stops when the run at its most probable parameter set is
                      within tol, by its own sigma rule, or when the same budget is spent.

All three use the same engine, model, factors, seeds (cycled) and run store, so an identical run is computed once and
a rerun of the bench is free. Columns: ``DEM runs`` (runs the method spent), ``first within tol`` (the run number of
the first single run within tol: the luck-included count), ``final |error|`` (relative error of the method's answer,
as defined above, from the method's own runs), ``check |error|`` (the same yardstick for all three: the mean of
``--check-seeds`` extra runs with fresh seeds 9001, 9002, ... at each method's answer; not counted in DEM runs).

GrainLearning pins numpy < 2 in its metadata but runs on numpy 2; install it with
``.venv/bin/pip install --no-deps grainlearning==2.0.5`` (it needs scikit-learn, scipy and matplotlib, which calib
already has). Without it the table says why column (c) is missing.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from calib.calibrate import calibrate, call_simulate as _call_simulate, parse_factor, resolve_factors  # noqa: E402
from calib.calibrate.settings import build  # noqa: E402
from calib.design.factors import coded_to_actual  # noqa: E402
from calib.errors import CalibError  # noqa: E402
from calib.model.campaign import load  # noqa: E402
from calib.model.seeds import rng  # noqa: E402
from calib.run.execution import Execution  # noqa: E402
from calib.run.rows import EngineSimulator  # noqa: E402

DEFAULT_SPEC = REPO / "campaigns" / "tiny_campaign.toml"
PAPER_STAGES = ("single_factor", "steepest", "ccd", "ccd_verify")


# ------------------------------------------------------------------ the analytic stand-in (--response analytic)
def point_eps(seed: int, tag: str, row, facs) -> float:
    """A standard normal deterministic in (seed, parameter values): a stand-in run repeated at one point on one
    packing gives the same force, as the engine does."""
    key = ":".join(f"{float(row[fac.name]):.9g}" for fac in facs)
    return rng(int(seed), f"{tag}:{key}").standard_normal()


def analytic_response(camp, facs, noise: float = 0.02):
    """F = target * prod (x_i / centre_i)^w_i * (1 + noise eps(seed, x)), w = 0.8, 0.2, 0.1, ...: the paper's kn/ks
    shape with a trade-off contour through the centre of the box; eps is deterministic in (seed, parameters)."""
    weights = [0.8, 0.2] + [0.1] * max(0, len(facs) - 2)
    target = camp.target

    def f(row) -> float:
        v = target
        for fac, w in zip(facs, weights):
            v *= (float(row[fac.name]) / fac.center) ** w
        return v * (1 + noise * point_eps(row["seed"], "bench-noise", row, facs))

    def simulate(rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        t = rows.reset_index(drop=True).copy()
        t["f_max_N"] = [f(r) for _, r in t.iterrows()]
        t["status"], t["reason"] = "ok", ""
        return t

    return simulate


@contextlib.contextmanager
def patched_workflow(simulate):
    """Run calib.stages.workflow's stages on ``simulate`` instead of the engine (the --response analytic mode)."""
    from calib.io import write_csv_atomic
    from calib.stages import workflow

    real = workflow.simulate_rows

    def fake(camp, rows, stage, out, fixed, execution):
        t = simulate(rows.assign(**{k: v for k, v in fixed.items() if k not in rows.columns}), stage)
        for col, val in (("cut_complete", True), ("wall_s", 0.0), ("run_dir", "")):
            t[col] = val
        (Path(out) / stage).mkdir(parents=True, exist_ok=True)
        write_csv_atomic(t.assign(stage=stage), Path(out) / stage / "results.csv")
        return t

    workflow.simulate_rows = fake
    try:
        yield
    finally:
        workflow.simulate_rows = real


# ------------------------------------------------------------------ (a) calib calibrate
def execution(args) -> Execution:
    """The engine runs' execution: --jobs engines at once, --store, no progress bar."""
    return Execution(jobs=args.jobs, store=args.store, quiet=True)


def first_within(f: np.ndarray, target: float, tol: float):
    hit = np.flatnonzero(np.abs(np.asarray(f, float) - target) <= tol * target)
    return int(hit[0]) + 1 if len(hit) else None


def method_calib(camp, facs, args, out: Path, simulate) -> dict:
    t0 = time.time()
    res = calibrate(build(camp, out, factors=facs, target=args.target, tol=args.tol, budget=args.budget,
                          batch=args.jobs, execution=execution(args), simulate=simulate, one_packing=args.one_packing))
    f = res.runs["f_max_N"].to_numpy(float)
    return {"method": "calib calibrate", "runs": res.runs_used, "first_within": first_within(f, args.target, args.tol),
            "error": res.final_error, "stopped": res.stopped_because, "wall_s": time.time() - t0,
            "answer": res.chosen_actual,
            "note": f"{res.simulated_n} run(s) at the chosen point; P(within tol) {res.probability:.2f}; "
                    f"{res.statement}"}


# ------------------------------------------------------------------ (b) the paper's workflow as calib runs it
def method_paper(camp, facs, args, out: Path) -> dict:
    from calib.stages import workflow

    t0 = time.time()
    camp2 = dataclasses.replace(camp, factors=tuple(facs))
    stopped, note = "verification done", ""
    try:
        workflow.single_factor(camp2, out, execution=execution(args))
        workflow.steepest(camp2, out, target=args.target, execution=execution(args))
        res = workflow.ccd(camp2, out, optimize=True, target=args.target, execution=execution(args))
        opt, info = res.opt, res.info
    except CalibError as exc:
        stopped, note, info = "stopped early", f"{type(exc).__name__}: {exc}", {}
    runs, fs, tables = 0, [], {}
    for stage in PAPER_STAGES:
        p = out / stage / "results.csv"
        if p.exists():
            tables[stage] = t = pd.read_csv(p)
            runs += len(t)
            fs.extend(t["f_max_N"].tolist())
    ver = info.get("verification") if info else None
    if ver:
        error = ver["relative_error"]
        note = note or f"verification mean {ver['mean']:.4g} N over {ver['n']} run(s) at the CCD optimum"
    else:  # no optimum verified: the best seed-averaged point of the last stage that ran
        error = None
        stage = next((s for s in ("ccd", "steepest", "single_factor") if s in tables), None)
        if stage is not None:
            t = tables[stage]
            cols = [f.name for f in facs if f.name in t.columns]
            means = t[t["status"] != "failed"].groupby(cols)["f_max_N"].mean()
            if len(means):
                error = float((means - args.target).abs().min() / args.target)
                note += f"; error = the best seed-averaged point of the {stage} stage"
        stopped = stopped if stopped != "verification done" else "no CCD optimum"
    return {"method": "paper workflow", "runs": runs, "first_within": first_within(fs, args.target, args.tol),
            "error": error, "stopped": stopped, "wall_s": time.time() - t0, "answer": _paper_answer(out),
            "note": note}


def _paper_answer(out: Path) -> dict | None:
    p = out / "ccd" / "manifest.json"
    if not p.exists():
        return None
    cal = json.loads(p.read_text()).get("calibrated") or None
    return {k: float(v) for k, v in cal.items()} if cal else None


# ------------------------------------------------------------------ (c) GrainLearning
def method_grainlearning(camp, facs, args, out: Path, simulate) -> dict:
    t0 = time.time()
    try:
        from grainlearning import BayesianCalibration
        from grainlearning.dynamic_systems import DynamicSystem
    except ImportError as exc:
        return {"method": "GrainLearning", "runs": None, "first_within": None, "error": None,
                "stopped": "not run", "wall_s": 0.0, "answer": None,
                "note": f"grainlearning is not installed ({exc}); .venv/bin/pip install --no-deps "
                        f"grainlearning==2.0.5"}
    names = [f.name for f in facs]
    seeds = camp.seeds[:1] if args.one_packing else camp.seeds
    target, tol, budget = args.target, args.tol, args.budget
    runs: list[dict] = []

    def callback(bc) -> None:
        X = np.clip(np.asarray(bc.system.param_data, float), -1, 1)
        rows = pd.DataFrame({f.name: coded_to_actual(X[:, j], f) for j, f in enumerate(facs)})
        rows["seed"] = [seeds[(len(runs) + i) % len(seeds)] for i in range(len(rows))]
        f, status, _ = _call_simulate(simulate, rows)
        for i in range(len(rows)):
            runs.append({"iteration": bc.curr_iter, **rows.iloc[i].to_dict(), "f_max_N": f[i], "status": status[i]})
        # a failed run counts as "no force": far from the target, so its likelihood is ~0
        bc.system.set_sim_data(np.where(np.isfinite(f), f, 0.0).reshape(-1, 1, 1))

    class Calibration(BayesianCalibration):
        """GrainLearning 2.0.5's BayesianCalibration with one method fixed: compute_errors normalises by the range
        of the observations, which is 0 for a single observation (one F_max), and sklearn then raises
        "Input contains infinity"; here the error per sample is relative to the observation instead."""

        def compute_errors(self):
            obs = np.asarray(self.system.obs_data, float)
            sim = np.asarray(self.system.sim_data, float)
            self.error_array = np.mean(np.abs(sim - obs[None]) / np.abs(obs[None]), axis=(1, 2))
            self.gl_errors.append(float(np.dot(self.error_array, self.inference.posterior)))

    n0 = min(args.gl_samples, budget)
    bc = Calibration.from_dict({
        "num_iter": 10 ** 6, "callback": callback, "save_fig": -1,
        "system": {"system_type": DynamicSystem, "param_names": names, "param_min": [-1.0] * len(facs),
                   "param_max": [1.0] * len(facs), "num_samples": n0, "obs_data": [[target]],
                   "ctrl_data": [0.0], "sim_name": "calib"},
        "inference": {"Bayes_filter": {"ess_target": 0.3},
                      "sampling": {"max_num_components": 2, "random_state": int(seeds[0])}},
    })
    stopped, error, answer, log = "budget spent", None, None, io.StringIO()
    with contextlib.redirect_stdout(log), warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        while len(runs) < budget:
            if bc.curr_iter > 0:  # the same budget: the last ensemble is cut to what is left
                left = budget - len(runs)
                bc.inference.param_data_list[-1] = bc.inference.param_data_list[-1][:left]
            own_stop = bc.run_one_iteration()
            i = int(bc.get_most_prob_params_id())
            f_best = float(bc.system.sim_data[i, 0, 0])
            error = abs(f_best - target) / target
            answer = {n: float(coded_to_actual(float(v), f))
                      for n, v, f in zip(names, bc.system.param_data[i], facs)}
            if error <= tol:
                stopped = "target met"
                break
            if own_stop:
                stopped = "own stop (sigma)"
                break
    pd.DataFrame(runs).to_csv(out / "grainlearning_runs.csv", index=False) if out.exists() else None
    f = [r["f_max_N"] for r in runs]
    return {"method": "GrainLearning", "runs": len(runs), "first_within": first_within(f, target, tol),
            "error": error, "stopped": stopped, "wall_s": time.time() - t0, "answer": answer,
            "note": f"{len({r['iteration'] for r in runs})} iteration(s) of up to {n0} samples; error = the run at its most probable "
                    f"parameter set; BayesianCalibration.compute_errors overridden (2.0.5 divides by the range "
                    f"of the observations, 0 for one F_max, and raises ValueError)"}


# ------------------------------------------------------------------ the same yardstick for every answer
def check(camp, answer: dict | None, args, out: Path, simulate) -> tuple[float | None, int, float | None]:
    """Relative error of the mean of ``--check-seeds`` fresh-seed runs at a method's answer (not counted as its
    runs): a single run within tol can be luck when the seed scatter is larger than tol. Also the standard error of
    that mean (relative), since the check is itself a sample. With ``--one-packing`` the yardstick is the run at the
    answer on that packing (the first campaign seed): the response is deterministic there, so one run is exact."""
    if not answer or (args.check_seeds <= 0 and not args.one_packing):
        return None, 0, None
    seeds = camp.seeds[:1] if args.one_packing else [9001 + i for i in range(args.check_seeds)]
    rows = pd.DataFrame([{**answer, "seed": s} for s in seeds])
    out.mkdir(parents=True, exist_ok=True)
    if isinstance(simulate, EngineSimulator):
        simulate = EngineSimulator(camp, out, execution(args))
    f, status, _ = _call_simulate(simulate, rows)
    ok = np.asarray(f, float)[np.isfinite(f)]
    if not len(ok):
        return None, 0, None
    se = float(ok.std(ddof=1) / math.sqrt(len(ok)) / args.target) if len(ok) > 1 else None
    return float(abs(ok.mean() - args.target) / args.target), int(len(ok)), se


# ------------------------------------------------------------------ main
def table(rows: list[dict]) -> str:
    def fmt_err(e, se=None):
        if e is None or not math.isfinite(e):
            return "n/a"
        return f"{100 * e:.2f} %" + (f" ± {100 * se:.1f}" if se is not None and math.isfinite(se) else "")

    n = max([r.get("check_n") or 0 for r in rows] + [0])
    chk = f"check |error| ± se (n={n})" if n != 1 else "check |error| (1 packing)"
    lines = [f"{'method':<17} {'DEM runs':>8} {'first within tol':>16} {'final |error|':>13} {chk:>25}  stopped"]
    for r in rows:
        runs = "-" if r["runs"] is None else str(r["runs"])
        fw = "-" if r["first_within"] is None else f"#{r['first_within']}"
        lines.append(f"{r['method']:<17} {runs:>8} {fw:>16} {fmt_err(r['error']):>13} "
                     f"{fmt_err(r.get('check_error'), r.get('check_se')):>25}  {r['stopped']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, default=DEFAULT_SPEC, help="campaign TOML (default: tiny_campaign)")
    ap.add_argument("--factor", action="append", default=None,
                    help="NAME or NAME:LOW:HIGH[:log|linear] (repeatable; default: the campaign's factors)")
    ap.add_argument("--target", type=float, default=None, help="target F_max (N); default: the campaign's")
    ap.add_argument("--tol", type=float, default=0.02)
    ap.add_argument("--budget", type=int, default=20, help="run budget of (a) and (c)")
    ap.add_argument("--jobs", type=int, default=2, help="engines at once (and calib's batch size)")
    ap.add_argument("--gl-samples", type=int, default=10, help="GrainLearning ensemble size per iteration")
    ap.add_argument("--check-seeds", type=int, default=6,
                    help="fresh-seed runs at each method's answer for the 'check |error|' column (0: none)")
    ap.add_argument("--store", type=Path, default=None, help="run store (default $CALIB_STORE or ~/.cache)")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "bench-calibrate")
    ap.add_argument("--methods", default="calib,paper,grainlearning")
    ap.add_argument("--one-packing", action="store_true",
                    help="(a) and (c) run every point on the first seed's packing and the check is the run at the "
                         "answer on it (deterministic, so 2 %% is meaningful); (b) keeps the campaign's seeds, "
                         "which its ANOVA needs (the paper's three straw models)")
    ap.add_argument("--response", choices=("engine", "analytic"), default="engine",
                    help="analytic: a power law with 2 %% seed noise instead of the engine (seconds)")
    args = ap.parse_args(argv)
    try:
        camp = load(args.spec)
        facs = list(resolve_factors(camp, [parse_factor(f, camp) for f in args.factor] if args.factor else None))
    except CalibError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.target = float(args.target if args.target is not None else camp.target)
    if args.response == "analytic":
        camp = dataclasses.replace(camp, factors=tuple(facs))
        camp.settings["campaign"]["target_f_max_N"] = args.target
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    out = args.out / args.response
    print(f"bench-calibrate: {args.spec} ({args.response}), factors "
          f"{', '.join(f'{f.name} [{f.low:g}, {f.high:g}] {f.scale}' for f in facs)}, target {args.target:g} N, "
          f"tol {100 * args.tol:g} %, budget {args.budget}, {args.jobs} engine(s), seeds {camp.seeds}", flush=True)
    rows = []
    for m in methods:
        d = out / m
        d.mkdir(parents=True, exist_ok=True)
        if args.response == "analytic":
            sim = analytic_response(camp, facs)
        else:
            sim = EngineSimulator(camp, d, execution(args))
        try:
            if m == "calib":
                r = method_calib(camp, facs, args, d, sim)
            elif m == "paper":
                if args.response == "analytic":
                    with patched_workflow(sim):
                        r = method_paper(camp, facs, args, d)
                else:
                    r = method_paper(camp, facs, args, d)
            elif m == "grainlearning":
                r = method_grainlearning(camp, facs, args, d, sim)
            else:
                print(f"unknown method {m!r}; use calib, paper, grainlearning", file=sys.stderr)
                return 2
        except CalibError as exc:
            r = {"method": m, "runs": None, "first_within": None, "error": None, "stopped": "error",
                 "wall_s": 0.0, "answer": None, "note": f"{type(exc).__name__}: {exc}"}
        r["check_error"], r["check_n"], r["check_se"] = check(camp, r.get("answer"), args, out / "check" / m, sim)
        rows.append(r)
        print(f"  {r['method']}: {r['runs']} runs, {r['stopped']}, {r['wall_s']:.0f} s", flush=True)
    print()
    print(table(rows))
    print()
    for r in rows:
        if r.get("answer"):
            print(f"{r['method']} answer: " + ", ".join(f"{k}={v:.4g}" for k, v in r["answer"].items()))
        if r.get("note"):
            print(f"{r['method']}: {r['note']}")
    (out).mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    print(f"-> {out}/bench.json")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
