"""Experimental designs: factors and coding, single-factor screening, steepest ascent, central composite."""

from calib.design.factors import (Factor, actual_to_coded, coded_to_actual, factor_from_levels, to_actual,
                                  to_coded)
from calib.design.single_factor import (FactorAnova, LevelStats, SingleFactorResult, analyse_single_factor,
                                        levels, one_at_a_time, significance_mark)
from calib.design.ccd import ccd_design, rotatable_alpha, rotatable_ccd
from calib.design.steepest import (SteepestDirection, SteepestResult, analyse_steepest,
                                   direction_from_screening, fit_first_order, steepest_path)

__all__ = [
    "Factor", "actual_to_coded", "coded_to_actual", "factor_from_levels", "to_actual", "to_coded",
    "FactorAnova", "LevelStats", "SingleFactorResult", "analyse_single_factor", "levels", "one_at_a_time",
    "significance_mark", "ccd_design", "rotatable_alpha", "rotatable_ccd",
    "SteepestDirection", "SteepestResult", "analyse_steepest", "direction_from_screening", "fit_first_order",
    "steepest_path",
]
