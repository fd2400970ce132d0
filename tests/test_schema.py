"""calib.model.schema: the one validator of a TOML table of typed keys (run-spec sections, campaign stage tables, [loop])."""
from __future__ import annotations

import ast
import dataclasses
import math
import sys
from pathlib import Path

import pytest

from calib import loop
from calib.errors import SpecError
from calib.model import campaign, spec
from calib.model.schema import KINDS, REQUIRED, Field, validate_table

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = {"real": 1.5, "pos": 1.0, "nonneg": 0.0, "ratio": 0.5, "frac": 0.2, "number": 199.0, "int": -2, "int0": 0,
           "int+": 1, "str": "auto", "bool": False, "list": [1, 2, 3], "table": {}, "ints": (), "names": ()}


def check(kind: str, value):
    """``value`` validated as key ``k`` of kind ``kind`` in [sec] of x.toml."""
    return validate_table({"k": value}, {"k": Field(DEFAULT[kind], kind, "a key")}, "x.toml: ", "sec")["k"]


def test_every_kind_has_a_case():
    assert set(DEFAULT) == set(KINDS)


@pytest.mark.parametrize("kind, value, stored", [
    ("real", -3, -3.0), ("real", 2.5, 2.5), ("pos", 5, 5.0), ("nonneg", 0, 0.0), ("ratio", 2, 2.0),
    ("frac", 1, 1.0), ("frac", 0.25, 0.25),
    ("number", 199, 199), ("number", 0.5, 0.5),  # kept as written
    ("int", -2, -2), ("int", 3.0, 3), ("int0", 0, 0), ("int+", 7, 7), ("int+", 2.0, 2),
    ("str", "carve", "carve"), ("bool", True, True), ("list", [1, "a"], [1, "a"]), ("table", {"a": 1}, {"a": 1}),
    ("ints", [1, 2, 3], (1, 2, 3)), ("ints", [], ()), ("names", ["pb_ten"], ("pb_ten",)),
])
def test_accepted_and_stored(kind, value, stored):
    got = check(kind, value)
    assert got == stored and type(got) is type(stored)


@pytest.mark.parametrize("kind, value, message", [
    ("real", "a", "x.toml: [sec].k must be a number, got 'a'; give a number, e.g. k = 1.5"),
    ("real", math.inf, "x.toml: [sec].k must be finite, got inf"),
    ("number", math.nan, "x.toml: [sec].k must be finite, got nan"),
    ("pos", 0, "x.toml: [sec].k must be > 0, got 0.0: give a positive value"),
    ("nonneg", -1, "x.toml: [sec].k must be >= 0, got -1.0"),
    ("ratio", -0.5, "x.toml: [sec].k must be >= 0, got -0.5"),
    ("frac", 1.5, "x.toml: [sec].k must be between 0 and 1, got 1.5"),
    ("int", 1.5, "x.toml: [sec].k must be a whole number, got 1.5; give a whole number, e.g. k = -2"),
    ("int0", -4, "x.toml: [sec].k must be a whole number >= 0, got -4; give a whole number >= 0, e.g. k = 0"),
    ("int+", 0, "x.toml: [sec].k must be a positive integer, got 0; give a positive integer, e.g. k = 1"),
    ("int+", math.inf, "x.toml: [sec].k must be a positive integer, got inf"),
    ("str", 3, "x.toml: [sec].k must be a string, got 3; give a string, e.g. k = \"auto\""),
    ("bool", "yes", "x.toml: [sec].k must be true or false, got 'yes'; give true or false, e.g. k = false"),
    ("bool", 1, "x.toml: [sec].k must be true or false, got 1"),
    ("list", "1,2", "x.toml: [sec].k must be a list, got '1,2'; give a list, e.g. k = [1, 2, 3]"),
    ("table", [1], "x.toml: [sec].k must be a table, got [1]"),  # an empty default makes no example
    ("ints", [0, 1], "x.toml: [sec].k must be a list of positive integers, got [0, 1]"),
    ("ints", 3, "x.toml: [sec].k must be a list of positive integers, got 3"),
    ("names", ["a", 2], "x.toml: [sec].k must be a list of names, got ['a', 2]"),
])
def test_refused_with_one_line(kind, value, message):
    with pytest.raises(SpecError) as e:
        check(kind, value)
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


