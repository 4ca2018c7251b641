"""Export of skinned meshes to files any mesh viewer opens (PLY, GLB, OBJ, STL)."""

from __future__ import annotations

import numpy as np
import trimesh

from service.errors import InvalidInput

__all__ = ["EXPORT_TYPES", "mesh_bytes"]

EXPORT_TYPES = ("ply", "glb", "obj", "stl")


def mesh_bytes(vertices: np.ndarray, faces: np.ndarray, file_type: str) -> bytes:
    """The mesh ``vertices (V, 3)``, ``faces (F, 3)`` encoded as ``file_type``."""
    kind = file_type.lower().lstrip(".")
    if kind not in EXPORT_TYPES:
        raise InvalidInput(f"expected an export type in {list(EXPORT_TYPES)}, got {file_type!r}")
    mesh = trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False)
    data = mesh.export(file_type=kind)
    return data.encode() if isinstance(data, str) else bytes(data)
