"""Engine benchmark: cost of calib's parallel-bond model against LIGGGHTS' own pair computation, in one real run.

    python bench/bench_engine.py                       # the paper's straw (15 x 120 mm, 1.8 mm particles)
    python bench/bench_engine.py --steps 5000 --spec campaigns/zheng2021.toml
    python bench/bench_engine.py --into-mm 3      # measure while the blade is 3 mm into the straw
    python bench/bench_engine.py --full-stroke    # the whole cut: every step of the real run, no early stop
    python bench/bench_engine.py --split --repeat 3   # the step's cost per part: the same run without each part
    python bench/bench_engine.py --vs-rev HEAD~1 --repeat 5   # this checkout's engine against an older one's

The job is the real cutting job (calib.model.simulate.build_job: packing, blade, supports, cut.in); only the deck's
`calib_run ...` line is replaced by a plain `run N` (after an unmeasured `run` that brings the blade `--into-mm` into
the straw, then `calib_bond timer reset`), so that LIGGGHTS prints its timing breakdown (Pair/Modify time,
Loop time; LIGGGHTS 3.8 has no Modify line, fixes and so the bond callback are in "Other"). The driver's last line `CALIB_BOND_TIME seconds S bond_steps B` gives the wall time spent in the bond
callback and the number of bond updates. Everything in the table comes from that one run. The first call packs the
straw (about 90 s for the paper's straw), later calls reuse the cached packing.

LIGGGHTS' timer puts every fix in "Other". --split runs the same window again without one part of the deck each
(DROPS: the six box walls, the mesh walls' contacts `fix walls`, the output `fix favg` and thermo), round-robin
--repeat times so that the machine's load falls on every variant alike, and prints the median change of the loop
time per step when each part is removed. That change holds the part's own cost and also the change of the run
without it (without the mesh walls' contacts the straw springs back from the blade; without a fix LIGGGHTS may
schedule differently), so for a part whose cost is small it bounds that cost rather than measures it. LIGGGHTS' pair
and neighbour times and the bond kernel's come from their own timers in the full runs.

--vs-rev REV builds engine/calib_lmp.cpp as of git revision REV beside this checkout's build (same flags) and runs
the same window on both --repeat times, in turn (A B, B A, ...; A = this checkout, B = REV), so that the machine's
drift falls on both alike. It prints each one's median loop and bond time per step, the median of the pairwise
ratios A/B, and whether the two engines wrote byte-identical results (every atom's position, velocity and spin to
17 digits after the window, and breaks_raw.csv): a change meant only to be faster must leave them so.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.model import engine  # noqa: E402
from calib.model import spec as specmod  # noqa: E402
from calib.model.simulate import build_job  # noqa: E402
from calib.run import with_engine  # noqa: E402

DEFAULT_SPEC = REPO / "campaigns" / "zheng2021.toml"
GOAL_RATIO = 0.5  # bond time / pair time

_NUM = r"([-+\d.eE]+)"


def load_spec(path: Path | None) -> tuple[specmod.RunSpec, str]:
    from calib.stages.run import load_model  # a run spec or a campaign's model

    if path is not None:
        return load_model(Path(path)), str(path)
    if DEFAULT_SPEC.exists():
        return load_model(DEFAULT_SPEC), str(DEFAULT_SPEC.relative_to(REPO))
    return specmod.from_mapping({}), "calib.model.spec defaults (the paper's model)"


def plain_run_deck(cut: str, steps: int, skip: int = 0) -> str:
    """cut.in with its `calib_run ...` line replaced by `run STEPS` (after `run SKIP` and a bond-timer reset)."""
    lines = cut.splitlines()
    idx = [i for i, ln in enumerate(lines) if ln.split()[:1] == ["calib_run"]]
    if len(idx) != 1:
        raise SystemExit(f"cut.in has {len(idx)} calib_run lines, expected 1")
    lines[idx[0]] = (f"run {skip}\ncalib_bond timer reset\n" if skip > 0 else "") + f"run {steps}"
    return "\n".join(lines) + "\n"


# After the measured run: every atom's position, velocity and spin to the last bit, for the digest of --vs-rev
EXACT_DUMP = ('write_dump all custom exact.dump id x y z vx vy vz omegax omegay omegaz modify format '
              '"%d' + ' %.17g' * 9 + '"\n')

# --split: what each variant leaves out (cut.in lines whose first two words match)
DROPS: dict[str, tuple[tuple[str, ...], ...]] = {
    "box walls": tuple(("fix", f"{side}{ax}") for side in ("wlo", "whi") for ax in "xyz"),
    "mesh walls": (("fix", "walls"),),
    "output": (("fix", "favg"), ("thermo",)),
}


def drop_lines(cut: str, drops: tuple[tuple[str, ...], ...]) -> str:
    """cut.in without the lines that start with any of `drops` (word tuples)."""
    keep = [ln for ln in cut.splitlines() if not any(tuple(ln.split()[:len(d)]) == d for d in drops)]
    return "\n".join(keep) + "\n"


def parse_log(log: str) -> dict[str, float]:
    """Numbers of one run from the engine's stdout; raises SystemExit naming what is missing."""
    pats = {
        "loop_s": rf"^Loop time of {_NUM} on (\d+) procs for (\d+) steps with (\d+) atoms",
        "pair_s": rf"^Pair\s+time \(%\) = {_NUM}",
        "modify_s": rf"^Modify\s+time \(%\) = {_NUM}",  # newer LAMMPS only; LIGGGHTS 3.8 counts fixes in Other
        "other_s": rf"^Other\s+time \(%\) = {_NUM}",
        "neigh_s": rf"^Neigh\s+time \(%\) = {_NUM}",
        "bonds": r"^CALIB_BONDS total (\d+) cross (\d+)",
        "bond_time": rf"^CALIB_BOND_TIME seconds {_NUM} bond_steps {_NUM}",
    }
    out: dict[str, float] = {}
    for name, pat in pats.items():
        hits = re.findall(pat, log, re.M)
        if not hits:
            if name in ("modify_s", "neigh_s", "other_s"):
                out[name] = float("nan")
                continue
            raise SystemExit(f"engine log has no line matching {pat!r}")
        last = hits[-1] if isinstance(hits[-1], tuple) else (hits[-1],)
        if name == "loop_s":
            out.update(loop_s=float(last[0]), procs=int(last[1]), steps=int(last[2]), particles=int(last[3]))
        elif name == "bonds":
            out.update(bonds=int(last[0]), bonds_cross=int(last[1]))
        elif name == "bond_time":
            out.update(bond_s=float(last[0]), bond_steps=float(last[1]))
        else:
            out[name] = float(last[0])
    return out