@pytest.mark.parametrize("kind", ["real", "pos", "nonneg", "ratio", "frac", "number", "int", "int0", "int+", "ints"])
def test_a_bool_is_not_a_number(kind):
    with pytest.raises(SpecError, match=r"\[sec\]\.k must be"):
        check(kind, [True] if kind == "ints" else True)


FIELDS = {"n_steps": Field(5, "int", "steps"), "step": Field(0.25, "number", "step length"),
          "factors": Field([], "list", "factors")}


def test_unknown_key_with_a_suggestion():
    with pytest.raises(SpecError) as e:
        validate_table({"nsteps": 3}, FIELDS, "c.toml: ", "steepest")
    assert str(e.value) == ("c.toml: unknown key [steepest].nsteps; did you mean [steepest].n_steps? known keys in "
                            "[steepest]: n_steps, step, factors")
    with pytest.raises(SpecError) as e:  # nothing close: no suggestion
        validate_table({"bogus": 3}, FIELDS, "c.toml: ", "steepest")
    assert "did you mean" not in str(e.value) and "known keys in [steepest]" in str(e.value)


def test_a_table_named_by_where():
    """Without a section, ``where`` names the table (a campaign's [loop]); sub-tables checked elsewhere are known."""
    assert validate_table({"step": 1, "sub": {}}, FIELDS, "c.toml: [loop]", more_known=("sub",)) == {"step": 1}
    with pytest.raises(SpecError) as e:
        validate_table({"stepp": 1}, FIELDS, "c.toml: [loop]", more_known=("sub",))
    assert str(e.value) == ("c.toml: [loop]: unknown key 'stepp'; did you mean 'step'? known: n_steps, step, factors, "
                            "sub")
    with pytest.raises(SpecError, match=r"^c\.toml: \[loop\]\.n_steps must be a whole number, got 'x'"):
        validate_table({"n_steps": "x"}, FIELDS, "c.toml: [loop]")
    with pytest.raises(SpecError, match=r"^c\.toml: \[loop\] must be a table$"):
        validate_table(5, FIELDS, "c.toml: [loop]")
    with pytest.raises(SpecError, match=r"^c\.toml: \[ccd\] must be a table$"):
        validate_table(5, FIELDS, "c.toml: ", "ccd")


def test_keys_given_or_every_field():
    assert list(validate_table({"step": 1, "n_steps": 2}, FIELDS, "", "s")) == ["step", "n_steps"]  # table order
    full = validate_table({"step": 1}, FIELDS, "", "s", fill_defaults=True)
    assert full == {"n_steps": 5, "step": 1, "factors": []} and list(full) == list(FIELDS)  # the fields' order
    full["factors"].append("x")  # a copy of the default
    assert FIELDS["factors"].default == []


def test_a_field_is_the_schema_tuple():
    f = spec.SCHEMA["contact"]["ball_facet_kn"]
    default, kind, description = f
    assert (f[0], f[1]) == (default, kind) == (17662.0, "pos") and isinstance(f, tuple) and "N/m" in description
    assert all(isinstance(f, Field) for fields in spec.SCHEMA.values() for f in fields.values())
    assert all(f.kind in KINDS for t in (*spec.SCHEMA.values(), *campaign.STAGE_SCHEMA.values(), loop.config.PLAIN)
               for f in t.values())


def test_one_wording_for_the_three_callers(tmp_path):
    """The same failure reads the same in a run spec, a campaign stage table and [loop]."""
    with pytest.raises(SpecError, match=r"^s\.toml: \[run\]\.vtk must be true or false, got 'yes'"):
        spec.from_mapping({"run": {"vtk": "yes"}}, where="s.toml: ")
    text = (ROOT / "campaigns" / "tiny_campaign.toml").read_text()
    p = tmp_path / "c.toml"
    p.write_text(text.replace("n_center = 3", "n_center = 3\nelimination = 'yes'"))
    with pytest.raises(SpecError, match=r"c\.toml: \[ccd\]\.elimination must be true or false, got 'yes'"):
        campaign.load(p)
    with pytest.raises(SpecError, match=r"^l\.toml: \[loop\]\.confirm must be true or false, got 'yes'"):
        loop.LoopConfig.from_mapping({"confirm": "yes"}, where="l.toml: [loop]")


