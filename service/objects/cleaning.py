"""Mesh cleaning and consistent, outward winding, in numpy only.

trimesh's ``fix_normals`` needs scipy or networkx for its face graph; neither is a
run-time dependency here, so the face graph is walked with vectorised numpy instead.
"""

from dataclasses import dataclass

import numpy as np

from service.errors import InvalidInput

__all__ = [
    "CleaningReport",
    "Orientation",
    "clean_mesh",
    "edge_groups",
    "orient_outward",
]

#: A face is degenerate when its area is at most this times the squared diagonal of
#: the mesh's bounding box (1e-14 m² for a 1 m object).
DEGENERATE_AREA = 1e-14


@dataclass(frozen=True)
class CleaningReport:
    """What cleaning changed. ``V_in = V_out + merged_vertices + dropped_unreferenced``.

    Attributes
    ----------
    dropped_degenerate : int
        Faces dropped for a repeated vertex or a (near) zero area.
    dropped_duplicate : int
        Faces dropped for using the same three vertices as an earlier face (in any
        order, so an oppositely wound copy counts too).
    merged_vertices : int
        Vertices merged into an earlier vertex with exactly the same coordinates.
    dropped_unreferenced : int
        Distinct vertices used by no remaining face.
    reoriented_faces : int
        Faces whose winding was reversed to make the surface consistent and outward.
    """

    dropped_degenerate: int = 0
    dropped_duplicate: int = 0
    merged_vertices: int = 0
    dropped_unreferenced: int = 0
    reoriented_faces: int = 0


def _first_of_equal_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group equal rows of ``rows`` (n, k).

    Returns ``(first, group)``: ``first`` (g,) the index of each group's first row, in
    increasing order; ``group`` (n,) each row's group, numbered in that order.
    """
    n = rows.shape[0]
    order = np.lexsort(rows.T[::-1])
    ordered = rows[order]
    starts = np.ones(n, dtype=bool)
    starts[1:] = (ordered[1:] != ordered[:-1]).any(axis=1)
    sorted_group = np.cumsum(starts) - 1
    first = order[starts]  # lexsort is stable: the smallest index of each group
    rank = np.empty(first.shape[0], dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    group = np.empty(n, dtype=np.int64)
    group[order] = rank[sorted_group]
    return np.sort(first), group


def clean_mesh(vertices: np.ndarray, faces: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, CleaningReport]:
    """Merge equal vertices, drop degenerate and duplicate faces and unused vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
        Finite positions.
    faces : (F, 3) int64
        Valid vertex indices.

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64
        Face order and winding kept; ``F' >= 1``.
    report : CleaningReport
    """
    vertices = vertices + 0.0  # -0.0 becomes 0.0, so it merges with 0.0
    first, group = _first_of_equal_rows(vertices)
    merged = vertices.shape[0] - first.shape[0]
    vertices = vertices[first]
    faces = group[faces]

    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 0] == faces[:, 2]))
    used = np.zeros(vertices.shape[0], dtype=bool)
    used[faces.reshape(-1)] = True
    lo, hi = vertices[used].min(axis=0), vertices[used].max(axis=0)
    corners = vertices[faces] - lo
    doubled = np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    tiny = 0.5 * doubled <= DEGENERATE_AREA * float(np.sum((hi - lo) ** 2))
    degenerate = repeated | tiny
    n_degenerate = int(degenerate.sum())
    faces = faces[~degenerate]
    n_duplicate = 0
    if faces.shape[0]:
        keep, _ = _first_of_equal_rows(np.sort(faces, axis=1))
        n_duplicate = faces.shape[0] - keep.shape[0]
        faces = faces[keep]
    if not faces.shape[0]:
        raise InvalidInput(
            f"nothing is left of the mesh after cleaning: all {n_degenerate + n_duplicate} "
            f"faces were degenerate ({n_degenerate}) or duplicates ({n_duplicate})"
        )
    referenced = np.zeros(vertices.shape[0], dtype=bool)
    referenced[faces.reshape(-1)] = True
    new_index = np.cumsum(referenced) - 1
    report = CleaningReport(
        dropped_degenerate=n_degenerate,
        dropped_duplicate=n_duplicate,
        merged_vertices=merged,
        dropped_unreferenced=int((~referenced).sum()),
    )
    return vertices[referenced], new_index[faces], report


def edge_groups(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The faces' half-edges grouped by undirected edge.

    Parameters
    ----------
    faces : (F, 3) int64
    n_vertices : int

    Returns
    -------
    order : (3F,) int64
        Half-edge ids (``3 * face + corner``, edge from corner to the next corner)
        sorted by undirected edge.
    starts : (E,) int64
        Start of each undirected edge's run in ``order``.
    edges : (E, 2) int64
        The undirected edges, smaller vertex first, sorted.
    """
    tail = faces.reshape(-1)
    head = faces[:, [1, 2, 0]].reshape(-1)
    small, large = np.minimum(tail, head), np.maximum(tail, head)
    key = small * n_vertices + large
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    run = np.ones(ordered.shape[0], dtype=bool)
    run[1:] = ordered[1:] != ordered[:-1]
    starts = np.flatnonzero(run)
    edges = np.stack([small[order[starts]], large[order[starts]]], axis=1)
    return order, starts, edges


