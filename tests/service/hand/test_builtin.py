from collections import Counter

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph
from numpy.testing import assert_allclose

from service.errors import InvalidInput
from service.hand.builtin import build_hand, default_hand
from service.hand.joints import FINGERS, JOINT_INDEX, PARENTS, SEGMENT_LABELS, finger_chain
from service.hand.transforms import is_rigid

MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def _edges(faces):
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def _wrist_loop(faces):
    e = _edges(faces)
    directed = set(map(tuple, e.tolist()))
    boundary = [tuple(x) for x in e.tolist() if (x[1], x[0]) not in directed]
    nxt = dict(boundary)
    loop = [boundary[0][0]]
    while nxt[loop[-1]] != loop[0]:
        loop.append(nxt[loop[-1]])
    return boundary, loop


def _closed(m):
    """Vertices and faces with the wrist loop closed by a fan about its centroid."""
    _, loop = _wrist_loop(m.faces)
    c = len(m.vertices)
    v = np.vstack([m.vertices, m.vertices[loop].mean(0)])
    cap = np.array([[loop[(i + 1) % len(loop)], loop[i], c] for i in range(len(loop))])
    return v, np.vstack([m.faces, cap])


def _normals(v, f):
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _segment_distance(points, a, b):
    """(P, S) distance of points to segments a[s]-b[s] and the nearest points."""
    d = b - a
    t = np.einsum("psi,si->ps", points[:, None] - a, d) / np.einsum("si,si->s", d, d)
    q = a + np.clip(t, 0, 1)[..., None] * d
    return np.linalg.norm(points[:, None] - q, axis=2), q


@pytest.mark.parametrize("hand", ["right_hand", "left_hand"])
def test_one_connected_skin_closed_but_at_the_wrist(request, hand):
    m = request.getfixturevalue(hand)
    assert 2000 <= m.triangles <= 6000
    e = _edges(m.faces)
    g = scipy.sparse.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(m.num_vertices,) * 2)
    n_comp, _ = scipy.sparse.csgraph.connected_components(g, directed=False)
    assert n_comp == 1
    assert np.all(np.bincount(m.faces.ravel(), minlength=m.num_vertices) > 0)
    # each directed edge once: consistent orientation and no edge with > 2 faces
    counts = Counter(map(tuple, e.tolist()))
    assert max(counts.values()) == 1
    boundary, loop = _wrist_loop(m.faces)
    assert len(loop) == len(boundary)  # one single boundary loop
    wrist_z = m.vertices[loop, 2]
    assert np.all(wrist_z > m.bind[0, 2, 3])  # the loop is at the wrist, proximal of the joint
    und = Counter(tuple(sorted(x)) for x in counts)
    assert sum(1 for c in und.values() if c == 1) == len(boundary)


@pytest.mark.parametrize("hand", ["right_hand", "left_hand"])
def test_outward_normals(request, hand):
    m = request.getfixturevalue(hand)
    v, f = _closed(m)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert 2e-4 < volume < 6e-4  # m³: an adult hand is 300-500 cm³
    # normal away from the nearest bone (crossing webs, where a neighbour's bone may be
    # nearer than the face's own, are the only exceptions allowed)
    cen = m.vertices[m.faces].mean(1)
    p = m.bind[:, :3, 3]
    dist, q = _segment_distance(cen, p[list(PARENTS[1:])], p[1:])
    nearest = q[np.arange(len(cen)), dist.argmin(1)]
    n = _normals(m.vertices, m.faces)
    away = np.einsum("ij,ij->i", n, cen - nearest) > 0
    assert away.mean() > 0.985


