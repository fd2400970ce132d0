"""The kinetic energy column of calib_run's series against the analytic value, on the real engine: particle 2 moves
at v (fix move linear), particle 1 spins at omega (fix move rotate), so KE = m v^2/2 + (2/5 m R^2) omega^2/2."""
import math

import pandas as pd
import pytest

from tests.test_bond import D, R, header, run_engine

pytestmark = pytest.mark.engine


def test_series_kinetic_energy_is_translation_plus_rotation(exe, tmp_path):
    v, period = 0.02, 0.01
    deck = header() + (f"unfix mv1\nfix rot p1 move rotate 0 0 0 0 0 1 {period!r}\n"
                       f"fix mv2 p2 move linear {v!r} 0 0\ncalib_run 100 every 10 series series.csv\n")
    run_engine(exe, tmp_path, deck)
    s = pd.read_csv(tmp_path / "series.csv")
    m = 243 * math.pi * D**3 / 6
    omega = 2 * math.pi / period
    expected = 0.5 * m * v**2 + 0.5 * (0.4 * m * R**2) * omega**2
    assert len(s) == 10
    assert s["ke"].to_numpy() == pytest.approx(expected, rel=1e-9)
