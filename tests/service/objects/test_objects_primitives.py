"""Primitive objects: sizes, volumes, watertightness, outward normals, bad specs."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from service.errors import InvalidInput
from service.objects import ObjectModel, from_primitive


def _assert_outward(obj: ObjectModel):
    centroids = obj.vertices[obj.faces].mean(axis=1)
    centre = obj.bounds.mean(axis=0)
    assert (np.einsum("ij,ij->i", obj.face_normals, centroids - centre) > 0).all()


def _assert_consistent(obj: ObjectModel):
    assert obj.vertices.dtype == np.float64 and obj.faces.dtype == np.int64
    assert_allclose(np.linalg.norm(obj.face_normals, axis=1), 1.0, atol=1e-12)
    corners = obj.vertices[obj.faces]
    assert_allclose(np.einsum("ij,ij->i", obj.face_normals, corners[:, 1]), obj.face_offsets,
                    atol=1e-12)
    assert_allclose(obj.face_areas.sum(), obj.area, rtol=1e-12)
    assert obj.tree.n_triangles == obj.n_triangles
    assert_allclose(obj.bounds, [obj.vertices.min(0), obj.vertices.max(0)], atol=0)
    for array in (obj.vertices, obj.faces, obj.face_normals, obj.bounds, obj.face_offsets,
                  obj.face_areas, obj.edges, obj.vertex_normals):
        assert not array.flags.writeable


def test_box():
    obj = from_primitive({"type": "box", "extents": [0.1, 0.2, 0.3]})
    assert obj.source == "primitive:box" and obj.name == "box" and obj.watertight
    assert obj.n_triangles == 12
    assert_allclose(obj.volume, 0.1 * 0.2 * 0.3, rtol=1e-12)
    assert_allclose(obj.area, 2 * (0.02 + 0.03 + 0.06), rtol=1e-12)
    assert_allclose(obj.bounds, [[-0.05, -0.1, -0.15], [0.05, 0.1, 0.15]], atol=1e-15)
    assert obj.edges.shape == (18, 2)
    _assert_outward(obj)
    _assert_consistent(obj)


@pytest.mark.parametrize("subdivisions", [0, 2, 3])
def test_sphere(subdivisions):
    obj = from_primitive({"type": "sphere", "radius": 0.04, "subdivisions": subdivisions})
    assert obj.watertight and obj.n_triangles == 20 * 4**subdivisions
    assert_allclose(np.linalg.norm(obj.vertices, axis=1), 0.04, rtol=1e-12)
    exact = 4.0 / 3.0 * math.pi * 0.04**3
    assert obj.volume < exact
    assert obj.volume == pytest.approx(exact, rel={0: 0.4, 2: 0.04, 3: 0.01}[subdivisions])
    _assert_outward(obj)
    _assert_consistent(obj)
    assert_allclose(np.linalg.norm(obj.vertex_normals, axis=1), 1.0, atol=1e-12)
    # an icosphere's vertex normals point away from the centre
    assert (np.einsum("ij,ij->i", obj.vertex_normals, obj.vertices) > 0).all()


def test_sphere_defaults_to_three_subdivisions():
    assert from_primitive({"type": "sphere", "radius": 1.0}).n_triangles == 1280


def test_cylinder():
    obj = from_primitive({"type": "cylinder", "radius": 0.03, "height": 0.12, "sections": 64})
    assert obj.watertight and obj.source == "primitive:cylinder"
    assert_allclose(obj.bounds, [[-0.03, -0.03, -0.06], [0.03, 0.03, 0.06]], atol=1e-15)
    polygon = 0.5 * 64 * 0.03**2 * math.sin(2 * math.pi / 64)
    assert_allclose(obj.volume, polygon * 0.12, rtol=1e-10)
    _assert_outward(obj)
    _assert_consistent(obj)


def test_capsule_height_is_the_cylindrical_part():
    obj = from_primitive({"type": "capsule", "radius": 0.02, "height": 0.1, "sections": 24})
    assert obj.watertight and obj.source == "primitive:capsule"
    assert_allclose(obj.bounds[:, 2], [-0.07, 0.07], atol=1e-15)  # total 0.1 + 2 * 0.02
    assert_allclose(obj.bounds[:, :2], [[-0.02, -0.02], [0.02, 0.02]], atol=1e-15)
    exact = math.pi * 0.02**2 * 0.1 + 4.0 / 3.0 * math.pi * 0.02**3
    assert obj.volume == pytest.approx(exact, rel=0.03)
    _assert_outward(obj)
    _assert_consistent(obj)


def test_friction_name_and_id():
    obj = from_primitive({"type": "box", "extents": [1, 1, 1]}, name=" mug ", friction=1.0,
                         object_id="o1")
    assert obj.name == "mug" and obj.id == "o1" and obj.friction == 1.0
    assert obj.cone_half_angle == pytest.approx(math.pi / 4)
    default = from_primitive({"type": "box", "extents": [1, 1, 1]})
    assert default.friction == 0.5
    assert default.cone_half_angle == pytest.approx(math.atan(0.5))
    assert len(default.id) == 32 and default.id != from_primitive({"type": "box",
                                                                   "extents": [1, 1, 1]}).id


def test_none_values_count_as_absent():
    obj = from_primitive({"type": "sphere", "radius": 1.0, "subdivisions": None,
                          "extents": None, "height": None})
    assert obj.n_triangles == 1280


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ({"type": "cone", "radius": 1.0}, "unknown primitive type 'cone', expected one of box"),
        ({"radius": 1.0}, "unknown primitive type None"),
        ({"type": "box"}, "expected the box's `extents` to be [x, y, z], got None"),
        ({"type": "box", "extents": [1, 2]}, "`extents` to be [x, y, z]"),
        ({"type": "box", "extents": [1, 0, 2]}, "`extents` to be a positive size"),
        ({"type": "box", "extents": [1, -2, 2]}, "got -2.0"),
        ({"type": "box", "extents": [1, float("nan"), 2]}, "got nan"),
        ({"type": "box", "extents": [1, "2", 2]}, "to be a number, got '2'"),
        ({"type": "sphere"}, "a sphere needs `radius`"),
        ({"type": "sphere", "radius": 0}, "`radius` to be a positive size"),
        ({"type": "sphere", "radius": -0.1}, "got -0.1"),
        ({"type": "sphere", "radius": float("inf")}, "got inf"),
        ({"type": "sphere", "radius": 2e6}, "up to 1e+06 m"),
        ({"type": "sphere", "radius": True}, "to be a number, got True"),
        ({"type": "sphere", "radius": 1, "subdivisions": 9}, "`subdivisions` to be an integer "
                                                             "from 0 to 6, got 9"),
        ({"type": "sphere", "radius": 1, "subdivisions": 1.5}, "got 1.5"),
        ({"type": "cylinder", "radius": 1}, "a cylinder needs `height`"),
        ({"type": "cylinder", "radius": 1, "height": -1}, "cylinder's `height`"),
        ({"type": "capsule", "radius": 1, "height": 1, "sections": 2}, "`sections`"),
        ({"type": "sphere", "radius": 1, "radus": 2}, "unknown key(s) 'radus' for a sphere"),
    ],
)
def test_bad_primitives_are_refused_clearly(spec, fragment):
    with pytest.raises(InvalidInput) as info:
        from_primitive(spec)
    assert fragment in str(info.value)


def test_primitive_must_be_a_mapping():
    with pytest.raises(InvalidInput, match="expected the primitive to be an object, got list"):
        from_primitive(["box"])
