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
``cor``
    the default: the joints' rotations blended as rotors about centres of rotation
    (:mod:`service.centres`): a knuckle's vertex (two joints, parent and child) turns
    about its foot on the bone's axis, a centre that a rule of the weights pulls
    toward the joint as the bone bends; every other vertex that blends about its
    optimised centre (Le & Hodgins 2016), precomputed once per model. It keeps
    ``cga``'s roundness under twist and invariance, the volume to 0.7 %, the outer
    side to 0.99 of the radius, and cuts the outward bulge of a bent joint to 1.7 %
    of the radius at 90° and 120° (``cga`` 13.9 % and 16.7 %), on the two-bone tube.

Eqs. 32–33 of the paper print a *sum of exponentials*; that is not eq. 31 (and not a
motor). This module follows eq. 31. Relative rotations of more than 180° between the
joints of one vertex are blended the short way round (as DQS does), which no real
finger joint reaches.

Joint motions come as ``(25, 4, 4)`` rigid matrices or ``(25, 32)`` CGA motors.
"""

from __future__ import annotations

import copy
from typing import Final

import numpy as np

import cga
from service.centres import carry_centres, centre_blend_kernel, joint_pivots, rotation_centres
from service.errors import InvalidInput
from service.hand.joints import NUM_JOINTS
from service.hand.model import HandModel
from service.hand.transforms import invert_rigid
from service.jit import kernel

__all__ = ["DEFAULT_METHOD", "METHODS", "Skinner", "inverse_binds", "joint_motions", "skin"]

METHODS: Final = ("cor", "cga", "dqs", "lbs", "rigid", "cga-world")
#: The method of a frame that names none.
DEFAULT_METHOD: Final = "cor"


def joint_motions(
    model: HandModel, poses: np.ndarray, *, inverse: np.ndarray | None = None
) -> np.ndarray:
    """``M_j = Pose_j · B_j⁻¹`` for every joint, ``(25, 4, 4)`` rigid matrices.

    Parameters
    ----------
    model : HandModel
    poses : (25, 4, 4) float64
        World pose of each joint (joint frame → world), e.g. from
        :func:`service.hand.pose.parse_joint_poses` or forward kinematics.
    inverse : (25, 4, 4) float64, optional
        The model's ``B_j⁻¹`` (:func:`inverse_binds`) when the caller holds them (a
        :class:`~service.prepared.PreparedHand` does); computed here otherwise.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (NUM_JOINTS, 4, 4):
        raise InvalidInput(f"expected joint poses of shape (25, 4, 4), got {poses.shape}")
    return poses @ (inverse_binds(model) if inverse is None else inverse)


