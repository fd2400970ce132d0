"""Engine start-up: Open MPI's default singleton against calib's (`calib.model.engine.SINGLETON_MPI`), side by side.

    python bench/bench_start.py [--spec campaigns/tiny.toml] [--set diameter_mm=5] [--rounds 7] [--out DIR]

Every engine is a one-process MPI program. By default Open MPI 4 starts it as a singleton that spawns an orted helper
and probes its network transports before the deck's first line; calib's engines start isolated with the in-process
transport only. Each round runs, under both environments in turn (the order alternating), calib-lmp on a one-line
deck (`units si`: start and exit) and the whole cut of the spec's job (build_job, its real cut.in). The table gives
the median wall of each and their ratio; the cuts' series.csv and breaks_raw.csv must be identical byte for byte
under both environments. Last line: `start <ratio>x at cut wall <ratio>x`.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import pandas as pd  # noqa: E402

from calib.io import write_csv_atomic, write_json  # noqa: E402
from calib.model import engine  # noqa: E402
from calib.model.simulate import build_job  # noqa: E402
from calib.run import with_engine  # noqa: E402
from calib.stages.run import load_with_overrides  # noqa: E402

OUTPUTS = ("series.csv", "breaks_raw.csv")


def environments(tmp: str) -> dict[str, dict[str, str]]:
    """Open MPI's default singleton and calib's, both with a private session directory."""
    base = {k: v for k, v in os.environ.items() if k not in engine.SINGLETON_MPI}
    return {"default": {**base, "OMPI_MCA_orte_tmpdir_base": tmp},
            "calib": {**base, **engine.SINGLETON_MPI, "OMPI_MCA_orte_tmpdir_base": tmp}}


def timed(argv: list[str], cwd: Path, env: dict[str, str]) -> float:
    """Wall seconds of one engine run (it must succeed)."""
    t0 = time.perf_counter()
    with open(cwd / "log.txt", "w") as log:
        code = engine.run(argv, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT)
    if code != 0:
        raise SystemExit(f"engine failed (exit {code}) in {cwd}; see {cwd / 'log.txt'}")
    return time.perf_counter() - t0


def measure(files: dict[str, str], argv: list[str], rounds: int, work: Path) -> tuple[pd.DataFrame, bool]:
    """Rounds of (start, cut) under both environments; whether the cuts' outputs were identical."""
    envs = environments(str(work / "mpi"))
    dirs = {}
    for name in envs:
        d = dirs[name] = work / name
        d.mkdir(parents=True)
        for fname, text in files.items():
            (d / fname).write_text(text)
        (d / "start.in").write_text("units si\n")
    rows = []
    for r in range(rounds):
        for name in (list(envs) if r % 2 == 0 else list(envs)[::-1]):
            start = timed([argv[0], "-in", "start.in"], dirs[name], envs[name])
            cut = timed(list(argv), dirs[name], envs[name])
            rows.append({"round": r, "env": name, "start_s": start, "cut_s": cut})
    same = all((dirs["default"] / f).read_bytes() == (dirs["calib"] / f).read_bytes() for f in OUTPUTS)
    return pd.DataFrame(rows), same


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/tiny.toml")
    ap.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    s = load_with_overrides(Path(args.spec), args.sets or ["diameter_mm=5"])
    [job] = with_engine([build_job(s)])
    with tempfile.TemporaryDirectory(prefix="calib-bench-start-") as tmp:
        runs, same = measure(dict(job.files), list(job.argv), args.rounds, Path(tmp))
    med = runs.groupby("env")[["start_s", "cut_s"]].median()
    start_x, cut_x = (med.loc["default"] / med.loc["calib"]).tolist()
    print(runs.to_string(index=False))
    print(f"\nmedian over {args.rounds} rounds: start {med.loc['default', 'start_s']:.3f} s (Open MPI default) vs "
          f"{med.loc['calib', 'start_s']:.3f} s (calib); cut {med.loc['default', 'cut_s']:.3f} vs "
          f"{med.loc['calib', 'cut_s']:.3f} s; outputs identical: {'yes' if same else 'NO'}")
    if args.out:
        write_csv_atomic(runs, args.out / "bench_start.csv")
        write_json(args.out / "bench_start.json", {"spec": args.spec, "sets": args.sets or ["diameter_mm=5"],
                                                    "rounds": args.rounds, "outputs_identical": same,
                                                    "median_s": med.to_dict(), "start_ratio": start_x,
                                                    "cut_ratio": cut_x})
    print(f"start {start_x:.2f}x at cut wall {cut_x:.2f}x")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
