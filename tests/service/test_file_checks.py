"""service.file_checks: a file's declared sizes against its bytes, before any allocation.

Each hostile file is refused with InvalidInput (a 422 upstream), and the call's peak
memory stays far below what the file asks for (``memory_support``: the process's peak
RSS over its RSS before the call). Real files of every format still load.
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh
from gltf_support import glb
from memory_support import MB, peak_growth

from service.errors import InvalidInput
from service.file_checks import (
    MAX_JSON_DEPTH,
    check_json_depth,
    check_mesh_file,
    gltf_triangles,
    json_depth,
    split_gltf,
)
from service.hand import load_gltf
from service.objects import from_file

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

HUGE = 200_000_000  # elements: 2.4 GB of float32 VEC3
BOUND = 32 * MB  # what any of these calls may add to the process, at most


def object_doc(count: int) -> dict:
    """One node, one mesh whose POSITION accessor has no data (zeros, by the spec)."""
    return {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "buffers": [{"byteLength": 4}],
        "bufferViews": [{"buffer": 0, "byteLength": 4}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"componentType": 5126, "type": "VEC3", "count": count}],
    }


def hand_doc(count: int) -> dict:
    """A skinned mesh whose three accessors declare ``count`` elements and hold none."""
    return {
        "asset": {"version": "2.0"},
        "nodes": [{"mesh": 0, "skin": 0}],
        "skins": [{"joints": [0]}],
        "buffers": [{"byteLength": 4}],
        "bufferViews": [{"buffer": 0, "byteLength": 4}],
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}
        ],
        "accessors": [
            {"componentType": 5126, "type": "VEC3", "count": count},
            {"componentType": 5123, "type": "VEC4", "count": count},
            {"componentType": 5126, "type": "VEC4", "count": count},
        ],
    }


def refused(call, match: str) -> int:
    """Run ``call``, expect InvalidInput matching ``match``; the peak memory growth of
    a second run (the first imports what the path needs, when the test runs alone)."""
    with pytest.raises(InvalidInput, match=match):
        call()
    with peak_growth() as growth, pytest.raises(InvalidInput, match=match):
        call()
    return growth.bytes


# -- the cases of the issue: a tiny file, a huge count ---------------------------------


def test_an_object_glb_with_a_huge_zero_accessor_allocates_nothing():
    data = glb(object_doc(HUGE), b"\0" * 4)
    assert len(data) < 600
    grown = refused(lambda: from_file(data, "glb", name="x"), "no buffer view: zeros larger")
    assert grown < BOUND


@pytest.mark.parametrize("count", [HUGE, 10**15])
def test_a_hand_glb_with_a_huge_count_allocates_nothing(count):
    data = glb(hand_doc(count), b"\0" * 4)
    grown = refused(lambda: load_gltf(data, "right"), f"declares {count} elements")
    assert grown < BOUND


def test_a_deeply_nested_gltf_is_refused_before_parsing():
    depth = 100_000
    deep = b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * depth + b"]" * depth + b"}"
    for call in (lambda: load_gltf(deep, "right"), lambda: from_file(deep, "gltf", name="x")):
        assert refused(call, "deeper than 100 levels") < BOUND
    inside = glb({"asset": {"version": "2.0"}, "extras": json.loads("[" * 150 + "]" * 150)})
    assert refused(lambda: load_gltf(inside, "right"), "deeper than 100 levels") < BOUND


def test_instancing_one_mesh_on_many_nodes_counts_every_copy():
    triangles = np.tile(np.eye(3, dtype=np.float32), (1000, 1)).tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": list(range(3000))}],
        "nodes": [{"mesh": 0} for _ in range(3000)],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "buffers": [{"byteLength": len(triangles)}],
        "bufferViews": [{"buffer": 0, "byteLength": len(triangles)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 3000}],
    }
    assert gltf_triangles(doc) == 3_000_000
    data = glb(doc, triangles)  # 92 KB; flattened by trimesh it took over 1 GB
    grown = refused(lambda: from_file(data, "glb", name="x"), "3000000 triangles once its nodes")
    assert grown < BOUND


def test_accessors_reading_past_their_view_or_sharing_it_too_often():
    blob = np.zeros((4, 3), dtype=np.float32).tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [{"buffer": 0, "byteLength": len(blob), "byteStride": 12}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 5}],
    }
    with pytest.raises(InvalidInput, match=r"bytes 0\.\.60 of a buffer view of 48"):
        check_mesh_file(glb(doc, blob), "glb", 100)
    doc["bufferViews"][0]["byteOffset"] = 40
    with pytest.raises(InvalidInput, match=r"spans bytes 40\.\.88 of buffer 0, which has 48"):
        check_mesh_file(glb(doc, blob), "glb", 100)
    big = np.zeros((4000, 3), dtype=np.float32).tobytes()
    doc["buffers"] = [{"byteLength": len(big)}]
    doc["bufferViews"] = [{"buffer": 0, "byteLength": len(big), "byteStride": 12}]
    accessor = {"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 4000}
    doc["accessors"] = [accessor] * 1000
    data = glb(doc, big)  # 1,000 accessors decoding the same 48 KB each: 48 MB
    with pytest.raises(InvalidInput, match="more than 2 times the file's"):
        check_mesh_file(data, "glb", 100)


@pytest.mark.parametrize(
    ("kind", "data", "match"),
    [
        ("stl", b"\0" * 80 + struct.pack("<I", HUGE) + b"\0" * 100, "STL of 200000000 triangles"),
        (
            "ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" % HUGE + b"\0" * 64,
            "declares 2400000000 bytes",
        ),
        (
            "ply",
            b"ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nend_header\n0\n" % HUGE,
            "declares 200000000 lines",
        ),
        ("off", b"OFF\n%d %d 0\n0 0 0\n" % (HUGE, HUGE), "one line each, the file has 4"),
    ],
)
def test_declared_counts_of_other_formats_against_their_bytes(kind, data, match):
    grown = refused(lambda: from_file(data, kind, name="x"), match)
    assert grown < BOUND


def test_real_files_of_every_format_pass(hand_glb):
    torus = trimesh.creation.torus(major_radius=0.05, minor_radius=0.01)
    for kind in ("stl", "ply", "off", "obj", "glb"):
        data = torus.export(file_type=kind)
        data = data if isinstance(data, bytes) else data.encode()
        check_mesh_file(data, kind, 100_000)
        assert from_file(data, kind, name="torus").n_triangles == len(torus.faces)
    binary_ply = trimesh.exchange.ply.export_ply(torus, encoding="binary")
    check_mesh_file(binary_ply, "ply", 100_000)
    ascii_stl = trimesh.exchange.stl.export_stl_ascii(torus).encode()
    check_mesh_file(ascii_stl, "stl", 100_000)
    with pytest.raises(InvalidInput, match="facets, more than the limit of 10"):
        check_mesh_file(ascii_stl, "stl", 10)
    doc, buffers = split_gltf(hand_glb)
    assert gltf_triangles(doc) > 0 and buffers
    check_mesh_file(hand_glb, "glb", 100_000)


@pytest.fixture(scope="module")
def hand_glb() -> bytes:
    return (Path(__file__).parents[1] / "data" / "webxr-generic-hand" / "right.glb").read_bytes()


# -- JSON nesting --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "depth"),
    [
        (b"{}", 1),
        (b'{"a": [1, {"b": []}]}', 4),
        (b'"[[[[[["', 0),  # inside a string
        (b'["\\"[[[[", [[]]]', 3),  # an escaped quote does not end the string
        (b'["\\\\", [[]]]', 3),  # an escaped backslash does
        (b"[" * 30 + b"]" * 30, 30),
    ],
)
def test_json_depth(text, depth):
    assert json_depth(text) == depth
    assert json_depth(text) == _python_depth(json.loads(text))


def _python_depth(value) -> int:
    if isinstance(value, dict):
        return 1 + max((_python_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_python_depth(v) for v in value), default=0)
    return 0


def test_json_depth_stops_past_the_limit():
    assert json_depth(b"[" * 10_000, limit=5) == 6
    check_json_depth(b"[" * MAX_JSON_DEPTH + b"]" * MAX_JSON_DEPTH, "x")
    with pytest.raises(InvalidInput, match="x nests arrays or objects deeper than 100 levels"):
        check_json_depth(b"[" * (MAX_JSON_DEPTH + 1), "x")


def test_trimesh_reads_what_passes(hand_glb):
    """The checks and trimesh agree on a real GLB (no false refusal)."""
    scene = trimesh.load_scene(file_obj=io.BytesIO(hand_glb), file_type="glb")
    assert sum(len(g.faces) for g in scene.dump()) == gltf_triangles(split_gltf(hand_glb)[0])
