"""Run spec: every model, fixture and run parameter of one straw-cutting simulation, validated on load.

A spec is TOML with the sections below. Units follow the paper and PFC 5 (see docs/physics.md): contact stiffnesses
in N/m, parallel-bond stiffnesses pb_kn/pb_ks in Pa/m (a bond's spring is pb_kn x bond area), bond strengths in Pa,
lengths in mm, blade speed in m/s. Every key has a flat name too (``ball_facet_kn``), used by ``--set`` and by
campaign factors.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from ..errors import SpecError
from .schema import Field, validate_table

# section -> key -> Field(default, kind, description), checked by calib.model.schema.validate_table. kind: "pos"
# (>0 float), "nonneg", "frac" (0..1), "int+", "str", "bool", "ratio" (critical damping ratio >= 0), "real"
# (calib.model.schema.KINDS).
SCHEMA: dict[str, dict[str, Field]] = {
    "straw": {
        "diameter_mm": Field(15.0, "pos", "straw diameter d"),
        "length_mm": Field(120.0, "pos", "straw length L"),
        "section_mm": Field(0.0, "nonneg", "length simulated, centred on the cut plane: the length_mm packing cropped "
                            "to |x| <= section_mm/2 (0 = the whole straw); valid where shown not to change F_max "
                            "(docs/physics.md)"),
        "particle_diameter_mm": Field(1.8, "pos", "particle diameter dp"),
        "size_spread": Field(0.0, "frac", "relative half-width of the particle size range (0 = monodisperse)"),
        "density": Field(243.0, "pos", "particle density rho (kg/m3)"),
        "seed": Field(1, "int+", "packing replicate seed"),
        "pack_method": Field("carve", "str", "carve: each seed carved out of a cached dense periodic block "
                             "(milliseconds per seed, docs/packing.md); grow-settle: grown and settled under gravity "
                             "in a cylinder (LIGGGHTS, tens of seconds per seed)"),
        "moisture_pct": Field(17.2, "nonneg", "straw moisture content (wet basis, %); used by the moisture effect"),
    },
    "contact": {
        "ball_ball_kn": Field(5e3, "pos", "ball-ball normal stiffness (N/m)"),
        "ball_ball_ks": Field(5e3, "pos", "ball-ball shear stiffness (N/m)"),
        "ball_facet_kn": Field(17662.0, "pos", "ball-facet (blade, supports) normal stiffness (N/m)"),
        "ball_facet_ks": Field(52499.0, "pos", "ball-facet shear stiffness (N/m)"),
        "emod": Field(0.0, "nonneg", "ball-ball effective modulus E* (Pa, PFC 5's deformability method; 0 = off): "
                      "ball_ball_kn = pi R^2 E*/(2R), ball_ball_ks = kn/kratio, R the mean radius, so the straw's "
                      "modulus does not change with the particle size; replaces ball_ball_kn/ks"),
        "kratio": Field(1.0, "pos", "ball-ball normal-to-shear stiffness ratio kn/ks (with emod)"),
        "facet_emod": Field(0.0, "nonneg", "ball-facet effective modulus E* (Pa; 0 = off): ball_facet_kn = pi R^2 "
                            "E*/R, ball_facet_ks = kn/facet_kratio; replaces ball_facet_kn/ks"),
        "facet_kratio": Field(1.0, "pos", "ball-facet kn/ks (with facet_emod)"),
        "mu": Field(0.35, "nonneg", "friction coefficient straw-wall (blade, supports)"),
        "mu_ball_ball": Field(0.35, "nonneg", "friction coefficient ball-ball (not in the paper; default = mu)"),
        "beta_n": Field(0.5, "ratio", "normal critical damping ratio (contacts and bonds)"),
        "beta_s": Field(1.0, "ratio", "shear critical damping ratio (contacts and bonds)"),
        "facet_shear_damping": Field(1.0, "frac", "ball-facet (blade, supports) shear dashpot as a fraction of the one "
                                     "beta_s gives (1 = like every contact, 0 = none): that dashpot over-damps the "
                                     "contact's shear + spin mode and sets the timestep (docs/quasi-static.md); valid "
                                     "where shown not to change F_max"),
        "contact_shear_damping": Field(1.0, "frac", "ball-ball contact shear dashpot as a fraction of the one beta_s "
                                       "gives (1 = like every contact, 0 = none); with facet_shear_damping and "
                                       "[bond].bond_shear_damping it tells which shear dashpot F_max depends on; valid "
                                       "where shown not to change F_max"),
        "contact_dashpot": Field("explicit", "str", "how the ball-ball contact shear dashpots are integrated: explicit "
                                 "(LIGGGHTS' -gammat meff v on the half-step velocity) or implicit (needs [bond]."
                                 "pb_dashpot = implicit: every step the sticking contacts' dashpots join the atoms' "
                                 "implicit solve with the bonds', so they do not bound dt; the same force on a steady "
                                 "motion; docs/physics.md)"),
        "local_damping": Field(0.0, "frac", "PFC local damping coefficient alpha (0 = off): each particle's force and "
                               "moment components are reduced by alpha |F| against its velocity (non-viscous); a "
                               "numerical device for quasi-static runs, valid where shown not to change F_max "
                               "(docs/quasi-static.md)"),
    },
    "bond": {
        "pb_kn": Field(2e7, "pos", "bond normal stiffness (Pa/m)"),
        "pb_ks": Field(2e7, "pos", "bond shear stiffness (Pa/m)"),
        "pb_emod": Field(0.0, "nonneg", "bond effective modulus E* (Pa; 0 = off): pb_kn = E*/(2R) (Pa/m), pb_ks = "
                         "pb_kn/pb_kratio, R the mean radius; replaces pb_kn/pb_ks"),
        "pb_kratio": Field(1.0, "pos", "bond pb_kn/pb_ks (with pb_emod)"),
        "pb_ten": Field(5e4, "pos", "bond tensile strength (Pa)"),
        "pb_coh": Field(1e5, "pos", "bond cohesion (shear) strength (Pa)"),
        "pb_strength_mul": Field(1.0, "pos", "scales pb_ten and pb_coh together (their ratio fixed): one factor for "
                                 "the bond strength when both failure modes matter"),
        "pb_rmul": Field(0.5, "pos", "bond radius multiplier: bond radius = pb_rmul x min(R1, R2)"),
        "gap": Field(0.1, "nonneg", "bond formation gap tolerance, as a fraction of dp"),
        "pb_fa": Field(0.0, "nonneg", "bond friction angle (degrees, PFC 5's pb_fa): shear strength pb_coh - sigma "
                       "tan(pb_fa), sigma the bond's normal stress (tension > 0), so compression strengthens it; 0 = "
                       "off"),
        "bond_shear_damping": Field(1.0, "frac", "bond shear dashpot as a fraction of the one beta_s gives (1 = like "
                                    "every contact, 0 = none); valid where shown not to change F_max"),
        "pb_dashpot": Field("explicit", "str", "how the bond dashpots (beta_n, beta_s) are integrated: explicit (the "
                            "force -c v on the half-step velocity; bounds dt while dt c/(2m) + dt^2 w^2/4 <= 1) or "
                            "exact (each bond's relative normal and shear velocity relaxed by exp(-c dt/m) per step, "
                            "bond by bond: stable for any damping ratio; docs/physics.md) or implicit (the shear "
                            "dashpots taken at each atom's new velocity: F' = M (M + dt C)^-1 F per atom, the same "
                            "steady force c v; they then do not bound dt)"),
        "implicit_every": Field(16, "int+", "with pb_dashpot = implicit: the steps between formings of each atom's "
                                "shear-dashpot matrix C and its solve's factors (1 = every step; a bond that breaks "
                                "leaves C at once); C then lags the bonds' turning by that many steps"),
        "implicit_sweeps": Field(0, "int0", "with pb_dashpot = implicit: Jacobi sweeps over the neighbours' part of "
                                 "the shear dashpots (0 = each atom's own part only, which adds dt C to its inertia "
                                 "in every motion; each sweep takes that added inertia down by a factor r = dt c/"
                                 "(m + dt c) and costs one pass over the bonds; docs/physics.md)"),
        "pb_duct": Field(0.0, "nonneg", "bond ductility (0 = brittle): a bond at its strength yields and carries it "
                         "(perfectly plastic) until its plastic displacement reaches pb_duct x its elastic limit "
                         "(pb_ten/pb_kn in tension, pb_coh/pb_ks in shear), then breaks; fracture work x (1 + 2 "
                         "pb_duct)"),
    },
    "blade": {
        "stl": Field("blades/wedge_3mm_30deg.stl", "str", "blade STL (closed surface, edge along y at its lowest z)"),
        "units": Field("mm", "str", "units of the STL coordinates: mm or m"),
        "speed_m_s": Field(0.025, "pos", "blade speed (m/s); 0.025 shown quasi-static on the paper's model "
                           "(docs/quasi-static.md); valid only where shown quasi-static"),
        "clearance_mm": Field(0.5, "nonneg", "gap between blade edge and straw top at the start"),
        "approach": Field("top", "str", "where clearance_mm is measured from: top (the straw's top, the higher of d/2 "
                          "and its highest particle) or contact (the blade starts clearance_mm of travel before it "
                          "first touches a particle, computed exactly from the packing and the blade mesh: no steps "
                          "spent in air over a particle that is not under the edge; docs/physics.md)"),
    },
    "fixture": {
        "type": Field("anvil", "str", "anvil: straw on a flat steel plate, the blade stops end_gap_mm above it; "
                      "supports: two blocks either side of a slot the blade passes through"),
        "end_gap_mm": Field(0.0, "nonneg", "anvil: gap left between blade edge and anvil at full stroke"),
        "support_gap_mm": Field(6.0, "pos", "supports: slot between the two supports, centred on the cut plane"),
        "support_height_mm": Field(5.0, "pos", "height of the support blocks"),
        "clamp_mm": Field(10.0, "nonneg", "length held fixed at each straw end (clamps)"),
        "overtravel_mm": Field(2.0, "nonneg", "supports: blade travel below the straw bottom at full stroke"),
    },
    "run": {
        "dt_s": Field(0.0, "nonneg", "timestep (0 = automatic: dt_safety x the stable limit); a dt_s above the "
                      "stable limit of the stiffest mode is refused (docs/physics.md)"),
        "dt_safety": Field(0.8, "pos", "automatic dt = dt_safety x the stable limit of the stiffest mode (rotation, "
                           "damping and the particle's other springs included, docs/physics.md); at most 1"),
        "samples": Field(400, "int+", "force samples over the full stroke (force averaged over each interval)"),
        "stop_frac": Field(0.2, "frac", "stop once severed and the force < stop_frac x peak"),
        "post_sever_mm": Field(1.0, "nonneg", "stop once severed and the blade has moved this far since (0 = off): "
                               "the cutting force is over; later force is fragments jammed in the slot"),
        "timeout_s": Field(7200.0, "pos", "wall-clock limit of one engine run"),
        "neighbor_skin": Field(0.3, "pos", "neighbour-list skin as a fraction of dp (numerical only: the list is "
                               "rebuilt whenever a particle or the blade has moved half of it)"),
        "spin_inertia_mul": Field(1.0, "pos", "rotational inertia multiplier S >= 1 (1 = solid spheres): every particle "
                                  "turns as if I = S 2/5 m r^2 (the engine divides its torques by S), which slows the "
                                  "shear + spin modes that set the timestep; a quasi-static device like a faster "
                                  "blade, valid where shown not to change F_max (docs/physics.md)"),
        "vtk": Field(False, "bool", "write VTK files (particles, bonds, blade) for ParaView"),
    },
}

def _effects_schema() -> dict[str, Field]:
    from ..effects import spec_keys

    return {key: Field(*f) for key, f in spec_keys().items()}


SCHEMA["effects"] = _effects_schema()

FLAT: dict[str, str] = {key: sec for sec, keys in SCHEMA.items() for key in keys}
if len(FLAT) != sum(len(k) for k in SCHEMA.values()):  # pragma: no cover - schema sanity
    raise RuntimeError("spec keys must be unique across sections")

# The paper's Table 1 parameters (12), as calib's spec keys.
PAPER_PARAMETERS = ("density", "ball_ball_kn", "ball_ball_ks", "mu", "beta_n", "beta_s", "pb_ten", "pb_coh",
                    "pb_kn", "pb_ks", "ball_facet_kn", "ball_facet_ks", "pb_rmul")


@dataclass(frozen=True)
class RunSpec:
    """One simulation's parameters (flat, every key of SCHEMA) plus the folder relative paths resolve against."""

    params: Mapping[str, Any]
    base_dir: Path = field(default=Path("."))

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))  # read-only

    def __reduce__(self):  # picklable despite the read-only mapping
        return (RunSpec, (dict(self.params), self.base_dir))

    def __getattr__(self, name: str) -> Any:
        try:
            return self.params[name]
        except KeyError:
            raise AttributeError(name) from None

    def with_values(self, values: Mapping[str, Any], where: str = "") -> "RunSpec":
        """A copy with some flat keys changed (validated)."""
        new = dict(self.params)
        for key, val in values.items():
            if key not in FLAT:
                raise SpecError(f"{where}unknown parameter {key!r}; known: {', '.join(sorted(FLAT))}")
            new.update(validate_table({key: val}, SCHEMA[FLAT[key]], where, FLAT[key]))
        return validate_consistency(RunSpec(new, self.base_dir), where, set(values))

    def blade_path(self) -> Path:
        """The blade STL: absolute, or relative to the spec's folder, the working folder, or calib's own
        repository (where the shipped blades/ live), first found."""
        p = Path(self.params["stl"])
        if p.is_absolute():
            return p
        for root in (self.base_dir, Path.cwd(), Path(__file__).resolve().parents[2]):
            if (root / p).exists():
                return root / p
        return self.base_dir / p

    def as_dict(self) -> dict[str, Any]:
        return dict(self.params)


