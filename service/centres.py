"""Optimised centres of rotation (Le & Hodgins 2016) for the ``cor`` skinning method.

Motor blending (``cga``) and dual quaternions keep a bent joint's volume but swell its
outer side: each vertex turns about a point that the blend puts off the bones, so the
skin is pushed outward by up to 14 % of the radius at 90°. Le & Hodgins' skin turns
each vertex ``v`` with weights ``w`` about its own *centre of rotation* ``p*``, a point
precomputed at bind time where the rest skin's triangles with weights like ``w`` are:

``p* = Σ_t s(w, w_t) c_t a_t / Σ_t s(w, w_t) a_t``

over the triangles ``t`` of the rest skin (``c_t`` centroid, ``a_t`` area, ``w_t`` the
mean of its corners' weights), with the weight similarity

``s(w_p, w_q) = Σ_{j≠k} w_pj w_pk w_qj w_qk exp(−(w_pj w_qk − w_pk w_qj)² / σ²)``,

``σ = 0.1``. Only the joints a vertex blends count (``j ≠ k``), so a vertex that follows
one joint has no centre (it moves rigidly with that joint whatever the method), and
every vertex that blends has one: its own triangles are similar to it. For a tube the
centre of a ring lies on the bone axis at the ring (the ring's triangles are the ones
with its weights), for a finger near the phalanx's axis.

Per frame (:func:`centre_blend_kernel`), with ``M_j`` the joint motions:

``v' = R(q) (v − p*) + Σ wⱼ Mⱼ p*``,

``q`` the normalised blend of the joints' rotors, each sign-aligned with the vertex's
dominant joint's (a rotor and its negative are one rotation): the rotation is
blended as the motors' rotation parts are, the translation is the linear blend of the
motions applied to the one point that the weight similarity puts inside the limb.

On the two-bone tube (radius r, weights ramped over ±r) that cuts the outward bulge
of ``cga`` (1.139 → 1.085 of the radius at 90°, 1.167 → 1.063 at 120°) and keeps the
outer side round (≥ 0.993 r), but does not remove it: the linear blend moves a centre
``p*`` at ``|p* − joint|`` from the joint off the bent axis, outward, by about
``min(t, 1 − t) |p* − joint| sin θ`` (``t`` the child's weight), and the ring turned
about it follows. No σ removes it (0.03 to 1: 1.081 to 1.128 at 90°). The volume
stays within 1.1 % (0.989 at 120°).

The centres are part of the skinning tables (:class:`~service.skinning.Skinner`),
built once per model. A model fitted to a tracked skeleton keeps its base model's
weights and moves its rest skin: :func:`carry_centres` moves each centre with its
vertex (the vertex's displacement, the offset to the centre turned by the dominant
joint's change of bind), which costs microseconds where a recomputation costs the
precompute again (15 ms per refit for the built-in hand, against a refit's 0.45 ms);
the skins agree to 0.17 mm for a hand fitted 7 % larger (0.5 mm at 20 %).

The precompute visits, for each vertex, only the triangles that have both joints of
one of its blending pairs (every other triangle adds exactly zero): the O(V·F) sum
in 15 ms for the built-in hand, 0.2 s at 9,079 vertices.
"""

from __future__ import annotations

import numpy as np

from service.hand.joints import NUM_JOINTS
from service.jit import kernel

__all__ = ["SIGMA", "carry_centres", "centre_blend_kernel", "rotation_centres"]

#: Width of the weight similarity (Le & Hodgins' σ).
SIGMA = 0.1


def rotation_centres(
    vertices: np.ndarray,
    faces: np.ndarray,
    weights: np.ndarray,
    weight_joints: np.ndarray,
    sigma: float = SIGMA,
) -> np.ndarray:
    """The centre of rotation of every vertex (see the module notes).

    Parameters
    ----------
    vertices : (V, 3) float64
        Rest skin.
    faces : (F, 3) int64
    weights, weight_joints : (V, K) float64, (V, K) int64
        Each vertex's influences (zero weights unused).
    sigma : float

    Returns
    -------
    (V, 3) float64
        Centres; NaN rows for the vertices that have none (a single influence, or no
        triangle like them).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    w = np.ascontiguousarray(weights, dtype=np.float64)
    j = np.ascontiguousarray(weight_joints, dtype=np.int64)
    corners = v[f]  # (F, 3, 3)
    centroid = np.ascontiguousarray(corners.mean(axis=1))
    area = 0.5 * np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    dense = np.zeros((len(v), NUM_JOINTS))
    np.add.at(dense, (np.arange(len(v))[:, None], j), w)
    tri_w = np.ascontiguousarray(dense[f].mean(axis=1))  # (F, 25)
    start, members = _pair_triangles(tri_w)
    floor = 1e-12 * float(area.sum())
    return _centres_kernel(
        w, j, centroid, area, tri_w, start, members, 1.0 / (sigma * sigma), floor
    )


def _pair_triangles(tri_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every joint pair ``a < b`` (key ``25 a + b``), the triangles whose mean weights
    have both: ``members[start[key]:start[key + 1]]`` (CSR, ``(626,)`` and ``(E,)``).
    A triangle outside all of a vertex's pairs' lists adds nothing to its sums."""
    a, b = np.triu_indices(NUM_JOINTS, 1)
    has = tri_w > 0.0
    both = has[:, a] & has[:, b]  # (F, 300)
    pair, tri = np.nonzero(both.T)  # by pair, then by triangle
    counts = np.zeros(NUM_JOINTS * NUM_JOINTS, dtype=np.int64)
    counts[a * NUM_JOINTS + b] = np.bincount(pair, minlength=len(a))
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return start, np.ascontiguousarray(tri, dtype=np.int64)


