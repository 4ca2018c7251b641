"""Import of skinned glTF 2.0 hands (GLB or .gltf with embedded base64 buffers).

What is read: the first mesh node that has a skin and whose mesh has a triangle
primitive (mode 4, indexed or not) with ``POSITION``, ``JOINTS_0`` and ``WEIGHTS_0``;
the skin's ``joints`` and ``inverseBindMatrices`` (identity when absent, per the spec);
the node hierarchy of the file (TRS or ``matrix``; joints may be nested or siblings).

Rest skin. glTF skins a vertex with the joints' world transforms and ignores the mesh
node's own transform, so the rest vertices are ``v' = Σ w_i (J_i · IBM_i) v`` with
``J_i`` the joint node's world matrix in the file's default pose (usually
``J_i · IBM_i = I``, and then ``v' = v``).

Bind pose. The bind pose of a WebXR joint is its node's world transform ``J_i``
(equal to ``IBM_i⁻¹`` when the file is stored in its bind pose), made rigid by a polar
decomposition: any node scale is factored out (vertices are already in world units).
The asset's joint frames are kept as they are, not re-oriented to the WebXR
convention: skinning needs only ``Pose_j · bind_j⁻¹``. (The WebXR generic hand does use
the WebXR convention; :mod:`service.hand.kinematics` assumes it.)

Joint names: WebXR names, case-insensitive, ``_`` and ``-`` interchangeable, with an
optional ``left``/``right``/``l``/``r``/``hand`` prefix (``"r_index_finger_tip"``,
``"Hand-Wrist"``). Skin joints that are not WebXR joints hand their weights to their
nearest WebXR ancestor (or the wrist when they have none). All 25 WebXR joints must be
in the skin.

Sparse accessors, external URIs and non-triangle primitives are refused with
:class:`~service.errors.InvalidInput`, and so is a file whose declared sizes exceed its
bytes (an accessor's elements × stride past its buffer view, a zero-filled accessor
larger than the file, JSON nested past 100 levels: :mod:`service.file_checks`), before
anything is allocated.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np

from service.errors import InvalidInput
from service.file_checks import check_gltf_layout, split_gltf
from service.hand.joints import JOINT_INDEX, JOINT_LABEL, JOINT_NAMES, NUM_JOINTS, PARENTS
from service.hand.model import HandModel, check_handedness
from service.hand.transforms import orthonormalize, pose_matrix

__all__ = ["load_gltf", "load_hand_file", "normalize_joint_name", "parse_gltf"]

_COMPONENT = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")
_PREFIX = re.compile(r"^(?:(?:left|right|l|r|hand)-)+")


def normalize_joint_name(name: object) -> str | None:
    """The WebXR joint name a node name stands for, or ``None``.

    Parameters
    ----------
    name : object
        A node name (non-strings give ``None``).

    Returns
    -------
    str or None
    """
    if not isinstance(name, str):
        return None
    n = name.strip().lower().replace("_", "-").replace(" ", "-")
    if n in JOINT_INDEX:
        return n
    stripped = _PREFIX.sub("", n)
    return stripped if stripped in JOINT_INDEX else None


# ---------------------------------------------------------------------------- container
def parse_gltf(data: bytes) -> tuple[dict, list[bytes]]:
    """Split a GLB or .gltf file into its JSON document and its buffers, every declared
    size checked against the bytes present (:mod:`service.file_checks`).

    Parameters
    ----------
    data : bytes
        GLB (binary, magic ``glTF``) or UTF-8 JSON.

    Returns
    -------
    doc : dict
    buffers : list of bytes
        One per ``doc["buffers"]`` entry.
    """
    doc, buffers = split_gltf(data)
    check_gltf_layout(doc, buffers, len(data))
    return doc, buffers


def _list(doc: dict, key: str) -> list:
    value = doc.get(key, [])
    if not isinstance(value, list):
        raise InvalidInput(f"expected `{key}` to be an array")
    return value


def _get(doc: dict, key: str, index: object, what: str) -> dict:
    items = _list(doc, key)
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(items):
        raise InvalidInput(f"{what} refers to {key}[{index}], which does not exist")
    item = items[index]
    if not isinstance(item, dict):
        raise InvalidInput(f"{key}[{index}] is not an object")
    return item


def read_accessor(doc: dict, buffers: list[bytes], index: int, what: str) -> np.ndarray:
    """Read an accessor as float64 (normalised integers mapped to [0, 1] / [-1, 1]).

    Parameters
    ----------
    doc : dict
    buffers : list of bytes
    index : int
    what : str
        Used in messages (``"POSITION"``).

    Returns
    -------
    (count, ncomp) float64 or (count,) for scalars; integer data keeps integer values
    unless ``normalized``.
    """
    acc = _get(doc, "accessors", index, what)
    if "sparse" in acc:
        raise InvalidInput(f"{what}: sparse accessors are not supported")
    ctype = acc.get("componentType")
    if ctype not in _COMPONENT:
        raise InvalidInput(f"{what}: unknown componentType {ctype!r}")
    atype = acc.get("type")
    if atype not in _NCOMP:
        raise InvalidInput(f"{what}: unknown accessor type {atype!r}")
    count = acc.get("count")
    if not isinstance(count, int) or count < 0:
        raise InvalidInput(f"{what}: invalid count {count!r}")
    dtype = np.dtype(_COMPONENT[ctype]).newbyteorder("<")
    ncomp = _NCOMP[atype]
    if "bufferView" not in acc:
        out = np.zeros((count, ncomp))
    else:
        out = _view_values(doc, buffers, acc, what, dtype, ncomp, count)
        if acc.get("normalized", False) and dtype.kind in "iu":
            info = np.iinfo(dtype)
            out = np.maximum(out.astype(np.float64) / info.max, -1.0)
        out = out.astype(np.float64)
    if not np.all(np.isfinite(out)):
        raise InvalidInput(f"{what}: the data contains NaN or infinity")
    return out[:, 0] if ncomp == 1 else out


def _view_values(doc, buffers, acc, what, dtype, ncomp: int, count: int) -> np.ndarray:
    """The (count, ncomp) values of ``dtype`` an accessor reads from its bufferView."""
    view = _get(doc, "bufferViews", acc["bufferView"], what)
    buf_i = view.get("buffer")
    if not isinstance(buf_i, int) or not 0 <= buf_i < len(buffers):
        raise InvalidInput(f"{what}: bufferView refers to missing buffer {buf_i!r}")
    buf = buffers[buf_i]
    v_off = int(view.get("byteOffset", 0))
    v_len = int(view.get("byteLength", 0))
    if v_off < 0 or v_len < 0 or v_off + v_len > len(buf):
        raise InvalidInput(
            f"{what}: bufferView range {v_off}..{v_off + v_len} is outside the buffer "
            f"({len(buf)} bytes)"
        )
    elem = dtype.itemsize * ncomp
    stride = int(view.get("byteStride", 0)) or elem
    a_off = int(acc.get("byteOffset", 0))
    end = a_off + (stride * (count - 1) + elem if count else 0)
    if a_off < 0 or stride < elem or end > v_len:
        raise InvalidInput(
            f"{what}: accessor needs bytes {a_off}..{end} of its bufferView, which has "
            f"{v_len}"
        )
    raw = np.frombuffer(buf, dtype=np.uint8, count=v_len, offset=v_off)
    if not count:
        return np.zeros((0, ncomp), dtype=dtype)
    rows = np.lib.stride_tricks.as_strided(
        raw[a_off:], shape=(count, elem), strides=(stride, 1), writeable=False
    )
    return np.ascontiguousarray(rows).view(dtype).reshape(count, ncomp)


def _expect(doc, acc_index, what, types, ctypes) -> None:
    acc = _get(doc, "accessors", acc_index, what)
    if acc.get("type") not in types:
        raise InvalidInput(f"expected {what} to be {'/'.join(types)}, got {acc.get('type')!r}")
    if acc.get("componentType") not in ctypes:
        raise InvalidInput(
            f"expected {what} componentType in {sorted(ctypes)}, got {acc.get('componentType')!r}"
        )


# ------------------------------------------------------------------------------- scene
def _local_matrix(node: dict, i: int) -> np.ndarray:
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,) or not np.all(np.isfinite(m)):
            raise InvalidInput(f"node {i}: expected `matrix` of 16 finite numbers")
        return m.reshape(4, 4).T
    t = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
    r = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
    if t.shape != (3,) or r.shape != (4,) or s.shape != (3,):
        raise InvalidInput(f"node {i}: malformed translation/rotation/scale")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r)) and np.all(np.isfinite(s))):
        raise InvalidInput(f"node {i}: translation/rotation/scale contain NaN or infinity")
    if np.linalg.norm(r) == 0:
        raise InvalidInput(f"node {i}: zero rotation quaternion")
    m = pose_matrix(t, r)
    m[:3, :3] = m[:3, :3] * s[None, :]
    return m


def node_world_matrices(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    """World matrix and parent of every node of a glTF document.

    Parameters
    ----------
    doc : dict

    Returns
    -------
    world : (N, 4, 4) float64
    parent : (N,) int64
        -1 for roots.
    """
    nodes = _list(doc, "nodes")
    n = len(nodes)
    parent = np.full(n, -1, dtype=np.int64)
    for i, node in enumerate(nodes):
        if not isinstance(node, dict):
            raise InvalidInput(f"nodes[{i}] is not an object")
        for c in node.get("children", []):
            if not isinstance(c, int) or not 0 <= c < n:
                raise InvalidInput(f"node {i} has a child {c!r} that does not exist")
            if parent[c] >= 0:
                raise InvalidInput(f"node {c} has two parents")
            parent[c] = i
    local = np.array([_local_matrix(node, i) for i, node in enumerate(nodes)]).reshape(n, 4, 4)
    world = np.full((n, 4, 4), np.nan)
    for i in range(n):
        chain = []
        j = i
        while j >= 0 and np.isnan(world[j, 0, 0]):
            chain.append(j)
            j = int(parent[j])
            if len(chain) > n:
                raise InvalidInput("the node hierarchy has a cycle")
        acc = np.eye(4) if j < 0 else world[j]
        for k in reversed(chain):
            acc = acc @ local[k]
            world[k] = acc
    return world, parent


# ------------------------------------------------------------------------------ import
def _skinned_primitive(doc: dict) -> tuple[int, dict, dict]:
    for i, node in enumerate(_list(doc, "nodes")):
        if not isinstance(node, dict) or "mesh" not in node or "skin" not in node:
            continue
        mesh = _get(doc, "meshes", node["mesh"], f"node {i}")
        for prim in mesh.get("primitives", []):
            attrs = prim.get("attributes", {})
            if prim.get("mode", 4) == 4 and "POSITION" in attrs:
                if "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs:
                    raise InvalidInput(
                        f"the skinned mesh of node {i} has no JOINTS_0/WEIGHTS_0 attributes"
                    )
                return i, _get(doc, "skins", node["skin"], f"node {i}"), prim
    raise InvalidInput(
        "no skinned mesh: expected a node with `mesh` and `skin` whose mesh has a triangle "
        "primitive with POSITION, JOINTS_0 and WEIGHTS_0"
    )


def _joint_radius(vertices, bind, dominant) -> np.ndarray:
    pos = bind[:, :3, 3]
    child = {p: j for j, p in reversed(list(enumerate(PARENTS))) if p >= 0}
    out = np.full(NUM_JOINTS, np.nan)
    for j in range(NUM_JOINTS):
        a = pos[j]
        b = pos[child[j]] if j in child else pos[PARENTS[j]]
        src = j if j in child else PARENTS[j]
        sel = vertices[dominant == src]
        if len(sel) == 0:
            continue
        d = b - a
        t = np.clip((sel - a) @ d / max(float(d @ d), 1e-12), 0.0, 1.0)
        out[j] = float(np.median(np.linalg.norm(sel - (a + t[:, None] * d), axis=1)))
    fill = np.nanmedian(out) if np.any(np.isfinite(out)) else 0.01
    return np.where(np.isfinite(out), out, fill)


def load_gltf(
    data: bytes,
    handedness: str,
    name: str | None = None,
    id: str | None = None,
) -> HandModel:
    """Build a :class:`HandModel` from a skinned glTF/GLB hand.

    Parameters
    ----------
    data : bytes
        The file content (GLB, or .gltf JSON with base64 data URIs).
    handedness : str
        ``"left"`` or ``"right"`` (not inferred from the file).
    name : str, optional
        Default: the mesh or file's node name.
    id : str, optional
        Default: ``"gltf-"`` plus a content hash.

    Returns
    -------
    HandModel

    Raises
    ------
    InvalidInput
        Not glTF, truncated, out-of-range accessors, no skinned mesh, missing
        attributes or WebXR joints, NaN data, out-of-range indices, ...
    """
    check_handedness(handedness)
    _check_name(name)
    doc, buffers = parse_gltf(data)
    node_i, skin, prim = _skinned_primitive(doc)
    pos, joints, weights, faces = _mesh(doc, buffers, prim)
    world, parent = node_world_matrices(doc)
    skin_joints, ibm = _skin(doc, buffers, skin, joints, weights, len(world))
    rest, w_file = _rest_skin(world[skin_joints] @ ibm, pos, joints, weights)
    remap, node_of = _webxr_joints(doc, skin_joints, parent)
    w4, order, trimmed = _joint_weights(remap[joints], w_file)
    bind, _scale = orthonormalize(np.array([world[node_of[j]] for j in range(NUM_JOINTS)]))
    label_map = np.array(JOINT_LABEL, dtype=np.int64)
    # a name from the file loses its control characters; one given must have none
    default_name = _CONTROL.sub("", str(doc["nodes"][node_i].get("name") or "")).strip()
    return HandModel(
        id=id or f"gltf-{hashlib.sha256(bytes(data)).hexdigest()[:12]}",
        name=name or default_name or "glTF hand",
        handedness=handedness,
        vertices=rest,
        faces=faces,
        bind=bind,
        weights=w4,
        weight_joints=order.astype(np.int64),
        face_labels=label_map[np.argmax(trimmed[faces].sum(axis=1), axis=1)],
        vertex_labels=label_map[order[:, 0]],
        joint_radius=_joint_radius(rest, bind, order[:, 0]),
    )


def _joint_weights(
    joints: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each vertex's four largest weights over the 25 WebXR joints (``joints``: the
    file's four joints per vertex as WebXR indices), their joints, and the dense
    ``(n, 25)`` weights kept to those four."""
    nv = len(joints)
    dense = np.zeros((nv, NUM_JOINTS))
    np.add.at(dense, (np.repeat(np.arange(nv), 4), joints.ravel()), weights.ravel())
    w4, order = _four_largest(dense)
    trimmed = np.zeros_like(dense)
    np.put_along_axis(trimmed, order, w4, axis=1)
    return w4, order, trimmed