def defaults() -> dict[str, Any]:
    return {key: SCHEMA[sec][key][0] for key, sec in FLAT.items()}


# modulus key -> (its stiffness-ratio key, the stiffnesses it sets, spring length L in radii): PFC 5's deformability
# method, k_n = A E*/L with A = pi R^2 for contacts (L = 2R ball-ball, R ball-facet) and k_n = E*/L per unit bond
# area for the parallel bond (Potyondy 2015, PFC 5 linear and linear parallel bond models).
MODULI = {"emod": ("kratio", ("ball_ball_kn", "ball_ball_ks"), 2.0),
          "facet_emod": ("facet_kratio", ("ball_facet_kn", "ball_facet_ks"), 1.0),
          "pb_emod": ("pb_kratio", ("pb_kn", "pb_ks"), 2.0)}


def stiffness_per_modulus(mod: str, radius_m: float) -> float:
    """k_n / E* for modulus key ``mod`` at particle radius R: A/L (m) for a contact, 1/L (1/m) for the bond."""
    length = MODULI[mod][2] * radius_m
    return (1.0 if mod == "pb_emod" else math.pi * radius_m**2) / length


def derive_stiffnesses(params: Mapping[str, Any], explicit: set[str], where: str = "") -> dict[str, Any]:
    """The stiffnesses each nonzero modulus sets (for the mean particle radius); a stiffness set explicitly
    alongside its modulus is refused, as it would be overwritten."""
    p = dict(params)
    R = p["particle_diameter_mm"] * 1e-3 / 2
    for mod, (ratio, (kn, ks), _) in MODULI.items():
        if not p[mod]:
            continue
        clash = explicit & {kn, ks}
        if clash:
            sec = FLAT[mod]
            raise SpecError(f"{where}[{sec}].{mod} sets {kn} and {ks} from the particle size: give either "
                            f"{mod} or {' and '.join(sorted(clash))}, not both")
        p[kn] = p[mod] * stiffness_per_modulus(mod, R)
        p[ks] = p[kn] / p[ratio]
    return p


