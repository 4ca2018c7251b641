"""Skinning: joint artifacts on a two-bone cylinder, invariance, and independent DQS."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.errors import InvalidInput
from service.hand.builtin import default_hand
from service.hand.gltf import load_hand_file
from service.hand.joints import NUM_JOINTS
from service.hand.kinematics import angles_to_poses, load_preset
from service.hand.model import HandModel
from service.hand.synthetic import joint_rotation_motions, ring_radii, tube_model, tube_volume
from service.skinning import joint_motions, skin

RADIUS = 0.01
LENGTH = 0.06
JOINT_X = 0.03
BLEND = 0.01  # weights blend over ±1 cm around the joint


def _rigid(rotation: np.ndarray, translation) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def _ring_min_radii(model: HandModel, skinned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rings within 1.5 cm of the joint: rest x and the deformed ring's radius."""
    xs, radii = ring_radii(model, skinned)
    near = np.abs(xs - JOINT_X) <= 0.015
    return xs[near], radii[near, 0]


def _two_bone_motions(tube: HandModel, rotation: np.ndarray) -> np.ndarray:
    return joint_rotation_motions(tube, 1, rotation)


@pytest.fixture(scope="module")
def tube() -> HandModel:
    model = tube_model((0.0, JOINT_X), LENGTH, RADIUS, BLEND)
    assert tube_volume(model.vertices, model.faces) > 0
    return model


BENDS = [30, 60, 90, 120]
TWISTS = [90, 180]


@pytest.mark.parametrize("method", ["cga", "dqs"])
@pytest.mark.parametrize("degrees", BENDS)
def test_bend_keeps_radius_andtube_volume(tube, method, degrees):
    rot = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
    out = skin(tube, _two_bone_motions(tube, rot), method)
    _, radii = _ring_min_radii(tube, out)
    assert radii.min() >= 0.99 * RADIUS
    rest = tube_volume(tube.vertices, tube.faces)
    assert abs(tube_volume(out, tube.faces) / rest - 1) <= 0.005


@pytest.mark.parametrize("method", ["cga", "dqs"])
@pytest.mark.parametrize("degrees", TWISTS)
def test_twist_keeps_radius_andtube_volume(tube, method, degrees):
    rot = Rotation.from_euler("x", degrees, degrees=True).as_matrix()
    out = skin(tube, _two_bone_motions(tube, rot), method)
    _, radii = _ring_min_radii(tube, out)
    assert radii.min() >= 0.99 * RADIUS
    assert abs(tube_volume(out, tube.faces) / tube_volume(tube.vertices, tube.faces) - 1) <= 0.005


@pytest.mark.parametrize("degrees", BENDS)
def test_lbs_collapses_like_cos_half_angle(tube, degrees):
    rot = Rotation.from_euler("z", degrees, degrees=True).as_matrix()
    out = skin(tube, _two_bone_motions(tube, rot), "lbs")
    xs, radii = _ring_min_radii(tube, out)
    at_joint = radii[np.argmin(np.abs(xs - JOINT_X))]
    assert_allclose(at_joint / RADIUS, np.cos(np.radians(degrees) / 2), atol=1e-3)
    assert tube_volume(out, tube.faces) < tube_volume(tube.vertices, tube.faces) * (1 - 0.001)


def test_lbs_candy_wrapper_under_half_twist(tube):
    rot = Rotation.from_euler("x", 180, degrees=True).as_matrix()
    _, radii = _ring_min_radii(tube, skin(tube, _two_bone_motions(tube, rot), "lbs"))
    assert radii.min() < 0.05 * RADIUS


def test_rigid_cracks_at_the_joint(tube):
    rot = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    out = skin(tube, _two_bone_motions(tube, rot), "rigid")
    edges = np.concatenate([tube.faces[:, [0, 1]], tube.faces[:, [1, 2]]])
    stretch = np.linalg.norm(out[edges[:, 0]] - out[edges[:, 1]], axis=1)
    rest = np.linalg.norm(tube.vertices[edges[:, 0]] - tube.vertices[edges[:, 1]], axis=1)
    assert (stretch / rest).max() > 3  # skin torn open where the dominant joint changes


def _random_rigid(rng) -> np.ndarray:
    return _rigid(
        Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(), rng.normal(size=3)
    )


@pytest.fixture(scope="module")
def finger() -> HandModel:
    return tube_model((0.0, 0.03, 0.055), 0.075, RADIUS, BLEND)


def _finger_motions(rng) -> np.ndarray:
    motions = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    for j, x in ((1, 0.03), (2, 0.055)):
        rot = Rotation.from_rotvec(rng.normal(size=3) * 0.8).as_matrix()
        motions[j] = motions[j - 1] @ _rigid(rot, [x, 0, 0] - rot @ [x, 0, 0])
    return motions


