"""The hand side of the broad phase: a sphere-tree topology built once, refit every frame."""

from __future__ import annotations

import weakref

import numpy as np

from service.collision.spheres import SphereTree, SphereTreeRefitter, build_sphere_tree
from service.errors import InvalidInput

__all__ = ["DEFAULT_HAND_LEAF_SIZE", "HandCollider"]

#: Triangles per leaf of the hand's tree (leaves hold 2 to 4). Larger leaves make the
#: refit and the traversal cheaper (fewer nodes and steps) but the candidate list
#: longer. Measured per frame (default hand, held / deep): 4, 8 and 16 tie on a box and
#: a 1,280-triangle sphere (2.5–5.5 ms); on an 81,920-triangle sphere 4 is fastest
#: (4.9 / 10.8 ms against 5.2 / 12.4 for 8 and 5.6 / 16.1 for 16).
DEFAULT_HAND_LEAF_SIZE = 4


class HandCollider:
    """Collision state of one hand mesh: topology built once, spheres refit per frame.

    Not thread-safe (it owns refit buffers): one per session or per thread. It also
    remembers, per object, each vertex's nearest object triangle of the last frames, a
    distance bound that speeds up the next frame's searches (results never depend on
    it: a fresh collider gives the same).

    Parameters
    ----------
    vertices : (V, 3) float64
        A pose of the mesh (the rest pose); only used to build the tree's layout.
    faces : (F, 3) int64
    face_labels : (F,) int64
        Segment label of each face (an index into ``label_names``).
    label_names : sequence of str, optional
        Names of the labels, e.g. :data:`service.hand.joints.SEGMENT_LABELS`
        (``"palm"``, ``"thumb-PP"``, ...). Default: ``"label-<i>"``.
    leaf_size, branching : int
        Shape of the hand's sphere tree (see :func:`build_sphere_tree`).

    Attributes
    ----------
    faces : (F, 3) int64
    face_labels : (F,) int64
    label_names : tuple of str
    n_labels : int
    label_vertex : (M, 2) int64
        Distinct ``(label, vertex)`` pairs (a vertex on the border of two segments
        belongs to both), sorted by label then vertex.
    label_start : (n_labels + 1,) int64
        Label ``l`` owns rows ``label_start[l]:label_start[l + 1]`` of ``label_vertex``.
    leaf_triangles : (n_leaves, L) int64
        Triangles of each leaf of the hand's tree, padded with -1.
    """

    def __init__(
        self,
        vertices,
        faces,
        face_labels,
        label_names=None,
        *,
        leaf_size: int = DEFAULT_HAND_LEAF_SIZE,
        branching: int = 8,
    ) -> None:
        tree = build_sphere_tree(vertices, faces, leaf_size=leaf_size, branching=branching)
        faces = np.asarray(faces).astype(np.int64)
        labels = np.asarray(face_labels)
        if labels.shape != (faces.shape[0],) or not np.issubdtype(labels.dtype, np.integer):
            raise InvalidInput(
                f"expected `face_labels` to be {faces.shape[0]} integers, got "
                f"shape {labels.shape} dtype {labels.dtype}"
            )
        labels = labels.astype(np.int64)
        if labels.min() < 0:
            raise InvalidInput(f"expected `face_labels` >= 0, got {labels.min()}")
        n_labels = int(labels.max()) + 1
        if label_names is None:
            label_names = tuple(f"label-{i}" for i in range(n_labels))
        label_names = tuple(str(name) for name in label_names)
        if len(label_names) < n_labels:
            raise InvalidInput(
                f"expected at least {n_labels} `label_names`, got {len(label_names)}"
            )
        n_labels = len(label_names)
        n_v = tree.n_vertices
        key = np.unique(np.repeat(labels, 3) * n_v + faces.ravel())
        label_vertex = np.stack([key // n_v, key % n_v], axis=1)
        for array in (faces, labels, label_vertex):
            array.flags.writeable = False
        self.faces = faces
        #: the three (F,) vertex-id columns of ``faces``, contiguous
        self.corner_columns = tuple(np.ascontiguousarray(faces[:, k]) for k in range(3))
        self._face_rows = np.ascontiguousarray(faces.T)  # (3, F)
        self.face_labels = labels
        self.label_names = label_names
        self.n_labels = n_labels
        self.label_vertex = label_vertex
        self.label_start = np.searchsorted(label_vertex[:, 0], np.arange(n_labels + 1))
        self.topology = tree
        counts = tree.leaf_tri_count
        slot = np.arange(int(counts.max()))[None, :]
        index = tree.leaf_tri_start[:, None] + np.minimum(slot, counts[:, None] - 1)
        self.leaf_triangles = np.where(slot < counts[:, None], tree.tri_order[index], -1)
        self.leaf_triangles.flags.writeable = False
        self._refitter = SphereTreeRefitter(tree)
        # the same tables with the leaves in the refitter's compute order
        order = self._refitter.leaf_order
        self._leaf_triangles_compute = self.leaf_triangles[order]
        self._leaf_vertices_compute = np.ascontiguousarray(tree.leaf_vertices[:, order])
        self._memory: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        #: :meth:`finger_segment` of each label
        self._finger_segments = tuple(self.finger_segment(lab) for lab in range(n_labels))

    @classmethod
    def from_model(cls, model, **kwargs) -> HandCollider:
        """From a :class:`~service.hand.HandModel` (its rest skin, faces and labels)."""
        from service.hand.joints import SEGMENT_LABELS

        return cls(model.vertices, model.faces, model.face_labels, SEGMENT_LABELS, **kwargs)

    @property
    def n_vertices(self) -> int:
        """Number of vertices ``V``."""
        return self.topology.n_vertices

    def refit(self, vertices) -> SphereTree:
        """The hand's tree fitted to this frame's skinned vertices.

        Parameters
        ----------
        vertices : (V, 3) float64
            World frame, finite.

        Returns
        -------
        SphereTree
        """
        return self._refitter.refit(vertices)

    def _nearest_memory(self, obj, slot: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Per vertex, its nearest triangle of ``obj`` when last computed ((V,) int64,
        -1 never) and where the vertex was then ((V, 3), object frame), for the
        ``slot``-th placement of ``obj`` in a frame.

        Only ever used as a distance bound, so results never depend on it.
        """
        per_object = self._memory.get(obj)
        if per_object is None:
            per_object = self._memory[obj] = {}
        memory = per_object.get(slot)
        if memory is None:
            memory = per_object[slot] = (
                np.full(self.n_vertices, -1, dtype=np.int64),
                np.zeros((self.n_vertices, 3)),
            )
        return memory

    def finger_segment(self, label: int) -> tuple[str, str | None]:
        """``("index", "PP")`` for ``"index-PP"``, ``("palm", None)`` for ``"palm"``."""
        name = self.label_names[label]
        finger, _, segment = name.partition("-")
        return finger, (segment or None)