def inverse_binds(model: HandModel) -> np.ndarray:
    """``B_j⁻¹`` of a model's joints, ``(25, 4, 4)``, read-only."""
    inv = invert_rigid(model.bind)
    inv.flags.writeable = False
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

    ``lbs``, ``dqs`` and ``rigid`` work component-first (``(3, V)`` rows), so that every
    step is a BLAS product or a short run of whole-array arithmetic, with the ``(25, V)``
    weight matrix. ``cga`` uses the distinct (dominant joint, other joint) pairs of the
    model and per vertex its pairs and weights, so that a frame takes P motor logs
    (P ≈ 60 for the built-in hand), not 4 V, and exponentials only for the vertices
    that blend; both steps are compiled loops (:data:`~service.jit.kernel`) with the
    closed forms of :func:`cga.rigid_log_coordinates` and
    :func:`cga.apply_exp_coordinates_soa`. ``cor`` uses each vertex's centre of rotation
    (``centres``, ``(V, 3)``, NaN for a vertex with one joint), computed here once, and
    its influences, and the pivot and bone axis of each knuckle's vertex
    (``pivot_child``, ``pivots``, ``pivot_axes``: :func:`service.centres.joint_pivots`),
    in one compiled loop (:func:`service.centres.centre_blend_kernel`).
    """

    def __init__(self, model: HandModel) -> None:
        self.model = model
        v = np.asarray(model.vertices, dtype=np.float64)
        w, j = model.weights, model.weight_joints
        nv = len(v)
        self.rest_t = np.ascontiguousarray(v.T)
        rows = np.repeat(np.arange(nv), j.shape[1])
        dense = np.bincount(j.ravel() * nv + rows, w.ravel(), minlength=NUM_JOINTS * nv)
        self.dense_t = dense.reshape(NUM_JOINTS, nv)
        self.dominant = j[:, 0].copy()
        # the distinct (dominant, other) joint pairs of the vertices that blend
        mixed = (w[:, 1:] > 0).any(axis=1)
        self.mixed = np.flatnonzero(mixed)
        pair_key = self.dominant[:, None] * NUM_JOINTS + j  # (V, 4)
        used = (w > 0) & (j != self.dominant[:, None])
        keys, inverse = np.unique(pair_key[used], return_inverse=True)
        self.pair_root = keys // NUM_JOINTS
        self.pair_other = keys % NUM_JOINTS
        owner = np.nonzero(used)[0]  # the vertex of each used influence (a mixed one)
        column = np.cumsum(mixed) - 1  # a mixed vertex's column among the mixed ones
        n_mixed = len(self.mixed)
        pair_w = np.bincount(
            inverse * n_mixed + column[owner], w[used], minlength=len(keys) * n_mixed
        )
        self.pair_weights_t = pair_w.reshape(len(keys), n_mixed)  # (P, V_mixed)
        # cga: per vertex, its distinct pairs in increasing order and their summed
        # weights, in slots 0, 1, ... (padded with pair -1)
        self.rest = np.ascontiguousarray(v)
        n_pairs = max(1, len(keys))
        vertex_pair, merged = np.unique(owner * n_pairs + inverse, return_inverse=True)
        summed = np.bincount(merged, weights=w[used], minlength=len(vertex_pair))
        vertex, pair = vertex_pair // n_pairs, vertex_pair % n_pairs
        slot = np.arange(len(vertex)) - np.searchsorted(vertex, vertex)
        width = max(1, int(slot.max(initial=-1)) + 1)
        self.vertex_pairs = np.full((nv, width), -1, dtype=np.int64)
        self.vertex_pair_weights = np.zeros((nv, width))
        self.vertex_pairs[vertex, slot] = pair
        self.vertex_pair_weights[vertex, slot] = summed
        # cor: each vertex's centre of rotation (NaN: it follows its dominant joint)
        self.weights = np.ascontiguousarray(w, dtype=np.float64)
        self.weight_joints = np.ascontiguousarray(j, dtype=np.int64)
        self.centres = rotation_centres(v, model.faces, self.weights, self.weight_joints)
        self.pivot_child, self.pivots, self.pivot_axes = joint_pivots(
            model.bind, self.weights, self.weight_joints
        )

    def for_rest(self, model: HandModel) -> Skinner:
        """The Skinner of ``model``, a model with this one's faces, weights and joints and
        other rest vertices (a model fitted to a tracked skeleton): this one's tables
        with the new rest skin, no rebuild; the centres of rotation are carried with
        their vertices (:func:`service.centres.carry_centres`), not computed again.

        Raises
        ------
        InvalidInput
            ``model``'s weights or weight joints differ from this Skinner's model's.
        """
        mine = self.model
        if not (
            model.weights.shape == mine.weights.shape
            and np.array_equal(model.weights, mine.weights)
            and np.array_equal(model.weight_joints, mine.weight_joints)
        ):
            raise InvalidInput(
                f"expected model '{model.id}' to have the weights of '{mine.id}' to share its "
                "skinning tables"
            )
        out = copy.copy(self)
        out.model = model
        v = np.asarray(model.vertices, dtype=np.float64)
        out.rest_t, out.rest = np.ascontiguousarray(v.T), np.ascontiguousarray(v)
        out.centres = carry_centres(
            self.centres, self.rest, out.rest, self.dominant, mine.bind, model.bind
        )
        out.pivot_child, out.pivots, out.pivot_axes = joint_pivots(
            model.bind, self.weights, self.weight_joints
        )
        return out

    def skin(self, motions: np.ndarray, method: str = DEFAULT_METHOD) -> np.ndarray:
        """Skinned vertices ``(V, 3)`` for joint motions ``(25, 4, 4)`` or ``(25, 32)``."""
        if method == "cor":
            mats = np.ascontiguousarray(_as_matrices(motions), dtype=np.float64)
            return centre_blend_kernel(
                mats, self.rest, self.centres, self.dominant, self.weights, self.weight_joints,
                self.pivot_child, self.pivots, self.pivot_axes,
            )  # fmt: skip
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
            choices = list(METHODS[:5])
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
        # logs of the relative motions M_r⁻¹ M_j of the model's (dominant, other) pairs,
        # then per vertex exp(Σ wᵢ log(M_r⁻¹ Mᵢ)) on the rest position and M_r on that
        mats = np.ascontiguousarray(mats, dtype=np.float64)
        n_pairs = self.pair_root.shape[0]
        xi, theta = np.empty((n_pairs, 6)), np.empty(n_pairs)
        if _pair_logs_kernel(mats, self.pair_root, self.pair_other, xi, theta):
            far = theta > _HALF_TURN
            _half_turn_logs(mats, self.pair_root[far], self.pair_other[far], xi, far)
        return _blend_kernel(
            mats, xi, self.rest, self.dominant, self.vertex_pairs, self.vertex_pair_weights
        )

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


#: :func:`cga.rigid_log_coordinates` hands rotations past this angle to the rotor log.
_HALF_TURN = 3.0
_TINY = 1e-300


@kernel
def _pair_logs_kernel(mats, root, other, xi, angles):
    """Screw coordinates ``xi (P, 6)`` of ``M_r⁻¹ M_o`` for the pairs ``(root, other)``
    of the rigid matrices ``mats (25, 4, 4)`` and their rotation angles ``angles (P,)``:
    the closed forms of :func:`cga.rigid_log_coordinates`. Returns whether an angle
    passes ``_HALF_TURN`` (those rows must then come from :func:`_half_turn_logs`)."""
    far = False
    m = np.empty((3, 3))
    for p in range(root.shape[0]):
        r, o = root[p], other[p]
        for i in range(3):
            for j in range(3):
                m[i, j] = mats[r, 0, i] * mats[o, 0, j] + mats[r, 1, i] * mats[o, 1, j]
                m[i, j] += mats[r, 2, i] * mats[o, 2, j]
        d0 = mats[o, 0, 3] - mats[r, 0, 3]
        d1 = mats[o, 1, 3] - mats[r, 1, 3]
        d2 = mats[o, 2, 3] - mats[r, 2, 3]
        t0 = mats[r, 0, 0] * d0 + mats[r, 1, 0] * d1 + mats[r, 2, 0] * d2
        t1 = mats[r, 0, 1] * d0 + mats[r, 1, 1] * d1 + mats[r, 2, 1] * d2
        t2 = mats[r, 0, 2] * d0 + mats[r, 1, 2] * d1 + mats[r, 2, 2] * d2
        sx = m[2, 1] - m[1, 2]
        sy = m[0, 2] - m[2, 0]
        sz = m[1, 0] - m[0, 1]
        two_sin = np.sqrt(sx * sx + sy * sy + sz * sz)
        two_cos = m[0, 0] + m[1, 1] + m[2, 2] - 1.0
        theta = np.arctan2(two_sin, two_cos)
        k = (theta + _TINY) / (two_sin + 2 * _TINY)
        w0, w1, w2 = k * sx, k * sy, k * sz
        half = 0.5 * theta
        alpha = (half + _TINY) / (np.tan(half) + _TINY)
        beta = (1.0 - alpha) / (theta * theta + _TINY)
        bt = beta * (t0 * w0 + t1 * w1 + t2 * w2)
        xi[p, 0], xi[p, 1], xi[p, 2] = w0, w1, w2
        xi[p, 3] = alpha * t0 + bt * w0 - 0.5 * (w1 * t2 - w2 * t1)
        xi[p, 4] = alpha * t1 + bt * w1 - 0.5 * (w2 * t0 - w0 * t2)
        xi[p, 5] = alpha * t2 + bt * w2 - 0.5 * (w0 * t1 - w1 * t0)
        angles[p] = theta
        far |= theta > _HALF_TURN
    return far


def _half_turn_logs(mats, root, other, xi, rows) -> None:
    """``xi[rows]``, the screw coordinates of ``M_r⁻¹ M_o`` for the pairs ``(root,
    other)``, from :func:`cga.rigid_log_coordinates` (the rotor log past a half turn)."""
    rt_root = np.swapaxes(mats[root, :3, :3], 1, 2)
    rel_rot = rt_root @ mats[other, :3, :3]
    rel_t = (rt_root @ (mats[other, :3, 3:] - mats[root, :3, 3:]))[..., 0]
    xi[rows] = cga.rigid_log_coordinates(rel_rot, rel_t)


@kernel
def _blend_kernel(mats, xi, rest, dominant, pairs, weights):
    """Skinned vertices ``(V, 3)``: per vertex ``ξ = Σ wᵢ xi[pairsᵢ]`` (pairs ``-1``
    unused), ``exp(ξ)`` on the rest position (the closed forms of
    :func:`cga.apply_exp_coordinates_soa`), then the dominant joint's matrix."""
    out = np.empty((rest.shape[0], 3))
    for v in range(rest.shape[0]):
        x0, x1, x2 = rest[v, 0], rest[v, 1], rest[v, 2]
        if pairs[v, 0] >= 0:
            w0 = w1 = w2 = v0 = v1 = v2 = 0.0
            for k in range(pairs.shape[1]):
                p = pairs[v, k]
                if p < 0:
                    break
                c = weights[v, k]
                w0 += c * xi[p, 0]
                w1 += c * xi[p, 1]
                w2 += c * xi[p, 2]
                v0 += c * xi[p, 3]
                v1 += c * xi[p, 4]
                v2 += c * xi[p, 5]
            theta2 = w0 * w0 + w1 * w1 + w2 * w2
            theta = np.sqrt(theta2)
            s = np.sin(theta)
            a = (s + _TINY) / (theta + _TINY)
            b = (1.0 - np.cos(theta)) / (theta2 + _TINY)
            c = (theta - s) / (theta2 * theta + _TINY)
            y0 = (w1 * x2 - w2 * x1 + v0) * b + (w1 * v2 - w2 * v1) * c + a * x0
            y1 = (w2 * x0 - w0 * x2 + v1) * b + (w2 * v0 - w0 * v2) * c + a * x1
            y2 = (w0 * x1 - w1 * x0 + v2) * b + (w0 * v1 - w1 * v0) * c + a * x2
            x0, x1, x2 = (
                w1 * y2 - w2 * y1 + x0 + v0,
                w2 * y0 - w0 * y2 + x1 + v1,
                w0 * y1 - w1 * y0 + x2 + v2,
            )
        d = dominant[v]
        for i in range(3):
            out[v, i] = mats[d, i, 0] * x0 + mats[d, i, 1] * x1 + mats[d, i, 2] * x2
            out[v, i] += mats[d, i, 3]
    return out


def skin(model: HandModel, joint_motors: np.ndarray, method: str = DEFAULT_METHOD) -> np.ndarray:
    """Skin the whole hand in one call (a one-off: see the notes).

    Parameters
    ----------
    model : HandModel
    joint_motors : (25, 4, 4) or (25, 32) float64
        ``M_j = Pose_j · B_j⁻¹`` as rigid matrices or CGA motors
        (see :func:`joint_motions`).
    method : {"cor", "cga", "dqs", "lbs", "rigid", "cga-world"}

    Returns
    -------
    (V, 3) float64
        Skinned vertex positions, world coordinates.

    Notes
    -----
    Builds the model's :class:`Skinner` (about 16 ms for the built-in hand, most of it
    the centres of rotation): to skin
    frame after frame, keep one (a :class:`~service.prepared.PreparedHand` holds it).
    """
    return Skinner(model).skin(joint_motors, method)