def _check_name(name: str | None) -> None:
    if name is not None and _CONTROL.search(str(name)):
        raise InvalidInput("expected the hand's `name` without control characters (NUL, tab, ...)")


def _rest_skin(skin_m, pos, joints, weights) -> tuple[np.ndarray, np.ndarray]:
    """The rest skin ``v' = Σ w (J · IBM) v`` with the file's own weights (normalised,
    returned too); ``skin_m`` (nj, 4, 4) the skin joints' ``J · IBM``."""
    sums = weights.sum(axis=1)
    if np.any(sums <= 0):
        raise InvalidInput(f"vertex {int(np.argmax(sums <= 0))} has no skinning weight")
    w_file = weights / sums[:, None]
    vh = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    per = np.einsum("vkij,vj->vki", skin_m[joints], vh)[..., :3]
    return np.einsum("vk,vki->vi", w_file, per), w_file


def _mesh(doc: dict, buffers: list[bytes], prim: dict) -> tuple:
    """The skinned primitive's positions (V, 3), joints and weights (V, 4) and faces
    (F, 3), checked."""
    attrs = prim["attributes"]
    _expect(doc, attrs["POSITION"], "POSITION", ("VEC3",), {5126})
    _expect(doc, attrs["JOINTS_0"], "JOINTS_0", ("VEC4",), {5121, 5123})
    _expect(doc, attrs["WEIGHTS_0"], "WEIGHTS_0", ("VEC4",), {5126, 5121, 5123})
    acc = doc["accessors"][attrs["WEIGHTS_0"]]
    if acc.get("componentType") in (5121, 5123) and not acc.get("normalized", False):
        raise InvalidInput("expected integer WEIGHTS_0 to be `normalized`")
    pos = read_accessor(doc, buffers, attrs["POSITION"], "POSITION")
    joints = read_accessor(doc, buffers, attrs["JOINTS_0"], "JOINTS_0").astype(np.int64)
    weights = read_accessor(doc, buffers, attrs["WEIGHTS_0"], "WEIGHTS_0")
    nv = len(pos)
    if len(joints) != nv or len(weights) != nv:
        raise InvalidInput(
            f"expected JOINTS_0 and WEIGHTS_0 to have {nv} entries like POSITION, got "
            f"{len(joints)} and {len(weights)}"
        )
    if "indices" in prim:
        _expect(doc, prim["indices"], "indices", ("SCALAR",), {5121, 5123, 5125})
        idx = read_accessor(doc, buffers, prim["indices"], "indices").astype(np.int64)
    else:
        idx = np.arange(nv, dtype=np.int64)
    if len(idx) == 0 or len(idx) % 3:
        raise InvalidInput(f"expected a multiple of 3 triangle indices, got {len(idx)}")
    if idx.min() < 0 or idx.max() >= nv:
        raise InvalidInput(f"triangle index {int(idx.max())} out of range for {nv} vertices")
    return pos, joints, weights, idx.reshape(-1, 3)