def test_no_fold_by_winding_number(right_hand):
    """Just outside each sampled face the winding number is 0, just inside it is 1."""
    v, f = _closed(right_hand)
    rng = np.random.default_rng(31)
    pick = rng.choice(right_hand.triangles, size=400, replace=False)
    cen = v[f[pick]].mean(1)
    n = _normals(v, f[pick])
    pts = np.concatenate([cen + 2e-4 * n, cen - 2e-4 * n])
    a, b, c = (v[f[:, i]][None] - pts[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    dot = lambda x, y: np.einsum("pfi,pfi->pf", x, y)  # noqa: E731
    den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
    w = np.arctan2(det, den).sum(1) / (2 * np.pi)
    assert_allclose(w[:400], 0.0, atol=1e-6)
    assert_allclose(w[400:], 1.0, atol=1e-6)


def test_no_degenerate_faces(right_hand):
    v, f = right_hand.vertices, right_hand.faces
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    assert area.min() > 1e-8
    assert len(np.unique(np.sort(f, axis=1), axis=0)) == len(f)
    edge = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2)
    assert edge.min() > 1e-4


def test_fingers_do_not_penetrate_their_neighbours(right_hand):
    m = right_hand
    p = m.bind[:, :3, 3]
    labels = np.array(SEGMENT_LABELS)[m.vertex_labels]
    for f in FINGERS:
        own = np.array([lab.startswith(f + "-") for lab in labels])
        for g in FINGERS:
            if g == f:
                continue
            chain = finger_chain(g)
            bones = chain[1:]
            a = p[[PARENTS[j] for j in bones]]
            dist, _ = _segment_distance(m.vertices[own], a, p[list(bones)])
            # capsule radius: 80 % of the joint radius at the bone's base
            radius = 0.8 * m.joint_radius[[PARENTS[j] for j in bones]]
            assert np.all(dist > radius), (f, g)


def test_weights(right_hand):
    m = right_hand
    assert_allclose(m.weights.sum(1), 1.0, atol=1e-12)
    assert np.all(np.diff(m.weights, axis=1) <= 0)
    # smooth: a smoothstep sampled by rings a few mm apart; no edge jumps by 0.75, and
    # fewer than 2 % of the edges by more than 0.5
    dense = np.zeros((m.num_vertices, 25))
    np.put_along_axis(dense, m.weight_joints, m.weights, axis=1)
    e = np.unique(np.sort(_edges(m.faces), axis=1), axis=0)
    jump = np.abs(dense[e[:, 0]] - dense[e[:, 1]]).max(axis=1)
    assert jump.max() < 0.75
    assert (jump > 0.5).mean() < 0.02
    # every finger joint is blended: some vertices share it with its parent bone
    for f in FINGERS:
        chain = finger_chain(f)
        for j in (chain[1:4] if f != "thumb" else chain[1:3]):
            w = dense[:, j]
            parent_w = dense[:, PARENTS[j]]
            if PARENTS[PARENTS[j]] == 0:  # an MCP: the palm side is wrist + metacarpals
                parent_w = dense[:, [0, *(finger_chain(g)[0] for g in FINGERS)]].sum(1)
            mixed = (w > 0.3) & (w < 0.7) & (parent_w > 0.3)
            assert mixed.sum() >= 5, (f, j)


def test_weights_rise_continuously_along_the_bone(right_hand):
    m = right_hand
    dense = np.zeros((m.num_vertices, 25))
    np.put_along_axis(dense, m.weight_joints, m.weights, axis=1)
    pip = JOINT_INDEX["middle-finger-phalanx-intermediate"]
    base, axis = m.bind[pip, :3, 3], -m.bind[pip, :3, 2]
    s = (m.vertices - base) @ axis
    lateral = np.linalg.norm(m.vertices - base - np.outer(s, axis), axis=1)
    middle = np.char.startswith(np.array(SEGMENT_LABELS)[m.vertex_labels], "middle-")
    near = middle & (lateral < 0.012) & (np.abs(s) < 0.015)
    order = np.argsort(s[near])
    w = dense[near, pip][order]
    assert w[0] < 0.05 and w[-1] > 0.95
    assert np.all(np.diff(w) > -0.06)  # monotone along the bone (rings tilt at the bend)
    assert_allclose(np.interp(0.0, s[near][order], w), 0.5, atol=0.1)


def test_labels(right_hand):
    m = right_hand
    p = m.bind[:, :3, 3]
    cen = m.vertices[m.faces].mean(1)
    for f in FINGERS:
        tip = p[finger_chain(f)[-1]]
        near = np.linalg.norm(cen - tip, axis=1) < 1.5 * m.joint_radius[finger_chain(f)[-1]]
        assert near.any()
        assert np.all(np.array(SEGMENT_LABELS)[m.face_labels[near]] == f"{f}-DP")
    palm_centre = np.linalg.norm(cen - [0.0, 0.0, -0.05], axis=1) < 0.01
    assert np.all(m.face_labels[palm_centre] == 0)
    assert set(np.unique(m.face_labels)) == set(range(16))


def test_rest_pose_conventions(right_hand):
    b = right_hand.bind
    assert_allclose(b[0], np.eye(4), atol=1e-15)
    assert np.all(is_rigid(b, atol=1e-12))
    for j in range(1, 25):  # each bone leaves its parent along the parent's -Z
        if j in {finger_chain(f)[0] for f in FINGERS}:
            continue
        d = b[j, :3, 3] - b[PARENTS[j], :3, 3]
        assert (b[PARENTS[j], :3, :3].T @ d)[2] < -0.99 * np.linalg.norm(d)
    tip = b[JOINT_INDEX["middle-finger-tip"], :3, 3]
    assert tip[2] < -0.15 and abs(tip[0]) < 0.02
    assert b[JOINT_INDEX["thumb-tip"], 0, 3] < -0.04  # right thumb on -X
    assert np.all(right_hand.vertices[:, 1].max() < 0.025)
    hand_length = -right_hand.vertices[:, 2].min()
    assert_allclose(hand_length, 0.189, atol=0.008)


def test_left_is_the_exact_mirror(right_hand, left_hand):
    assert left_hand.handedness == "left" and left_hand.id == "builtin-left"
    assert_allclose(left_hand.vertices, right_hand.vertices * [-1, 1, 1], atol=0)
    assert_allclose(left_hand.bind, MIRROR @ right_hand.bind @ MIRROR, atol=0)
    assert np.all(is_rigid(left_hand.bind, atol=1e-12))
    assert left_hand.bind[JOINT_INDEX["thumb-tip"], 0, 3] > 0.04
    assert_allclose(left_hand.weights, right_hand.weights, atol=0)


def test_cached_and_sized():
    assert default_hand("right") is default_hand("right")
    big = build_hand("right", length=0.21, breadth=0.09)
    assert_allclose(-big.vertices[:, 2].min(), 0.21, atol=0.01)
    assert big.triangles == default_hand().triangles
    with pytest.raises(InvalidInput, match="length"):
        build_hand("right", length=2.0)
    with pytest.raises(InvalidInput, match="handedness"):
        default_hand("middle")
