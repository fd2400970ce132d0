"""`calib run`: one straw-cutting simulation from a spec, its products written atomically into OUT."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np
import pandas as pd

from ..errors import EngineError
from ..model import engine, geometry, simulate, spec as specmod
from ..model.pack import read_dump
from ..run import run_jobs, with_engine
from ..run.execution import Execution


def run_spec(spec: specmod.RunSpec, out: Path, execution: Execution = Execution(),
             vtk: bool | None = None) -> dict[str, Any]:
    """Run one simulation (or reuse it) and write decks, log, force.csv, breaks.csv, force.png, summary.json (one
    run: of ``execution``, only the store and quiet matter)."""
    out = Path(out)
    geometry.load_stl(spec.blade_path(), units=spec.units)  # a bad blade STL fails now, not after the packing
    engine.calib_lmp()  # a missing engine fails now, not after the packing
    [job] = with_engine([simulate.build_job(spec)])
    report = run_jobs([job], execution.root, n_jobs=1, quiet=execution.quiet)
    row = report.rows.iloc[0]
    if row["status"] == "failed":
        raise EngineError(f"engine run failed: {row['reason']} (log: {row['run_dir']}/log.txt)")
    run_dir = Path(row["run_dir"])
    summary = dict(cast("dict[str, Any]", report.summaries[0]))  # set: the run did not fail
    summary.update({"engine": {**engine.versions(Path(job.argv[0])), "engine_id": job.engine_id},
                    "run_dir": str(run_dir), "status": row["status"]})
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    simulate.write_products(run_dir, tmp, summary)
    if vtk if vtk is not None else spec.params["vtk"]:
        write_vtk(run_dir, tmp)
    out.mkdir(parents=True, exist_ok=True)
    for item in tmp.iterdir():
        target = out / item.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(item, target)
    tmp.rmdir()
    return summary


def write_vtk(run_dir: Path, out: Path) -> None:
    """ParaView files: final particles (with broken-bond counts), intact and broken bonds, blade at full travel."""
    import meshio

    a = read_dump(run_dir / "final.dump")
    ids = a[:, 0].astype(int)
    xyz = a[:, 2:5]
    index = {tag: k for k, tag in enumerate(ids)}
    bonds = pd.read_csv(run_dir / "bonds_initial.csv")
    breaks = pd.read_csv(run_dir / "breaks_raw.csv")
    broken_pairs = set(zip(breaks["id1"], breaks["id2"]))
    counts = np.zeros(len(ids), dtype=int)
    for i1, i2 in broken_pairs:
        for t in (i1, i2):
            if t in index:
                counts[index[t]] += 1
    (out / "vtk").mkdir(parents=True, exist_ok=True)
    meshio.write(out / "vtk" / "particles.vtu", meshio.Mesh(xyz, [("vertex", np.arange(len(ids))[:, None])],
                 point_data={"radius": a[:, 5], "broken_bonds": counts, "id": ids}))
    pairs = [(index[i1], index[i2], (i1, i2) in broken_pairs) for i1, i2 in zip(bonds["id1"], bonds["id2"])
             if i1 in index and i2 in index]
    if pairs:
        cells = np.array([(p, q) for p, q, _ in pairs])
        meshio.write(out / "vtk" / "bonds.vtu", meshio.Mesh(xyz, [("line", cells)],
                     cell_data={"broken": [np.array([int(b) for _, _, b in pairs])]}))
    meta = json.loads((run_dir / "params.json").read_text())
    from ..model.geometry import load_stl

    blade = load_stl(run_dir / "blade.stl", units="m")
    series = pd.read_csv(run_dir / "series.csv")
    blade.points = blade.points * 1e-3  # load_stl returns mm
    blade.points[:, 2] -= float(series["time"].iloc[-1]) * meta["params"]["speed_m_s"]
    meshio.write(out / "vtk" / "blade.vtu", meshio.Mesh(blade.points, blade.cells))
    fixture = load_stl(run_dir / "supports.stl", units="m")
    meshio.write(out / "vtk" / "fixture.vtu", meshio.Mesh(fixture.points * 1e-3, fixture.cells))


def load_model(path: Path) -> specmod.RunSpec:
    """The model of a run spec, or of a campaign file (its model sections; the campaign's own are validated and
    otherwise unused: [campaign], [[factor]], the stage tables, [loop])."""
    from ..model import campaign

    if campaign.is_campaign(specmod.read_toml(path)):
        return campaign.load(path).model
    return specmod.load(path)


def load_with_overrides(path: Path, sets: list[str] | None) -> specmod.RunSpec:
    s = load_model(path)
    return s.with_values(specmod.parse_set(sets), where="--set: ") if sets else s


def peak_after_sever(summary: Mapping[str, Any]) -> bool:
    """Whether a complete cut's F_max comes after the straw was first severed: the blade pressing a fragment onto
    the anvil or a support, not the cut's peak."""
    sev = summary.get("severed_at_mm")
    return bool(summary.get("cut_complete")) and sev is not None and summary["displacement_at_f_max_mm"] > sev


def summary_line(summary: Mapping[str, Any]) -> str:
    """One line per run; it says so when F_max comes after the straw was first severed (`peak_after_sever`)."""
    late = (f" (AFTER the straw was severed at {summary['severed_at_mm']:.3g} mm: a fragment pressed, not the cut's "
            "peak)" if peak_after_sever(summary) else "")
    return (f"F_max = {summary['f_max_N']:.4g} N at {summary['displacement_at_f_max_mm']:.3g} mm{late}; cut "
            f"{'complete' if summary['cut_complete'] else 'INCOMPLETE'}; bonds {summary['bonds_broken']}/"
            f"{summary['bonds_total']} broken; {summary['particles']} particles (solid fraction "
            f"{summary['solid_fraction']:.3f}); dt {summary['dt_s']:.3g} s, {summary['steps']} steps")
