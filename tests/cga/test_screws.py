"""Screw coordinates of motor logs and their closed-form exponential on points."""

import numpy as np
from numpy.testing import assert_allclose
from oracle import random_motor

import cga


def test_log_coordinates_read_the_log(rng):
    M = random_motor(rng, 200)
    xi = cga.log_coordinates(M)
    B = np.zeros((200, 32))
    w, v = xi[:, :3], xi[:, 3:]
    # log M = −½ (ω I₃ + v ∧ e∞); ω I₃ = ω1 e23 + ω2 e31 + ω3 e12
    B[:, 10], B[:, 7], B[:, 6] = -0.5 * w[:, 0], 0.5 * w[:, 1], -0.5 * w[:, 2]
    B -= 0.5 * cga.outer_product(cga.vectors(v), cga.einf)
    assert_allclose(B, cga.log(M), atol=1e-14)
    assert np.all(np.linalg.norm(w, axis=1) <= np.pi + 1e-12)


def test_apply_exp_coordinates_equals_exp_then_transform(rng):
    xi = np.concatenate([rng.uniform(-3, 3, (500, 3)), rng.normal(size=(500, 3))], axis=1)
    xi[:20, :3] *= 1e-6  # the series branch
    x = rng.normal(size=(500, 3))
    B = np.zeros((500, 32))
    w, v = xi[:, :3], xi[:, 3:]
    B[:, 10], B[:, 7], B[:, 6] = -0.5 * w[:, 0], 0.5 * w[:, 1], -0.5 * w[:, 2]
    B -= 0.5 * cga.outer_product(cga.vectors(v), cga.einf)
    expected = cga.down(cga.apply_versor(cga.exp(B), cga.up(x)))
    assert_allclose(cga.apply_exp_coordinates(xi, x), expected, atol=1e-12)


def test_log_then_exp_coordinates_round_trip(rng):
    M = random_motor(rng, 300, angle=rng.uniform(-np.pi, np.pi, 300))
    x = rng.normal(size=(300, 3))
    assert_allclose(
        cga.apply_exp_coordinates(cga.log_coordinates(M), x),
        cga.transform_points(M, x),
        atol=1e-12,
    )


def test_rigid_log_coordinates_equal_the_motor_log(rng):
    angles = np.concatenate([rng.uniform(-np.pi, np.pi, 995), [0.0, 1e-9, np.pi, -np.pi, 3.14159]])
    M = random_motor(rng, 1000, angle=angles)
    m4 = cga.motor_to_matrix4(M)
    ours = cga.rigid_log_coordinates(m4[:, :3, :3], m4[:, :3, 3])
    ref = cga.log_coordinates(M)
    # at exactly 180° the axis sign is free: compare the motions they generate
    x = rng.normal(size=(1000, 3))
    assert_allclose(cga.apply_exp_coordinates(ours, x), cga.transform_points(M, x), atol=1e-12)
    half_turn = np.abs(np.linalg.norm(ref[:, :3], axis=1) - np.pi) < 1e-6
    assert_allclose(ours[~half_turn], ref[~half_turn], atol=1e-12)
