"""One cutting simulation: spec + packing -> a runner Job (rendered decks, meshes, data) -> parsed summary.

The straw lies on the fixture: an anvil plate (default; the blade stops `end_gap_mm` above it) or two supports
either side of a slot (the blade travels `overtravel_mm` below the straw); its ends are clamped (particles within
`clamp_mm` of each end held fixed). The blade starts `clearance_mm` above the straw.
Severed = no path of intact bonds bridges the band the blade cuts in (`sever_band_mm`: from x < -b to x > +b;
union-find over the bond graph in the engine), so a tear at a clamp is not a cut; the run then stops once the
force has also fallen below stop_frac x its peak, or once the blade has moved `post_sever_mm` since (the cut
is over: on the test machine the halves fall away, in the model the fragments stay jammed in the slot), otherwise it runs the full stroke. Displacement is measured from the first possible
contact (the straw top), as on the test machine. The force is the z component of the total particle force on the
blade mesh (fix mesh/surface/stress), averaged over each sampling interval. With `section_mm` only a centred
section of the packed straw is simulated (`crop_packing`).
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from .. import effects, plots
from ..errors import EngineError, InputError
from . import deck, geometry, physics, spec as specmod
from .job import ENGINE, Job
from .pack import Packing, make_packing

PARSER = "calib.model.simulate:parse_run"
LOST_TOLERANCE = 0.01  # fragments thrown out of the box by the cut; more than 1 % of the straw is a failed run


def params_hash(params: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:16]


def blade_stl_text(spec: specmod.RunSpec, z_top_mm: float | None = None,
                   packing: Packing | None = None) -> tuple[str, dict]:
    """The user's blade, checked, converted to metres and placed with its edge `clearance_mm` above the straw's top
    (z_top_mm, default d/2); with [blade].approach = "contact" and the packing, lowered further until it travels
    `clearance_mm` before it first touches a particle (`geometry.first_contact_travel`; info["approach_mm"] is how
    much lower, 0 otherwise)."""
    path = spec.blade_path()
    mesh = geometry.load_stl(path, units=spec.units)  # mm, checked closed and outward
    info = geometry.mesh_info(mesh, str(path))
    pts = mesh.points.astype(float).copy()
    (xmin, ymin, zmin), (xmax, ymax, _) = info["bbox_mm"]
    width = ymax - ymin
    if width < spec.diameter_mm:
        raise InputError(f"{path}: blade is {width:.3g} mm wide (y) but the straw is {spec.diameter_mm} mm: use a "
                         f"blade wider than the straw")
    edge = pts[np.isclose(pts[:, 2], zmin, atol=1e-6 * max(1.0, abs(zmin)))]
    pts[:, 0] -= edge[:, 0].mean()
    info["half_width_mm"] = float(np.abs(pts[:, 0]).max())
    pts[:, 1] -= (ymin + ymax) / 2
    pts[:, 2] += (spec.diameter_mm / 2 if z_top_mm is None else z_top_mm) + spec.clearance_mm - zmin
    info["approach_mm"] = 0.0
    if spec.params["approach"] == "contact" and packing is not None and len(packing.radius):
        tri = pts[geometry._triangles(mesh)]
        travel = geometry.first_contact_travel(tri, packing.x * 1e3, packing.radius * 1e3)
        if math.isfinite(travel) and travel > spec.clearance_mm:
            info["approach_mm"] = float(travel - spec.clearance_mm)
            pts[:, 2] -= info["approach_mm"]
    mesh.points = pts * 1e-3
    return _stl_text(mesh), info


def sim_length_mm(p: Mapping[str, Any]) -> float:
    """Length of straw simulated: `section_mm` when set (a centred crop of the packing), else `length_mm`."""
    return float(p["section_mm"] or p["length_mm"])


def crop_packing(packing: Packing, p: Mapping[str, Any]) -> Packing:
    """The packing's particles with |x| <= section_mm/2 (the same particles as in the whole straw near the cut),
    or the packing itself when section_mm is 0. Pure."""
    if not p["section_mm"]:
        return packing
    keep = np.abs(packing.x[:, 0]) <= p["section_mm"] * 1e-3 / 2
    info = {**packing.info, "particles": int(keep.sum()), "particles_whole_straw": int(len(keep)),
            "section_mm": float(p["section_mm"])}
    source = None if packing.source is None else packing.source[keep]
    return Packing(packing.x[keep], packing.radius[keep], info, packing.folder, source)


def supports_stl_text(spec: specmod.RunSpec, z_bot_mm: float | None = None) -> str:
    """The fixture under the straw (metres): a flat anvil plate, or two support blocks either side of a slot, its
    top at the straw's lowest point (z_bot_mm, default -d/2)."""
    p = spec.params
    half = sim_length_mm(p) / 2 + 2 * p["particle_diameter_mm"]
    width = p["diameter_mm"] + 4 * p["particle_diameter_mm"]
    top = -p["diameter_mm"] / 2 if z_bot_mm is None else z_bot_mm
    if p["type"] == "anvil":
        mesh = geometry.box(-half, half, -width / 2, width / 2, top - p["support_height_mm"], top)
    else:
        gap = p["support_gap_mm"]
        mesh = geometry.support_blocks(gap_mm=gap, length_mm=half - gap / 2, width_mm=width,
                                       height_mm=p["support_height_mm"], top_z_mm=top)
    mesh.points = mesh.points * 1e-3
    return _stl_text(mesh)


