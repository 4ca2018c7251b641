"""Mesh-building helpers for the built-in hand: ring strips, fans, frames along chains.

Private to :mod:`service.hand.builtin`; numpy only.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fan", "smoothstep", "strip"]


def smoothstep(t: np.ndarray) -> np.ndarray:
    """Cubic smoothstep ``3t² − 2t³`` of ``t`` clipped to [0, 1].

    Parameters
    ----------
    t : (...) float64

    Returns
    -------
    (...) float64
    """
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def strip(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Triangles joining two closed rings of equal length.

    Each quad ``(a[i], a[i+1], b[i+1], b[i])`` is split along its shorter diagonal.
    Ring ``a`` is used backwards (``a[i+1] → a[i]``) and ``b`` forwards, so that the
    strips of a tube ``r0, r1, r2, ...`` (all rings ordered the same way) are
    consistently oriented.

    Parameters
    ----------
    a, b : (n,) int64
        Vertex indices of the two rings.
    points : (V, 3) float64
        Vertex positions (to choose the diagonals).

    Returns
    -------
    (2n, 3) int64
    """
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    a1, b1 = np.roll(a, -1), np.roll(b, -1)
    d1 = np.linalg.norm(points[a1] - points[b], axis=1)  # diagonal a[i+1]-b[i]
    d2 = np.linalg.norm(points[a] - points[b1], axis=1)  # diagonal a[i]-b[i+1]
    use1 = d1 <= d2
    t1 = np.where(use1[:, None], np.stack([a1, a, b], 1), np.stack([a1, a, b1], 1))
    t2 = np.where(use1[:, None], np.stack([a1, b, b1], 1), np.stack([a, b, b1], 1))
    return np.concatenate([t1, t2]).astype(np.int64)


def fan(ring: np.ndarray, apex: int) -> np.ndarray:
    """Triangles closing a ring with one apex vertex (same orientation as :func:`strip`).

    Parameters
    ----------
    ring : (n,) int64
    apex : int

    Returns
    -------
    (n, 3) int64
    """
    ring = np.asarray(ring, dtype=np.int64)
    r1 = np.roll(ring, -1)
    return np.stack([r1, ring, np.full_like(ring, apex)], axis=1)


def rotation_slerp(r0: np.ndarray, r1: np.ndarray, t: float) -> np.ndarray:
    """Rotation a fraction ``t`` of the way from ``r0`` to ``r1``.

    Parameters
    ----------
    r0, r1 : (3, 3) float64
    t : float

    Returns
    -------
    (3, 3) float64
    """
    from service.hand.transforms import axis_angle_matrix

    rel = r0.T @ r1
    angle = np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))
    if angle < 1e-12:
        return r0.copy()
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    return r0 @ axis_angle_matrix(axis, t * angle)


def loop_from_edges(edges: np.ndarray) -> np.ndarray:
    """Chain directed boundary edges into one closed loop.

    Parameters
    ----------
    edges : (n, 2) int64
        Directed edges forming a single cycle.

    Returns
    -------
    (n,) int64
        Vertices in cycle order, ``loop[i] → loop[i+1]`` being an edge.
    """
    nxt = {int(a): int(b) for a, b in edges}
    start = int(edges[0, 0])
    loop = [start]
    while True:
        v = nxt[loop[-1]]
        if v == start:
            break
        loop.append(v)
        if len(loop) > len(edges):
            raise RuntimeError("boundary edges do not form one loop")
    if len(loop) != len(edges):
        raise RuntimeError("boundary edges form more than one loop")
    return np.array(loop, dtype=np.int64)