@kernel
def _centres_kernel(weights, joints, centroid, area, tri_w, start, members, inv_s2, floor):
    """Centres ``(V, 3)`` (NaN: none): the sum of the module notes over the vertices
    that blend, the pairs of their nonzero influences and the triangles that have both
    joints of one of those pairs (``start``, ``members``: :func:`_pair_triangles`)."""
    nv, nk = weights.shape
    out = np.full((nv, 3), np.nan)
    ja = np.empty(nk * nk, dtype=np.int64)
    jb = np.empty(nk * nk, dtype=np.int64)
    wa = np.empty(nk * nk)
    wb = np.empty(nk * nk)
    seen = np.full(centroid.shape[0], -1)
    for v in range(nv):
        n = 0  # the vertex's pairs a < b of nonzero influences (by joint index)
        for a in range(nk):
            for b in range(a + 1, nk):
                if weights[v, a] > 0.0 and weights[v, b] > 0.0:
                    lo, hi = min(joints[v, a], joints[v, b]), max(joints[v, a], joints[v, b])
                    wa[n] = weights[v, a] if joints[v, a] == lo else weights[v, b]
                    wb[n] = weights[v, b] if joints[v, a] == lo else weights[v, a]
                    ja[n], jb[n] = lo, hi
                    n += 1
        s0 = s1 = s2 = den = 0.0
        for p in range(n):
            key = ja[p] * NUM_JOINTS + jb[p]
            for e in range(start[key], start[key + 1]):
                t = members[e]
                if seen[t] == v:
                    continue
                seen[t] = v
                s = 0.0
                for r in range(n):
                    qa, qb = tri_w[t, ja[r]], tri_w[t, jb[r]]
                    if qa > 0.0 and qb > 0.0:
                        d = wa[r] * qb - wb[r] * qa  # j≠k: both orders, hence the 2
                        s += 2.0 * wa[r] * wb[r] * qa * qb * np.exp(-d * d * inv_s2)
                s *= area[t]
                den += s
                s0 += s * centroid[t, 0]
                s1 += s * centroid[t, 1]
                s2 += s * centroid[t, 2]
        if n > 0 and den > floor:
            out[v, 0], out[v, 1], out[v, 2] = s0 / den, s1 / den, s2 / den
    return out


def carry_centres(
    centres: np.ndarray,
    rest: np.ndarray,
    new_rest: np.ndarray,
    dominant: np.ndarray,
    bind: np.ndarray,
    new_bind: np.ndarray,
) -> np.ndarray:
    """Centres ``(V, 3)`` of a model whose rest skin moved from ``rest`` to ``new_rest``
    (both ``(V, 3)``) and bind pose from ``bind`` to ``new_bind`` (both ``(25, 4, 4)``),
    same weights: ``p' = v' + C_r (p − v)``, ``C_r`` the rotation of the dominant joint's
    ``bind'_r · bind_r⁻¹`` (see the module notes). NaN rows stay NaN."""
    change = np.ascontiguousarray(new_bind[:, :3, :3] @ np.swapaxes(bind[:, :3, :3], 1, 2))
    return _carry_centres_kernel(
        np.ascontiguousarray(centres), np.ascontiguousarray(rest),
        np.ascontiguousarray(new_rest, dtype=np.float64), dominant, change,
    )  # fmt: skip


@kernel
def _carry_centres_kernel(centres, rest, new_rest, dominant, change):
    """``new_rest + change[dominant] @ (centres − rest)`` row by row, ``(V, 3)``."""
    out = np.empty(centres.shape)
    for v in range(centres.shape[0]):
        c = change[dominant[v]]
        d0 = centres[v, 0] - rest[v, 0]
        d1 = centres[v, 1] - rest[v, 1]
        d2 = centres[v, 2] - rest[v, 2]
        for i in range(3):
            out[v, i] = new_rest[v, i] + c[i, 0] * d0 + c[i, 1] * d1 + c[i, 2] * d2
    return out


