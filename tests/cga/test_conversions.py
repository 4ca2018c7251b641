"""Rotor/motor conversions: matrices, quaternions, dual quaternions (and eq. 21)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracle import random_motor
from scipy.spatial.transform import Rotation

import cga


def _sandwich_matrix(R):
    cols = [cga.apply_versor(R, cga.vectors(np.eye(3)[k]))[..., 1:4] for k in range(3)]
    return np.stack(cols, axis=-1)


def test_rotor_to_matrix_agrees_with_the_sandwich(rng):
    R = cga.rotor(rng.normal(size=(1000, 3)), rng.uniform(-np.pi, np.pi, 1000))
    assert_allclose(cga.rotor_to_matrix(R), _sandwich_matrix(R), atol=1e-12)


def test_paper_equation_21_is_the_transpose(rng):
    """Erratum: the printed eq. 21 is the transpose of the true rotor matrix."""
    R = cga.rotor(rng.normal(size=3), 1.1)
    u, a, b, c = R[0], R[10], -R[7], R[6]  # R = u + a e23 + b e31 + c e12 (eq. 17)
    printed = np.array(
        [
            [1 - 2 * b * b - 2 * c * c, 2 * a * b - 2 * u * c, 2 * a * c + 2 * u * b],
            [2 * b * a + 2 * u * c, 1 - 2 * a * a - 2 * c * c, 2 * b * c - 2 * u * a],
            [2 * c * a - 2 * u * b, 2 * b * c + 2 * u * a, 1 - 2 * a * a - 2 * b * b],
        ]
    )
    true = cga.rotor_to_matrix(R)
    assert_allclose(printed.T, true, atol=1e-12)
    assert np.abs(printed - true).max() > 1e-3


def test_matrix_round_trips_including_half_turns(rng):
    axes = rng.normal(size=(500, 3))
    angles = np.concatenate([rng.uniform(0, np.pi, 497), [np.pi, np.pi - 1e-9, 0.0]])
    m = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True) * angles[:, None])
    R = cga.matrix_to_rotor(m.as_matrix())
    assert_allclose(cga.rotor_to_matrix(R), m.as_matrix(), atol=1e-12)
    q = cga.matrix_to_quaternion(m.as_matrix())
    ref = m.as_quat()
    sign = np.sign(np.sum(q * ref, axis=1, keepdims=True))
    assert_allclose(q * sign, ref, atol=1e-12)


def test_rotor_quaternion_correspondence(rng):
    q = Rotation.random(200, random_state=1).as_quat()
    R = cga.quaternion_to_rotor(q)
    assert_allclose(cga.rotor_to_quaternion(R), q, atol=1e-15)
    # bivector coefficients are minus the quaternion's vector part (e23, e31, e12)
    assert_allclose(R[:, 10], -q[:, 0], atol=1e-15)
    assert_allclose(-R[:, 7], -q[:, 1], atol=1e-15)
    assert_allclose(R[:, 6], -q[:, 2], atol=1e-15)


def test_motor_matrix4_round_trip_and_action(rng):
    M = random_motor(rng, 300)
    m4 = cga.motor_to_matrix4(M)
    x = rng.normal(size=(300, 3))
    expected = cga.down(cga.apply_versor(M, cga.up(x)))
    assert_allclose(np.einsum("nij,nj->ni", m4[:, :3, :3], x) + m4[:, :3, 3], expected, atol=1e-12)
    back = cga.matrix4_to_motor(m4)
    sign = np.sign(np.sum(back * M, axis=1, keepdims=True))
    assert_allclose(back * sign, M, atol=1e-12)


def test_motor_translation_is_the_image_of_the_origin(rng):
    M = random_motor(rng, 100)
    assert_allclose(
        cga.motor_translation(M), cga.transform_points(M, np.zeros((100, 3))), atol=1e-12
    )


def test_dual_quaternion_matches_the_textbook_formula(rng):
    rot = Rotation.random(200, random_state=2)
    t = rng.normal(size=(200, 3))
    M = cga.motor(cga.quaternion_to_rotor(rot.as_quat()), t)
    dq = cga.motor_to_dual_quaternion(M)
    qr = rot.as_quat()
    # q_d = ½ t q_r, Hamilton product with t = (t, 0)
    x, y, z, w = qr.T
    tx, ty, tz = t.T
    qd = 0.5 * np.stack(
        [
            tx * w + ty * z - tz * y,
            ty * w + tz * x - tx * z,
            tz * w + tx * y - ty * x,
            -(tx * x + ty * y + tz * z),
        ],
        axis=1,
    )
    sign = np.sign(np.sum(dq[:, :4] * qr, axis=1, keepdims=True))
    assert_allclose(dq[:, :4] * sign, qr, atol=1e-12)
    assert_allclose(dq[:, 4:] * sign, qd, atol=1e-12)
    back = cga.dual_quaternion_to_motor(dq)
    assert_allclose(back, M * np.sign(np.sum(back * M, axis=1, keepdims=True)), atol=1e-12)


def test_motor_from_pose(rng):
    q = Rotation.random(10, random_state=3).as_quat()
    t = rng.normal(size=(10, 3))
    M = cga.motor_from_pose(q, t)
    x = rng.normal(size=(10, 3))
    assert_allclose(cga.transform_points(M, x), Rotation.from_quat(q).apply(x) + t, atol=1e-12)


def test_conversions_refuse_bad_input():
    with pytest.raises(ValueError, match="rotation"):
        cga.matrix_to_rotor(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="last row"):
        cga.matrix4_to_motor(np.ones((4, 4)))
    with pytest.raises(ValueError, match="nonzero"):
        cga.quaternion_to_rotor([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 4\)"):
        cga.quaternion_to_rotor([0.0, 0.0, 1.0])
