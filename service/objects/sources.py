"""Where objects come from: raw arrays, primitives and mesh files.

Each source validates its input, cleans the mesh (:func:`clean_mesh`), winds it
consistently and outward (:func:`orient_outward`), computes the per-face data the
contact queries use and builds the object's sphere tree, once.

trimesh is used for primitives and file parsing only (no scipy, networkx or other
optional dependency is needed on these paths); the resulting :class:`ObjectModel`
holds plain numpy arrays.
"""

import dataclasses
import io
import math
import uuid
from collections.abc import Mapping
from numbers import Real

import numpy as np
import trimesh

from service.collision.spheres import build_sphere_tree
from service.errors import InvalidInput
from service.file_checks import check_mesh_file
from service.limits import MAX_COORDINATE
from service.objects.cleaning import clean_mesh, orient_outward
from service.objects.model import ObjectModel, prepared_object
from service.objects.validation import (
    check_faces,
    check_friction,
    check_max_triangles,
    check_name,
    check_vertices,
)

__all__ = [
    "DEFAULT_FRICTION",
    "DEFAULT_MAX_TRIANGLES",
    "PRIMITIVE_TYPES",
    "SUPPORTED_FILE_TYPES",
    "from_file",
    "from_mesh",
    "from_primitive",
]

DEFAULT_FRICTION = 0.5
DEFAULT_MAX_TRIANGLES = 500_000
#: File types :func:`from_file` reads (``stl`` covers ASCII and binary).
SUPPORTED_FILE_TYPES = ("glb", "gltf", "obj", "off", "ply", "stl")
#: Primitive types :func:`from_primitive` builds, with their keys (type excluded).
PRIMITIVE_TYPES = {
    "box": ("extents",),
    "sphere": ("radius", "subdivisions"),
    "cylinder": ("radius", "height", "sections"),
    "capsule": ("radius", "height", "sections"),
}
_SUBDIVISIONS = (0, 6)  # icosphere levels: 20 to 81,920 triangles
_SECTIONS = (3, 256)  # a capsule has 2 * sections**2 triangles


def _assemble(vertices, faces, *, name, friction, max_triangles, source: str,
              object_id: str | None) -> ObjectModel:
    name = check_name(name)
    friction = check_friction(friction)
    max_triangles = check_max_triangles(max_triangles)
    if object_id is not None and (not isinstance(object_id, str) or not object_id):
        raise InvalidInput(f"expected `object_id` to be a non-empty string, got {object_id!r}")
    vertices = check_vertices(vertices)
    faces = check_faces(faces, vertices.shape[0], max_triangles)
    vertices, faces, report = clean_mesh(vertices, faces)
    oriented = orient_outward(vertices, faces)
    faces = oriented.faces
    report = dataclasses.replace(report, reoriented_faces=oriented.flipped)

    corners = vertices[faces]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    doubled = np.linalg.norm(cross, axis=1)
    normals = cross / doubled[:, None]
    offsets = np.einsum("ij,ij->i", normals, corners[:, 0])
    bounds = np.stack([vertices.min(axis=0), vertices.max(axis=0)])
    volume = None
    if oriented.watertight:
        centred = corners - bounds.mean(axis=0)
        volume = float(np.einsum("ij,ij->", centred[:, 0],
                                 np.cross(centred[:, 1], centred[:, 2])) / 6.0)
    flat = faces.reshape(-1)
    summed = np.stack(
        [np.bincount(flat, weights=np.repeat(cross[:, j], 3), minlength=vertices.shape[0])
         for j in range(3)], axis=1)
    length = np.linalg.norm(summed, axis=1)
    vertex_normals = np.divide(summed, length[:, None], out=np.zeros_like(summed),
                               where=length[:, None] > 0.0)
    tree = build_sphere_tree(vertices, faces)
    return prepared_object(
        {
            "id": object_id or uuid.uuid4().hex,
            "name": name,
            "vertices": vertices,
            "faces": faces,
            "friction": friction,
            "watertight": oriented.watertight,
            "face_normals": normals,
            "bounds": bounds,
            "area": float(0.5 * doubled.sum()),
            "volume": volume,
            "cleaning": report,
            "source": source,
            "tree": tree,
            "face_offsets": offsets,
            "face_areas": 0.5 * doubled,
            "edges": oriented.edges,
            "vertex_normals": vertex_normals,
        }
    )


