"""Rate dependence: bond strength grows with the loading rate, as in viscoelastic plant tissue.

strength x (loading_rate_mm_min / rate_ref_mm_min) ** rate_exponent; off when rate_exponent = 0. The loading rate
is the measured test's (the loop maps the covariate blade_speed_mm_min to it), never the DEM blade speed
speed_m_s: that is raised within the quasi-static range to keep runs short and must not change the material.
"""
from . import Applied, Effect


def apply(p):
    return Applied(smul=(p["loading_rate_mm_min"] / p["rate_ref_mm_min"]) ** p["rate_exponent"])


EFFECT = Effect("rate", __doc__, {"rate_exponent": (0.0, 0.0, 0.3), "rate_ref_mm_min": (60.0, 0.1, 1e5),
                                  "loading_rate_mm_min": (60.0, 0.1, 1e5)}, apply, switches=("rate_exponent",),
                anchors={"rate_ref_mm_min": "loading_rate_mm_min"},
                notes={"rate_exponent": "strength x (loading_rate_mm_min / rate_ref_mm_min) ** rate_exponent",
                       "rate_ref_mm_min": "loading rate at which the rate effect is neutral (mm/min)",
                       "loading_rate_mm_min": "the measured test's loading (blade) rate (mm/min; not the DEM "
                                              "blade speed speed_m_s)"})
