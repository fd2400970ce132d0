"""Campaign spec: validated on load into frozen dataclasses; bad keys and values name the key."""
from pathlib import Path

import pytest

from calib.errors import SpecError
from calib.model import campaign

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_campaigns_load():
    paper = campaign.load(ROOT / "campaigns" / "zheng2021_campaign.toml")
    assert [f.name for f in paper.factors] == ["ball_ball_kn", "ball_ball_ks", "pb_ten", "pb_coh", "pb_kn", "pb_ks",
                                                "ball_facet_kn", "ball_facet_ks"]
    assert paper.factor("ball_facet_kn").low == 2e2 and paper.factor("ball_facet_kn").high == 2e6
    assert paper.seeds == [1, 2, 3] and paper.target == 199.0
    tiny = campaign.load(ROOT / "campaigns" / "tiny_campaign.toml")
    assert tiny.model.params["diameter_mm"] == 6.0 and tiny.stage("steepest")["n_steps"] == 3
    with pytest.raises(TypeError):
        tiny.model.params["diameter_mm"] = 1.0  # specs are read-only


@pytest.mark.parametrize("text,words", [
    ("[campaign]\nseedz = [1]\n", ["seedz"]),
    ("[campaign]\nseeds = []\n", ["seeds"]),
    ("[campaign]\nseeds = [0, 1]\n", ["seeds"]),
    ("[campaign]\ntarget_f_max_N = 'a lot'\n", ["target_f_max_N"]),
    ("[single_factor]\nlevels = 1\n", ["levels"]),
    ("[[factor]]\nname = 'pb_kx'\nlow = 1\nhigh = 2\n", ["pb_kx"]),
    ("[[factor]]\nname = 'pb_kn'\nlow = 5\nhigh = 2\n", ["pb_kn", "low"]),
    ("[[factor]]\nname = 'pb_kn'\nlow = -5\nhigh = 2\nscale = 'linear'\n", ["pb_kn", "> 0"]),
    ("[[factor]]\nname = 'pb_kn'\nlow = 1\nhigh = 2\nscale = 'cubic'\n", ["scale"]),
    ("[[factor]]\nname = 'pb_kn'\nlow = 1\nhigh = 2\nstep = 3\n", ["step"]),
    ("[contact]\nball_facet_kn = 0\n", ["ball_facet_kn"]),
    ("[mystery]\n", ["mystery"]),
])
def test_bad_campaign(tmp_path, text, words):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(SpecError) as e:
        campaign.load(p)
    for w in words:
        assert w in str(e.value)
    assert str(p) in str(e.value)


SCHEME = {"pb_dashpot": "implicit", "implicit_sweeps": 2, "contact_dashpot": "implicit", "facet_shear_damping": 0.0}


def test_the_tiny_campaigns_are_tiny_explicit_with_the_implicit_scheme():
    """campaigns/tiny_explicit.toml is the benches' reference for the tiny straw: it must stay the very model of
    tiny.toml, tiny_campaign.toml and loop_tiny.toml but for the scheme's four keys, which it leaves at their
    (explicit) defaults."""
    from calib.model import spec
    explicit = dict(spec.load(ROOT / "campaigns" / "tiny_explicit.toml").params)
    assert {k: explicit[k] for k in SCHEME} == {k: spec.defaults()[k] for k in SCHEME}
    for name in ("tiny.toml", "tiny_campaign.toml", "loop_tiny.toml"):
        p = dict(campaign.load(ROOT / "campaigns" / name).model.params)
        differ = {k for k in p if p[k] != explicit[k]}
        assert {k: p[k] for k in SCHEME} == SCHEME, name
        assert differ - set(SCHEME) <= ({"pb_ten", "end_gap_mm"} if name == "loop_tiny.toml" else set()), name