def measure(spec: specmod.RunSpec, steps: int | None, keep: Path | None = None, into_mm: float | None = None,
            drops: tuple[tuple[str, ...], ...] = (), exe: Path | None = None) -> dict[str, Any]:
    """One engine run of `steps` plain steps (None: the job's full stroke) after an optional unmeasured approach,
    without the deck lines `drops`, on calib's build or the calib-lmp `exe`; `digest` hashes its results."""
    t0 = time.perf_counter()
    if exe is None:
        [job] = with_engine([build_job(spec)])
    else:
        job = build_job(spec).with_engine(str(exe), engine.engine_id(exe))
    prep_s = time.perf_counter() - t0
    meta = json.loads(job.files["params.json"])
    dt, v = float(meta["timestep"]["dt_s"]), float(meta["params"]["speed_m_s"])
    clearance = float(meta["params"]["clearance_mm"])
    skip = 0 if into_mm is None else int(round((clearance + into_mm) * 1e-3 / (v * dt)))
    full = steps is None
    if full:
        steps = int(meta["nsteps"]) - skip
    with tempfile.TemporaryDirectory(prefix="calib-bench-engine-") as tmp:
        work = keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for name, text in job.files.items():
            (work / name).write_text(drop_lines(plain_run_deck(text, steps, skip), drops) + EXACT_DUMP
                                     if name == "cut.in" else text)
        t1 = time.perf_counter()
        with open(work / "log.txt", "w") as log:
            code = engine.run(job.argv, cwd=work, stdout=log, stderr=subprocess.STDOUT)
        wall = time.perf_counter() - t1
        text = (work / "log.txt").read_text(errors="replace")
        digest = hashlib.sha256(b"".join((work / f).read_bytes() for f in ("exact.dump", "breaks_raw.csv")
                                         if (work / f).exists())).hexdigest()
    err = next((ln for ln in text.splitlines() if ln.startswith("ERROR")), None)
    if code != 0 or err:
        tail = "\n".join(text.splitlines()[-15:])
        raise SystemExit(f"engine failed (exit {code}): {err or ''}\n{tail}")
    r = parse_log(text)
    if r["steps"] != steps:
        raise SystemExit(f"LIGGGHTS ran {r['steps']} steps, asked {steps}")
    r.update(prep_s=prep_s, wall_s=wall, dt_s=dt, skip_steps=skip, full_stroke=full and skip == 0, digest=digest)
    r["blade_from_mm"] = 1e3 * skip * dt * v
    r["blade_travel_mm"] = 1e3 * (skip + steps) * dt * v
    r["clearance_mm"] = clearance
    r["steps_per_s"] = steps / r["loop_s"]
    r["ns_per_bond_step"] = 1e9 * r["bond_s"] / r["bond_steps"] if r["bond_steps"] else float("nan")
    r["ratio"] = r["bond_s"] / r["pair_s"] if r["pair_s"] > 0 else float("nan")
    return r


