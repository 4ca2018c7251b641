"""``cor`` skinning: rotors blended about optimised centres of rotation (Le & Hodgins)."""

from __future__ import annotations

import numpy as np
import pytest
from clifford.g3 import blades, layout
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.centres import rotation_centres
from service.hand.builtin import default_hand
from service.hand.fit import SkeletonFit
from service.hand.kinematics import angles_to_poses, load_preset
from service.hand.model import HandModel
from service.hand.synthetic import (
    joint_rotation_motions,
    knuckle_excess,
    tube_artefacts,
    tube_model,
)
from service.prepared import prepare_hand
from service.skinning import Skinner, joint_motions, skin

JOINT_X, LENGTH, BLEND = 0.03, 0.06, 0.01
MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])
FULL_FLEXION = {
    **{f: {"mcp_flexion": 90, "pip_flexion": 110, "dip_flexion": 90}
       for f in ("index", "middle", "ring", "pinky")},
    "thumb": {"cmc_flexion": 50, "mcp_flexion": 60, "ip_flexion": 80},
}  # fmt: skip


@pytest.fixture(scope="module")
def tube() -> HandModel:
    return tube_model((0.0, JOINT_X), LENGTH, 0.01, BLEND)


@pytest.fixture(scope="module")
def tube_skinner(tube) -> Skinner:
    return Skinner(tube)


def _bend(tube, axis: str, degrees: float) -> np.ndarray:
    rot = Rotation.from_euler(axis, degrees, degrees=True).as_matrix()
    return joint_rotation_motions(tube, 1, rot)


def test_tube_centres_lie_on_the_axis_at_their_ring_pulled_toward_the_joint(tube, tube_skinner):
    c = tube_skinner.centres[:-2].reshape(-1, 48, 3)
    xs = tube.vertices[:-2].reshape(-1, 48, 3)[:, 0, 0]
    blends = np.abs(xs - JOINT_X) < BLEND - 1e-9
    assert np.isnan(c[~blends]).all()  # one influence: no centre, the vertex is rigid
    c, xs = c[blends], xs[blends]
    assert_allclose(c, c[:, :1].repeat(48, axis=1), atol=1e-12)  # one centre per ring
    cx = c[:, 0, 0]
    assert_allclose(c[:, 0, 1:], 0.0, atol=1e-12)  # on the bone axis (the tube's symmetry)
    assert np.all(np.abs(cx - JOINT_X) <= np.abs(xs - JOINT_X) + 1e-12)  # toward the joint
    assert np.all(np.abs(cx - xs) <= 0.0015)  # at its own ring, to 1.5 mm
    assert np.all(np.diff(cx) > 0)
    # weights t and 1 − t mirror each other about the joint, and so do the centres
    assert_allclose(cx + cx[::-1], 2 * JOINT_X, atol=1e-12)


@pytest.mark.parametrize("degrees", [30, 60, 90, 120])
def test_bends_keep_the_outer_side_and_volume_and_bulge_less_than_cga(
    tube, tube_skinner, degrees
):
    motions = _bend(tube, "z", degrees)
    cor = tube_artefacts(tube, tube_skinner.skin(motions, "cor"), motions)
    assert cor["outer"] >= 0.99
    assert abs(cor["volume"] - 1) <= 0.011  # 1.08 % at 120°
    assert cor["bulge"] <= 1.09  # 1.085 at 90° (the target 1.03 is not met)
    for method in ("cga", "dqs"):
        other = tube_artefacts(tube, tube_skinner.skin(motions, method), motions)
        if degrees > 30:
            assert cor["bulge"] < other["bulge"] - 0.015
        else:
            assert cor["bulge"] <= other["bulge"]


