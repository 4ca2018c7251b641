"""The recorded-style session of examples/sequences: the states and the carried object."""

import json
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from service.hand.builtin import default_hand
from service.hand.pose import parse_joint_poses
from service.pipeline import replay
from service.scenarios import place_object

SEQUENCE = Path(__file__).resolve().parents[2] / "examples" / "sequences" / "hold-rod.jsonl"


def _load():
    lines = SEQUENCE.read_text().splitlines()
    header = json.loads(lines[0])
    return header, [json.loads(line) for line in lines[1:]]


def _matrix(pose: dict) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(pose["orientation"]).as_matrix()
    m[:3, 3] = pose["position"]
    return m


def test_free_manipulating_released_at_the_right_frames():
    header, frames = _load()
    phases = header["recording"]["phases"]
    results, summary = replay(
        default_hand("right"), [place_object(o) for o in header["scene"]["objects"]], frames
    )
    states = [r.hand_state for r in results]
    start = next(e for e in summary["events"] if e["event"] == "grasp_start")["frame"]
    release = next(e for e in summary["events"] if e["event"] == "release")["frame"]
    # the grasp starts as the fingers finish closing, once steady (eq. 44)
    assert phases["close"][0] + 30 <= start <= phases["hold"][0] + 10
    assert all(s == "free" for s in states[:start])
    assert all(s == "manipulating" for s in states[start:release])
    # held through the whole hold and carry, let go once the fingers open
    assert start < phases["carry"][0] and release >= phases["carry"][1]
    assert phases["open"][0] < release <= phases["open"][0] + 15
    assert states[release] == "released" and set(states[release + 1 :]) == {"free"}
    assert summary["frames"] == len(frames) and summary["time_to_grasp_ms"] > 0


def test_the_object_follows_the_wrist_while_held_and_stays_when_let_go():
    header, frames = _load()
    results, summary = replay(
        default_hand("right"), [place_object(o) for o in header["scene"]["objects"]], frames
    )
    start = next(e for e in summary["events"] if e["event"] == "grasp_start")["frame"]
    release = next(e for e in summary["events"] if e["event"] == "release")["frame"]
    wrists = [parse_joint_poses(f["hand"]["joints"]).matrices[0] for f in frames]
    object_at = [_matrix(r.objects[0]["pose"]) for r in results]
    relative = np.linalg.inv(wrists[start]) @ object_at[start]
    for i in range(start, release):
        assert_allclose(object_at[i], wrists[i] @ relative, atol=1e-9)
    carried = object_at[release - 1][:3, 3] - object_at[start][:3, 3]
    assert np.linalg.norm(carried) > 0.09  # carried 10 cm up
    for i in range(release, len(results)):
        assert_allclose(object_at[i], object_at[release - 1], atol=1e-12)
