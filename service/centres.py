"""Rotors blended about centres of rotation (after Le & Hodgins 2016): the ``cor`` skinning.

Motor blending (``cga``) and dual quaternions keep a bent joint's volume but swell its
outer side: each vertex turns about a point that the blend puts off the bones, so the
skin is pushed outward by up to 14 % of the radius at 90°. Le & Hodgins' skin turns
each vertex ``v`` with weights ``w`` about its own *centre of rotation* ``p*``, a point
precomputed at bind time where the rest skin's triangles with weights like ``w`` are:

``p* = Σ_t s(w, w_t) c_t a_t / Σ_t s(w, w_t) a_t``

over the triangles ``t`` of the rest skin (``c_t`` centroid, ``a_t`` area, ``w_t`` the
mean of its corners' weights), with the weight similarity

``s(w_p, w_q) = Σ_{j≠k} w_pj w_pk w_qj w_qk exp(−(w_pj w_qk − w_pk w_qj)² / σ²)``,

``σ = 0.1``, and moves it by ``v' = R(q)(v − p*) + Σ wⱼ Mⱼ p*`` (``M_j`` the joint
motions, ``q`` the normalised blend of the joints' rotors, each sign-aligned with the
vertex's dominant joint's). Only the joints a vertex blends count (``j ≠ k``), so a
vertex that follows one joint has no centre (it moves rigidly with that joint), and
every vertex that blends has one.

That alone does not remove the bulge. On the two-bone tube (radius r, weights ramped
over ±r) it gives 1.085 r at 90° and 1.063 r at 120°, and loses 1.1 % of the volume:
the linear blend moves a centre at ``|p* − J|`` from the joint ``J`` off the bent axis,
outward, by about ``min(t, 1 − t) |p* − J| sin θ`` (``t`` the child's weight), and no σ
removes it (0.03 to 1: 1.081 to 1.128 at 90°).

**Where this departs from Le & Hodgins.** A vertex that blends exactly two joints, a
parent ``p`` and its child ``c`` (every vertex of a finger's knuckle), turns about its
foot on the parent's bone axis, ``o = J + ℓ a`` (``J`` the child's bind position, the
pivot both motions share; ``a`` the unit bone direction from parent to child;
``ℓ = (v − J)·a``), and that centre is placed by a rule, not by the linear blend:

``v' = R(q)(v − o) + J' + λ ℓ R(q_β) a``,
``J' = w_p M_p J + w_c M_c J``, ``β = 4 w_p w_c``, ``λ = 1 − β sin⁶(min(swing, 90°))``,

``q_β`` the normalised ``(1 − β) R_d + β q`` (``R_d`` the dominant joint's rotor), the
swing the angle between the bone axis turned by either joint. Why: each ring of a tube
moves rigidly, tilted by the blend's angle φ (``q``). With its centre at along-axis
distance ``a`` from the joint and outward offset ``h``, integrating by parts, the
swept volume of the parent half of the blend is ``πr² (r − ∫(a sin φ − h cos φ) dφ)``:
volume is kept where ``h = a tan φ`` (the centre on the ray from the joint turned by
φ, where DQS and CGA put it, at the ring's full distance: hence their bulge), while a
ring whose outer point stays on the parent's cylinder needs ``h ≈ r(1 − cos φ)`` and,
past the joint, a centre within ``√(B² − 1) r`` of it for a bulge ``B`` (0.25 r for
1.03). So the rule pulls the centre toward the joint (``λ``, smallest where the two
weights are equal and the bone bent) and turns its ray by only part of φ (``q_β``,
the dominant bone's direction at the ends of the blend, the blend's in the middle).
Both are functions of the weights, continuous (``β = 0`` where one weight is 1, so the
skin meets the rigid parts), equal to the rest skin at rest and under pure twist
(``swing = 0`` ⇒ ``λ = 1``; the ring does not slide along the bone), and invariant to a
global motion and to mirroring. The weights are the model's; nothing is narrowed. The
pull grows with the bend as ``sin⁶``: ``cga``'s bulge is small at moderate bends (6 %
at 30°) and large past 60° (10 to 17 %), so the pull is kept for the large bends (the
tube's skin moves 0.3 mm from ``cga``'s at 30°, 1.7 mm at 60°, 4 mm at 90°). With
``sin²`` or ``sin⁴`` the paper's scenario 10(a) turns valid: its thumb's skin at the
IP joint (60°) moves 1.1 mm, its contact onto another facet of the object, and that
verdict hangs on 0.7° of the friction cone (``sin⁶``: 0.6 mm, the verdict kept). The centres ``p*``
still serve every other vertex that blends (the palm's, three or four influences, or
two joints that are not parent and child).

Measured on the tube (``bench/bench_skinning.py``), bulge / outer side / volume:
1.040 / 1.000 / 0.999 at 30°, 1.036 / 1.000 / 0.997 at 60°, 1.017 / 0.996 / 0.996 at
90°, 1.017 / 0.992 / 0.993 at 120° (``cga``: 1.058, 1.103, 1.139, 1.167 bulge). The
price is on the inner side and in the spacing of the rings: a bulge of 3 % at 90° needs
the tilted rings near the joint, so they fan about it as the union of the two bones'
capsules does, and their inner sides cross earlier than ``cga``'s (collapse 0.49
against 0.69 at 90°, inside the crease); the outer skin stretches up to 3.6× along the
bone at the ends of the blend (``cga`` 1.9×). On the built-in hand at full flexion the
knuckles stay within 0.001 mm of their phalanx capsules.

Per frame the pair rule is a quadratic form in the rotors: for ``q = α R_p + γ R_c``,
``q y q~ = α² R_p y R̃_p + γ² R_c y R̃_c + α γ (R_p y R̃_c + R_c y R̃_p)``, whose cross
term is one linear map per joint and frame (:func:`_pair_tables`), so a vertex costs a
3×3 blend and one square root.

The centres ``p*`` are part of the skinning tables (:class:`~service.skinning.Skinner`),
built once per model, with the pivots and bone axes (:func:`joint_pivots`). A model
fitted to a tracked skeleton keeps its base model's weights and moves its rest skin:
:func:`carry_centres` moves each centre with its vertex (the vertex's displacement, the
offset to the centre turned by the dominant joint's change of bind), which costs
microseconds where a recomputation costs the precompute again (15 ms per refit for the
built-in hand, against a refit's 0.45 ms); the pivots and axes come from its bind.

The precompute visits, for each vertex, only the triangles that have both joints of
one of its blending pairs (every other triangle adds exactly zero): the O(V·F) sum
in 15 ms for the built-in hand, 0.2 s at 9,079 vertices.
"""