def table(r: dict[str, Any]) -> str:
    rows = [
        ("particles", f"{r['particles']:d}"),
        ("bonds (formed)", f"{r['bonds']:d}"),
        ("bonds per particle", f"{2 * r['bonds'] / r['particles']:.2f}"),
        ("steps", f"{r['steps']:d}"),
        ("dt (s)", f"{r['dt_s']:.3g}"),
        ("blade travel measured (mm)", f"{r['blade_from_mm']:.3f} -> {r['blade_travel_mm']:.3f}  (clearance "
                                       f"{r['clearance_mm']:g} mm: {'blade not yet on the straw' if r['blade_travel_mm'] < r['clearance_mm'] else 'cutting'})"),
        ("steps/s (LIGGGHTS loop)", f"{r['steps_per_s']:.1f}"),
        ("loop time (s)", f"{r['loop_s']:.3f}"),
        ("bond-model ns per bond-step", f"{r['ns_per_bond_step']:.1f}"),
        ("LIGGGHTS pair time (s)", f"{r['pair_s']:.3f}"),
        ("LIGGGHTS neigh time (s)", f"{r['neigh_s']:.3f}"),
        ("LIGGGHTS Other time (s, incl. fixes)", f"{r['other_s']:.3f}"),
        ("bond time (s)", f"{r['bond_s']:.3f}"),
        ("ratio bond/pair", f"{r['ratio']:.3f}  " + (
            f"(goal <= {GOAL_RATIO} over the whole cut: {'met' if r['ratio'] <= GOAL_RATIO else 'NOT met'})"
            if r.get("full_stroke") else f"(a window of the cut; the goal <= {GOAL_RATIO} is over the whole cut: "
                                         "--full-stroke)")),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def split(spec: specmod.RunSpec, steps: int, into_mm: float | None, repeat: int) -> list[tuple[str, float, float]]:
    """(part, its median cost per step in us, its share of the full step) for LIGGGHTS' pair and neighbour lists and
    the bond kernel (their own timers) and for each part of DROPS (full minus without it), round-robin runs."""
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in ("full", *DROPS)}
    for _ in range(repeat):
        for name in runs:
            runs[name].append(measure(spec, steps, None, into_mm, DROPS.get(name, ())))
    per_step = {name: statistics.median(r["loop_s"] / r["steps"] for r in rs) for name, rs in runs.items()}
    full = runs["full"]
    parts = [(label, statistics.median(r[key] / r["steps"] for r in full)) for label, key in
             (("LIGGGHTS pair", "pair_s"), ("neighbour lists", "neigh_s"), ("bond kernel", "bond_s"))]
    parts += [(name, per_step["full"] - per_step[name]) for name in DROPS]
    parts.append(("the rest (nve/sphere, gravity, callbacks)", per_step["full"] - sum(c for _, c in parts)))
    parts.append(("whole step", per_step["full"]))
    return [(label, 1e6 * c, c / per_step["full"]) for label, c in parts]


def rev_engine(rev: str) -> Path:
    """calib-lmp built from engine/calib_lmp.cpp as of git revision `rev`, beside this checkout's build."""
    res = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:engine/calib_lmp.cpp"], capture_output=True)
    if res.returncode != 0:
        raise SystemExit(f"--vs-rev {rev}: {res.stderr.decode(errors='replace').strip() or 'git show failed'}")
    with tempfile.TemporaryDirectory(prefix="calib-bench-rev-") as tmp:
        src = Path(tmp) / "calib_lmp.cpp"
        src.write_bytes(res.stdout)
        return engine.build(source=src)