# the README's table: bulge / collapse / volume against the moved bones, per method
TABLE = {
    ("z", 30): {"lbs": (1.033, 0.900, 0.993), "dqs": (1.057, 0.925, 1.000),
                "cga": (1.058, 0.925, 1.000), "cor": (1.055, 0.928, 1.000)},
    ("z", 90): {"lbs": (1.020, 0.500, 0.944), "dqs": (1.133, 0.697, 1.000),
                "cga": (1.139, 0.691, 1.000), "cor": (1.085, 0.702, 0.996)},
    ("z", 120): {"lbs": (1.010, 0.192, 0.917), "dqs": (1.156, 0.366, 1.000),
                 "cga": (1.167, 0.366, 1.000), "cor": (1.063, 0.283, 0.989)},
    ("x", 180): {"lbs": (1.000, 0.000, 0.778), "dqs": (1.000, 1.000, 1.000),
                 "cga": (1.000, 1.000, 1.000), "cor": (1.000, 1.000, 1.000)},
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(TABLE))
def test_the_artefact_table_of_every_method(tube, tube_skinner, case):
    motions = _bend(tube, *case)
    for method, expected in TABLE[case].items():
        a = tube_artefacts(tube, tube_skinner.skin(motions, method), motions)
        got = (a["bulge"], a["collapse"], a["volume"])
        assert_allclose(got, expected, atol=0.0015, err_msg=f"{method} at {case}")


@pytest.mark.parametrize("degrees", [90, 180])
def test_no_candy_wrapper_under_twist(tube, tube_skinner, degrees):
    motions = _bend(tube, "x", degrees)
    a = tube_artefacts(tube, tube_skinner.skin(motions, "cor"), motions)
    assert a["collapse"] >= 0.99 and a["bulge"] <= 1.01
    assert abs(a["volume"] - 1) <= 0.005
    lbs = tube_artefacts(tube, tube_skinner.skin(motions, "lbs"), motions)
    assert lbs["collapse"] < 0.75  # what a candy-wrapper looks like here


def test_knuckles_stay_within_their_phalanx_capsules_at_full_flexion():
    hand = default_hand("right")
    motions = joint_motions(hand, angles_to_poses(hand, FULL_FLEXION))
    excess = knuckle_excess(hand, skin(hand, motions, "cor"), motions)
    assert len(excess) > 100
    assert excess.max() <= 0.001  # 1 mm (0.001 mm measured)
    assert knuckle_excess(hand, hand.vertices, joint_motions(hand, hand.bind)).max() < 1e-15


def _clifford_rotor(rotation: np.ndarray):
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return w - x * blades["e23"] + y * blades["e13"] - z * blades["e12"]  # e31 = −e13


def _clifford_vector(p: np.ndarray):
    return p[0] * blades["e1"] + p[1] * blades["e2"] + p[2] * blades["e3"]


def test_the_kernel_is_the_rotor_blend_about_the_centre(rng):
    """Per vertex, with clifford's algebra: q = Σ ±wⱼ Rⱼ aligned with the dominant
    joint's rotor, v' = q (v − p*) q~ / |q|² + Σ wⱼ Mⱼ p*."""
    hand = default_hand("right")
    poses = angles_to_poses(hand, load_preset("grasp")["angles"])
    motions = joint_motions(hand, poses)
    skinner = Skinner(hand)
    out = skinner.skin(motions, "cor")
    rotors = [_clifford_rotor(m[:3, :3]) for m in motions]
    for j in range(25):  # the sandwich is the matrix (erratum of eq. 21 respected)
        e = _clifford_vector(np.array([0.3, -0.2, 0.9]))
        got = (rotors[j] * e * ~rotors[j]).value[1:4]
        assert_allclose(got, motions[j, :3, :3] @ [0.3, -0.2, 0.9], atol=1e-12)
    mixed = np.flatnonzero(~np.isnan(skinner.centres[:, 0]))
    for v in rng.choice(mixed, 60, replace=False):
        p = skinner.centres[v]
        d = hand.weight_joints[v, 0]
        q, t = 0 * blades["e1"], np.zeros(3)
        for w, j in zip(hand.weights[v], hand.weight_joints[v], strict=True):
            if w == 0:
                continue
            sign = 1.0 if (rotors[j] * ~rotors[d])(0).value[0] >= 0 else -1.0
            q = q + sign * w * rotors[j]
            t += w * (motions[j, :3, :3] @ p + motions[j, :3, 3])
        y = (q * _clifford_vector(hand.vertices[v] - p) * ~q).value[1:4] / (q * ~q).value[0]
        assert_allclose(out[v], y + t, atol=1e-12)
    rigid = np.isnan(skinner.centres[:, 0])
    assert_allclose(out[rigid], skinner.skin(motions, "rigid")[rigid], atol=1e-15)
    assert layout.dims == 3


