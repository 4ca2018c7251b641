"""Small batched helpers for rigid transforms: quaternions and 4x4 matrices.

Quaternions are ``[x, y, z, w]`` (WebXR ``DOMPointReadOnly`` order, scalar last).
Matrices are 4x4 homogeneous, acting on column vectors (``p' = T @ [p, 1]``);
WebXR's ``XRRigidTransform.matrix`` is the same matrix stored column-major.

:func:`rigidity` is the engine's one rigidity check (of a hand model's bind matrices,
:func:`is_rigid`; of a client's matrix pose, :func:`service.hand.pose.rigid_matrix`;
of an object's pose in a collision query, :func:`rigid_parts`).
"""

from __future__ import annotations

import numpy as np

import cga
from service.errors import InvalidInput
from service.jit import kernel

__all__ = [
    "NOT_FINITE",
    "NOT_ORTHONORMAL",
    "NOT_PROPER",
    "RIGID",
    "RIGID_ATOL",
    "WRONG_LAST_ROW",
    "axis_angle_matrix",
    "invert_rigid",
    "is_rigid",
    "matrix_to_quaternion",
    "orthonormalize",
    "pose_matrix",
    "quaternion_to_matrix",
    "rigid_parts",
    "rigidity",
    "rotation_quaternions",
    "transform_points",
]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions (normalised here; a zero quaternion gives NaN).

    Parameters
    ----------
    q : (..., 4) float64
        Quaternions ``[x, y, z, w]``.

    Returns
    -------
    (..., 3, 3) float64
    """
    q = np.asarray(q, dtype=np.float64)
    return cga.quaternion_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[x, y, z, w]`` with ``w >= 0`` of rotation matrices.

    Parameters
    ----------
    m : (..., 3, 3) or (..., 4, 4) float64
        Rotation matrices (the upper-left 3x3 block of a 4x4 is used); checked.

    Returns
    -------
    (..., 4) float64
    """
    q = cga.matrix_to_quaternion(np.asarray(m, dtype=np.float64)[..., :3, :3])
    return np.where(q[..., 3:] < 0, -q, q)


@kernel
def rotation_quaternions(m):
    """Unit quaternions ``(N, 4)`` ``[x, y, z, w]`` of rotation matrices ``(N, 3, 3)``
    (contiguous float64): :func:`cga.matrix_to_quaternion`'s numbers (Shepperd's method,
    the candidate of the largest of ``m00, m11, m22, trace``, the first on a tie),
    without its rotation check (the engine's poses are rigid: a 1e-6 drift must not
    stop a frame) and without its array overhead (about 0.15 ms a call for one pose)."""
    n = m.shape[0]
    out = np.empty((n, 4))
    for i in range(n):
        m00, m01, m02 = m[i, 0, 0], m[i, 0, 1], m[i, 0, 2]
        m10, m11, m12 = m[i, 1, 0], m[i, 1, 1], m[i, 1, 2]
        m20, m21, m22 = m[i, 2, 0], m[i, 2, 1], m[i, 2, 2]
        tr = m00 + m11 + m22
        if m00 >= m11 and m00 >= m22 and m00 >= tr:
            q = (1 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12)
        elif m11 >= m22 and m11 >= tr:
            q = (m01 + m10, 1 - m00 + m11 - m22, m12 + m21, m02 - m20)
        elif m22 >= tr:
            q = (m02 + m20, m12 + m21, 1 - m00 - m11 + m22, m10 - m01)
        else:
            q = (m21 - m12, m02 - m20, m10 - m01, 1 + tr)
        norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        for k in range(4):
            out[i, k] = q[k] / norm
    return out