@pytest.mark.parametrize("method", ["cga", "cor", "dqs", "lbs"])
def test_invariant_to_global_motion_on_a_three_bone_finger(finger, method, rng):
    for _ in range(10):
        m = _finger_motions(rng)
        g = _random_rigid(rng)
        moved = skin(finger, g @ m, method)
        expected = skin(finger, m, method) @ g[:3, :3].T + g[:3, 3]
        assert_allclose(moved, expected, atol=1e-9)


@pytest.mark.parametrize("method", ["cga", "dqs", "lbs"])
def test_invariant_to_global_motion_on_the_full_hand(method, rng):
    hand = default_hand("right")
    poses = angles_to_poses(hand, load_preset("grasp")["angles"])
    m = joint_motions(hand, poses)
    for _ in range(5):
        g = _random_rigid(rng)
        moved = skin(hand, g @ m, method)
        expected = skin(hand, m, method) @ g[:3, :3].T + g[:3, 3]
        assert_allclose(moved, expected, atol=1e-9)


def test_literal_world_space_form_is_not_invariant(rng):
    """Eq. 31 taken literally, exp(Σ wᵢ log Mᵢ), drifts once the hand moves."""
    hand = default_hand("right")
    m = joint_motions(hand, angles_to_poses(hand, load_preset("grasp")["angles"]))
    errors = []
    for degrees in (30.0, 170.0, 190.0):
        g = _rigid(Rotation.from_euler("y", degrees, degrees=True).as_matrix(), [0.1, 0.2, 0.0])
        moved = skin(hand, g @ m, "cga-world")
        expected = skin(hand, m, "cga-world") @ g[:3, :3].T + g[:3, 3]
        errors.append(np.linalg.norm(moved - expected, axis=1).max())
    assert errors[0] > 1e-4  # ≥ 0.1 mm already at 30°
    assert max(errors) > 5e-3  # millimetres once a joint's rotation passes 180°
    # and the relative form does not drift at all
    g = _rigid(Rotation.from_euler("y", 190.0, degrees=True).as_matrix(), [0.1, 0.2, 0.0])
    assert_allclose(
        skin(hand, g @ m, "cga"), skin(hand, m, "cga") @ g[:3, :3].T + g[:3, 3], atol=1e-9
    )


@pytest.mark.parametrize("method", ["cga", "cor", "dqs", "lbs", "rigid"])
def test_bind_pose_gives_the_rest_skin(method):
    hand = default_hand("left")
    out = skin(hand, joint_motions(hand, hand.bind), method)
    assert_allclose(out, hand.vertices, atol=1e-12)


def test_motors_and_matrices_give_the_same_skin():
    import cga

    hand = default_hand("right")
    m = joint_motions(hand, angles_to_poses(hand, load_preset("fist")["angles"]))
    for method in ("cga", "cor", "dqs", "lbs"):
        assert_allclose(
            skin(hand, cga.matrix4_to_motor(m), method), skin(hand, m, method), atol=1e-12
        )


def test_gltf_asset_moves_rigidly_with_its_joints(data_dir, rng):
    hand = load_hand_file(data_dir / "webxr-generic-hand" / "right.glb", handedness="right")
    g = _random_rigid(rng)
    for method in ("cga", "dqs", "lbs"):
        out = skin(hand, joint_motions(hand, g @ hand.bind), method)
        assert_allclose(out, hand.vertices @ g[:3, :3].T + g[:3, 3], atol=1e-9)


def test_dqs_agrees_with_libigl(finger, rng):
    igl = pytest.importorskip("igl")
    if not hasattr(igl, "dqs"):
        pytest.fail("libigl without igl.dqs: the test extra pins libigl<2.6")
    checked = 0
    while checked < 5:
        m = _finger_motions(rng)
        q = Rotation.from_matrix(m[:, :3, :3]).as_quat()  # x, y, z, w
        q[q[:, 3] < 0] *= -1
        if min(q[0] @ q[1], q[1] @ q[2], q[0] @ q[2]) <= 0:
            continue  # libigl does not align per vertex: only aligned sets compare
        checked += 1
        dense = np.zeros((len(finger.vertices), NUM_JOINTS))
        np.put_along_axis(dense, finger.weight_joints, finger.weights, axis=1)
        ref = igl.dqs(finger.vertices, dense, q, np.ascontiguousarray(m[:, :3, 3]))
        assert_allclose(skin(finger, m, "dqs"), ref, atol=1e-10)


def test_bad_input_is_refused():
    hand = default_hand("right")
    with pytest.raises(InvalidInput, match="skinning"):
        skin(hand, np.tile(np.eye(4), (NUM_JOINTS, 1, 1)), "quaternion")
    with pytest.raises(InvalidInput, match=r"\(25, 4, 4\) or \(25, 32\)"):
        skin(hand, np.eye(4), "lbs")
    with pytest.raises(InvalidInput, match=r"\(25, 4, 4\)"):
        joint_motions(hand, np.eye(4))