def _skin(doc, buffers, skin: dict, joints, weights, n_nodes: int) -> tuple[list, np.ndarray]:
    """The skin's joint nodes and inverse bind matrices (nj, 4, 4), checked against the
    vertices' joints and weights."""
    skin_joints = skin.get("joints")
    if not isinstance(skin_joints, list) or not skin_joints:
        raise InvalidInput("the skin has no `joints`")
    if any(not isinstance(j, int) or not 0 <= j < n_nodes for j in skin_joints):
        raise InvalidInput("the skin's `joints` refer to nodes that do not exist")
    nj = len(skin_joints)
    if joints.min() < 0 or joints.max() >= nj:
        raise InvalidInput(
            f"JOINTS_0 index {int(joints.max())} out of range for a skin of {nj} joints"
        )
    if np.any(weights < 0):
        raise InvalidInput("WEIGHTS_0 contains negative weights")
    if "inverseBindMatrices" not in skin:
        return skin_joints, np.tile(np.eye(4), (nj, 1, 1))
    _expect(doc, skin["inverseBindMatrices"], "inverseBindMatrices", ("MAT4",), {5126})
    ibm = read_accessor(doc, buffers, skin["inverseBindMatrices"], "inverseBindMatrices")
    if len(ibm) != nj:
        raise InvalidInput(f"expected {nj} inverseBindMatrices, got {len(ibm)}")
    return skin_joints, ibm.reshape(nj, 4, 4).transpose(0, 2, 1)


