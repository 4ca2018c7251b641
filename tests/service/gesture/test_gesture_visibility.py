"""The ID buffer and the hand frame on constructed cases."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from service.errors import InvalidInput
from service.gesture import hand_frame, rasterize_labels, recognize
from service.gesture.frame import VIEWS, anatomical_coordinates, tilted_view, view_coordinates
from service.hand.joints import JOINT_INDEX

PALM, SEG = 0, 6  # labels: palm, index-DP


def _quad(x0, y0, x1, y1, z):
    """Two triangles of a square at depth ``z``, counter-clockwise seen from +z."""
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _scene(*quads):
    verts, faces, labels = [], [], []
    for label, q in quads:
        v, f = _quad(*q)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        labels += [label, label]
    return np.concatenate(verts), np.concatenate(faces), np.array(labels)


def test_isolated_segment_is_fully_visible():
    v, f, lab = _scene((SEG, (0.0, 0.0, 0.02, 0.01, 0.0)))
    cov = rasterize_labels(v, f, lab, resolution=0.001)
    assert cov.projected[SEG] == 200 and cov.visible[SEG] == 200  # 20 x 10 pixel centres
    assert cov.fraction[SEG] == 1.0 and cov.fraction[PALM] == 0.0


def test_segment_behind_the_palm_is_hidden():
    v, f, lab = _scene(
        (PALM, (-0.01, -0.01, 0.05, 0.05, 0.01)),  # nearer the viewer (larger depth)
        (SEG, (0.0, 0.0, 0.02, 0.01, 0.0)),
    )
    cov = rasterize_labels(v, f, lab, resolution=0.001)
    assert cov.projected[SEG] == 200 and cov.visible[SEG] == 0
    assert cov.fraction[PALM] == 1.0
    # and from the other side (depth flipped) it is in front
    cov = rasterize_labels(v * [1, 1, -1], f, lab, resolution=0.001)
    assert cov.fraction[SEG] == 1.0


def test_half_covered_segment():
    v, f, lab = _scene(
        (PALM, (0.01, -0.01, 0.05, 0.05, 0.01)),
        (SEG, (0.0, 0.0, 0.02, 0.01, 0.0)),
    )
    cov = rasterize_labels(v, f, lab, resolution=0.001)
    assert_allclose(cov.fraction[SEG], 0.5, atol=1e-12)
    ids = cov.ids
    assert set(np.unique(ids)) == {-1, PALM, SEG}


def test_back_faces_are_culled():
    v, f, lab = _scene((SEG, (0.0, 0.0, 0.02, 0.01, 0.0)))
    assert rasterize_labels(v, f, lab, orientation=1).projected[SEG] > 0
    assert rasterize_labels(v, f, lab, orientation=-1).projected[SEG] == 0
    assert rasterize_labels(v, f[:, ::-1], lab, orientation=-1).projected[SEG] > 0


def test_raster_accepts_component_rows():
    v, f, lab = _scene((PALM, (0.0, 0.0, 0.03, 0.03, 0.01)), (SEG, (0.0, 0.0, 0.02, 0.01, 0.0)))
    a = rasterize_labels(v, f, lab)
    b = rasterize_labels(np.ascontiguousarray(v.T), f, lab)
    assert np.array_equal(a.visible, b.visible) and np.array_equal(a.projected, b.projected)


def test_raster_bad_input():
    v, f, lab = _scene((SEG, (0.0, 0.0, 0.02, 0.01, 0.0)))
    with pytest.raises(InvalidInput, match="resolution"):
        rasterize_labels(v, f, lab, resolution=-1.0)
    with pytest.raises(InvalidInput, match="uvd"):
        rasterize_labels(v[:, :2], f, lab)
    with pytest.raises(InvalidInput, match="labels"):
        rasterize_labels(v, f, lab, num_labels=40)


def test_finger_behind_the_palm_on_the_hand(right_hand, pose_of):
    # the open hand seen from the back: the palm hides the thumb's distal phalanx, which
    # lies palmar of it; seen from the palm side, nothing hides it
    v, poses = pose_of("open")
    back = recognize(right_hand, v, poses, planes=("dorsal", "radial"))
    front = recognize(right_hand, v, poses, planes=("palmar", "radial"))
    assert front.visible_fraction["thumb"]["DP"][0] == 1.0
    assert front.visible_fraction["index"]["DP"][0] == 1.0
    assert back.visible_fraction["index"]["DP"][0] == 1.0
    assert back.visible_fraction["thumb"]["MP"][0] > 0.9  # beside the palm, not under it


def test_hand_frame_is_right_handed_and_webxr_like(right_hand, left_hand):
    for m in (right_hand, left_hand):
        f = hand_frame(m.bind, m.handedness)
        r = f[:3, :3]
        assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        assert_allclose(f[:3, 3], m.bind[0, :3, 3])
        # the built-in rest hand: fingers along -Z, back +Y (the wrist joint's frame)
        assert r[:, 2] @ [0, 0, 1] > 0.99 and r[:, 1] @ [0, 1, 0] > 0.99
        a = anatomical_coordinates(m.bind[:, :3, 3], f, m.handedness)
        tip = a[JOINT_INDEX["thumb-tip"]]
        assert tip[0] > 0.05 and tip[2] > 0.05  # the thumb is radial and distal


def test_views_are_orthonormal():
    for name, rows in VIEWS.items():
        assert_allclose(rows @ rows.T, np.eye(3), atol=1e-12, err_msg=name)
    t = tilted_view("distal", "dorsal", 30.0)
    assert_allclose(t[2], [0.0, -0.5, np.sqrt(3) / 2], atol=1e-12)
    assert_allclose(t[0], [1.0, 0.0, 0.0], atol=1e-12)
    assert abs(VIEWS["radial"][2] @ VIEWS["distodorsal"][2]) < 1e-12  # orthogonal planes
    with pytest.raises(InvalidInput, match="orthogonal"):
        tilted_view("distal", "proximal", 10.0)
    with pytest.raises(InvalidInput, match="view"):
        view_coordinates(np.zeros((3, 3)), "above")
    with pytest.raises(InvalidInput, match="orthonormal"):
        view_coordinates(np.zeros((3, 3)), np.ones((3, 3)))


def test_hand_frame_bad_input(right_hand):
    with pytest.raises(InvalidInput, match="handedness"):
        hand_frame(right_hand.bind, "both")
    p = right_hand.bind[:, :3, 3].copy()
    p[
        [JOINT_INDEX[f"{f}-finger-phalanx-proximal"] for f in ("index", "middle", "ring", "pinky")]
    ] = 0
    with pytest.raises(InvalidInput, match="MCP"):
        hand_frame(p, "right")


def test_a_view_too_large_for_an_id_buffer_is_refused():
    uvd = np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [0.0, 100.0, 0.0]])
    with pytest.raises(InvalidInput, match="pixels"):
        rasterize_labels(uvd, np.array([[0, 1, 2]]), np.array([0]), resolution=0.001)
    ok = rasterize_labels(uvd * 1e-3, np.array([[0, 1, 2]]), np.array([0]), resolution=0.001)
    assert ok.projected[0] > 0
