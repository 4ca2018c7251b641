"""service.hand.transforms: the one rigidity check and what is built on it."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.transform import Rotation

import cga
from service.errors import InvalidInput
from service.hand import transforms
from service.hand.transforms import is_rigid, rigid_parts, rigidity, rotation_quaternions


def _rigid(rng) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.normal(size=3)
    return m


def test_rigidity_names_what_fails_first(rng):
    m = _rigid(rng)
    assert rigidity(m, 1e-6) == transforms.RIGID
    for verdict, (where, value) in {
        transforms.NOT_FINITE: ((1, 2), np.nan),
        transforms.WRONG_LAST_ROW: ((3, 0), 2e-6),
    }.items():
        broken = m.copy()
        broken[where] = value
        assert rigidity(broken, 1e-6) == verdict
    scaled = m.copy()
    scaled[:3, :3] *= 1.0 + 1e-5  # RᵀR − I about 2e-5
    assert rigidity(scaled, 1e-6) == transforms.NOT_ORTHONORMAL
    mirrored = m.copy()
    mirrored[:3, 0] *= -1.0  # orthonormal, det -1
    assert rigidity(mirrored, 1e-6) == transforms.NOT_PROPER
    # within the tolerance, and a deviation larger than it but within a looser one
    nearly = m.copy()
    nearly[3, 0] = 0.5e-6
    assert rigidity(nearly, 1e-6) == transforms.RIGID
    nearly[3, 0] = 5e-4
    assert rigidity(nearly, 1e-6) == transforms.WRONG_LAST_ROW
    assert rigidity(nearly, 1e-3) == transforms.RIGID


def test_is_rigid_is_the_check_over_a_batch(rng):
    batch = np.stack([_rigid(rng) for _ in range(6)]).reshape(2, 3, 4, 4)
    batch[1, 2, :3, :3] *= 1.01  # scaled
    batch[0, 1, 3, 3] = np.inf
    want = np.array([[True, False, True], [True, True, False]])
    assert_array_equal(is_rigid(batch), want)
    assert is_rigid(batch[0, 0]).shape == () and bool(is_rigid(batch[0, 0]))


def test_rigid_parts_splits_a_checked_matrix(rng):
    m = _rigid(rng)
    rotation, shift = rigid_parts(m)
    assert_array_equal(rotation, m[:3, :3])
    assert_array_equal(shift, m[:3, 3])
    with pytest.raises(InvalidInput, match=r"an object pose to have shape \(4, 4\), got \(3, 4\)"):
        rigid_parts(m[:3], "an object pose")
    bad = {
        "finite": (np.nan, (1, 2)),
        "finite ": (np.inf, (0, 3)),
        "rigid": (1e-5, (3, 0)),
        "rigid ": (1.0 + 1e-5, (1, 1)),
    }
    for message, (value, where) in bad.items():
        broken = m.copy()
        broken[where] = value
        with pytest.raises(InvalidInput, match=message.strip()):
            rigid_parts(broken)
    mirrored = m.copy()
    mirrored[:3, 0] *= -1.0
    with pytest.raises(InvalidInput, match="rigid"):
        rigid_parts(mirrored)
    nearly = m.copy()
    nearly[3, 0] = 0.5e-6  # within the tolerance
    rigid_parts(nearly)


def test_rotation_quaternions_are_cgas_bit_for_bit_and_scipys_rotation():
    """The kernel gives cga.matrix_to_quaternion's numbers exactly (random rotations,
    their float32 roundings, and the exact quarter and half turns where Shepperd's
    candidates tie), each the rotation scipy reads from the matrix."""
    quarter = [
        Rotation.from_euler(axis, angle, degrees=True).as_matrix()
        for axis in "xyz"
        for angle in (45, 90, 135, 180, 270, -90)
    ]
    random = Rotation.random(2000, random_state=7).as_matrix()
    for m in (np.array([np.eye(3), *quarter]), random, random.astype(np.float32).astype(float)):
        q = rotation_quaternions(np.ascontiguousarray(m))
        assert_array_equal(q, np.array([cga.matrix_to_quaternion(r) for r in m]))
        expected = Rotation.from_matrix(m).as_quat()
        sign = np.sign(np.sum(q * expected, axis=1, keepdims=True))
        assert_allclose(q, sign * expected, atol=1e-6)
