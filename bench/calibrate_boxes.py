"""calib calibrate vs GrainLearning over many boxes, on an emulator of the engine's response on one packing.

    python bench/calibrate_boxes.py --spec campaigns/bench_paper.toml --runs out/bench-paper/engine --boxes 40

The real-engine bench (``bench_calibrate.py --one-packing``) is one draw: one box, one design seed. GrainLearning's
first ensemble is an unscrambled Halton sequence, fixed by the box alone, so whether one of its points lands in the
+-tol band is luck of the box. This script repeats the comparison over ``--boxes`` random square sub-boxes (coded
half-width ``--width``) of the campaign box that the target contour crosses, on an emulator of the engine:

- the smooth part is the mean of a GP (``calib.calibrate.Surrogate``, log F_max) fitted to every engine run found
  under ``--runs`` on the packing (seed) of the campaign's first seed: calib's, GrainLearning's and the paper
  workflow's runs of the real bench;
- the roughness of one packing (brittle fracture is a sequence of discrete events) is that GP's fitted white-noise
  sd, applied as a deterministic term per point: a run repeated at one point gives the same force, as on the engine.

calib runs with ``one_packing`` and design seed = box number; GrainLearning as in bench_calibrate.py. Both have the
same budget and tol; the yardstick is the emulated force at each method's answer. Not a substitute for the engine:
the distribution of run counts it prints is for a response shaped like the engine's, which the single engine draw
cannot give.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for p in (REPO, REPO / "bench"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from bench_calibrate import method_grainlearning, point_eps  # noqa: E402
from calib.calibrate import RESPONSE, Surrogate, calibrate  # noqa: E402
from calib.calibrate.settings import build  # noqa: E402
from calib.design.factors import Factor, actual_to_coded, coded_to_actual  # noqa: E402
from calib.errors import CalibError  # noqa: E402
from calib.model.campaign import load  # noqa: E402
from calib.model.seeds import rng  # noqa: E402


def engine_runs(root: Path, names: list[str], seed: int) -> pd.DataFrame:
    """Every successful run on packing ``seed`` in the bench's run tables under ``root`` (one row per point)."""
    frames = []
    for p in sorted(root.rglob("*.csv")):
        if p.name not in ("calibrate.csv", "results.csv", "grainlearning_runs.csv"):
            continue
        t = pd.read_csv(p)
        if not set(names + ["seed", RESPONSE]) <= set(t.columns):
            continue
        if "status" in t:
            t = t[t["status"] != "failed"]
        frames.append(t.loc[t["seed"] == seed, names + [RESPONSE]])
    if not frames:
        raise CalibError(f"calibrate_boxes: no run tables with {', '.join(names)}, seed, {RESPONSE} under {root}; "
                         f"run bench/bench_calibrate.py --one-packing first")
    t = pd.concat(frames, ignore_index=True).dropna()
    return t.round({n: 6 for n in names}).drop_duplicates(subset=names).reset_index(drop=True)


