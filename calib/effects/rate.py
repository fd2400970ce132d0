"""Rate dependence: bond strength grows with loading rate (blade speed), as in viscoelastic plant tissue.

strength x (v / rate_ref_m_s) ** rate_exponent, with v the blade speed; off when rate_exponent = 0.
"""
from . import Applied, Effect


def apply(p):
    return Applied(smul=(p["speed_m_s"] / p["rate_ref_m_s"]) ** p["rate_exponent"])


EFFECT = Effect("rate", __doc__, {"rate_exponent": (0.0, 0.0, 0.3), "rate_ref_m_s": (0.1, 0.001, 1.0)}, apply,
                switches=("rate_exponent",))
