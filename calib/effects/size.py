"""Size/maturity dependence: thicker, more mature stalks have stronger (or weaker) tissue.

strength x (diameter_mm / size_ref_mm) ** size_strength_exp; off when size_strength_exp = 0. This is on top of
the geometric growth of the cut section with diameter, which the packing already carries.
"""
from . import Applied, Effect


def apply(p):
    return Applied(smul=(p["diameter_mm"] / p["size_ref_mm"]) ** p["size_strength_exp"])


EFFECT = Effect("size", __doc__, {"size_strength_exp": (0.0, -2.0, 2.0), "size_ref_mm": (15.0, 1.0, 100.0)}, apply,
                switches=("size_strength_exp",), anchors={"size_ref_mm": "diameter_mm"},
                notes={"size_strength_exp": "strength x (diameter_mm / size_ref_mm) ** size_strength_exp",
                       "size_ref_mm": "diameter at which the size effect is neutral (mm)"})