@kernel
def centre_blend_kernel(mats, rest, centres, dominant, weights, joints):
    """Skinned vertices ``(V, 3)`` about the centres ``(V, 3)`` (NaN row: the vertex
    follows its dominant joint), for the rigid matrices ``mats (25, 4, 4)`` and the
    influences ``weights, joints (V, K)``: ``v' = R(q)(v − p*) + Σ wⱼ Mⱼ p*``.

    The joints' rotors ``R = s + b₂₃ e23 + b₃₁ e31 + b₁₂ e12`` (``R x R~ = M x``) come
    from the matrices by Shepperd's method (the closed form of
    :func:`cga.matrix_to_rotor`), the blend's rotation matrix from the rotor's sandwich
    (:func:`cga.rotor_to_matrix`)."""
    rot = np.empty((NUM_JOINTS, 4))  # (s, b23, b31, b12)
    for j in range(NUM_JOINTS):
        _rotor_of(mats, j, rot)
    out = np.empty((rest.shape[0], 3))
    for v in range(rest.shape[0]):
        x0, x1, x2 = rest[v, 0], rest[v, 1], rest[v, 2]
        d = dominant[v]
        p0 = centres[v, 0]
        if np.isnan(p0):
            for i in range(3):
                out[v, i] = mats[d, i, 0] * x0 + mats[d, i, 1] * x1 + mats[d, i, 2] * x2
                out[v, i] += mats[d, i, 3]
            continue
        p1, p2 = centres[v, 1], centres[v, 2]
        qs = q1 = q2 = q3 = t0 = t1 = t2 = 0.0
        for k in range(weights.shape[1]):
            c = weights[v, k]
            if c == 0.0:
                continue
            j = joints[v, k]
            t0 += c * (mats[j, 0, 0] * p0 + mats[j, 0, 1] * p1 + mats[j, 0, 2] * p2 + mats[j, 0, 3])
            t1 += c * (mats[j, 1, 0] * p0 + mats[j, 1, 1] * p1 + mats[j, 1, 2] * p2 + mats[j, 1, 3])
            t2 += c * (mats[j, 2, 0] * p0 + mats[j, 2, 1] * p1 + mats[j, 2, 2] * p2 + mats[j, 2, 3])
            dot = rot[j, 0] * rot[d, 0] + rot[j, 1] * rot[d, 1]
            dot += rot[j, 2] * rot[d, 2] + rot[j, 3] * rot[d, 3]
            if dot < 0.0:
                c = -c
            qs += c * rot[j, 0]
            q1 += c * rot[j, 1]
            q2 += c * rot[j, 2]
            q3 += c * rot[j, 3]
        n2 = qs * qs + q1 * q1 + q2 * q2 + q3 * q3
        # R(q) (x − p*) for the rotor q / |q|: with u = −(b23, b31, b12), the rotation
        # u-vector of the sandwich, y + 2 qs (u × y) + 2 u × (u × y), over |q|²
        y0, y1, y2 = x0 - p0, x1 - p1, x2 - p2
        u0, u1, u2 = -q1, -q2, -q3
        c0, c1, c2 = u1 * y2 - u2 * y1, u2 * y0 - u0 * y2, u0 * y1 - u1 * y0
        e0, e1, e2 = u1 * c2 - u2 * c1, u2 * c0 - u0 * c2, u0 * c1 - u1 * c0
        k2 = 2.0 / n2
        out[v, 0] = y0 + k2 * (qs * c0 + e0) + t0
        out[v, 1] = y1 + k2 * (qs * c1 + e1) + t1
        out[v, 2] = y2 + k2 * (qs * c2 + e2) + t2
    return out


@kernel
def _rotor_of(mats, j, rot):
    """``rot[j]`` = the rotor (s, b23, b31, b12) of ``mats[j, :3, :3]``, scalar ≥ 0
    (Shepperd's method: the largest of 4s², 4x², 4y², 4z² for the square root; the
    quaternion (x, y, z, w) is the rotor (w, −x, −y, −z))."""
    m00, m01, m02 = mats[j, 0, 0], mats[j, 0, 1], mats[j, 0, 2]
    m10, m11, m12 = mats[j, 1, 0], mats[j, 1, 1], mats[j, 1, 2]
    m20, m21, m22 = mats[j, 2, 0], mats[j, 2, 1], mats[j, 2, 2]
    tr = m00 + m11 + m22
    if tr >= m00 and tr >= m11 and tr >= m22:
        w, x, y, z = 1.0 + tr, m21 - m12, m02 - m20, m10 - m01
    elif m00 >= m11 and m00 >= m22:
        w, x, y, z = m21 - m12, 1.0 + m00 - m11 - m22, m01 + m10, m02 + m20
    elif m11 >= m22:
        w, x, y, z = m02 - m20, m01 + m10, 1.0 - m00 + m11 - m22, m12 + m21
    else:
        w, x, y, z = m10 - m01, m02 + m20, m12 + m21, 1.0 - m00 - m11 + m22
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = np.sqrt(w * w + x * x + y * y + z * z)
    rot[j, 0], rot[j, 1], rot[j, 2], rot[j, 3] = w / n, -x / n, -y / n, -z / n
