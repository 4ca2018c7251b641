"""Table 1 as data and the nearest-template rule."""

import numpy as np
import pytest

from service.errors import InvalidInput
from service.gesture.templates import (
    GESTURES,
    TABLE_1,
    match,
    pattern_array,
    pattern_dict,
    template_array,
)

PRINTED = """\
Thumb PP Y/N Y/N Y/N
Thumb MP Y/Y Y/N Y/Y
Thumb DP Y/N Y/N Y/N
Index PP Y/Y Y/Y Y/Y
Index MP Y/Y Y/Y Y/Y
Index DP Y/Y Y/N Y/N
Middle PP Y/Y Y/Y N/Y
Middle MP Y/Y Y/Y Y/Y
Middle DP Y/Y N/N Y/N"""  # the paper's Table 1, columns grasp, pinch, hold


def test_table_is_the_printed_one():
    for line in PRINTED.splitlines():
        digit, seg, *cells = line.split()
        for gesture, cell in zip(GESTURES, cells, strict=True):
            assert TABLE_1[gesture][digit.lower()][seg] == cell


def test_templates_differ_in_few_cells():
    t = {g: template_array(g) for g in GESTURES}
    assert t["grasp"].shape == (9, 2)
    dist = {(a, b): int((t[a] != t[b]).sum()) for a in GESTURES for b in GESTURES if a < b}
    assert dist == {("grasp", "pinch"): 4, ("grasp", "hold"): 3, ("hold", "pinch"): 3}


def test_each_template_matches_itself():
    for g in GESTURES:
        label, mism = match(template_array(g))
        assert label == g and mism[g] == 0


def test_pattern_round_trip():
    p = template_array("hold")
    d = pattern_dict(p)
    assert d["middle"]["PP"] == [False, True]
    assert np.array_equal(pattern_array(d), p)
    with pytest.raises(InvalidInput, match=r"index\.PP"):
        pattern_array({"thumb": d["thumb"], "middle": d["middle"]})


def test_mismatch_limit_and_counts():
    p = template_array("grasp").copy()
    p[0, 1] = ~p[0, 1]  # thumb PP, plane 2
    p[6, 0] = ~p[6, 0]  # middle PP, plane 1
    label, mism = match(p, max_mismatches=2)
    assert mism["grasp"] == 2 and label == "grasp"
    assert match(p, max_mismatches=1)[0] == "none"
    assert match(p, max_mismatches=1)[1] == mism


def test_ties_go_to_the_least_certain_disagreement():
    # grasp and pinch differ in 4 cells; take grasp with two of them as in pinch
    grasp, pinch = template_array("grasp"), template_array("pinch")
    diff = [tuple(c) for c in np.argwhere(grasp != pinch)]
    assert diff == [(1, 1), (5, 1), (8, 0), (8, 1)]  # thumb MP, index DP, middle DP ×2
    p = grasp.copy()
    for c in diff[:2]:
        p[c] = pinch[c]
    mism = match(p)[1]
    assert mism["grasp"] == mism["pinch"] == 2 and mism["hold"] == 3
    assert match(p)[0] == "grasp"  # no fractions: the order grasp, pinch, hold
    # fractions: the template whose disagreeing cells are the least certain wins
    confident = np.where(p, 0.9, 0.05)
    f = confident.copy()
    for c in diff[:2]:  # the cells off grasp barely below the threshold
        f[c] = 0.28
    assert match(p, f, 0.3)[0] == "grasp"
    f = confident.copy()
    for c in diff[2:]:  # the cells off pinch barely above it
        f[c] = 0.33
    assert match(p, f, 0.3)[0] == "pinch"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((np.zeros((9, 3), bool),), r"shape \(9, 2\)"),
        ((np.zeros((9, 2), bool), None, 0.3, 19), "max_mismatches"),
        ((np.zeros((9, 2), bool), None, 0.3, "2"), "max_mismatches"),
    ],
)
def test_match_bad_input(args, message):
    with pytest.raises(InvalidInput, match=message):
        match(*args)


def test_unknown_gesture():
    with pytest.raises(InvalidInput, match="gesture"):
        template_array("wave")
