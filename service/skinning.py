"""Skinning: the hand model's rest skin moved by its joints' motions, one call per frame.

Every method takes the joint motions ``M_j = Pose_j · B_j⁻¹`` (bind pose ``B_j``) and
moves each vertex by a blend of the motions of its (up to four) joints:

``rigid``
    no blending: each vertex follows its dominant joint (cracks at the joints; the
    first column of the paper's Figs. 4–5).
``lbs``
    linear blend of the matrices, ``v' = (Σ wᵢ Mᵢ) v`` (eqs. 27–28); collapses at bent
    joints (the outer radius shrinks like cos(θ/2)) and candy-wraps under twist.
``dqs``
    dual quaternion blending (Kavan et al. 2008) with per-vertex hemisphere alignment
    to the dominant joint.
``cga``
    the paper's motor blending, eq. 31, in the relative form
    ``M_v = M_r · exp(Σ wᵢ log(M_r⁻¹ Mᵢ))`` (``r`` the vertex's dominant joint). The
    literal world-space form of eq. 31, ``exp(Σ wᵢ log Mᵢ)``, is not invariant to a
    global motion of the hand: it drifts by millimetres once the hand is rotated and
    breaks when a rotation passes 180° (the log's branch jumps). It is kept as
    ``cga-world`` so that the tests can show it failing; do not use it.

Eqs. 32–33 of the paper print a *sum of exponentials*; that is not eq. 31 (and not a
motor). This module follows eq. 31. Relative rotations of more than 180° between the
joints of one vertex are blended the short way round (as DQS does), which no real
finger joint reaches.

Joint motions come as ``(25, 4, 4)`` rigid matrices or ``(25, 32)`` CGA motors.
"""

from __future__ import annotations

import weakref
from typing import Final

import numpy as np

import cga
from service.errors import InvalidInput
from service.hand.joints import NUM_JOINTS
from service.hand.model import HandModel
from service.hand.transforms import invert_rigid

__all__ = ["METHODS", "Skinner", "joint_motions", "skin", "skinner_for"]

METHODS: Final = ("cga", "dqs", "lbs", "rigid", "cga-world")


def joint_motions(model: HandModel, poses: np.ndarray) -> np.ndarray:
    """``M_j = Pose_j · B_j⁻¹`` for every joint, ``(25, 4, 4)`` rigid matrices.

    Parameters
    ----------
    model : HandModel
    poses : (25, 4, 4) float64
        World pose of each joint (joint frame → world), e.g. from
        :func:`service.hand.pose.parse_joint_poses` or forward kinematics.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (NUM_JOINTS, 4, 4):
        raise InvalidInput(f"expected joint poses of shape (25, 4, 4), got {poses.shape}")
    return poses @ _inverse_bind(model)


_INVERSE_BINDS: weakref.WeakKeyDictionary[HandModel, np.ndarray] = weakref.WeakKeyDictionary()


def _inverse_bind(model: HandModel) -> np.ndarray:
    """``B_j⁻¹`` of a model's joints (cached per model; read-only)."""
    inv = _INVERSE_BINDS.get(model)
    if inv is None:
        inv = invert_rigid(model.bind)
        inv.flags.writeable = False
        _INVERSE_BINDS[model] = inv
    return inv


def _as_matrices(motions: np.ndarray) -> np.ndarray:
    m = np.asarray(motions, dtype=np.float64)
    if m.shape == (NUM_JOINTS, 32):
        return cga.motor_to_matrix4(m)
    if m.shape == (NUM_JOINTS, 4, 4):
        return m
    raise InvalidInput(
        f"expected joint motions of shape (25, 4, 4) or (25, 32), got {tuple(m.shape)}"
    )


def _as_motors(motions: np.ndarray) -> np.ndarray:
    m = np.asarray(motions, dtype=np.float64)
    if m.shape == (NUM_JOINTS, 32):
        return m
    return cga.matrix4_to_motor(_as_matrices(m))


