"""bench/bench_engine.py's --split decks: each variant leaves out exactly its part of the real cut deck."""
from __future__ import annotations

from bench.bench_engine import DROPS, drop_lines, plain_run_deck
from calib.model import simulate
from calib.stages.run import load_model
from tests.test_timestep import TINY


def test_split_variants_drop_exactly_their_lines():
    cut = plain_run_deck(simulate.build_job(load_model(TINY)).files["cut.in"], 100, 10)
    lines = cut.splitlines()
    for name, want in (("box walls", 6), ("mesh walls", 1), ("output", 2)):
        left = drop_lines(cut, DROPS[name]).splitlines()
        gone = [ln for ln in lines if ln not in left]
        assert len(lines) - len(left) == want, (name, gone)
        assert all(ln.split()[0] in ("fix", "thermo") for ln in gone)
    assert "fix walls " not in drop_lines(cut, DROPS["mesh walls"]) and "fix walls " in cut
    # thermo_style and thermo_modify stay: only the `thermo N` line goes
    assert "thermo_style" in drop_lines(cut, DROPS["output"]) and "\nthermo " not in drop_lines(cut, DROPS["output"])
    assert "run 100" in drop_lines(cut, DROPS["box walls"])
