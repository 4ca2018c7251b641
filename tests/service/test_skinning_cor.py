"""``cor`` skinning: rotors blended about optimised centres of rotation (Le & Hodgins)."""

from __future__ import annotations

import numpy as np
import pytest
from clifford.g3 import blades, layout
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.centres import centre_blend_kernel, joint_pivots, rotation_centres
from service.hand.builtin import default_hand
from service.hand.fit import SkeletonFit
from service.hand.joints import PARENTS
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


#: the bulge targets (90° and 120°), and bounds on the measured 1.040 and 1.036 below
BULGE_TARGET = {30: 1.045, 60: 1.04, 90: 1.03, 120: 1.05}


@pytest.mark.parametrize("degrees", [30, 60, 90, 120])
def test_bends_meet_the_bulge_outer_side_and_volume_targets(tube, tube_skinner, degrees):
    motions = _bend(tube, "z", degrees)
    cor = tube_artefacts(tube, tube_skinner.skin(motions, "cor"), motions)
    assert cor["bulge"] <= BULGE_TARGET[degrees]  # 1.040, 1.036, 1.017, 1.017 measured
    assert cor["outer"] >= 0.99  # 0.992 at 120°
    assert abs(cor["volume"] - 1) <= 0.01  # 0.72 % at 120°
    for method in ("cga", "dqs"):
        other = tube_artefacts(tube, tube_skinner.skin(motions, method), motions)
        assert cor["bulge"] < other["bulge"] - 0.015


def test_le_and_hodgins_centres_alone_miss_the_bulge_target(tube, tube_skinner):
    """The pair rule is what meets the target: the same centres moved by the linear
    blend of their joints' motions (every vertex as a palm vertex) bulge by 8.5 %."""
    motions = _bend(tube, "z", 90)
    s = tube_skinner
    no_pairs = np.full_like(s.pivot_child, -1)
    args = (s.rest, s.centres, s.dominant, s.weights, s.weight_joints)
    lh = centre_blend_kernel(motions, *args, no_pairs, s.pivots, s.pivot_axes)
    assert_allclose(tube_artefacts(tube, lh, motions)["bulge"], 1.085, atol=0.0015)