def from_mesh(vertices, faces, *, name: str, friction: float = DEFAULT_FRICTION,
              max_triangles: int = DEFAULT_MAX_TRIANGLES,
              object_id: str | None = None) -> ObjectModel:
    """An object from vertex and face arrays (the JSON ``mesh`` upload).

    Parameters
    ----------
    vertices : array_like, (V, 3)
        ``[x, y, z]`` positions, metres, finite, each ``|x| <= 1e6``.
    faces : array_like, (F, 3)
        Vertex index triples (integers; ``2.0`` is accepted), ``1 <= F <=
        max_triangles``. Non-watertight meshes are accepted (``watertight=False``).
    name : str
        Non-empty.
    friction : float
        μ >= 0 (default 0.5).
    max_triangles : int
        Largest accepted ``F`` before cleaning (default 500,000).
    object_id : str, optional
        Defaults to a fresh uuid4 hex string.

    Returns
    -------
    ObjectModel
        ``source="mesh"``.
    """
    return _assemble(vertices, faces, name=name, friction=friction,
                     max_triangles=max_triangles, source="mesh", object_id=object_id)


def _positive(spec: Mapping, key: str, kind: str) -> float:
    if key not in spec:
        raise InvalidInput(f"a {kind} needs `{key}`")
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InvalidInput(f"expected the {kind}'s `{key}` to be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0.0 or value > MAX_COORDINATE:
        raise InvalidInput(
            f"expected the {kind}'s `{key}` to be a positive size up to "
            f"{MAX_COORDINATE:g} m, got {value}"
        )
    return value


def _count(spec: Mapping, key: str, kind: str, default: int, limits: tuple[int, int]) -> int:
    value = spec.get(key, default)
    low, high = limits
    if (isinstance(value, bool) or not isinstance(value, int | np.integer)
            or not low <= value <= high):
        raise InvalidInput(
            f"expected the {kind}'s `{key}` to be an integer from {low} to {high}, "
            f"got {value!r}"
        )
    return int(value)


def _primitive_mesh(spec: Mapping) -> tuple[str, trimesh.Trimesh]:
    if not isinstance(spec, Mapping):
        raise InvalidInput(f"expected the primitive to be an object, got {type(spec).__name__}")
    spec = {key: value for key, value in spec.items() if value is not None}
    kind = spec.get("type")
    if kind not in PRIMITIVE_TYPES:
        raise InvalidInput(
            f"unknown primitive type {kind!r}, expected one of "
            f"{', '.join(sorted(PRIMITIVE_TYPES))}"
        )
    unknown = sorted(set(spec) - {"type", *PRIMITIVE_TYPES[kind]})
    if unknown:
        raise InvalidInput(
            f"unknown key(s) {', '.join(map(repr, unknown))} for a {kind}, expected "
            f"{', '.join(PRIMITIVE_TYPES[kind])}"
        )
    if kind == "box":
        extents = spec.get("extents")
        if isinstance(extents, str | bytes) or np.shape(extents) != (3,):
            raise InvalidInput(
                f"expected the box's `extents` to be [x, y, z], got {extents!r}"
            )
        sizes = [_positive({"extents": e}, "extents", "box") for e in extents]
        return kind, trimesh.creation.box(extents=sizes)
    radius = _positive(spec, "radius", kind)
    if kind == "sphere":
        level = _count(spec, "subdivisions", kind, 3, _SUBDIVISIONS)
        return kind, trimesh.creation.icosphere(subdivisions=level, radius=radius)
    height = _positive(spec, "height", kind)
    sections = _count(spec, "sections", kind, 32, _SECTIONS)
    if kind == "cylinder":
        return kind, trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    return kind, trimesh.creation.capsule(height=height, radius=radius,
                                          count=[sections, sections])


def from_primitive(spec: Mapping, *, name: str | None = None,
                   friction: float = DEFAULT_FRICTION,
                   object_id: str | None = None) -> ObjectModel:
    """An object from a primitive description, centred at the origin.

    Parameters
    ----------
    spec : Mapping
        One of (keys with a ``None`` value count as absent; other keys are refused)

        - ``{"type": "box", "extents": [x, y, z]}``, edge lengths;
        - ``{"type": "sphere", "radius": r, "subdivisions": 3}``, an icosphere
          (``20 * 4**subdivisions`` triangles, subdivisions 0 to 6) whose vertices lie
          on the sphere (its volume is a little less than 4/3 π r³);
        - ``{"type": "cylinder", "radius": r, "height": h, "sections": 32}``, axis Z,
          ``h`` the full length;
        - ``{"type": "capsule", "radius": r, "height": h, "sections": 32}``, axis Z,
          ``h`` the length of the cylindrical part, i.e. the distance between the
          centres of the two hemispheres (trimesh's meaning): the total length is
          ``h + 2 r``.

        Sizes are metres, positive and at most 1e6; ``sections`` (around the axis and
        along each hemisphere) from 3 to 256.
    name : str, optional
        Defaults to the type (``"box"``).
    friction : float
        μ >= 0 (default 0.5).
    object_id : str, optional
        Defaults to a fresh uuid4 hex string.

    Returns
    -------
    ObjectModel
        ``source="primitive:<type>"``, watertight, outward normals.
    """
    kind, mesh = _primitive_mesh(spec)
    vertices = np.array(mesh.vertices, dtype=np.float64)
    vertices -= 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return _assemble(vertices, np.array(mesh.faces, dtype=np.int64),
                     name=kind if name is None else name, friction=friction,
                     max_triangles=DEFAULT_MAX_TRIANGLES, source=f"primitive:{kind}",
                     object_id=object_id)


def _load_file(data: bytes, file_type: str, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    label = file_type.upper() if file_type != "gltf" else "glTF"
    if not data:
        raise InvalidInput(f"the {label} file is empty")
    hint = ""
    if file_type == "gltf":
        hint = " (a .gltf upload must embed its buffers as data: URIs; or send a .glb)"
    try:
        check_mesh_file(data, file_type, max_triangles)  # before trimesh allocates anything
    except InvalidInput as exc:
        raise InvalidInput(f"could not read the {label} file: {exc}{hint}") from None
    options = {"process": False}
    if file_type in ("glb", "gltf"):
        options["skip_materials"] = True  # geometry only: no texture decoding
    try:
        with np.errstate(all="ignore"):
            scene = trimesh.load_scene(file_obj=io.BytesIO(data), file_type=file_type,
                                       **options)
            parts = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh)]
            vertices = [np.asarray(g.vertices, dtype=np.float64).reshape(-1, 3) for g in parts]
            faces = [np.asarray(g.faces, dtype=np.int64).reshape(-1, 3) for g in parts]
    except Exception as exc:  # any loader failure is the file's fault
        detail = f"{type(exc).__name__}: {exc}"
        if len(detail) > 300:
            detail = detail[:297] + "..."
        raise InvalidInput(f"could not read the {label} file: {detail}{hint}") from None
    if not sum(f.shape[0] for f in faces):
        raise InvalidInput(f"could not read the {label} file: it holds no triangles")
    offsets = np.cumsum([0] + [v.shape[0] for v in vertices[:-1]])
    return (np.concatenate(vertices),
            np.concatenate([f + o for f, o in zip(faces, offsets, strict=True)]))