@dataclass(frozen=True)
class Orientation:
    """Result of :func:`orient_outward`.

    Attributes
    ----------
    faces : (F, 3) int64
        Re-wound faces (same order).
    edges : (E, 2) int64
        Unique undirected edges, smaller vertex first.
    watertight : bool
        Every edge is shared by exactly two faces and the winding is consistent.
    flipped : int
        Number of faces whose winding was reversed.
    """

    faces: np.ndarray
    edges: np.ndarray
    watertight: bool
    flipped: int


def _components(n_faces: int, f1: np.ndarray, f2: np.ndarray) -> np.ndarray:
    """Connected component label (its smallest face) per face, by hooking + jumping."""
    parent = np.arange(n_faces, dtype=np.int64)
    while f1.shape[0]:
        p1, p2 = parent[f1], parent[f2]
        differ = p1 != p2
        if not differ.any():
            break
        p1, p2 = p1[differ], p2[differ]
        low = np.minimum(p1, p2)
        np.minimum.at(parent, p1, low)
        np.minimum.at(parent, p2, low)
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
    return parent


def _propagate_flips(n_faces: int, seeds: np.ndarray, f1: np.ndarray, f2: np.ndarray,
                     parity: np.ndarray) -> np.ndarray:
    """Breadth-first flip assignment from every component's seed at once."""
    src = np.concatenate([f1, f2])
    dst = np.concatenate([f2, f1])
    par = np.concatenate([parity, parity])
    order = np.argsort(src, kind="stable")
    dst, par = dst[order], par[order]
    degree = np.bincount(src, minlength=n_faces)
    start = np.cumsum(degree) - degree
    flip = np.zeros(n_faces, dtype=bool)
    seen = np.zeros(n_faces, dtype=bool)
    seen[seeds] = True
    frontier = seeds
    while frontier.shape[0]:
        counts = degree[frontier]
        offsets = np.cumsum(counts)
        rank = np.arange(int(offsets[-1])) - np.repeat(offsets - counts, counts)
        slot = np.repeat(start[frontier], counts) + rank
        near, near_par = dst[slot], par[slot]
        from_face = np.repeat(frontier, counts)
        fresh = ~seen[near]
        near, near_par, from_face = near[fresh], near_par[fresh], from_face[fresh]
        frontier, first = np.unique(near, return_index=True)
        flip[frontier] = flip[from_face[first]] ^ near_par[first]
        seen[frontier] = True
    return flip


def orient_outward(vertices: np.ndarray, faces: np.ndarray) -> Orientation:
    """Wind every face consistently with its neighbours and outward.

    Faces that share a manifold edge (one used by exactly two faces) are made to
    traverse it in opposite directions, component by component. Then each closed,
    orientable component is turned so that its signed volume is positive (normals
    point out of the enclosed solid), and each other component so that most of its
    area (area-weighted) keeps the winding it came with.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Cleaned: no degenerate or duplicate faces.

    Returns
    -------
    Orientation
    """
    n_faces = faces.shape[0]
    order, starts, edges = edge_groups(faces, vertices.shape[0])
    counts = np.diff(np.append(starts, order.shape[0]))
    pair = starts[counts == 2]
    h1, h2 = order[pair], order[pair + 1]
    f1, f2 = h1 // 3, h2 // 3
    tail = faces.reshape(-1)
    parity = tail[h1] == tail[h2]  # same direction along the edge: one of them must flip

    label = _components(n_faces, f1, f2)
    seeds = np.flatnonzero(label == np.arange(n_faces))
    flip = _propagate_flips(n_faces, seeds, f1, f2, parity)

    inconsistent = (flip[f1] ^ flip[f2]) != parity
    bad = np.zeros(n_faces, dtype=bool)  # components that are open or not orientable
    bad[label[f1[inconsistent]]] = True
    open_half = order[np.repeat(counts != 2, counts)]
    bad[label[open_half // 3]] = True
    bad = bad[label]

    oriented = np.where(flip[:, None], faces[:, [0, 2, 1]], faces)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    corners = vertices[oriented] - centre
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    volume = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))
    area = np.linalg.norm(cross, axis=1)
    kept_area = np.where(flip, -area, area)
    score = np.where(bad, kept_area, volume)
    turn = np.bincount(label, weights=score, minlength=n_faces) < 0.0
    flip ^= turn[label]
    oriented = np.where(flip[:, None], faces[:, [0, 2, 1]], faces)
    return Orientation(
        faces=oriented,
        edges=edges,
        watertight=not bool(bad.any()),
        flipped=int(flip.sum()),
    )