def pose_matrix(position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """Homogeneous rigid transforms from positions and quaternions.

    Parameters
    ----------
    position : (..., 3) float64
    orientation : (..., 4) float64
        ``[x, y, z, w]``.

    Returns
    -------
    (..., 4, 4) float64
    """
    position = np.asarray(position, dtype=np.float64)
    r = quaternion_to_matrix(orientation)
    shape = np.broadcast_shapes(position.shape[:-1], r.shape[:-2])
    out = np.zeros((*shape, 4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = position
    out[..., 3, 3] = 1.0
    return out


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices about unit axes (Rodrigues).

    Parameters
    ----------
    axis : (..., 3) float64
        Rotation axes (normalised here).
    angle : (...) float64
        Angles in radians, right-hand rule.

    Returns
    -------
    (..., 3, 3) float64
    """
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.asarray(angle, dtype=np.float64)
    half = 0.5 * angle
    q = np.concatenate([axis * np.sin(half)[..., None], np.cos(half)[..., None]], axis=-1)
    return quaternion_to_matrix(q)


def invert_rigid(t: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms, ``[R, p] -> [R^T, -R^T p]``.

    Parameters
    ----------
    t : (..., 4, 4) float64

    Returns
    -------
    (..., 4, 4) float64
    """
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros_like(t)
    rt = np.swapaxes(t[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


RIGID_ATOL = 1e-6
"""Tolerance of :func:`is_rigid` and :func:`rigid_parts` (matrices the engine itself
made, or a caller's: rounding only)."""

#: :func:`rigidity`'s verdicts: rigid, or what failed first.
RIGID, NOT_FINITE, WRONG_LAST_ROW, NOT_ORTHONORMAL, NOT_PROPER = 0, 1, 2, 3, 4


@kernel
def rigidity(m, tol):
    """Whether the (4, 4) float64 matrix ``m`` is a rigid transform within ``tol``.

    Returns :data:`RIGID` (0), or what failed first: :data:`NOT_FINITE` (a value is
    NaN or infinite), :data:`WRONG_LAST_ROW` (an entry of the last row is more than
    ``tol`` off ``[0, 0, 0, 1]``), :data:`NOT_ORTHONORMAL` (an entry of ``RᵀR − I``
    exceeds ``tol``: scaled or sheared) or :data:`NOT_PROPER` (``|det R − 1|`` exceeds
    ``tol``: a reflection).
    """
    for a in range(4):
        for b in range(4):
            if not m[a, b] - m[a, b] == 0.0:  # NaN or infinity
                return NOT_FINITE
    for b in range(4):
        if not abs(m[3, b] - (1.0 if b == 3 else 0.0)) <= tol:
            return WRONG_LAST_ROW
    for a in range(3):
        for b in range(3):
            g = m[0, a] * m[0, b] + m[1, a] * m[1, b] + m[2, a] * m[2, b]
            if not abs(g - (1.0 if a == b else 0.0)) <= tol:
                return NOT_ORTHONORMAL
    det = (
        m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
        - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
        + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
    )
    return RIGID if abs(det - 1.0) <= tol else NOT_PROPER


def is_rigid(t: np.ndarray, atol: float = RIGID_ATOL) -> np.ndarray:
    """Whether each 4x4 matrix is a proper rigid transform (:func:`rigidity`).

    Parameters
    ----------
    t : (..., 4, 4) float64
    atol : float
        Tolerance on ``R^T R = I``, ``det R = 1`` and the last row ``[0, 0, 0, 1]``.

    Returns
    -------
    (...) bool
    """
    t = np.asarray(t, dtype=np.float64)
    flat = np.ascontiguousarray(t.reshape(-1, 4, 4))
    verdicts = [rigidity(m, float(atol)) == RIGID for m in flat]
    return np.array(verdicts, dtype=bool).reshape(t.shape[:-2])


def rigid_parts(transform, what: str = "the transform") -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``(3, 3)`` and translation ``(3,)`` of a rigid 4×4 matrix, checked
    (:func:`rigidity` within :data:`RIGID_ATOL`); ``what`` names it in the error
    message."""
    matrix = np.ascontiguousarray(transform, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise InvalidInput(f"expected {what} to have shape (4, 4), got {matrix.shape}")
    verdict = rigidity(matrix, RIGID_ATOL)
    if verdict == NOT_FINITE:
        raise InvalidInput(f"expected {what} to be finite, got NaN or infinity")
    if verdict != RIGID:
        raise InvalidInput(
            f"expected {what} to be rigid (rotation and translation, last row [0, 0, 0, 1])"
        )
    return matrix[:3, :3], matrix[:3, 3]


def orthonormalize(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rigid transforms (polar decomposition) and the factored-out scales.

    Parameters
    ----------
    t : (..., 4, 4) float64
        Affine transforms with a positive-determinant linear part.

    Returns
    -------
    rigid : (..., 4, 4) float64
        Same translation, rotation ``U V^T`` of the SVD ``A = U S V^T``.
    scale : (...) float64
        Cube root of ``det A`` (1 for a rigid input).
    """
    t = np.asarray(t, dtype=np.float64)
    a = t[..., :3, :3]
    u, s, vt = np.linalg.svd(a)
    r = u @ vt
    flip = np.linalg.det(r) < 0
    if np.any(flip):
        u = u.copy()
        u[flip, :, 2] *= -1.0
        r = u @ vt
    out = np.zeros_like(t)
    out[..., :3, :3] = r
    out[..., :3, 3] = t[..., :3, 3]
    out[..., 3, 3] = 1.0
    return out, np.cbrt(np.prod(s, axis=-1))


def transform_points(t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply 4x4 transforms to points.

    Parameters
    ----------
    t : (..., 4, 4) float64
    points : (..., 3) float64
        Broadcast against ``t``'s leading axes.

    Returns
    -------
    (..., 3) float64
    """
    t = np.asarray(t, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...j->...i", t[..., :3, :3], points) + t[..., :3, 3]
