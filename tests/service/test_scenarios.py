"""The paper's six experiments (Figs. 8–10) reproduce: each verdict and failing rule."""

import dataclasses

import pytest

from service.errors import NotFound
from service.figures.scene import render_scene
from service.hand.builtin import default_hand
from service.scenarios import demo_rows, failing_rules, list_scenarios, load_scenario, run_scenario
from service.skinning import DEFAULT_METHOD

EXPECTED = {
    "8a": (False, "grasp"),
    "8b": (True, "grasp"),
    "9a": (False, "pinch"),
    "9b": (True, "pinch"),
    "10a": (False, "hold"),
    "10b": (True, "hold"),
}


def test_all_six_experiments_ship_in_order():
    assert list_scenarios() == ["8a", "8b", "9a", "9b", "10a", "10b"]


@pytest.mark.parametrize("sid", sorted(EXPECTED))
def test_scenario_verdict(sid):
    s = load_scenario(sid)
    r = run_scenario(s)
    valid, gesture = EXPECTED[sid]
    assert s.expected["valid"] == valid  # the file agrees with the paper
    assert r.valid == valid
    assert r.gesture.label == gesture
    assert failing_rules(r) == s.expected["failing"]
    if valid:
        assert r.rules.reasons == []
    else:
        assert r.rules.reasons  # and it says why


@pytest.mark.parametrize("sid", sorted(EXPECTED))
def test_the_default_skinning_and_the_papers_motor_blending_agree(sid):
    """The default ``cor`` moves the skin at bent knuckles by up to millimetres from the
    paper's motor blending (``cga``): the same six verdicts, failing rules and touching
    segments with either (10(a) hangs on 0.7° of the friction cone)."""
    s = load_scenario(sid)
    assert s.skinning == DEFAULT_METHOD == "cor"
    r, paper = run_scenario(s), run_scenario(dataclasses.replace(s, skinning="cga"))
    assert (paper.valid, paper.gesture.label) == EXPECTED[sid]
    assert failing_rules(paper) == s.expected["failing"]
    assert {(c.finger, c.segment) for c in r.contacts} == {
        (c.finger, c.segment) for c in paper.contacts
    }


def test_figure_specifics():
    touching = {sid: {(c.finger, c.segment) for c in run_scenario(load_scenario(sid)).contacts}
                for sid in ("8a", "9a", "8b", "9b", "10a")}  # fmt: skip
    assert touching["8a"] == set()  # Fig. 8(a): the cuboid is not touched
    assert {f for f, s in touching["9a"] if s == "DP"} == {"index"}  # one distal segment
    for sid in ("8b", "9b"):  # thumb, index and middle all touch
        assert {("thumb", "DP"), ("index", "DP"), ("middle", "DP")} <= touching[sid]
    assert {f for f, _ in touching["10a"]} == {"thumb", "index"}  # Fig. 10(a)
    pair = run_scenario(load_scenario("10a")).rules.grasp_pairs[0]
    assert min(pair.angles_deg) > pair.cone_deg  # the line leaves the cone


def test_demo_table_matches_the_paper():
    rows = demo_rows()
    assert [r["scenario"] for r in rows] == list_scenarios()
    assert all(r["matches_paper"] for r in rows)


def test_unknown_scenario():
    with pytest.raises(NotFound, match="no scenario '11c'"):
        load_scenario("11c")


def test_scene_figure_renders(tmp_path):
    import matplotlib.image as mpimg

    s = load_scenario("8b")
    out = render_scene(
        tmp_path / "8b.png", default_hand("right"), s.hand, s.objects, run_scenario(s)
    )
    image = mpimg.imread(out)
    red = (image[..., 0] > 0.6) & (image[..., 1] < 0.3) & (image[..., 2] < 0.3)
    assert red.sum() > 200  # the touching segments are drawn in red
