"""Axial/transverse anisotropy: fibres run along the stalk, so bonds along the axis are stiffer and stronger.

A bond at angle a to the straw axis gets multiplier 1 + (mul - 1) cos^2 a (axial bonds x mul, transverse x 1),
with axial_stiffness_mul and axial_strength_mul; off when both are 1.
"""
from . import Applied, Effect


def apply(p):
    return Applied(bond_options={"axial_kmul": p["axial_stiffness_mul"], "axial_smul": p["axial_strength_mul"]})


EFFECT = Effect("anisotropy", __doc__, {"axial_strength_mul": (1.0, 1.0, 10.0),
                                        "axial_stiffness_mul": (1.0, 1.0, 10.0)}, apply,
                switches=("axial_strength_mul", "axial_stiffness_mul"))