def validate_consistency(spec: RunSpec, where: str = "", explicit: set[str] | None = None) -> RunSpec:
    if any(spec.params[m] for m in MODULI):
        spec = RunSpec(derive_stiffnesses(spec.params, explicit or set(), where), spec.base_dir)
    p = spec.params
    if p["particle_diameter_mm"] >= p["diameter_mm"]:
        raise SpecError(f"{where}[straw].particle_diameter_mm ({p['particle_diameter_mm']}) must be smaller than "
                        f"[straw].diameter_mm ({p['diameter_mm']})")
    if p["length_mm"] < 4 * p["particle_diameter_mm"]:
        raise SpecError(f"{where}[straw].length_mm must be at least 4 particle diameters")
    if p["section_mm"] > p["length_mm"]:
        raise SpecError(f"{where}[straw].section_mm ({p['section_mm']}) must not exceed [straw].length_mm "
                        f"({p['length_mm']}): it is the part of the straw simulated")
    simulated = "section_mm" if p["section_mm"] else "length_mm"  # the straw the clamps hold
    if 2 * p["clamp_mm"] + p["support_gap_mm"] >= p[simulated]:
        raise SpecError(f"{where}[fixture].clamp_mm x 2 + support_gap_mm must be shorter than [straw].{simulated}")
    if p["type"] not in ("anvil", "supports"):
        raise SpecError(f"{where}[fixture].type must be 'anvil' or 'supports', got {p['type']!r}")
    if p["type"] == "anvil" and p["end_gap_mm"] >= p["diameter_mm"]:
        raise SpecError(f"{where}[fixture].end_gap_mm must be smaller than [straw].diameter_mm")
    if p["pb_fa"] >= 90:
        raise SpecError(f"{where}[bond].pb_fa must be below 90 degrees, got {p['pb_fa']}")
    if p["pb_dashpot"] not in ("explicit", "exact", "implicit"):
        raise SpecError(f"{where}[bond].pb_dashpot must be 'explicit', 'exact' or 'implicit', got {p['pb_dashpot']!r}")
    if p["pb_dashpot"] == "implicit" and p["local_damping"] > 0:
        raise SpecError(f"{where}[bond].pb_dashpot = 'implicit' does not go with [contact].local_damping > 0: set "
                        "local_damping = 0 or pb_dashpot = 'explicit'")
    if p["contact_dashpot"] not in ("explicit", "implicit"):
        raise SpecError(f"{where}[contact].contact_dashpot must be 'explicit' or 'implicit', got "
                        f"{p['contact_dashpot']!r}")
    if p["contact_dashpot"] == "implicit" and p["pb_dashpot"] != "implicit":
        raise SpecError(f"{where}[contact].contact_dashpot = 'implicit' needs [bond].pb_dashpot = 'implicit' (the "
                        "same solve): set pb_dashpot = 'implicit' or contact_dashpot = 'explicit'")
    if p["spin_inertia_mul"] < 1:
        raise SpecError(f"{where}[run].spin_inertia_mul must be >= 1 (1 = solid spheres), got {p['spin_inertia_mul']}")
    if p["local_damping"] >= 1:
        raise SpecError(f"{where}[contact].local_damping must be below 1 (PFC uses 0.7), got {p['local_damping']}")
    if p["pack_method"] not in ("carve", "grow-settle"):
        raise SpecError(f"{where}[straw].pack_method must be 'carve' or 'grow-settle', got {p['pack_method']!r}")
    if p["approach"] not in ("top", "contact"):
        raise SpecError(f"{where}[blade].approach must be 'top' or 'contact', got {p['approach']!r}")
    if p["units"] not in ("mm", "m"):
        raise SpecError(f"{where}[blade].units must be 'mm' or 'm', got {p['units']!r}")
    if p["size_spread"] > 0.3:
        raise SpecError(f"{where}[straw].size_spread must be <= 0.3 (a narrow size range), got {p['size_spread']}")
    from ..effects import combine

    try:
        combine(p)  # an effect's own consistency rules (e.g. one rind thickness), refused on load
    except SpecError as exc:
        raise SpecError(f"{where}{exc}") from None
    return spec