# the README's table: bulge / collapse / volume against the moved bones, per method
TABLE = {
    ("z", 30): {"lbs": (1.033, 0.900, 0.993), "dqs": (1.057, 0.925, 1.000),
                "cga": (1.058, 0.925, 1.000), "cor": (1.040, 0.934, 0.999)},
    ("z", 90): {"lbs": (1.020, 0.500, 0.944), "dqs": (1.133, 0.697, 1.000),
                "cga": (1.139, 0.691, 1.000), "cor": (1.017, 0.488, 0.996)},
    ("z", 120): {"lbs": (1.010, 0.192, 0.917), "dqs": (1.156, 0.366, 1.000),
                 "cga": (1.167, 0.366, 1.000), "cor": (1.017, 0.065, 0.993)},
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
    assert excess.max() <= 0.001  # 1 mm (0.0007 mm measured)
    assert knuckle_excess(hand, hand.vertices, joint_motions(hand, hand.bind)).max() < 1e-15


def _clifford_rotor(rotation: np.ndarray):
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return w - x * blades["e23"] + y * blades["e13"] - z * blades["e12"]  # e31 = −e13


def _clifford_vector(p: np.ndarray):
    return p[0] * blades["e1"] + p[1] * blades["e2"] + p[2] * blades["e3"]


def _turn(rotor, y: np.ndarray) -> np.ndarray:
    """``R y R~ / (R R~)`` for a (not necessarily unit) even multivector ``R``."""
    return (rotor * _clifford_vector(y) * ~rotor).value[1:4] / (rotor * ~rotor).value[0]


def _expected_pair_vertex(hand, motions, rotors, v) -> np.ndarray:
    """The pair rule of the module notes for vertex ``v``, in clifford's algebra."""
    w, jj = hand.weights[v], hand.weight_joints[v]
    c = jj[0] if PARENTS[jj[0]] == jj[1] else jj[1]
    p = PARENTS[c]
    wc, wp = (w[0], w[1]) if jj[0] == c else (w[1], w[0])
    rp, rc = rotors[p], rotors[c]
    if (rp * ~rc)(0).value[0] < 0:
        rc = -rc  # a rotor and its negative are one rotation
    pivot = hand.bind[c, :3, 3]
    axis = pivot - hand.bind[p, :3, 3]
    axis /= np.linalg.norm(axis)
    ell = (hand.vertices[v] - pivot) @ axis
    q = wp * rp + wc * rc
    q_unit = q / np.sqrt((q * ~q).value[0])
    beta = 4 * wp * wc
    q_beta = (1 - beta) * (rc if jj[0] == c else rp) + beta * q_unit
    cos_swing = _turn(rp, axis) @ _turn(rc, axis)
    lam = 1 - beta * (1 - cos_swing**2 if cos_swing > 0 else 1.0) ** 3
    images = [motions[j, :3, :3] @ pivot + motions[j, :3, 3] for j in (p, c)]
    turned = _turn(q, hand.vertices[v] - pivot - ell * axis)
    return turned + wp * images[0] + wc * images[1] + lam * ell * _turn(q_beta, axis)


def test_the_kernel_is_the_pair_rule_and_the_rotor_blend_about_the_centre(rng):
    """Per vertex, with clifford's algebra: a parent–child pair's vertex by the rule of
    the module notes; any other that blends by q = Σ ±wⱼ Rⱼ aligned with the dominant
    joint's rotor, v' = q (v − p*) q~ / |q|² + Σ wⱼ Mⱼ p*; the rest rigidly."""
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
    pairs = np.flatnonzero(skinner.pivot_child >= 0)
    for v in rng.choice(pairs, 60, replace=False):
        assert_allclose(out[v], _expected_pair_vertex(hand, motions, rotors, v), atol=1e-12)
    mixed = np.flatnonzero(~np.isnan(skinner.centres[:, 0]) & (skinner.pivot_child < 0))
    assert len(mixed) > 100 and len(pairs) > 500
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
        assert_allclose(out[v], _turn(q, hand.vertices[v] - p) + t, atol=1e-12)
    rigid = np.isnan(skinner.centres[:, 0]) & (skinner.pivot_child < 0)
    assert_allclose(out[rigid], skinner.skin(motions, "rigid")[rigid], atol=1e-15)
    assert layout.dims == 3


def test_joint_pivots_of_the_tube_and_the_hand(tube, tube_skinner):
    """Every blending ring of the tube is a pair (wrist → thumb metacarpal, joints 0 and
    1) about the joint at 3 cm along +x; on the hand the palm's vertices of three or
    four influences, or of two joints that are not parent and child, are not."""
    child, pivots, axes = joint_pivots(tube.bind, tube.weights, tube.weight_joints)
    blends = tube.weights[:, 1] > 0
    assert np.array_equal(child >= 0, blends) and set(child[blends]) == {1}
    assert_allclose(pivots[1], [JOINT_X, 0, 0], atol=0)
    assert_allclose(axes[1], [1.0, 0, 0], atol=1e-15)
    assert np.isnan(axes[0]).all()  # the wrist has no parent
    assert np.isnan(axes[3]).all()  # the tube's joints 2 and 3 are both at 0: no bone
    assert_allclose(axes[2], [-1.0, 0, 0], atol=1e-15)
    hand = default_hand("right")
    child, _, axes = joint_pivots(hand.bind, hand.weights, hand.weight_joints)
    n_used = (hand.weights > 0).sum(axis=1)
    assert (child[n_used != 2] == -1).all() and (child[n_used == 1] == -1).all()
    two = np.flatnonzero(n_used == 2)
    a, b = hand.weight_joints[two, 0], hand.weight_joints[two, 1]
    related = (np.asarray(PARENTS)[a] == b) | (np.asarray(PARENTS)[b] == a)
    assert np.array_equal(child[two] >= 0, related)
    assert (~related).any()  # e.g. two neighbouring metacarpals in the palm
    assert_allclose(np.linalg.norm(axes[1:], axis=1), 1.0, atol=1e-12)


def test_rest_and_pure_twist_leave_the_rings_where_they_are(tube, tube_skinner):
    """At rest the skin is the rest skin; under a twist about the bone the swing is
    zero, so nothing is pulled toward the joint: every ring keeps its place on the
    axis and turns about it, by the blend's angle."""
    still = np.tile(np.eye(4), (25, 1, 1))
    assert_allclose(tube_skinner.skin(still, "cor"), tube.vertices, atol=1e-15)
    for degrees in (60, 150):
        out = tube_skinner.skin(_bend(tube, "x", degrees), "cor")
        rings = out[:-2].reshape(-1, 48, 3)
        rest = tube.vertices[:-2].reshape(-1, 48, 3)
        assert_allclose(rings[..., 0], rest[..., 0], atol=1e-15)
        assert_allclose(np.linalg.norm(rings[..., 1:], axis=2), 0.01, atol=1e-15)


def test_the_bend_pulls_the_rings_toward_the_joint_in_order(tube, tube_skinner):
    """Bent, each blending ring's centre is pulled toward the joint (λ < 1) but no ring
    passes its neighbour: the centres' distances from the joint keep their rest order."""
    motions = _bend(tube, "z", 90)
    rings = tube_skinner.skin(motions, "cor")[:-2].reshape(-1, 48, 3)
    xs = tube.vertices[:-2].reshape(-1, 48, 3)[:, 0, 0]
    parent = (xs > JOINT_X - BLEND + 1e-9) & (xs < JOINT_X - 1e-9)
    reach = np.linalg.norm(rings[parent].mean(axis=1) - [JOINT_X, 0, 0], axis=1)
    rest = JOINT_X - xs[parent]
    assert np.all(reach < rest - 1e-6)
    assert np.all(np.diff(reach) < 0)  # toward the joint, rest order kept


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