def _webxr_joints(doc: dict, skin_joints: list, parent: np.ndarray) -> tuple:
    """The WebXR joint of each skin joint ((nj,) int64; a non-WebXR joint takes its
    nearest WebXR ancestor's) and the node of each WebXR joint."""
    webxr_of_node: dict[int, int] = {}
    for node_idx in skin_joints:
        nm = normalize_joint_name(doc["nodes"][node_idx].get("name"))
        if nm is not None:
            if JOINT_INDEX[nm] in webxr_of_node.values():
                raise InvalidInput(f"joint {nm!r} appears twice in the skin")
            webxr_of_node[node_idx] = JOINT_INDEX[nm]
    missing = [n for n in JOINT_NAMES if JOINT_INDEX[n] not in webxr_of_node.values()]
    if missing:
        raise InvalidInput(
            f"the skin lacks {len(missing)} WebXR joint(s): {', '.join(missing)} "
            "(node names must be WebXR joint names, optionally prefixed)"
        )
    remap = np.empty(len(skin_joints), dtype=np.int64)
    for k, node_idx in enumerate(skin_joints):
        j = node_idx
        while j >= 0 and j not in webxr_of_node:
            j = int(parent[j])
        remap[k] = webxr_of_node[j] if j >= 0 else 0
    return remap, {v: k for k, v in webxr_of_node.items()}


def _four_largest(dense: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's four largest weights (V, 4), summing to 1, and their joints."""
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    w4 = np.take_along_axis(dense, order, axis=1)
    w4 /= w4.sum(axis=1, keepdims=True)
    w4[:, 0] += 1.0 - w4.sum(axis=1)
    resort = np.argsort(-w4, axis=1, kind="stable")
    return np.take_along_axis(w4, resort, axis=1), np.take_along_axis(order, resort, axis=1)


def load_hand_file(
    path: str | Path, handedness: str | None = None, name: str | None = None
) -> HandModel:
    """Load a ``.glb`` / ``.gltf`` hand from disk.

    Parameters
    ----------
    path : str or Path
    handedness : str, optional
        Default: guessed from the file name (``left`` in it → left, else right).
    name : str, optional
        Default: the file stem.

    Returns
    -------
    HandModel
    """
    path = Path(path)
    if handedness is None:
        handedness = "left" if "left" in path.stem.lower() else "right"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InvalidInput(f"cannot read hand file {str(path)!r}: {exc.strerror}") from None
    return load_gltf(data, handedness, name=name or path.stem)
