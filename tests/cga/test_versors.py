"""Rotors, translators, motors, exp and log: against scipy, clifford and each other."""

import numpy as np
import pytest
from clifford.taylor_expansions import exp as clifford_exp
from clifford.tools.g3c.rotor_parameterisation import general_logarithm
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from oracle import mv, random_bivector, random_motor, value
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

import cga
from cga.products import _from_matrix, _to_matrix


def _same_up_to_sign(a, b, atol):
    sign = np.sign(np.sum(a * b, axis=-1, keepdims=True))
    sign[sign == 0] = 1
    assert_allclose(a * sign, b, atol=atol)


def test_rotor_matches_scipy_rotvec(rng):
    axis = rng.normal(size=(1000, 3))
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, 1000)
    x = rng.normal(size=(1000, 3))
    R = cga.rotor(axis, angle)
    unit = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    expected = Rotation.from_rotvec(unit * angle[:, None]).apply(x)
    assert_allclose(cga.down(cga.apply_versor(R, cga.up(x))), expected, atol=1e-12)


def test_rotor_is_the_exponential_of_eq_8(rng):
    axis = rng.normal(size=(200, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(-3, 3, 200)
    # l = n I3 as a bivector: n1 e23 + n2 e31 + n3 e12
    B = np.zeros((200, 32))
    B[:, 10], B[:, 7], B[:, 6] = axis[:, 0], -axis[:, 1], axis[:, 2]
    assert_allclose(cga.exp(-0.5 * angle[:, None] * B), cga.rotor(axis, angle), atol=1e-12)


def test_translator_and_motor_match_rigid_motion(rng):
    t = rng.normal(size=(1000, 3))
    x = rng.normal(size=(1000, 3))
    assert_allclose(cga.down(cga.apply_versor(cga.translator(t), cga.up(x))), x + t, atol=1e-12)
    rot = Rotation.random(1000, random_state=5)
    M = cga.motor(cga.quaternion_to_rotor(rot.as_quat()), t)
    assert_allclose(cga.down(cga.apply_versor(M, cga.up(x))), rot.apply(x) + t, atol=1e-12)
    assert_allclose(cga.transform_points(M, x), rot.apply(x) + t, atol=1e-12)


def test_translator_is_the_exponential_of_eq_13(rng):
    t = rng.normal(size=(50, 3))
    B = -0.5 * cga.outer_product(cga.vectors(t), cga.einf)
    assert_allclose(cga.exp(B), cga.translator(t), atol=1e-14)


def test_sandwich_matches_clifford(rng):
    M = random_motor(rng, 100)
    X = rng.normal(size=(100, 32))
    ref = np.array([value(mv(m) * mv(x) * ~mv(m)) for m, x in zip(M, X, strict=True)])
    assert_allclose(cga.apply_versor(M, X), ref, atol=1e-10)


def test_transform_points_single_motor_equals_the_generic_sandwich(rng):
    M = random_motor(rng, 1)[0]
    x = rng.normal(size=(500, 3))
    expected = cga.down(cga.apply_versor(M, cga.up(x)))
    assert_allclose(cga.transform_points(M, x), expected, atol=1e-12)
    assert_allclose(cga.transform_points(2.0 * M, x), expected, atol=1e-12)  # any weight


def test_transform_points_refuses_non_finite(rng):
    M = random_motor(rng, 1)[0]
    x = rng.normal(size=(10, 3))
    x[3, 1] = np.nan
    with pytest.raises(ValueError, match="`points` to be finite"):
        cga.transform_points(M, x)
    bad = M.copy()
    bad[8] = np.inf
    with pytest.raises(ValueError, match="finite motor"):
        cga.transform_points(bad, x[:2])
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        cga.transform_points(M, np.zeros((4, 2)))


def test_exp_matches_clifford_on_general_bivectors(rng):
    # clifford's exp is a truncated Taylor series: accurate for small bivectors only
    B = random_bivector(rng, 300, scale=0.3)
    ref = np.array([value(clifford_exp(mv(b))) for b in B])
    assert_allclose(cga.exp(B), ref, atol=1e-12)


def test_exp_matches_a_pade_matrix_exponential(rng):
    """Large general bivectors: scipy's expm of the 4×4 complex representation."""
    B = random_bivector(rng, 1000, scale=1.5)
    ref = np.array([_from_matrix(expm(_to_matrix(b))) for b in B])
    assert_allclose(cga.exp(B), ref, atol=1e-12 * np.abs(ref).max())


def test_exp_of_special_bivectors(rng):
    # isoclinic e12 + e34 (λ1 = λ2) and boosts e45 (squares to +1)
    B = np.zeros((3, 32))
    B[0, 6], B[0, 13] = 0.8, 0.8
    B[1, 15] = 0.9
    B[2, 9], B[2, 11] = 0.5, -1.3
    ref = np.array([value(clifford_exp(mv(b))) for b in B])
    assert_allclose(cga.exp(B), ref, atol=1e-12)


def test_exp_refuses_non_bivectors():
    with pytest.raises(ValueError, match="bivector"):
        cga.exp(cga.E1)


@pytest.mark.parametrize(
    "degrees", [0.0, 1e-9, 1e-4, 0.5, 30.0, 90.0, 179.0, 179.999, 179.9999999, 180.0]
)
def test_log_round_trips_over_the_whole_angle_range(degrees, rng):
    axis = rng.normal(size=(50, 3))
    M = cga.motor(cga.rotor(axis, np.radians(degrees)), rng.normal(size=(50, 3)))
    _same_up_to_sign(cga.exp(cga.log(M)), M, atol=1e-12)
    _same_up_to_sign(cga.exp(cga.log(-M)), M, atol=1e-12)


def test_log_of_pure_translation(rng):
    t = rng.normal(size=(20, 3))
    B = cga.log(cga.translator(t))
    assert_allclose(B, -0.5 * cga.outer_product(cga.vectors(t), cga.einf), atol=1e-15)


def test_log_agrees_with_cliffords_general_logarithm(rng):
    M = random_motor(rng, 200, angle=rng.uniform(-3.0, 3.0, 200))
    ours = cga.log(M)
    for b, m in zip(ours, M, strict=True):
        ref = value(general_logarithm(mv(m)))
        # both logs must generate the same motion; compare motors up to sign
        _same_up_to_sign(cga.exp(ref[None]), cga.exp(b[None]), atol=1e-9)
    assert_allclose(cga.grade(ours, 2), ours, atol=0)


def test_log_is_continuous_through_half_turn(rng):
    axis = rng.normal(size=3)
    t = rng.normal(size=3)
    angles = np.radians([179.9, 179.99, 180.0, 180.01, 180.1])
    x = rng.normal(size=(5, 3))
    for a in angles:
        M = cga.motor(cga.rotor(axis, a), t)
        half = cga.exp(0.5 * cga.log(M))  # the square root of M is a motor
        twice = cga.geometric_product(half, half)
        _same_up_to_sign(twice[None], M[None], atol=1e-12)
        assert_allclose(cga.transform_points(twice, x), cga.transform_points(M, x), atol=1e-12)


def test_screw_motor_is_eq_29(rng):
    p = rng.normal(size=(100, 3))
    n = rng.normal(size=(100, 3))
    theta = rng.uniform(-3, 3, 100)
    slide = rng.normal(size=100)
    M = cga.screw_motor(p, n, theta, slide)
    unit = n / np.linalg.norm(n, axis=1, keepdims=True)
    x = rng.normal(size=(100, 3))
    rot = Rotation.from_rotvec(unit * theta[:, None])
    expected = rot.apply(x - p) + p + unit * slide[:, None]
    assert_allclose(cga.transform_points(M, x), expected, atol=1e-12)
    point, direction, angle, s = cga.screw_parameters(M)
    sign = np.sign(np.sum(direction * unit, axis=1))
    # the axis is the same line, angle and slide carry the direction's sign
    assert_allclose(np.abs(np.sum(direction * unit, axis=1)), 1.0, atol=1e-9)
    assert_allclose(angle * sign, np.where(theta * sign < 0, 0, 1) * theta, atol=1e-9)
    assert_allclose(s * sign, slide, atol=1e-9)
    offset = point - p
    assert_allclose(np.cross(offset, unit), 0.0, atol=1e-9)


unit_axes = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)
angles = st.floats(-np.pi, np.pi, allow_nan=False)
shifts = st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3)