def test_schema_depends_on_the_standard_library_and_errors_only():
    tree = ast.parse((ROOT / "calib" / "model" / "schema.py").read_text())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {"." * n.level + n.module if n.level else n.module.split(".")[0]
             for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {m for m in mods if m not in sys.stdlib_module_names and m != "__future__"} == {"..errors"}


NEEDS = {"name": Field(REQUIRED, "str", "the factor's run-spec key"), "low": Field(None, "real", "the range's bottom")}


def test_a_required_field_must_be_given():
    assert validate_table({"name": "pb_ten"}, NEEDS, "c.toml: [[factor]] #1") == {"name": "pb_ten"}
    assert validate_table({"name": "pb_ten"}, NEEDS, "", "s", fill_defaults=True) == {"name": "pb_ten", "low": None}
    with pytest.raises(SpecError) as e:
        validate_table({"low": 1}, NEEDS, "c.toml: [[factor]] #1")
    assert str(e.value) == "c.toml: [[factor]] #1: missing key 'name' (the factor's run-spec key)"
    with pytest.raises(SpecError) as e:
        validate_table({}, NEEDS, "c.toml: ", "sec", fill_defaults=True)
    assert str(e.value) == "c.toml: missing key [sec].name (the factor's run-spec key)"
    with pytest.raises(SpecError, match=r"unknown key 'nme'; did you mean 'name'\?"):  # the table's keys come first
        validate_table({"nme": "pb_ten"}, NEEDS, "c.toml: [[factor]] #1")
    with pytest.raises(SpecError) as e:  # REQUIRED makes no example
        validate_table({"name": 5}, NEEDS, "c.toml: [[factor]] #1")
    assert str(e.value) == "c.toml: [[factor]] #1.name must be a string, got 5"
    assert repr(REQUIRED) == "REQUIRED"


def test_factor_and_measured_tables_are_schemas(tmp_path):
    """[[factor]] and [loop].measured are checked by validate_table too, in the words of the other tables."""
    from calib.loop.measured import MEASURED_FIELDS, MeasuredConfig

    assert list(campaign.FACTOR_FIELDS) == sorted(campaign.FACTOR_FIELDS)  # "known: base, high, low, name, scale"
    assert campaign.FACTOR_FIELDS["name"].default is REQUIRED
    defaults = {f.name: f.default for f in dataclasses.fields(MeasuredConfig) if f.name != "resolution"}
    assert list(MEASURED_FIELDS) == ["path", *defaults]  # resolution is [loop.resolution]
    assert all(MEASURED_FIELDS[k].default == d and MEASURED_FIELDS[k].kind in KINDS for k, d in defaults.items())
    text = (ROOT / "campaigns" / "tiny_campaign.toml").read_text()
    p = tmp_path / "c.toml"
    p.write_text(text.replace('name = "pb_ten"\n', "", 1))
    with pytest.raises(SpecError, match=r"c\.toml: \[\[factor\]\] #1: missing key 'name' \(the run-spec key"):
        campaign.load(p)
    p.write_text(text.replace("low = 1e4", "low = '1e4'"))
    with pytest.raises(SpecError, match=r"c\.toml: \[\[factor\]\] #1\.low must be a number, got '1e4'$"):
        campaign.load(p)
    with pytest.raises(SpecError) as e:
        loop.LoopConfig.from_mapping({"measured": {"skiprows": -1}}, where="l.toml: [loop]")
    assert str(e.value) == ("l.toml: [loop].measured.skiprows must be a whole number >= 0, got -1; give a whole "
                            "number >= 0, e.g. skiprows = 0")
    with pytest.raises(SpecError, match=r"^l\.toml: \[loop\]\.measured: unknown key 'curve_patern'; did you mean "
                                        r"'curve_pattern'\? known: path, specimen_col, "):
        loop.LoopConfig.from_mapping({"measured": {"curve_patern": "x"}}, where="l.toml: [loop]")
    assert MeasuredConfig.from_mapping({"path": "m.csv", "skiprows": 2, "covariates": ["d"]}) == \
        MeasuredConfig(skiprows=2, covariates=("d",))