def _cga_closed_forms(skinner, mats: np.ndarray) -> np.ndarray:
    """``cga`` skinning written with the cga functions: pair logs, weighted sums, exps."""
    import cga

    rot, t = mats[:, :3, :3], mats[:, :3, 3]
    rt = np.swapaxes(rot[skinner.pair_root], 1, 2)
    rel_t = np.einsum("pij,pj->pi", rt, t[skinner.pair_other] - t[skinner.pair_root])
    xi = cga.rigid_log_coordinates(rt @ rot[skinner.pair_other], rel_t)  # (P, 6)
    local = skinner.rest.T.copy()
    local[:, skinner.mixed] = cga.apply_exp_coordinates_soa(
        xi.T @ skinner.pair_weights_t, local[:, skinner.mixed]
    )
    d = skinner.dominant
    return np.einsum("vij,vj->vi", rot[d], local.T) + t[d]


@pytest.mark.parametrize("spread", [0.3, np.pi])
def test_cga_kernels_match_the_cga_closed_forms(spread, rng):
    from service.skinning import _HALF_TURN, Skinner

    model = default_hand("right")
    skinner = Skinner(model)
    for _ in range(5):
        mats = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
        rotvec = Rotation.random(NUM_JOINTS, random_state=rng).as_rotvec()
        mats[:, :3, :3] = Rotation.from_rotvec(rotvec * (spread / np.pi)).as_matrix()
        mats[:, :3, 3] = rng.normal(scale=0.05, size=(NUM_JOINTS, 3))
        got = skin(model, mats, "cga")
        assert_allclose(got, _cga_closed_forms(skinner, mats), rtol=0, atol=1e-12)
    rel = np.swapaxes(mats[skinner.pair_root, :3, :3], 1, 2) @ mats[skinner.pair_other, :3, :3]
    angles = Rotation.from_matrix(rel).magnitude()
    # the wide spread reaches the half-turn branch of the logs, the narrow one does not
    assert (angles > _HALF_TURN).any() == (spread > 1.0)


def _pair_tables(model: HandModel, pairs: dict) -> tuple[list, list]:
    """Per vertex its distinct (dominant, other) pairs in increasing order and their
    summed weights, one vertex at a time (the oracle of the Skinner's vectorised tables)."""
    rows, weights = [], []
    for js, ws in zip(model.weight_joints, model.weights, strict=True):
        mine: dict[int, float] = {}
        for j, w in zip(js, ws, strict=True):
            if w > 0 and j != js[0]:
                p = pairs[(int(js[0]), int(j))]
                mine[p] = mine.get(p, 0.0) + float(w)
        rows.append(sorted(mine))
        weights.append([mine[p] for p in sorted(mine)])
    return rows, weights


@pytest.mark.parametrize("which", ["builtin", "gltf", "repeated"])
def test_skinner_pair_tables(which, data_dir):
    from service.skinning import Skinner

    model = default_hand("right")
    if which == "gltf":
        model = load_hand_file(data_dir / "webxr-generic-hand" / "right.glb", "right")
    elif which == "repeated":  # a joint listed twice in a vertex's influences
        j, w = model.weight_joints.copy(), model.weights.copy()
        two = np.flatnonzero(w[:, 2] > 0)[:40]
        j[two, 2] = j[two, 1]
        model = HandModel(**{**model.__dict__, "weight_joints": j, "weights": w})
    s = Skinner(model)
    pairs = {
        (int(r), int(o)): p for p, (r, o) in enumerate(zip(s.pair_root, s.pair_other, strict=True))
    }
    rows, weights = _pair_tables(model, pairs)
    for v in range(model.num_vertices):
        n = len(rows[v])
        assert s.vertex_pairs[v, :n].tolist() == rows[v]
        assert np.all(s.vertex_pairs[v, n:] == -1)
        assert_allclose(s.vertex_pair_weights[v, :n], weights[v], rtol=0, atol=1e-15)
    # the dual-quaternion table: the same weights, mixed vertices as columns
    dense = np.zeros((len(pairs), model.num_vertices))
    for v in range(model.num_vertices):
        dense[rows[v], v] = weights[v]
    assert_allclose(s.pair_weights_t, dense[:, s.mixed], rtol=0, atol=1e-15)
    assert s.vertex_pairs.shape[1] == max(1, max(map(len, rows)))


def test_a_fitted_model_shares_its_bases_skinning_tables():
    from service.hand.fit import SkeletonFit
    from service.skinning import Skinner

    model = default_hand("right")
    fit = SkeletonFit(model)
    fit.update(model.scaled(1.07).bind, np.ones(25, dtype=bool))
    fitted = fit.model
    assert fitted is not model
    base = Skinner(model)
    shared = base.for_rest(fitted)
    assert shared.vertex_pairs is base.vertex_pairs  # the tables, not rebuilt
    motions = joint_motions(fitted, angles_to_poses(fitted, load_preset("grasp")["angles"]))
    for method in ("cga", "dqs", "lbs", "rigid"):  # cor: carried centres, test_skinning_cor
        assert_allclose(shared.skin(motions, method), Skinner(fitted).skin(motions, method),
                        atol=1e-15, rtol=0)  # fmt: skip
    with pytest.raises(InvalidInput, match="weights"):
        base.for_rest(model.subdivided(1))
