"""Small batched helpers for rigid transforms: quaternions and 4x4 matrices.

Quaternions are ``[x, y, z, w]`` (WebXR ``DOMPointReadOnly`` order, scalar last).
Matrices are 4x4 homogeneous, acting on column vectors (``p' = T @ [p, 1]``);
WebXR's ``XRRigidTransform.matrix`` is the same matrix stored column-major.
"""

from __future__ import annotations

import numpy as np

import cga

__all__ = [
    "axis_angle_matrix",
    "invert_rigid",
    "is_rigid",
    "matrix_to_quaternion",
    "orthonormalize",
    "pose_matrix",
    "quaternion_to_matrix",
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


def is_rigid(t: np.ndarray, atol: float = 1e-6) -> np.ndarray:
    """Whether each 4x4 matrix is a proper rigid transform.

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
    r = t[..., :3, :3]
    eye = np.eye(3)
    ortho = np.all(np.abs(np.swapaxes(r, -1, -2) @ r - eye) <= atol, axis=(-1, -2))
    det = np.abs(np.linalg.det(r) - 1.0) <= atol
    row = np.all(np.abs(t[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) <= atol, axis=-1)
    finite = np.all(np.isfinite(t), axis=(-1, -2))
    return ortho & det & row & finite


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