def _stl_text(mesh) -> str:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return geometry.write_stl(mesh, Path(tmp) / "m.stl").read_text()


def effective_bond_params(p: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, float]]:
    """Bond parameters after the active effects (calib.effects), and the per-bond options for calib_bond."""
    a = effects.combine(p)
    q = dict(p)
    for key in ("pb_kn", "pb_ks"):
        q[key] = p[key] * a.kmul
    for key in ("pb_ten", "pb_coh"):
        q[key] = p[key] * a.smul * p["pb_strength_mul"]
    return q, dict(a.bond_options)


def stiffest_bond_params(p: Mapping[str, Any]) -> dict[str, Any]:
    """Parameters with the stiffest bond any effect creates (for the timestep rule)."""
    q, opts = effective_bond_params(p)
    m = max(1.0, opts.get("shell_kmul", 1.0)) * max(1.0, opts.get("axial_kmul", 1.0))
    return {**q, "pb_kn": q["pb_kn"] * m, "pb_ks": q["pb_ks"] * m}


def sever_band_mm(p: Mapping[str, Any], blade_half_width_mm: float) -> float:
    """Half-width b of the band |x| <= b the blade cuts in: the blade's half-thickness plus one particle diameter,
    and at least the slot's half-width on supports (fragments pushed into the slot stay inside it). The straw is
    severed when no intact-bond path joins a particle at x < -b to one at x > +b, so a tear elsewhere (at a clamp)
    is not a cut."""
    b = blade_half_width_mm + p["particle_diameter_mm"] * (1 + p["size_spread"])
    b = max(b, p["support_gap_mm"] / 2) if p["type"] == "supports" else b
    free = sim_length_mm(p) / 2 - p["clamp_mm"]
    if b >= free:
        raise InputError(f"the blade's band |x| <= {b:.3g} mm reaches the clamps ({free:.3g} mm from the cut): "
                         f"use a longer straw (length_mm / section_mm) or shorter clamps (clamp_mm)")
    return b


