"""bench/bench_engine.py: the --split decks leave out exactly their parts of the real cut deck; --vs-rev compares two
builds run by run and says whether their results are byte-identical."""
from __future__ import annotations

import pytest

from bench.bench_engine import DROPS, drop_lines, plain_run_deck, rev_engine, versus
from calib.model import engine, simulate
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


@pytest.mark.engine
def test_versus_tells_identical_builds_from_a_one_ulp_change(tmp_path):
    """--vs-rev's comparison: the AVX2 build gives this build's bits (the kernel's widths agree bit for bit); a build
    whose 1/|d| is dist/d2 (one ulp off at most) does not; a revision git does not know is one line."""
    spec = load_model(TINY)
    same = versus(spec, 300, 0.2, engine.calib_lmp(), engine.build(extra_flags=("-mno-avx512f",)), "avx2", 2)
    assert same[-1] == "results byte-identical: yes"
    assert same[-2].startswith("median ratio A/B: loop ")
    src = engine.SOURCE.read_text()
    assert src.count("inv = 1.0 / dist; }") == 3  # the 1-, 8- and 4-wide lengths
    mutated = tmp_path / "calib_lmp.cpp"
    mutated.write_text(src.replace("inv = 1.0 / dist; }", "inv = dist / d2; }"))
    other = versus(spec, 300, 0.2, engine.calib_lmp(), engine.build(source=mutated), "mutated", 1)
    assert other[-1] == "results byte-identical: NO"
    with pytest.raises(SystemExit, match="no-such-rev"):
        rev_engine("no-such-rev")
