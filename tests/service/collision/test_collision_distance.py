"""Point–mesh distances: closest points, the tree search and pseudo-normal signs."""

import numpy as np
import pytest
import trimesh
from collision_oracles import winding_numbers
from numpy.testing import assert_allclose, assert_array_equal

from service.collision import (
    closest_points_on_triangles,
    nearest_surface_points,
    signed_distances,
    surface_tables,
)
from service.errors import InvalidInput
from service.objects import from_mesh, from_primitive


def test_closest_points_match_trimesh():
    rng = np.random.default_rng(1)
    tri = rng.normal(size=(5000, 3, 3))
    points = rng.normal(size=(5000, 3)) * 2.0
    closest, feature = closest_points_on_triangles(points, tri)
    expected = trimesh.triangles.closest_point(tri, points)
    assert_allclose(closest, expected, atol=1e-12)
    assert set(np.unique(feature)) == set(range(7))
    # features: a vertex feature is that vertex, an edge feature lies on that edge
    vertex = (feature >= 1) & (feature <= 3)
    assert_allclose(closest[vertex], tri[vertex, feature[vertex] - 1], atol=0)
    edge = feature >= 4
    k = feature[edge] - 4
    a, b = tri[edge, k], tri[edge, (k + 1) % 3]
    cross = np.cross(b - a, closest[edge] - a)
    assert np.abs(cross).max() <= 1e-12


def test_degenerate_triangle_distance():
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])  # collinear
    closest, feature = closest_points_on_triangles(np.array([[1.5, 1.0, 0.0]]), tri)
    assert_allclose(closest, [[1.5, 0.0, 0.0]], atol=1e-15)
    assert feature[0] >= 4


OBJECTS = {
    "box": lambda: from_primitive({"type": "box", "extents": [0.08, 0.05, 0.03]}),
    "sphere": lambda: from_primitive({"type": "sphere", "radius": 0.04, "subdivisions": 3}),
    "torus": lambda: from_mesh(
        *(lambda m: (m.vertices, m.faces))(
            trimesh.creation.torus(major_radius=0.05, minor_radius=0.015)
        ),
        name="torus",
    ),
}


@pytest.mark.parametrize("name", list(OBJECTS))
def test_signed_distances_exact_on_watertight(name):
    obj = OBJECTS[name]()
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.07, 0.07, size=(600, 3))
    # and some right on / near the surface, at vertices and edge midpoints
    points = np.concatenate(
        [
            points,
            obj.vertices[:50] * (1 + 1e-3),
            obj.vertices[obj.edges[:50]].mean(axis=1) * (1 - 1e-3),
        ]
    )
    sd = signed_distances(obj, points)
    tri = np.array(obj.vertices)[obj.faces]
    n, f = len(points), len(tri)
    cp, _ = closest_points_on_triangles(np.repeat(points, f, axis=0), np.tile(tri, (n, 1, 1)))
    brute = np.linalg.norm(np.repeat(points, f, axis=0) - cp, axis=1).reshape(n, f).min(axis=1)
    assert_allclose(np.abs(sd.distance), brute, atol=1e-15)
    inside = winding_numbers(points, tri) > 0.5
    assert_array_equal(sd.distance < 0, inside)
    assert_allclose(np.linalg.norm(sd.closest - points, axis=1), brute, atol=1e-15)
    assert_allclose(np.linalg.norm(sd.normal, axis=1), 1.0, atol=1e-12)


def test_max_distance_and_tables():
    obj = OBJECTS["sphere"]()
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0405], [0.0, 0.0, 0.2]])
    tri, closest, dist, _ = nearest_surface_points(
        obj.tree, surface_tables(obj), points, max_distance=0.01
    )
    assert tri[0] == -1 and tri[2] == -1 and np.isinf(dist[0]) and np.isinf(dist[2])
    assert tri[1] >= 0 and dist[1] < 0.001
    assert np.isnan(closest[0]).all()
    assert surface_tables(obj) is surface_tables(obj)  # cached
    tables = surface_tables(obj)
    assert tables.pseudo_normals.shape == (obj.n_triangles, 7, 3)
    assert not tables.pseudo_normals.flags.writeable
    # face pseudo-normals are the face normals; vertex ones point outward on a sphere
    assert_allclose(tables.pseudo_normals[:, 0], obj.face_normals, atol=0)
    radial = obj.vertices[obj.faces] / np.linalg.norm(obj.vertices[obj.faces], axis=2)[..., None]
    assert (np.einsum("fkj,fkj->fk", tables.pseudo_normals[:, 1:4], radial) > 0.99).all()


def test_open_mesh_sign_is_the_side_of_the_surface():
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    keep = box.face_normals[:, 2] > 0.5  # only the top face: z = 0.5, normal +z
    sheet = from_mesh(box.vertices, box.faces[keep], name="sheet")
    sd = signed_distances(sheet, np.array([[0.1, 0.1, 0.7], [0.1, -0.2, 0.2]]))
    assert_allclose(sd.distance, [0.2, -0.3], atol=1e-15)


def test_bad_points():
    obj = OBJECTS["box"]()
    with pytest.raises(InvalidInput, match=r"\(N, 3\)"):
        signed_distances(obj, np.zeros((3, 2)))
    empty = signed_distances(obj, np.zeros((0, 3)))
    assert empty.distance.shape == (0,)
