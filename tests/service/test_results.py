"""service.results: the result record's JSON, shaped in one place."""

import base64
import json

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.hand.builtin import default_hand
from service.hand.fit import SkeletonFit
from service.hand.joints import FINGERS
from service.pipeline import PlacedObject, validate_frame
from service.results import (
    contact_dict,
    fit_dict,
    frame_dict,
    gesture_dict,
    grasp_pair_dict,
    mesh_dict,
    near_dict,
    pose_dict,
    posture_dict,
)
from service.scenarios import load_scenario

TRACKED = np.ones(25, dtype=bool)


def test_fit_dict_in_millimetres_and_none_where_nothing_was_measured():
    right_hand = default_hand("right")
    r = SkeletonFit(right_hand).update(right_hand.scaled(1.1).bind, TRACKED)
    d = fit_dict(r)
    assert set(d) == {
        "scale", "applied_scale", "residual_mm", "fingertip_mm", "fingertips_mm", "bones",
        "refitted", "refits",
    }  # fmt: skip
    assert d["scale"] == pytest.approx(1.1, abs=1e-12)
    assert d["applied_scale"] == pytest.approx(1.1, abs=1e-12)
    assert d["refitted"] is True and d["refits"] == 1 and d["bones"] == 24
    assert set(d["fingertips_mm"]) == set(FINGERS)
    assert d["residual_mm"] == round(1e3 * r.residual_m, 4)
    nothing = SkeletonFit(right_hand).update(np.full((25, 4, 4), np.nan), np.zeros(25, bool))
    d = fit_dict(nothing)
    assert d["residual_mm"] is None and d["fingertip_mm"] is None and d["scale"] is None
    assert not nothing.refitted and nothing.model is right_hand
    json.dumps(d, allow_nan=False)


def test_pose_dict_is_position_and_unit_quaternion(rng):
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.normal(size=3)
    d = pose_dict(m)
    assert d["position"] == m[:3, 3].tolist()
    q = np.array(d["orientation"])
    assert_allclose(Rotation.from_quat(q).as_matrix(), m[:3, :3], atol=1e-12)
    assert_allclose(np.linalg.norm(q), 1.0, atol=1e-12)
    assert pose_dict(np.asfortranarray(m)) == d  # any memory layout


def test_the_frame_json_is_made_of_the_record_shapers():
    """Every member of a frame's JSON is the shaper of its record (and nothing else
    shapes it), the result's own ``as_dict`` is :func:`frame_dict`."""
    s = load_scenario("9b")  # a valid pinch with contacts, grasp pairs and a posture
    r = validate_frame(default_hand("right"), s.hand, [PlacedObject(o.model, o.pose)
                                                       for o in s.objects])  # fmt: skip
    assert r.valid and r.contacts and r.rules.grasp_pairs
    d = frame_dict(r)
    assert d == r.as_dict()
    assert d["gesture"] == gesture_dict(r.gesture)
    assert d["gesture"]["posture"] == posture_dict(r.gesture.posture)
    assert d["contacts"] == [contact_dict(c) for c in r.contacts]
    assert d["near"] == [near_dict(n) for n in r.near]
    assert d["grasp_pairs"] == [grasp_pair_dict(p) for p in r.rules.grasp_pairs]
    assert d["fit"] is None and r.fit is None  # angles: the model as it is
    assert all(v == round(v, 4) for v in d["timing_ms"].values())
    pair = d["grasp_pairs"][0]
    assert pair["cone_deg"] == round(r.rules.grasp_pairs[0].cone_deg, 3)
    json.dumps(d, allow_nan=False)
    none = gesture_dict(None)
    assert none["label"] == "none" and none["posture"] is None and none["reasons"]


def test_the_mesh_is_float32_triples_in_base64_and_only_when_asked():
    rng = np.random.default_rng(7)
    skin = rng.normal(scale=0.1, size=(11, 3))
    mesh = mesh_dict(skin)
    assert mesh["encoding"] == "float32-le-base64" and mesh["vertex_count"] == 11
    raw = base64.b64decode(mesh["vertices"])
    assert len(raw) == 11 * 12
    back = np.frombuffer(raw, dtype="<f4").reshape(11, 3)
    assert_allclose(back, skin, atol=1e-7, rtol=1e-6)
    assert mesh_dict(None) is None
    hand = default_hand("right")
    result = validate_frame(hand, {"handedness": "right", "angles": {}}, [])
    assert "mesh" not in frame_dict(result)
    assert list(frame_dict(result, mesh=True))[-1] == "mesh"
    assert frame_dict(result, mesh=True)["mesh"]["vertex_count"] == hand.num_vertices