class Skinner:
    """Per-model precomputation for :meth:`skin` (built once, reused every frame).

    Works component-first (``(3, V)`` rows) so that every step is a BLAS product or a
    short run of whole-array arithmetic. Holds the ``(25, V)`` weight matrix for
    ``lbs`` and ``dqs``; for ``cga`` the distinct (dominant joint, other joint) pairs of
    the model with a weight matrix over them, so that a frame takes P motor logs
    (P ≈ 60 for the built-in hand), not 4 V, and exponentials only for the vertices
    that blend.
    """

    def __init__(self, model: HandModel) -> None:
        self.model = model
        v = np.asarray(model.vertices, dtype=np.float64)
        w, j = model.weights, model.weight_joints
        nv = len(v)
        self.rest_t = np.ascontiguousarray(v.T)
        dense = np.zeros((NUM_JOINTS, nv))
        np.add.at(dense, (j.ravel(), np.repeat(np.arange(nv), 4)), w.ravel())
        self.dense_t = dense
        self.dominant = j[:, 0].copy()
        # the distinct (dominant, other) joint pairs of the vertices that blend
        mixed = (w[:, 1:] > 0).any(axis=1)
        self.mixed = np.flatnonzero(mixed)
        self.rest_mixed_t = np.ascontiguousarray(v[mixed].T)
        pair_key = self.dominant[:, None] * NUM_JOINTS + j  # (V, 4)
        used = (w > 0) & (j != self.dominant[:, None])
        keys, inverse = np.unique(pair_key[used], return_inverse=True)
        self.pair_root = keys // NUM_JOINTS
        self.pair_other = keys % NUM_JOINTS
        pair_w = np.zeros((len(keys), nv))
        np.add.at(pair_w, (inverse, np.nonzero(used)[0]), w[used])
        self.pair_weights_t = np.ascontiguousarray(pair_w[:, mixed])  # (P, V_mixed)
        # cga works on the vertices reordered blending first, then the rigid ones, so
        # that a frame's local positions are one concatenation; ``unorder`` maps back
        order = np.concatenate([self.mixed, np.flatnonzero(~mixed)])
        self.rest_rigid_t = np.ascontiguousarray(v[order[len(self.mixed) :]].T)
        self.dominant_ordered = self.dominant[order]
        self.unorder = np.argsort(order)

    def skin(self, motions: np.ndarray, method: str = "cga") -> np.ndarray:
        """Skinned vertices ``(V, 3)`` for joint motions ``(25, 4, 4)`` or ``(25, 32)``."""
        if method == "lbs":
            out = self._lbs(_as_matrices(motions))
        elif method == "cga":
            return self._cga(_as_matrices(motions))  # already (V, 3)
        elif method == "dqs":
            out = self._dqs(_as_motors(motions))
        elif method == "rigid":
            out = self._rigid(_as_matrices(motions))
        elif method == "cga-world":
            out = self._cga_world(_as_motors(motions))
        else:
            choices = list(METHODS[:4])
            raise InvalidInput(f"expected `skinning` to be one of {choices}, got {method!r}")
        return np.ascontiguousarray(out.T)

    # -- methods (component-first: every array here is (3, V) or (12, V)) ----------

    @staticmethod
    def _apply(rows: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Per-vertex 3×4 matrices ``rows (12, V)`` (row-major entries) on ``x (3, V)``."""
        r = rows.reshape(3, 4, -1)
        out = r[:, 0] * x[0]
        out += r[:, 1] * x[1]
        out += r[:, 2] * x[2]
        out += r[:, 3]
        return out

    def _lbs(self, mats: np.ndarray) -> np.ndarray:
        blended = mats[:, :3, :].reshape(NUM_JOINTS, 12).T @ self.dense_t  # (12, V)
        return self._apply(blended, self.rest_t)

    def _rigid(self, mats: np.ndarray) -> np.ndarray:
        rows = mats[:, :3, :].reshape(NUM_JOINTS, 12).T[:, self.dominant]
        return self._apply(rows, self.rest_t)

    def _cga(self, mats: np.ndarray) -> np.ndarray:
        # logs of the relative motions M_r⁻¹ M_j of the model's (dominant, other) pairs
        rot, t = mats[:, :3, :3], mats[:, :3, 3:]
        rt_root = np.swapaxes(rot[self.pair_root], 1, 2)
        rel_rot = rt_root @ rot[self.pair_other]
        rel_t = (rt_root @ (t[self.pair_other] - t[self.pair_root]))[..., 0]
        xi_pairs = cga.rigid_log_coordinates(rel_rot, rel_t)  # (P, 6)
        xi = xi_pairs.T @ self.pair_weights_t  # (6, V_mixed): Σ wᵢ log(M_r⁻¹ Mᵢ)
        # local positions in the blending-first order, then each vertex's dominant motion
        local = np.concatenate(
            [cga.apply_exp_coordinates_soa(xi, self.rest_mixed_t), self.rest_rigid_t], axis=1
        )
        rows = np.ascontiguousarray(mats[:, :3, :].reshape(NUM_JOINTS, 12).T)  # (12, 25)
        moved = self._apply(rows.take(self.dominant_ordered, axis=1), local)
        return moved.T.take(self.unorder, axis=0)  # (V, 3), model order

    def _cga_world(self, motors: np.ndarray) -> np.ndarray:
        xi = cga.log_coordinates(motors).T @ self.dense_t
        return cga.apply_exp_coordinates_soa(xi, self.rest_t)

    def _dqs(self, motors: np.ndarray) -> np.ndarray:
        dq = cga.motor_to_dual_quaternion(motors)  # (25, 8): [q_r xyzw, q_d xyzw]
        blend = dq.T @ self.dense_t  # (8, V)
        # hemisphere alignment: flip a joint whose rotation is on the other side of the
        # vertex's dominant joint's (only the blending vertices have other joints)
        flip = np.einsum("pi,pi->p", dq[self.pair_root, :4], dq[self.pair_other, :4]) < 0
        if flip.any():
            correction = (2.0 * flip[:, None] * dq[self.pair_other]).T @ self.pair_weights_t
            blend[:, self.mixed] -= correction
        blend /= np.sqrt(blend[0] ** 2 + blend[1] ** 2 + blend[2] ** 2 + blend[3] ** 2)
        x, y, z, w, dx, dy, dz, dw = blend
        p0, p1, p2 = self.rest_t
        # v' = v + 2w (q × v) + 2 q × (q × v) + t,  t = 2 (w d − dw q + q × d)
        c0, c1, c2 = y * p2 - z * p1, z * p0 - x * p2, x * p1 - y * p0
        e0, e1, e2 = y * c2 - z * c1, z * c0 - x * c2, x * c1 - y * c0
        t0 = 2 * (w * dx - dw * x + y * dz - z * dy)
        t1 = 2 * (w * dy - dw * y + z * dx - x * dz)
        t2 = 2 * (w * dz - dw * z + x * dy - y * dx)
        return np.stack(
            [p0 + 2 * (w * c0 + e0) + t0, p1 + 2 * (w * c1 + e1) + t1, p2 + 2 * (w * c2 + e2) + t2]
        )


_SKINNERS: weakref.WeakKeyDictionary[HandModel, Skinner] = weakref.WeakKeyDictionary()


def skinner_for(model: HandModel) -> Skinner:
    """The cached :class:`Skinner` of a model (built on first use)."""
    s = _SKINNERS.get(model)
    if s is None:
        s = _SKINNERS[model] = Skinner(model)
    return s


def skin(model: HandModel, joint_motors: np.ndarray, method: str = "cga") -> np.ndarray:
    """Skin the whole hand in one call.

    Parameters
    ----------
    model : HandModel
    joint_motors : (25, 4, 4) or (25, 32) float64
        ``M_j = Pose_j · B_j⁻¹`` as rigid matrices or CGA motors
        (see :func:`joint_motions`).
    method : {"cga", "dqs", "lbs", "rigid", "cga-world"}

    Returns
    -------
    (V, 3) float64
        Skinned vertex positions, world coordinates.
    """
    return skinner_for(model).skin(joint_motors, method)
