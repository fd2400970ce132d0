"""Rind/pith layering: maize stalk is a stiff, strong rind around a soft pith.

The rind is the straw's outer shell of thickness t: t = rind_thickness_mm, or t = rind_fraction x diameter_mm
(one of the two, not both). Bonds whose midpoint lies further than shell_r from the straw axis are rind, with
stiffness x rind_stiffness_mul and strength x rind_strength_mul relative to the pith bonds:

    shell_r = R_b (R - t) / R,   R = diameter_mm / 2,

with R_b the radius the particle centres fill: R for carved packings (centres within R, surface particles stand
out), R - dp/2 for grow-settle packings (centres one radius inside the wall). The shell is the rind's annulus
scaled onto the bonded cross-section, so it holds the outer fraction 1 - (1 - t/R)^2 of that cross-section and
every t > 0 selects the outermost bonds (counted on real packings across the declared ranges in
tests/test_effects.py); t >= R makes every bond rind.
"""
from ..errors import SpecError
from . import Applied, Effect


def thickness_mm(p) -> float:
    """The rind thickness t (mm): rind_thickness_mm, or rind_fraction x diameter_mm."""
    t, f = p["rind_thickness_mm"], p["rind_fraction"]
    if t and f:
        raise SpecError(f"[effects]: rind_thickness_mm = {t:g} and rind_fraction = {f:g} both set the rind "
                        f"thickness; set one of them (the other to 0)")
    return t if t else f * p["diameter_mm"]


def shell_radius_mm(p) -> float:
    """shell_r = R_b (R - t) / R (module docstring), never below 0."""
    R = p["diameter_mm"] / 2
    r_b = R if p.get("pack_method", "carve") == "carve" else R - p["particle_diameter_mm"] / 2
    return max(r_b * (R - thickness_mm(p)) / R, 0.0)


def apply(p):
    return Applied(bond_options={"shell_r": shell_radius_mm(p) * 1e-3, "shell_kmul": p["rind_stiffness_mul"],
                                 "shell_smul": p["rind_strength_mul"]})


EFFECT = Effect("rind", __doc__, {"rind_thickness_mm": (0.0, 0.5, 3.0), "rind_fraction": (0.0, 0.05, 0.25),
                                  "rind_stiffness_mul": (1.0, 1.0, 20.0), "rind_strength_mul": (1.0, 1.0, 20.0)},
                apply, switches=("rind_thickness_mm", "rind_fraction"),
                notes={"rind_thickness_mm": "rind thickness t (mm; or rind_fraction, not both)",
                       "rind_fraction": "rind thickness as a fraction of the diameter, t = rind_fraction x d",
                       "rind_stiffness_mul": "rind bond stiffness / pith bond stiffness",
                       "rind_strength_mul": "rind bond strength / pith bond strength"})