def from_file(data: bytes, file_type: str, *, name: str, friction: float = DEFAULT_FRICTION,
              max_triangles: int = DEFAULT_MAX_TRIANGLES,
              object_id: str | None = None) -> ObjectModel:
    """An object from the bytes of a mesh file.

    Parameters
    ----------
    data : bytes
        The whole file (bytes, bytearray or memoryview).
    file_type : str
        One of :data:`SUPPORTED_FILE_TYPES` (case and a leading dot are ignored):
        ``stl`` (ASCII or binary), ``obj``, ``ply``, ``off``, ``glb`` or ``gltf``
        (self-contained, buffers as data URIs). A glTF/GLB scene is flattened into
        one mesh with every node's transform applied; materials are ignored.
    name : str
        Non-empty.
    friction : float
        μ >= 0 (default 0.5).
    max_triangles : int
        Largest accepted triangle count (default 500,000).
    object_id : str, optional
        Defaults to a fresh uuid4 hex string.

    Returns
    -------
    ObjectModel
        ``source="file:<type>"``.
    """
    if not isinstance(file_type, str):
        raise InvalidInput(f"expected `file_type` to be a string, got {type(file_type).__name__}")
    kind = file_type.strip().lower().lstrip(".")
    if kind not in SUPPORTED_FILE_TYPES:
        raise InvalidInput(
            f"file type {file_type!r} is not supported, expected one of "
            f"{', '.join(SUPPORTED_FILE_TYPES)}"
        )
    if not isinstance(data, bytes | bytearray | memoryview):
        raise InvalidInput(f"expected the file's bytes, got {type(data).__name__}")
    check_name(name)
    check_friction(friction)
    check_max_triangles(max_triangles)
    vertices, faces = _load_file(bytes(data), kind, max_triangles)
    return _assemble(vertices, faces, name=name, friction=friction,
                     max_triangles=max_triangles, source=f"file:{kind}",
                     object_id=object_id)
