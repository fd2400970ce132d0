"""Bad input: one clear line naming the key or file and the fix, non-zero exit, no traceback, nothing in OUT.
In-process (typer's CliRunner on calib.cli.app, reported as calib.cli.main reports), no engine."""
from pathlib import Path

import pytest

from tests import clirun

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"


def run_cli(args, env=None):
    return clirun.calib(args, env=env)


def check_clean_error(res, out: Path, *words):
    clirun.check_clean_error(res, None, *words)
    assert not out.exists()


def write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text,words", [
    ("[contact]\nball_facet_kx = 1\n", ["ball_facet_kx", "[contact]"]),
    ("[nonsense]\na = 1\n", ["[nonsense]"]),
    ("[contact]\nball_facet_kn = 'stiff'\n", ["ball_facet_kn", "number"]),
    ("[contact]\nball_ball_kn = 0\n", ["ball_ball_kn", "> 0"]),
    ("[bond]\npb_kn = -2e7\n", ["pb_kn", "> 0"]),
    ("[straw]\ndensity = 0\n", ["density", "> 0"]),
    ("[straw]\ndiameter_mm = 2.0\nparticle_diameter_mm = 2.0\n", ["particle_diameter_mm", "diameter_mm"]),
    ("[run]\ndt_s = 1e-3\n", ["dt_s", "stable limit"]),
    ("[blade]\nstl = 'missing.stl'\n", ["missing.stl"]),
    ("[blade]\nunits = 'inch'\n", ["units"]),
    ("[straw\n", ["not valid TOML"]),
])
def test_bad_spec(tmp_path, text, words):
    out = tmp_path / "out"
    res = run_cli(["run", str(write(tmp_path, text)), "--out", str(out)])
    check_clean_error(res, out, *words)


def test_open_stl(tmp_path):
    stl = tmp_path / "open.stl"
    stl.write_text("solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 10 0 0\n"
                   "   vertex 0 10 0\n  endloop\n endfacet\nendsolid x\n")
    out = tmp_path / "out"
    res = run_cli(["run", str(write(tmp_path, f"[blade]\nstl = '{stl}'\n")), "--out", str(out)])
    check_clean_error(res, out, "open.stl")


def test_bad_set_option(tmp_path):
    out = tmp_path / "out"
    check_clean_error(run_cli(["run", str(TINY), "--out", str(out), "--set", "pb_kn"]), out, "KEY=VALUE")
    check_clean_error(run_cli(["run", str(TINY), "--out", str(out), "--set", "nokey=1"]), out, "nokey")
    check_clean_error(run_cli(["run", str(TINY), "--out", str(out), "--set", "ball_facet_ks=-5"]), out,
                      "ball_facet_ks")


def test_missing_spec(tmp_path):
    out = tmp_path / "out"
    check_clean_error(run_cli(["run", str(tmp_path / "nope.toml"), "--out", str(out)]), out, "nope.toml")


def test_engine_not_installed(tmp_path):
    out = tmp_path / "out"
    res = run_cli(["run", str(TINY), "--out", str(out)],
                  env={"CALIB_ENGINE": "", "CALIB_LIGGGHTS": str(tmp_path / "no-liggghts"),
                       "CALIB_CACHE": str(tmp_path / "cache")})
    check_clean_error(res, out, "LIGGGHTS", "install")


@pytest.mark.parametrize("args,words", [
    (["single-factor", str(TINY), "--out", "OUT", "--jobs", "abc"], ["integer"]),
    (["single-factor", str(TINY), "--out", "OUT", "--jobs", "-3"], ["--jobs"]),
    (["run", "--out", "OUT"], ["spec"]),
    (["frobnicate"], ["frobnicate"]),
])
def test_bad_cli_usage(tmp_path, args, words):
    out = tmp_path / "out"
    res = run_cli([str(out) if a == "OUT" else a for a in args])
    check_clean_error(res, out, *words)


def test_help_shows_toml_section_names_literally():
    """TOML section names in help texts ([campaign], [[factor]]) must not be eaten as rich markup."""
    from typer.testing import CliRunner

    from calib.cli import app

    res = CliRunner().invoke(app, ["calibrate", "--help"])
    assert res.exit_code == 0
    assert "[[factor]]" in res.output and "[campaign]" in res.output
    res = CliRunner().invoke(app, ["loop", "--help"])
    text = " ".join(res.output.split())
    assert res.exit_code == 0 and "default [loop].measured" in text and "\\[" not in text
