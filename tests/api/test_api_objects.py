"""``/v1/objects``: JSON primitives and meshes, multipart files, list, get, delete."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import trimesh
from api_support import assert_problem
from numpy.testing import assert_allclose

TETRA = {
    "vertices": [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]],
    "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
}


def test_demo_objects_are_listed(client):
    items = client.get("/v1/objects").json()["items"]
    by_id = {item["id"]: item for item in items}
    assert list(by_id)[:3] == ["demo-cuboid", "demo-sphere", "demo-cylinder"]
    cuboid = by_id["demo-cuboid"]
    assert cuboid["builtin"] and cuboid["watertight"] and cuboid["friction"] == 0.5
    assert_allclose(cuboid["bounds"], [[-0.03, -0.03, -0.06], [0.03, 0.03, 0.06]], atol=1e-12)
    assert_allclose(cuboid["volume"], 0.06 * 0.06 * 0.12, atol=1e-12)
    assert_allclose(by_id["demo-cylinder"]["bounds"][1], [0.02, 0.02, 0.075], atol=1e-12)
    assert_allclose(by_id["demo-sphere"]["bounds"][1], [0.03] * 3, atol=1e-12)
    assert_allclose(cuboid["cone_half_angle_deg"], math.degrees(math.atan(0.5)), atol=1e-12)


@pytest.mark.parametrize(
    ("primitive", "triangles"),
    [
        ({"type": "box", "extents": [0.1, 0.2, 0.3]}, 12),
        ({"type": "sphere", "radius": 0.05, "subdivisions": 1}, 80),
        ({"type": "cylinder", "radius": 0.02, "height": 0.1, "sections": 8}, 32),
        ({"type": "capsule", "radius": 0.02, "height": 0.1, "sections": 8}, None),
    ],
)
def test_create_primitive(client, primitive, triangles):
    r = client.post("/v1/objects", json={"name": "thing", "friction": 0.3, "primitive": primitive})
    assert r.status_code == 201, r.text
    body = r.json()
    assert r.headers["location"] == f"/v1/objects/{body['id']}"
    assert body["source"] == f"primitive:{primitive['type']}"
    assert body["watertight"] and not body["builtin"] and body["friction"] == 0.3
    if triangles is not None:
        assert body["triangles"] == triangles
    assert set(body["cleaning"]) == {
        "dropped_degenerate",
        "dropped_duplicate",
        "merged_vertices",
        "dropped_unreferenced",
        "reoriented_faces",
    }
    assert client.get(f"/v1/objects/{body['id']}").json() == {**body, "mesh": None}


def test_primitive_name_defaults_to_type(client):
    r = client.post("/v1/objects", json={"primitive": {"type": "sphere", "radius": 0.01}})
    assert r.status_code == 201 and r.json()["name"] == "sphere"


def test_create_mesh_and_fetch_it_back(client):
    r = client.post("/v1/objects", json={"name": "tetra", "mesh": TETRA})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["triangles"] == 4 and body["vertices"] == 4 and body["watertight"]
    assert body["source"] == "mesh"
    assert_allclose(body["volume"], 0.05**3 / 6, atol=1e-15)
    detail = client.get(f"/v1/objects/{body['id']}", params={"include_mesh": True}).json()
    assert_allclose(detail["mesh"]["vertices"], TETRA["vertices"], atol=0)
    assert len(detail["mesh"]["faces"]) == 4


def test_mesh_is_cleaned_and_reported(client):
    mesh = {
        "vertices": [*TETRA["vertices"], [0, 0, 0], [1, 1, 1]],
        "faces": [*TETRA["faces"], [0, 2, 1], [4, 1, 3]],
    }
    body = client.post("/v1/objects", json={"name": "dirty", "mesh": mesh}).json()
    assert body["triangles"] == 4
    assert body["cleaning"]["dropped_duplicate"] >= 1
    assert body["cleaning"]["merged_vertices"] == 1
    assert body["cleaning"]["dropped_unreferenced"] == 1


def test_open_mesh_is_accepted_not_watertight(client):
    mesh = {"vertices": TETRA["vertices"], "faces": TETRA["faces"][:3]}
    body = client.post("/v1/objects", json={"name": "open", "mesh": mesh}).json()
    assert body["watertight"] is False and body["volume"] is None


def _file(kind: str) -> bytes:
    box = trimesh.creation.box(extents=[0.04, 0.05, 0.06])
    if kind in ("glb", "gltf"):
        data = trimesh.Scene(box).export(file_type=kind)
        if isinstance(data, dict):  # gltf export gives {name: bytes}; embed is simpler
            raise AssertionError("unexpected multi-file export")
        return data
    data = box.export(file_type=kind)
    return data.encode() if isinstance(data, str) else data


@pytest.mark.parametrize("kind", ["stl", "obj", "ply", "off", "glb"])
def test_upload_mesh_file(client, kind):
    r = client.post(
        "/v1/objects", files={"file": (f"crate.{kind}", _file(kind))}, data={"friction": "0.7"}
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["name"] == "crate" and body["source"] == f"file:{kind}"
    assert body["triangles"] == 12 and body["watertight"] and body["friction"] == 0.7
    assert_allclose(np.subtract(*body["bounds"][::-1]), [0.04, 0.05, 0.06], atol=1e-6)


def test_upload_with_explicit_file_type_and_name(client):
    r = client.post(
        "/v1/objects",
        files={"file": ("blob", io.BytesIO(_file("stl")))},
        data={"file_type": "stl", "name": "my crate"},
    )
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "my crate"


def test_upload_unsupported_type_is_415(client):
    r = client.post("/v1/objects", files={"file": ("crate.3ds", b"\x00" * 64)})
    assert_problem(r, 415, contains="3ds")
    r = client.post("/v1/objects", files={"file": ("crate", b"\x00" * 64)})
    assert_problem(r, 415, contains="file_type")


def test_upload_garbage_file_is_422(client):
    r = client.post("/v1/objects", files={"file": ("crate.ply", b"not a ply at all")})
    assert_problem(r, 422, contains="PLY")


def test_upload_form_errors(client):
    stl = _file("stl")
    r = client.post("/v1/objects", files={"file": ("c.stl", stl)}, data={"friction": "nan"})
    body = assert_problem(r, 422)
    assert body["errors"][0]["loc"] == ["body", "friction"]
    r = client.post("/v1/objects", files={"file": ("c.stl", stl)}, data={"colour": "red"})
    assert assert_problem(r, 422)["errors"][0]["loc"] == ["body", "colour"]
    r = client.post("/v1/objects", data={"name": "x"}, files={"other": ("c.stl", stl)})
    locs = [e["loc"] for e in assert_problem(r, 422)["errors"]]
    assert ["body", "file"] in locs and ["body", "other"] in locs


def test_too_many_triangles_is_422(client_factory):
    client = client_factory(max_triangles=10)
    r = client.post(
        "/v1/objects", json={"name": "t", "primitive": {"type": "sphere", "radius": 0.1}}
    )
    assert_problem(r, 422, contains="limit of 10")
    r = client.post("/v1/objects", files={"file": ("c.stl", _file("stl"))})
    assert_problem(r, 422, contains="limit of 10")


def test_delete(client):
    object_id = client.post("/v1/objects", json={"mesh": TETRA}).json()["id"]
    assert client.delete(f"/v1/objects/{object_id}").status_code == 204
    assert_problem(client.get(f"/v1/objects/{object_id}"), 404, contains=object_id)
    assert_problem(client.delete(f"/v1/objects/{object_id}"), 404, contains=object_id)
    assert object_id not in [o["id"] for o in client.get("/v1/objects").json()["items"]]


def test_demo_objects_cannot_be_deleted(client):
    assert_problem(client.delete("/v1/objects/demo-cuboid"), 409, contains="demo-cuboid")
    assert client.get("/v1/objects/demo-cuboid").status_code == 200


def test_unknown_object_is_404_naming_the_id(client):
    body = assert_problem(client.get("/v1/objects/no-such-thing"), 404)
    assert "no-such-thing" in body["detail"] and body["instance"] == "/v1/objects/no-such-thing"