@given(unit_axes, angles, shifts)
def test_motors_are_unit_and_preserve_distances(axis, angle, t):
    M = cga.motor(cga.rotor(axis, angle), t)
    one = cga.geometric_product(M, cga.reverse(M))
    assert_allclose(one, np.eye(32)[0], atol=1e-12)
    pts = np.array([[0.0, 0, 0], [1.0, 2, 3], [-2.0, 0.5, 1]])
    moved = cga.transform_points(M, pts)
    d0 = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    d1 = np.linalg.norm(moved[:, None] - moved[None], axis=-1)
    assert_allclose(d1, d0, atol=1e-11)


@given(unit_axes, st.floats(0, np.pi, allow_nan=False), shifts)
def test_exp_log_round_trip_property(axis, angle, t):
    M = cga.motor(cga.rotor(axis, angle), t)
    _same_up_to_sign(cga.exp(cga.log(M))[None], M[None], atol=1e-11)


def test_screw_fast_path_equals_the_general_formula(rng):
    from cga.versors import _exp_general, _exp_screw, _is_screw

    M = random_motor(rng, 500, angle=rng.uniform(-np.pi, np.pi, 500))
    B = cga.log(M)
    B[:5, [6, 7, 10]] *= 1e-9  # tiny rotations take the series
    assert _is_screw(B).all()
    assert_allclose(_exp_screw(B), _exp_general(B), atol=1e-12)
    general = random_bivector(rng, 10)
    assert not _is_screw(general).any()