from __future__ import annotations

import numpy as np

from service.hand.joints import NUM_JOINTS, PARENTS
from service.jit import inline_kernel, kernel

__all__ = [
    "SIGMA",
    "carry_centres",
    "centre_blend_kernel",
    "joint_pivots",
    "rotation_centres",
]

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


def joint_pivots(
    bind: np.ndarray, weights: np.ndarray, weight_joints: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joint between the two bones of every vertex that blends exactly a parent and
    its child, and every joint's pivot and bone axis (see the module notes).

    Parameters
    ----------
    bind : (25, 4, 4) float64
        Bind pose of the joints.
    weights, weight_joints : (V, K) float64, (V, K) int64

    Returns
    -------
    child : (V,) int64
        The child joint of the vertex's pair; −1 for a vertex with one influence, with
        three or more, with two that are not a parent and its child, or whose pair's
        bone has no length.
    pivots : (25, 3) float64
        Each joint's bind position (its pivot, which its motion and its parent's share).
    axes : (25, 3) float64
        The unit direction, at bind, from each joint's parent to it (NaN rows for the
        wrist and for bones of no length).
    """
    w = np.asarray(weights, dtype=np.float64)
    j = np.asarray(weight_joints, dtype=np.int64)
    parents = np.asarray(PARENTS)
    pivots = np.ascontiguousarray(np.asarray(bind, dtype=np.float64)[:, :3, 3])
    bone = pivots - pivots[np.maximum(parents, 0)]
    length = np.linalg.norm(bone, axis=1)
    ok = (parents >= 0) & (length > 1e-9)
    axes = np.full((NUM_JOINTS, 3), np.nan)
    axes[ok] = bone[ok] / length[ok, None]
    # a vertex with two influences has them in its first two slots (weights sorted)
    used = w > 0.0
    first = j[:, 0]
    second = j[:, 1] if j.shape[1] > 1 else j[:, 0]
    child = np.where(
        parents[second] == first, second, np.where(parents[first] == second, first, -1)
    )
    two = (used.sum(axis=1) == 2) & used[:, : min(2, j.shape[1])].all(axis=1)
    child = np.where(two & (child >= 0) & ok[np.maximum(child, 0)], child, -1)
    return child.astype(np.int64), pivots, np.ascontiguousarray(axes)


@kernel
def centre_blend_kernel(mats, rest, centres, dominant, weights, joints, child, pivots, axes):
    """Skinned vertices ``(V, 3)`` for the rigid matrices ``mats (25, 4, 4)`` and the
    influences ``weights, joints (V, K)``: a vertex of a parent–child pair (``child``,
    ``pivots``, ``axes``: :func:`joint_pivots`) turns about its foot on the bone's axis
    (:func:`_pair_vertex`), any other that blends about its centre ``centres (V, 3)``,
    ``v' = R(q)(v − p*) + Σ wⱼ Mⱼ p*``, and one whose centre is NaN follows its
    dominant joint (module notes).

    The joints' rotors ``R = s + b₂₃ e23 + b₃₁ e31 + b₁₂ e12`` (``R x R~ = M x``) come
    from the matrices by Shepperd's method (the closed form of
    :func:`cga.matrix_to_rotor`), the blend's rotation from the rotor's sandwich
    (:func:`cga.rotor_to_matrix`)."""
    rot = np.empty((NUM_JOINTS, 4))  # (s, b23, b31, b12)
    for j in range(NUM_JOINTS):
        _rotor_of(mats, j, rot)
    cross, dirs, images, dots = _pair_tables(mats, rot, pivots, axes)
    out = np.empty((rest.shape[0], 3))
    for v in range(rest.shape[0]):
        x0, x1, x2 = rest[v, 0], rest[v, 1], rest[v, 2]
        d = dominant[v]
        p0 = centres[v, 0]
        if child[v] >= 0:
            _pair_vertex(mats, v, child[v], rest, weights, joints, pivots, axes, cross, dirs,
                         images, dots, out)  # fmt: skip
            continue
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
def _pair_tables(mats, rot, pivots, axes):
    """Per joint ``c`` with a bone (parent ``p``), for this frame: the cross term of the
    rotor blend, ``X (25, 3, 3)`` with ``X y = R_p y R̃_c + R_c y R̃_p`` (``R_c`` on
    ``R_p``'s side), computed as ``|R_p + R_c|² R(R_p + R_c) − M_p − M_c`` on the rotation
    parts; the bone axis ``a`` turned by ``R_p``, by ``R_c`` and by ``X``,
    ``(25, 3, 3)``; the pivot's images under ``M_p`` and ``M_c``, ``(25, 2, 3)``; and the
    rotors' dot product ``R_p · R_c ≥ 0``, ``(25,)``. Rows of other joints stay zero."""
    cross = np.zeros((NUM_JOINTS, 3, 3))
    dirs = np.zeros((NUM_JOINTS, 3, 3))
    images = np.zeros((NUM_JOINTS, 2, 3))
    dots = np.zeros(NUM_JOINTS)
    for c in range(NUM_JOINTS):
        p = PARENTS[c]
        if p < 0 or np.isnan(axes[c, 0]):
            continue
        k = rot[p, 0] * rot[c, 0] + rot[p, 1] * rot[c, 1] + rot[p, 2] * rot[c, 2]
        k += rot[p, 3] * rot[c, 3]
        sign = 1.0 if k >= 0.0 else -1.0
        ms = rot[p, 0] + sign * rot[c, 0]
        m1 = rot[p, 1] + sign * rot[c, 1]
        m2 = rot[p, 2] + sign * rot[c, 2]
        m3 = rot[p, 3] + sign * rot[c, 3]
        dots[c] = sign * k
        n2 = ms * ms + m1 * m1 + m2 * m2 + m3 * m3  # = 2 + 2 R_p · R_c ≥ 2
        n = np.sqrt(n2)
        for col in range(3):  # column col of |m|² R(m) − M_p − M_c
            e0 = 1.0 if col == 0 else 0.0
            e1 = 1.0 if col == 1 else 0.0
            e2 = 1.0 if col == 2 else 0.0
            r0, r1, r2 = _rotated(ms / n, m1 / n, m2 / n, m3 / n, e0, e1, e2)
            cross[c, 0, col] = n2 * r0 - mats[p, 0, col] - mats[c, 0, col]
            cross[c, 1, col] = n2 * r1 - mats[p, 1, col] - mats[c, 1, col]
            cross[c, 2, col] = n2 * r2 - mats[p, 2, col] - mats[c, 2, col]
        for i in range(3):
            for col in range(3):
                dirs[c, 0, i] += mats[p, i, col] * axes[c, col]
                dirs[c, 1, i] += mats[c, i, col] * axes[c, col]
                dirs[c, 2, i] += cross[c, i, col] * axes[c, col]
            images[c, 0, i] = mats[p, i, 3] + mats[p, i, 0] * pivots[c, 0]
            images[c, 0, i] += mats[p, i, 1] * pivots[c, 1] + mats[p, i, 2] * pivots[c, 2]
            images[c, 1, i] = mats[c, i, 3] + mats[c, i, 0] * pivots[c, 0]
            images[c, 1, i] += mats[c, i, 1] * pivots[c, 1] + mats[c, i, 2] * pivots[c, 2]
    return cross, dirs, images, dots


@inline_kernel
def _pair_vertex(mats, v, c, rest, weights, joints, pivots, axes, cross, dirs, images, dots,
                 out):  # fmt: skip
    """``out[v]`` for vertex ``v`` of the pair (``PARENTS[c]``, ``c``) (module notes):
    ``v' = R(q)(v − o) + J' + λ ℓ R(q_β) a``, ``o = J + ℓ a`` the vertex's foot on the
    bone's axis ``a`` through the pivot ``J``, with the blends as quadratic forms in the
    rotors (:func:`_pair_tables`): for ``q = α R_p + γ R_c``,
    ``q y q~ = α² R_p y R̃_p + γ² R_c y R̃_c + α γ X y`` and ``|q|² = α² + γ² + 2 α γ k``."""
    p = PARENTS[c]
    if joints[v, 0] == c:
        wc, wp = weights[v, 0], weights[v, 1]
    else:
        wc, wp = weights[v, 1], weights[v, 0]
    s = wc + wp
    wc, wp = wc / s, wp / s
    k = dots[c]
    y0 = rest[v, 0] - pivots[c, 0]
    y1 = rest[v, 1] - pivots[c, 1]
    y2 = rest[v, 2] - pivots[c, 2]
    ell = y0 * axes[c, 0] + y1 * axes[c, 1] + y2 * axes[c, 2]
    y0, y1, y2 = y0 - ell * axes[c, 0], y1 - ell * axes[c, 1], y2 - ell * axes[c, 2]
    nq = wp * wp + wc * wc + 2.0 * wp * wc * k  # |q|², q = wp R_p + wc R_c
    beta = 4.0 * wp * wc
    cs = dirs[c, 0, 0] * dirs[c, 1, 0] + dirs[c, 0, 1] * dirs[c, 1, 1]
    cs += dirs[c, 0, 2] * dirs[c, 1, 2]  # cos of the swing
    bend = 1.0 - cs * cs if cs > 0.0 else 1.0  # sin²(min(swing, 90°))
    reach = (1.0 - beta * bend * bend * bend) * ell  # λ ℓ
    # q_β = (1 − β) R_d + β q / |q| = α R_p + γ R_c
    n = np.sqrt(nq)
    alpha, gamma = beta * wp / n, beta * wc / n
    if joints[v, 0] == c:
        gamma += 1.0 - beta
    else:
        alpha += 1.0 - beta
    aa, gg, ag = alpha * alpha, gamma * gamma, alpha * gamma
    r = reach / (aa + gg + 2.0 * ag * k)
    pp, cc, pc = wp * wp / nq, wc * wc / nq, wp * wc / nq
    for i in range(3):
        turned = pp * (mats[p, i, 0] * y0 + mats[p, i, 1] * y1 + mats[p, i, 2] * y2)
        turned += cc * (mats[c, i, 0] * y0 + mats[c, i, 1] * y1 + mats[c, i, 2] * y2)
        turned += pc * (cross[c, i, 0] * y0 + cross[c, i, 1] * y1 + cross[c, i, 2] * y2)
        axis = aa * dirs[c, 0, i] + gg * dirs[c, 1, i] + ag * dirs[c, 2, i]
        out[v, i] = turned + wp * images[c, 0, i] + wc * images[c, 1, i] + r * axis


@inline_kernel
def _rotated(qs, q1, q2, q3, y0, y1, y2):
    """``q y q~`` for the unit rotor ``q = qs + q1 e23 + q2 e31 + q3 e12``: with
    ``u = −(q1, q2, q3)``, the rotation vector part of the sandwich,
    ``y + 2 qs (u × y) + 2 u × (u × y)``."""
    u0, u1, u2 = -q1, -q2, -q3
    c0, c1, c2 = u1 * y2 - u2 * y1, u2 * y0 - u0 * y2, u0 * y1 - u1 * y0
    e0, e1, e2 = u1 * c2 - u2 * c1, u2 * c0 - u0 * c2, u0 * c1 - u1 * c0
    return y0 + 2.0 * (qs * c0 + e0), y1 + 2.0 * (qs * c1 + e1), y2 + 2.0 * (qs * c2 + e2)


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
