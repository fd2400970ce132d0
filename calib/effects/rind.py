"""Rind/pith layering: maize stalk is a stiff, strong rind around a soft pith.

Bonds whose midpoint lies in the outer shell of thickness `rind_thickness_mm` (distance from the straw axis >
R - t) have stiffness x `rind_stiffness_mul` and strength x `rind_strength_mul` relative to the pith bonds.
"""
from . import Applied, Effect


def apply(p):
    r = p["diameter_mm"] / 2 - p["rind_thickness_mm"]
    return Applied(bond_options={"shell_r": max(r, 0.0) * 1e-3, "shell_kmul": p["rind_stiffness_mul"],
                                 "shell_smul": p["rind_strength_mul"]})


EFFECT = Effect("rind", __doc__, {"rind_thickness_mm": (0.0, 0.5, 3.0), "rind_stiffness_mul": (1.0, 1.0, 20.0),
                                  "rind_strength_mul": (1.0, 1.0, 20.0)}, apply, switches=("rind_thickness_mm",))