@dataclasses.dataclass(frozen=True)
class Emulator:
    """exp(GP mean of log F) x (1 + rough * eps(point)): smooth, with a deterministic per-point roughness."""

    sur: Surrogate
    factors: tuple[Factor, ...]
    rough: float
    seed: int

    @classmethod
    def fit(cls, runs: pd.DataFrame, factors: tuple[Factor, ...], seed: int) -> "Emulator":
        X = np.column_stack([actual_to_coded(runs[f.name].to_numpy(float), f) for f in factors])
        sur = Surrogate(X, runs[RESPONSE].to_numpy(float), log=True, random_state=seed, n_restarts=5)
        return cls(sur, factors, sur.noise_sd, seed)

    def smooth(self, actual: pd.DataFrame) -> np.ndarray:
        X = np.column_stack([actual_to_coded(actual[f.name].to_numpy(float), f) for f in self.factors])
        return np.exp(self.sur.predict(X)[0])

    def __call__(self, rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        t = rows.reset_index(drop=True).copy()
        eps = [point_eps(self.seed, "emulator", r, self.factors) for _, r in t.iterrows()]
        t[RESPONSE] = self.smooth(t) * (1 + self.rough * np.asarray(eps))
        t["status"], t["reason"] = "ok", ""
        return t


def sub_boxes(factors, emu: Emulator, target: float, n: int, width: float, seed: int):
    """``n`` square sub-boxes (coded half-width ``width``) whose emulated F_max range contains the target."""
    g = np.linspace(-1, 1, 21)
    gen = rng(seed, "calibrate_boxes")
    out, tries = [], 0
    while len(out) < n:
        tries += 1
        if tries > 100 * n:
            raise CalibError(f"calibrate_boxes: the target {target:g} N crosses too few boxes of half-width {width}")
        c = gen.uniform(-(1 - width), 1 - width, size=len(factors))
        sub = tuple(Factor(f.name, float(coded_to_actual(ci - width, f)), float(coded_to_actual(ci + width, f)),
                           scale=f.scale) for f, ci in zip(factors, c))
        grid = np.meshgrid(*[g] * len(sub), indexing="ij")
        pts = pd.DataFrame({f.name: coded_to_actual(x.ravel(), f) for f, x in zip(sub, grid)})
        fs = emu.smooth(pts)
        if fs.min() < target < fs.max():
            out.append((c, sub))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, required=True, help="the bench's campaign TOML")
    ap.add_argument("--runs", type=Path, required=True, help="the bench's output folder (out/bench-paper/engine)")
    ap.add_argument("--boxes", type=int, default=40)
    ap.add_argument("--width", type=float, default=0.6, help="coded half-width of a sub-box (campaign box = 1)")
    ap.add_argument("--target", type=float, default=None)
    ap.add_argument("--tol", type=float, default=0.02)
    ap.add_argument("--budget", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2, help="calib's batch size (as on the engine)")
    ap.add_argument("--gl-samples", type=int, default=10)
    ap.add_argument("--out", type=Path, default=None, help="write boxes.csv and boxes.json here")
    args = ap.parse_args(argv)
    try:
        import grainlearning  # noqa: F401
    except ImportError:
        print("error: grainlearning is not installed; .venv/bin/pip install --no-deps grainlearning==2.0.5",
              file=sys.stderr)
        return 2
    try:
        camp = load(args.spec)
        if not 0 < args.width <= 1:
            raise CalibError(f"calibrate_boxes: --width must be in (0, 1], got {args.width}")
        facs = tuple(camp.factors)
        names = [f.name for f in facs]
        seed = camp.seeds[0]
        runs = engine_runs(args.runs, names, seed)
        emu = Emulator.fit(runs, facs, seed)
        args.target = float(args.target if args.target is not None else camp.target)
        boxes = sub_boxes(facs, emu, args.target, args.boxes, args.width, seed)
    except CalibError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.one_packing = True  # method_grainlearning then runs every point on the first seed, like calib
    print(f"emulator: GP on {len(runs)} engine runs on packing {seed} ({emu.sur.kernel_text}); roughness "
          f"{100 * emu.rough:.1f} % per point; {len(boxes)} boxes of coded half-width {args.width}", flush=True)
    rows = []
    for k, (c, sub) in enumerate(boxes, start=1):
        res = calibrate(build(None, None, factors=sub, target=args.target, tol=args.tol, budget=args.budget,
                              batch=args.jobs, simulate=emu, seeds=[seed], one_packing=True, design_seed=k))
        gl = method_grainlearning(camp, list(sub), args, Path("/nonexistent"), emu)
        f_ans = float(emu(pd.DataFrame([res.chosen_actual]).assign(seed=seed), "check")[RESPONSE][0])
        row = {"box": k, **{f"{n}_centre_coded": float(ci) for n, ci in zip(names, c)},
               "calib_runs": res.runs_used, "calib_met": res.stopped_because == "target met",
               "calib_error": abs(f_ans - args.target) / args.target,
               "gl_runs": gl["runs"], "gl_met": gl["stopped"] == "target met", "gl_error": gl["error"]}
        rows.append(row)
        print(f"  box {k:>2}: calib {row['calib_runs']:>2} runs ({'met' if row['calib_met'] else 'not met'}), "
              f"GrainLearning {row['gl_runs']:>2} runs ({'met' if row['gl_met'] else 'not met'})", flush=True)
    t = pd.DataFrame(rows)
    summary = {}
    for m in ("calib", "gl"):
        summary[m] = {"met": int(t[f"{m}_met"].sum()), "boxes": len(t),
                      "median_runs": float(t[f"{m}_runs"].median()), "mean_runs": float(t[f"{m}_runs"].mean()),
                      "median_error": float(t[f"{m}_error"].median())}
    summary["calib_fewer"] = int((t["calib_runs"] < t["gl_runs"]).sum())
    summary["equal"] = int((t["calib_runs"] == t["gl_runs"]).sum())
    summary["gl_fewer"] = int((t["calib_runs"] > t["gl_runs"]).sum())
    print()
    print(f"{'method':<16} {'met (of ' + str(len(t)) + ')':>12} {'median runs':>12} {'mean runs':>10} "
          f"{'median |error|':>15}")
    for m, label in (("calib", "calib calibrate"), ("gl", "GrainLearning")):
        s = summary[m]
        print(f"{label:<16} {s['met']:>12} {s['median_runs']:>12.1f} {s['mean_runs']:>10.1f} "
              f"{100 * s['median_error']:>14.2f} %")
    print(f"paired: calib fewer runs in {summary['calib_fewer']} boxes, equal in {summary['equal']}, "
          f"GrainLearning fewer in {summary['gl_fewer']} (budget {args.budget}, tol {100 * args.tol:g} %; a "
          f"method that does not meet the target counts its whole budget)")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        t.to_csv(args.out / "boxes.csv", index=False)
        (args.out / "boxes.json").write_text(json.dumps(
            {"engine_runs": len(runs), "kernel": emu.sur.kernel_text, "roughness": emu.rough,
             "width": args.width, "budget": args.budget, "tol": args.tol, "target": args.target,
             "summary": summary}, indent=2) + "\n")
        print(f"-> {args.out}/boxes.csv, boxes.json")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