def versus(spec: specmod.RunSpec, steps: int, into_mm: float | None, a: Path, b: Path, label: str,
           repeat: int) -> list[str]:
    """Engine a (A) against engine b (B, `label`) on the same window, alternating: the lines to print."""
    exes = {"A": a, "B": b}
    runs: dict[str, list[dict[str, Any]]] = {"A": [], "B": []}
    for rnd in range(repeat):  # A B, B A, A B, ...: neither always runs first
        for name in ("A", "B") if rnd % 2 == 0 else ("B", "A"):
            runs[name].append(measure(spec, steps, None, into_mm, exe=exes[name]))
    med = {name: {key: statistics.median(r[key] / r["steps"] for r in rs) for key in ("loop_s", "bond_s", "pair_s")}
           for name, rs in runs.items()}
    ratio = {key: statistics.median(ra[key] / rb[key] for ra, rb in zip(runs["A"], runs["B"]))
             for key in ("loop_s", "bond_s")}
    same = len({r["digest"] for rs in runs.values() for r in rs}) == 1
    lines = [f"A = {exes['A'].name}, B = {label} ({exes['B'].name}); {repeat} runs each of "
             f"{steps} steps, in turn (A B, B A, ...); per step, medians:"]
    for name in exes:
        m = med[name]
        lines.append(f"  {name}: loop {1e6 * m['loop_s']:8.1f} us   bond callback {1e6 * m['bond_s']:8.1f} us   "
                     f"LIGGGHTS pair {1e6 * m['pair_s']:8.1f} us")
    lines.append(f"median ratio A/B: loop {ratio['loop_s']:.3f}, bond callback {ratio['bond_s']:.3f}")
    lines.append(f"results byte-identical: {'yes' if same else 'NO'}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000, help="timesteps of the plain run (default 2000)")
    ap.add_argument("--spec", type=Path, default=None,
                    help=f"run spec TOML (default {DEFAULT_SPEC.relative_to(REPO)} if it exists, else the defaults)")
    ap.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE",
                    help="the spec with these values (e.g. --set pb_dashpot=exact)")
    ap.add_argument("--keep", type=Path, default=None, help="run in this folder and keep it (default: a temp dir)")
    ap.add_argument("--full-stroke", action="store_true",
                    help="measure every step of the real run's stroke (overrides --steps)")
    ap.add_argument("--into-mm", type=float, default=None,
                    help="first bring the blade this far into the straw (unmeasured), then measure")
    ap.add_argument("--split", action="store_true",
                    help="the step's cost per part: runs without each of the box walls, mesh walls and output")
    ap.add_argument("--repeat", type=int, default=3, help="with --split or --vs-rev: round-robin rounds (default 3)")
    ap.add_argument("--vs-rev", default=None, metavar="REV",
                    help="compare this checkout's engine with the one of git revision REV, run by run")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    if args.steps <= 0:
        ap.error("--steps must be > 0")
    if args.into_mm is not None and args.into_mm < 0:
        ap.error("--into-mm must be >= 0")
    spec, where = load_spec(args.spec)
    if args.sets:
        spec = spec.with_values(specmod.parse_set(args.sets))
        where += " with " + ", ".join(args.sets)
    print(f"spec: {where}", flush=True)
    if args.vs_rev:
        b = rev_engine(args.vs_rev)
        print("\n".join(versus(spec, args.steps, args.into_mm, engine.calib_lmp(), b, args.vs_rev, args.repeat)))
        return 0
    if args.split:
        print(f"per step, median of {args.repeat} round-robin rounds of {args.steps} steps each:")
        for label, us, share in split(spec, args.steps, args.into_mm, args.repeat):
            print(f"  {label:<42} {us:8.1f} us  {100 * share:5.1f} %")
        return 0
    r = measure(spec, None if args.full_stroke else args.steps, args.keep, args.into_mm)
    print(f"(job built in {r['prep_s']:.1f} s, engine wall {r['wall_s']:.1f} s; "
          f"bond updates {r['bond_steps']:.0f})")
    print(table(r))
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