def deck_variables(p: Mapping[str, Any], packing: Packing, blade_half_width_mm: float,
                   approach_mm: float = 0.0) -> dict[str, Any]:
    """Every variable of templates/cut.in.j2 (pure); approach_mm: how much lower than clearance_mm above the top the
    blade starts ([blade].approach = "contact"), which shortens its stroke as much."""
    ts = physics.timestep(stiffest_bond_params(p))
    q, bond_options = effective_bond_params(p)
    dt = ts["dt_s"]
    d_mean = float(2 * packing.radius.mean())
    m = physics.particle_mass(d_mean, p["density"])
    z_bot, z_top = packing.z_extent(p["diameter_mm"])
    travel = p["clearance_mm"] - approach_mm + (z_top - z_bot)
    travel = 1e-3 * (travel - p["end_gap_mm"] if p["type"] == "anvil" else travel + p["overtravel_mm"])
    nsteps = int(math.ceil(travel / (p["speed_m_s"] * dt)))
    every = max(1, nsteps // p["samples"])
    post_sever = int(math.ceil(p["post_sever_mm"] * 1e-3 / (p["speed_m_s"] * dt))) if p["post_sever_mm"] else 0
    return {
        "skin": p["neighbor_skin"] * p["particle_diameter_mm"] * 1e-3,
        "kn_bb": p["ball_ball_kn"], "kn_bf": p["ball_facet_kn"], "ks_bb": p["ball_ball_ks"],
        "ks_bf": p["ball_facet_ks"],
        **physics.contact_gammas(p, m),
        "mu_bb": p["mu_ball_ball"], "mu": p["mu"], "dt": dt, "speed": p["speed_m_s"],
        "half_length": sim_length_mm(p) * 1e-3 / 2, "clamp_m": p["clamp_mm"] * 1e-3,
        "bond_gap": p["gap"] * p["particle_diameter_mm"] * 1e-3, "pb_rmul": p["pb_rmul"], "pb_kn": q["pb_kn"],
        "pb_ks": q["pb_ks"], "pb_ten": q["pb_ten"], "pb_coh": q["pb_coh"], "beta_n": p["beta_n"],
        "bond_options": " ".join(f"{k} {v:.12g}" for k, v in bond_options.items()), "effects": effects.active(p),
        "beta_s": physics.bond_beta_s(p), "nsteps": nsteps, "every": every, "stop_frac": p["stop_frac"],
        "post_sever": post_sever, "local_damping": p["local_damping"], "pb_fa": p["pb_fa"],
        "pb_duct": p["pb_duct"], "pb_dashpot": p["pb_dashpot"], "implicit_every": p["implicit_every"],
        "implicit_sweeps": p["implicit_sweeps"], "contact_dashpot": p["contact_dashpot"],
        "spin": p["spin_inertia_mul"],
        "params_hash": params_hash(p), "sever_band": sever_band_mm(p, blade_half_width_mm) * 1e-3,
        "timestep": ts,
    }


def sim_box(p: Mapping[str, Any], blade_info: Mapping[str, Any],
            z_extent: tuple[float, float] | None = None) -> tuple[float, ...]:
    """Simulation box (m): straw + 10 particle diameters (walled), fixture, blade's whole stroke; z_extent is the
    straw's (lowest, highest) point in mm (default -d/2, d/2)."""
    m = 10 * p["particle_diameter_mm"] * (1 + p["size_spread"])
    (bx0, by0, bz0), (bx1, by1, bz1) = blade_info["bbox_mm"]
    R = p["diameter_mm"] / 2
    z_bot, z_top = z_extent or (-R, R)
    hx = max(sim_length_mm(p) / 2 + m, (bx1 - bx0) / 2 + m)
    hy = max(R + m, (by1 - by0) / 2 + 1.0)
    zlo = z_bot - p["support_height_mm"] - m - (p["overtravel_mm"] if p["type"] == "supports" else 0.0)
    zhi = z_top + p["clearance_mm"] + (bz1 - bz0) + m
    return tuple(v * 1e-3 for v in (-hx, hx, -hy, hy, zlo, zhi))


def build_job(spec: specmod.RunSpec, stage: str = "run", label: Mapping[str, Any] | None = None,
              packing: Packing | None = None) -> Job:
    """Everything one engine run needs, as a content-addressed Job (packing computed or reused first). Pure of the
    engine: the job names calib's engine build (`calib.model.job.ENGINE`), found when it runs (`Job.with_engine`)."""
    p = dict(spec.params)
    physics.timestep(stiffest_bond_params(p))  # refuse an unstable dt before any work
    packing = crop_packing(packing or make_packing(p), p)
    z_extent = packing.z_extent(p["diameter_mm"])
    blade_text, blade_info = blade_stl_text(spec, z_extent[1], packing)
    var = deck_variables(p, packing, blade_info["half_width_mm"], blade_info["approach_mm"])
    box = sim_box(p, blade_info, z_extent)
    inset = p["particle_diameter_mm"] * 1e-3
    var["box_walls"] = [(ax, box[2 * k] + inset, box[2 * k + 1] - inset) for k, ax in enumerate("xyz")]
    cut = deck.render("cut.in.j2", var)
    meta = {"params": p, "effects": var["effects"], "timestep": var["timestep"], "nsteps": var["nsteps"], "every": var["every"],
            "packing": dict(packing.info), "blade": {k: blade_info[k] for k in ("volume_mm3", "bbox_mm", "approach_mm")},
            "params_hash": var["params_hash"]}
    files = {"cut.in": cut, "straw.data": packing.data_file(p["density"], box),
             "blade.stl": blade_text,
             "supports.stl": supports_stl_text(spec, z_extent[0]), "params.json": json.dumps(meta, indent=2, default=str),
             "spec.toml": specmod.to_toml(p)}
    return Job(stage=stage, label=dict(label or {}), seed=int(p["seed"]), files=files,
               argv=(ENGINE, "-in", "cut.in"), parser=PARSER, engine_id=ENGINE, timeout_s=float(p["timeout_s"]))


def force_table(run_dir: Path, meta: Mapping[str, Any]) -> pd.DataFrame:
    """force.csv content: time_s, displacement_mm (from the straw top, whichever `approach` placed the blade: a
    contact approach starts approach_mm lower), force_N, bonds_intact."""
    s = pd.read_csv(run_dir / "series.csv")
    p = meta["params"]
    travel_mm = s["time"] * p["speed_m_s"] * 1e3 + meta.get("blade", {}).get("approach_mm", 0.0)
    return pd.DataFrame({"time_s": s["time"], "displacement_mm": travel_mm - p["clearance_mm"],
                         "force_N": s["fz"], "bonds_intact": s["intact"], "bonds_intact_cut_plane": s["intact_cross"],
                         "bridged": s["connected"], "particles": s["natoms"],
                         "kinetic_energy_J": s["ke"] if "ke" in s else np.nan})


def ke_over_work(ft: pd.DataFrame, i_peak: int) -> float | None:
    """Kinetic-energy indicator: the straw's largest kinetic energy up to the peak over the work the blade has done
    by then, max KE / integral F dz. Loading inertia would grow like the blade speed squared; on a brittle cut the
    snapping bonds dominate it, so it does not replace the half-speed check (docs/quasi-static.md)."""
    head = ft.iloc[: i_peak + 1]
    z = np.clip(head["displacement_mm"].to_numpy() * 1e-3, 0, None)
    f = head["force_N"].to_numpy()
    work = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(z)))
    ke = head["kinetic_energy_J"].to_numpy()
    return float(np.nanmax(ke) / work) if work > 0 and np.isfinite(ke).any() else None


