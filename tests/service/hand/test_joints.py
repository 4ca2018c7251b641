from itertools import pairwise

import pytest

from service.errors import InvalidInput
from service.hand.joints import (
    FINGERS,
    JOINT_INDEX,
    JOINT_LABEL,
    JOINT_NAMES,
    PALM,
    PARENTS,
    SEGMENT_JOINT,
    SEGMENT_LABELS,
    SEGMENTS,
    finger_chain,
    finger_of_joint,
    label_of,
)


def test_joint_names_follow_the_webxr_order():
    assert len(JOINT_NAMES) == 25
    assert JOINT_NAMES[:5] == (
        "wrist", "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal",
        "thumb-tip",
    )
    assert JOINT_NAMES[5:10] == (
        "index-finger-metacarpal", "index-finger-phalanx-proximal",
        "index-finger-phalanx-intermediate", "index-finger-phalanx-distal", "index-finger-tip",
    )
    assert JOINT_NAMES[-1] == "pinky-finger-tip"
    assert PALM == "palm" and PALM not in JOINT_INDEX
    assert all(JOINT_NAMES[i] == n for n, i in JOINT_INDEX.items())


def test_parents_form_a_tree_rooted_at_the_wrist():
    assert PARENTS[0] == -1
    assert all(0 <= p < j for j, p in enumerate(PARENTS) if j)
    for f in FINGERS:
        chain = finger_chain(f)
        assert PARENTS[chain[0]] == 0
        assert all(PARENTS[b] == a for a, b in pairwise(chain))
    assert len(finger_chain("thumb")) == 4 and len(finger_chain("ring")) == 5


def test_segment_labels_and_driving_joints():
    assert len(SEGMENT_LABELS) == 16 and SEGMENT_LABELS[0] == "palm"
    assert SEGMENT_LABELS[label_of("thumb", "PP")] == "thumb-PP"
    assert SEGMENT_LABELS[label_of("pinky", "DP")] == "pinky-DP"
    assert label_of("index", "palm") == 0
    names = {SEGMENT_LABELS[i]: JOINT_NAMES[j] for i, j in enumerate(SEGMENT_JOINT)}
    assert names["palm"] == "wrist"
    assert names["thumb-PP"] == "thumb-metacarpal"
    assert names["thumb-MP"] == "thumb-phalanx-proximal"
    assert names["thumb-DP"] == "thumb-phalanx-distal"
    assert names["index-PP"] == "index-finger-phalanx-proximal"
    assert names["middle-MP"] == "middle-finger-phalanx-intermediate"
    assert names["ring-DP"] == "ring-finger-phalanx-distal"
    assert SEGMENTS == ("PP", "MP", "DP")


def test_joint_labels():
    assert JOINT_LABEL[JOINT_INDEX["wrist"]] == 0
    assert JOINT_LABEL[JOINT_INDEX["middle-finger-metacarpal"]] == 0
    assert JOINT_LABEL[JOINT_INDEX["index-finger-tip"]] == label_of("index", "DP")
    assert JOINT_LABEL[JOINT_INDEX["thumb-metacarpal"]] == label_of("thumb", "PP")
    assert finger_of_joint(0) is None
    assert finger_of_joint(JOINT_INDEX["ring-finger-tip"]) == "ring"


@pytest.mark.parametrize(("finger", "segment"), [("toe", "PP"), ("index", "XP")])
def test_bad_labels_are_rejected(finger, segment):
    with pytest.raises(InvalidInput, match="expected"):
        label_of(finger, segment)


def test_bad_finger_chain():
    with pytest.raises(InvalidInput, match="thumb"):
        finger_chain("toe")
