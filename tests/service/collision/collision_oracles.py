"""Independent oracles for the collision tests: SAT, brute force, python-fcl, winding
numbers; and the small objects the kernel tests share."""

import fcl
import numpy as np
import trimesh

from service.objects import from_mesh, from_primitive


def small_objects(sphere_radius: float, box_extents: list[float]) -> dict:
    """A closed sphere, a closed box and an open box (no bottom), object models."""
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.04])
    keep = box.face_normals[:, 2] > -0.5  # open at the bottom
    return {
        "sphere": from_primitive({"type": "sphere", "radius": sphere_radius, "subdivisions": 3}),
        "box": from_primitive({"type": "box", "extents": box_extents}),
        "open": from_mesh(box.vertices, box.faces[keep], name="open"),
    }

_NEXT = [1, 2, 0]


def sat_intersect(ta, tb):
    """(P,) bool: separating axes (2 normals, 9 edge crosses, 6 in-plane edge normals,
    the axis set of python-fcl's triangle test); touching is not separated."""
    ea, eb = ta[:, _NEXT] - ta, tb[:, _NEXT] - tb
    na, nb = np.cross(ea[:, 0], ea[:, 1]), np.cross(eb[:, 0], eb[:, 1])
    axes = [na, nb]
    axes += [np.cross(ea[:, i], eb[:, k]) for i in range(3) for k in range(3)]
    axes += [np.cross(ea[:, i], na) for i in range(3)] + [np.cross(eb[:, i], nb) for i in range(3)]
    ok = np.ones(ta.shape[0], dtype=bool)
    for axis in axes:
        pa = np.einsum("pij,pj->pi", ta, axis)
        pb = np.einsum("pij,pj->pi", tb, axis)
        ok &= ~((pa.max(axis=1) < pb.min(axis=1)) | (pb.max(axis=1) < pa.min(axis=1)))
    return ok


def box_overlap_pairs(tri_a, tri_b, chunk=512):
    """(K, 2) all pairs whose axis-aligned boxes overlap (all F_a × F_b pairs, chunked)."""
    lo_a, hi_a = tri_a.min(axis=1), tri_a.max(axis=1)
    lo_b, hi_b = tri_b.min(axis=1), tri_b.max(axis=1)
    found = []
    for start in range(0, tri_a.shape[0], chunk):
        la, ha = lo_a[start : start + chunk, None], hi_a[start : start + chunk, None]
        ok = ((la <= hi_b[None]) & (lo_b[None] <= ha)).all(axis=2)
        i, j = np.nonzero(ok)
        found.append(np.stack([i + start, j], axis=1))
    return np.concatenate(found)


def brute_force_pairs(va, fa, vb, fb):
    """(P, 2) sorted intersecting pairs by the SAT oracle over every box-overlapping pair
    (a box overlap is necessary, so this covers all F_a × F_b pairs)."""
    ta, tb = va[fa], vb[fb]
    pairs = box_overlap_pairs(ta, tb)
    hit = sat_intersect(ta[pairs[:, 0]], tb[pairs[:, 1]])
    pairs = pairs[hit]
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def fcl_pairs(va, fa, vb, fb, pose_b=None):
    """(P, 2) sorted (triangle of A, triangle of B) pairs python-fcl reports.

    ``b1`` of a contact indexes the first object's triangles (A, identity pose), ``b2``
    the second's (B, placed by ``pose_b``).
    """
    model_a = fcl.BVHModel()
    model_a.beginModel(len(va), len(fa))
    model_a.addSubModel(np.asarray(va, dtype=np.float64), np.asarray(fa, dtype=np.int64))
    model_a.endModel()
    model_b = fcl.BVHModel()
    model_b.beginModel(len(vb), len(fb))
    model_b.addSubModel(np.asarray(vb, dtype=np.float64), np.asarray(fb, dtype=np.int64))
    model_b.endModel()
    pose_b = np.eye(4) if pose_b is None else pose_b
    a = fcl.CollisionObject(model_a, fcl.Transform())
    b = fcl.CollisionObject(model_b, fcl.Transform(pose_b[:3, :3], pose_b[:3, 3]))
    request = fcl.CollisionRequest(num_max_contacts=100_000, enable_contact=True)
    result = fcl.CollisionResult()
    fcl.collide(a, b, request, result)
    pairs = np.array(sorted({(c.b1, c.b2) for c in result.contacts}), dtype=np.int64)
    return pairs.reshape(-1, 2)


def winding_numbers(points, triangles, chunk=256):
    """(N,) generalised winding numbers (sum of solid angles / 4π), brute force."""
    out = np.zeros(points.shape[0])
    for start in range(0, points.shape[0], chunk):
        p = points[start : start + chunk]
        a, b, c = (triangles[None, :, k] - p[:, None] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("pfj,pfj->pf", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("pfj,pfj->pf", a, b) * lc
            + np.einsum("pfj,pfj->pf", b, c) * la
            + np.einsum("pfj,pfj->pf", c, a) * lb
        )
        out[start : start + chunk] = 2.0 * np.arctan2(det, den).sum(axis=1) / (4.0 * np.pi)
    return out


def transform(points, pose):
    return points @ pose[:3, :3].T + pose[:3, 3]


def rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
