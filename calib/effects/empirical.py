"""Empirical trend: a bond property varies with a covariate that no physical effect of the library represents.

strength x exp(empirical_strength_slope (empirical_x - empirical_ref) / empirical_scale), stiffness likewise with
empirical_stiffness_slope; off when both slopes are 0. empirical_x carries the covariate's value (the loop maps
the structured covariate to it, with empirical_ref its mean and empirical_scale its spread over the measured
conditions), so a slope is the change of log strength across the measured spread. It describes the data; it
explains nothing, and calib reports it as empirical.
"""
import math

from . import Applied, Effect


def apply(p):
    z = (p["empirical_x"] - p["empirical_ref"]) / p["empirical_scale"]
    return Applied(kmul=math.exp(p["empirical_stiffness_slope"] * z), smul=math.exp(p["empirical_strength_slope"] * z))


EFFECT = Effect("empirical", __doc__, {"empirical_strength_slope": (0.0, -1.0, 1.0),
                                       "empirical_stiffness_slope": (0.0, -1.0, 1.0),
                                       "empirical_x": (0.0, -1e9, 1e9), "empirical_ref": (0.0, -1e9, 1e9),
                                       "empirical_scale": (1.0, 1e-9, 1e9)}, apply,
                switches=("empirical_strength_slope", "empirical_stiffness_slope"), empirical=True,
                notes={"empirical_strength_slope": "EMPIRICAL: strength x exp(slope (empirical_x - empirical_ref) / "
                                                   "empirical_scale)",
                       "empirical_stiffness_slope": "EMPIRICAL: stiffness x exp(slope (empirical_x - "
                                                    "empirical_ref) / empirical_scale)",
                       "empirical_x": "the covariate value the empirical effect follows",
                       "empirical_ref": "covariate value at which the empirical effect is neutral",
                       "empirical_scale": "covariate unit of the empirical slope (its measured spread)"})
