"""Moisture dependence: wetter straw is softer and weaker (bond stiffness and strength fall with moisture).

stiffness x exp(moisture_stiffness_slope * (moisture_pct - moisture_ref_pct)), strength likewise with
moisture_strength_slope (per percentage point; negative = softening); off when both slopes are 0.
"""
import math

from . import Applied, Effect


def apply(p):
    dm = p["moisture_pct"] - p["moisture_ref_pct"]
    return Applied(kmul=math.exp(p["moisture_stiffness_slope"] * dm), smul=math.exp(p["moisture_strength_slope"] * dm))


EFFECT = Effect("moisture", __doc__, {"moisture_strength_slope": (0.0, -0.2, 0.0),
                                      "moisture_stiffness_slope": (0.0, -0.2, 0.0),
                                      "moisture_ref_pct": (17.2, 5.0, 80.0)}, apply,
                switches=("moisture_strength_slope", "moisture_stiffness_slope"),
                anchors={"moisture_ref_pct": "moisture_pct"})