def _random_rigid(rng) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    m[:3, 3] = rng.normal(size=3)
    return m


def test_invariant_to_global_motion_on_the_full_hand(rng):
    hand = default_hand("right")
    skinner = Skinner(hand)
    m = joint_motions(hand, angles_to_poses(hand, load_preset("grasp")["angles"]))
    rest = skinner.skin(m, "cor")
    for _ in range(5):
        g = _random_rigid(rng)
        assert_allclose(skinner.skin(g @ m, "cor"), rest @ g[:3, :3].T + g[:3, 3], atol=1e-9)


def test_a_mirrored_hand_skins_to_the_mirror_image():
    right, left = default_hand("right"), default_hand("left")
    m = joint_motions(right, angles_to_poses(right, load_preset("fist")["angles"]))
    assert_allclose(Skinner(left).centres, Skinner(right).centres * [-1, 1, 1], atol=1e-15)
    mirrored = skin(left, MIRROR @ m @ MIRROR, "cor")
    assert_allclose(mirrored, skin(right, m, "cor") * [-1, 1, 1], atol=1e-12)


def test_a_fitted_model_carries_the_centres_with_its_skin():
    """A fitted hand's centres come from its base's (moved with their vertices), not
    from a new precompute: both skins agree to a fraction of a millimetre."""
    model = default_hand("right")
    fit = SkeletonFit(model)
    fit.update(model.scaled(1.07).bind, np.ones(25, dtype=bool))
    fitted = fit.model
    base = prepare_hand(model)
    prepared = base.fitted(fitted)
    carried, own = prepared.skinner, Skinner(fitted)
    assert carried.vertex_pairs is base.skinner.vertex_pairs
    assert_allclose(base.skinner.for_rest(model).centres, base.skinner.centres, atol=0)
    has = ~np.isnan(own.centres[:, 0])
    assert np.array_equal(has, ~np.isnan(carried.centres[:, 0]))
    # the centres moved with the skin (up to 13 mm here), not left behind
    moved = np.linalg.norm(fitted.vertices - model.vertices, axis=1)
    assert moved.max() > 0.01
    assert np.median(np.linalg.norm(carried.centres[has] - own.centres[has], axis=1)) < 0.0005
    assert_allclose(carried.skin(joint_motions(fitted, fitted.bind), "cor"), fitted.vertices,
                    atol=1e-12)  # fmt: skip
    m = joint_motions(fitted, angles_to_poses(fitted, load_preset("grasp")["angles"]))
    gap = np.linalg.norm(carried.skin(m, "cor") - own.skin(m, "cor"), axis=1)
    assert gap.max() < 0.00025  # 0.17 mm measured


def test_centres_without_a_blending_vertex_are_all_nan():
    tube = tube_model((0.0, JOINT_X), LENGTH, 0.01, BLEND)
    w = np.zeros_like(tube.weights)
    w[:, 0] = 1.0
    assert np.isnan(rotation_centres(tube.vertices, tube.faces, w, tube.weight_joints)).all()


def test_the_measures_read_the_rest_tube_as_the_tube(tube):
    """At rest every ring vertex is one radius from its bone."""
    still = np.tile(np.eye(4), (25, 1, 1))
    a = tube_artefacts(tube, tube.vertices, still)
    assert_allclose([a["bulge"], a["collapse"], a["outer"], a["volume"]], 1.0, atol=1e-12)