def parse_run(run_dir: Path) -> dict[str, Any]:
    """Read an engine run folder into a summary; raises EngineError when the output cannot be trusted."""
    run_dir = Path(run_dir)
    try:
        meta = json.loads((run_dir / "params.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise EngineError(f"params.json unreadable ({exc})") from None
    log = (run_dir / "log.txt").read_text(errors="replace") if (run_dir / "log.txt").exists() else ""
    m = re.search(r"^CALIB_PARAMS (\w+)", log, re.M)
    if not m or m.group(1) != meta["params_hash"] or params_hash(meta["params"]) != meta["params_hash"]:
        raise EngineError("parameter echo mismatch: the log does not belong to params.json")
    run = re.search(r"^CALIB_RUN steps (\d+) reason (\w+)", log, re.M)
    bonds = re.search(r"^CALIB_BONDS total (\d+) cross (\d+)", log, re.M)
    if not run or not bonds or not (run_dir / "series.csv").exists():
        raise EngineError("engine output incomplete (no CALIB_RUN line or series.csv)")
    ft = force_table(run_dir, meta)
    if ft.empty:
        raise EngineError("series.csv is empty")
    if not np.isfinite(ft["force_N"]).all():
        raise EngineError("NaN force in series.csv (unstable run: lower dt_safety)")
    n0 = int(meta["packing"]["particles"])
    lost = int(n0 - ft["particles"].min())
    if lost > LOST_TOLERANCE * n0:
        raise EngineError(f"{lost} of {n0} atoms lost (left the box): unstable or exploding run (lower dt_safety "
                          f"or the blade speed)")
    i = int(ft["force_N"].values.argmax())
    breaks = pd.read_csv(run_dir / "breaks_raw.csv")
    total, cross = int(bonds.group(1)), int(bonds.group(2))
    reason = run.group(2)
    summary = {
        "f_max_N": float(ft["force_N"].iloc[i]),
        "displacement_at_f_max_mm": float(ft["displacement_mm"].iloc[i]),
        "cut_complete": bool(reason == "severed" or int(ft["bridged"].iloc[-1]) == 0),
        "severed_at_mm": (float(ft["displacement_mm"][ft["bridged"] == 0].iloc[0])
                          if (ft["bridged"] == 0).any() else None),
        "stop_reason": reason,
        "ke_over_work_to_peak": ke_over_work(ft, i),
        "bonds_total": total, "bonds_cut_plane": cross, "bonds_broken": int(len(breaks)),
        "bonds_per_particle": 2.0 * total / n0, "particles": n0, "lost_atoms": lost,
        "solid_fraction": meta["packing"]["solid_fraction"],
        "solid_fraction_core": meta["packing"]["solid_fraction_core"],
        "dt_s": meta["timestep"]["dt_s"], "dt_limit_s": meta["timestep"]["dt_limit_s"],
        "stiffest_spring": meta["timestep"]["stiffest_spring"], "steps": int(run.group(1)),
        "steps_full_stroke": int(meta["nsteps"]),
        "break_modes": breaks["mode"].value_counts().to_dict() if len(breaks) else {},
        "break_x_abs_max_mm": float(breaks["x"].abs().max() * 1e3) if len(breaks) else None,
        "break_x_abs_median_mm": float(breaks["x"].abs().median() * 1e3) if len(breaks) else None,
        "params": meta["params"],
    }
    bt = re.search(r"^CALIB_BOND_TIME seconds ([\d.eE+-]+) bond_steps ([\d.eE+-]+)", log, re.M)
    if bt:
        summary["bond_model_s"] = float(bt.group(1))
    return summary


def write_products(run_dir: Path, out: Path, summary: Mapping[str, Any]) -> None:
    """The user-facing files of `calib run` in OUT: decks, log, force.csv, breaks.csv, force.png, summary.json."""
    from ..io import atomic_write_text, write_csv_atomic

    out.mkdir(parents=True, exist_ok=True)
    meta = json.loads((run_dir / "params.json").read_text())
    for name in ("cut.in", "spec.toml", "log.txt", "params.json", "blade.stl", "supports.stl"):
        if (run_dir / name).exists():
            atomic_write_text(out / name, (run_dir / name).read_text(errors="replace"))
    ft = force_table(run_dir, meta)
    write_csv_atomic(ft[["time_s", "displacement_mm", "force_N", "bonds_intact"]], out / "force.csv")
    br = pd.read_csv(run_dir / "breaks_raw.csv")
    br.insert(1, "time_s", br.pop("time"))
    write_csv_atomic(br, out / "breaks.csv")
    plots.save(plot_force(ft, summary), out / "force.png", dpi=120)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=str))


def plot_force(ft: pd.DataFrame, summary: Mapping[str, Any]):
    fig, ax = plots.pyplot().subplots(figsize=(6, 4))
    ax.plot(ft["displacement_mm"], ft["force_N"], lw=1.2, label="blade force")
    ax.axhline(summary["f_max_N"], ls=":", c="gray")
    ax.set_xlabel("blade displacement from straw top (mm)")
    ax.set_ylabel("cutting force (N)")
    ax2 = ax.twinx()
    ax2.plot(ft["displacement_mm"], ft["bonds_intact"], c="tab:red", lw=0.8, alpha=0.6)
    ax2.set_ylabel("intact bonds", color="tab:red")
    ax.set_title(f"F_max = {summary['f_max_N']:.1f} N, cut {'complete' if summary['cut_complete'] else 'incomplete'}")
    fig.tight_layout()
    return fig