def from_mapping(data: Mapping[str, Any], where: str = "", base_dir: Path = Path("."),
                 base: Mapping[str, Any] | None = None) -> RunSpec:
    """Validate a TOML-like mapping {section: {key: value}} on top of `base` (defaults if None)."""
    params = dict(base) if base is not None else defaults()
    explicit: set[str] = set()
    for sec, table in data.items():
        if sec not in SCHEMA:
            raise SpecError(f"{where}unknown section [{sec}]; known sections: {', '.join(SCHEMA)}")
        vals = validate_table(table, SCHEMA[sec], where, sec)
        params.update(vals)
        explicit.update(vals)
    return validate_consistency(RunSpec(params, base_dir), where, explicit)


def read_toml(path: Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: spec file not found")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not UTF-8 text (byte {exc.start}); save the spec as UTF-8 TOML") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None


def load(path: Path) -> RunSpec:
    """Load and validate a run spec; a relative blade STL path resolves as RunSpec.blade_path says."""
    path = Path(path)
    return from_mapping(read_toml(path), where=f"{path}: ", base_dir=path.resolve().parent)


def parse_set(items: list[str] | None) -> dict[str, Any]:
    """Parse ``--set KEY=VALUE`` options (KEY flat or section.key; VALUE parsed as a TOML value, else string)."""
    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise SpecError(f"--set {item!r}: expected KEY=VALUE, e.g. --set ball_facet_kn=2e4")
        key, raw = item.split("=", 1)
        key = key.strip().split(".")[-1]
        if key not in FLAT:
            raise SpecError(f"--set {item!r}: unknown parameter {key!r}; known: {', '.join(sorted(FLAT))}")
        try:
            val = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            val = raw.strip()
        out[key] = val
    return out


def to_toml(params: Mapping[str, Any]) -> str:
    """Render flat params back into sectioned TOML (echoed into every run folder)."""
    lines = []
    derived = {k: m for m, (_, ks, _) in MODULI.items() if params[m] for k in ks}
    for sec, keys in SCHEMA.items():
        lines.append(f"[{sec}]")
        for key in keys:
            val = params[key]
            if key in derived:  # set by its modulus: a comment, so that the file loads back
                lines.append(f"# {key} = {float(val)!r}  (from {derived[key]})")
                continue
            if isinstance(val, bool):
                txt = "true" if val else "false"
            elif isinstance(val, str):
                txt = '"' + val.replace("\\", "\\\\").replace('"', '\\"') + '"'
            elif isinstance(val, int):
                txt = str(val)
            else:
                txt = repr(float(val))
            lines.append(f"{key} = {txt}")
        lines.append("")
    return "\n".join(lines)


__all__ = ["RunSpec", "SCHEMA", "FLAT", "PAPER_PARAMETERS", "load", "from_mapping", "parse_set", "defaults",
           "to_toml", "read_toml"]
