"""Objects from raw arrays: validation messages, cleaning, winding, watertightness."""

import numpy as np
import pytest
import trimesh
from numpy.testing import assert_allclose, assert_array_equal

from service.errors import InvalidInput
from service.objects import CleaningReport, from_mesh, transform_object_vertices

TETRA_V = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.1]]
TETRA_F = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]  # outward


def _torus():
    mesh = trimesh.creation.torus(major_radius=0.05, minor_radius=0.015)
    return np.array(mesh.vertices), np.array(mesh.faces), mesh.volume


def test_tetrahedron():
    obj = from_mesh(TETRA_V, TETRA_F, name="tetra")
    assert obj.source == "mesh" and obj.watertight
    assert_allclose(obj.volume, 0.1**3 / 6, rtol=1e-12)
    assert obj.cleaning == CleaningReport()
    assert_array_equal(obj.faces, TETRA_F)
    assert_array_equal(obj.edges, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


def test_inside_out_mesh_is_turned_outward():
    obj = from_mesh(TETRA_V, np.array(TETRA_F)[:, ::-1], name="tetra")
    assert obj.watertight and obj.volume > 0
    assert obj.cleaning.reoriented_faces == 4
    assert_array_equal(np.sort(obj.faces, axis=1), np.sort(TETRA_F, axis=1))


def test_scrambled_winding_is_made_consistent_and_outward():
    vertices, faces, volume = _torus()
    rng = np.random.default_rng(1)
    flipped = rng.random(faces.shape[0]) < 0.4
    scrambled = np.where(flipped[:, None], faces[:, ::-1], faces)
    obj = from_mesh(vertices, scrambled, name="torus")
    assert obj.watertight
    assert_allclose(obj.volume, volume, rtol=1e-12)
    assert obj.cleaning.reoriented_faces == flipped.sum()
    # the same winding as trimesh's outward torus, up to a rotation of each triangle
    reference = trimesh.Trimesh(vertices, faces, process=False).face_normals
    assert_allclose(obj.face_normals, reference, atol=1e-12)
    assert_array_equal(obj.faces[~flipped], faces[~flipped])


def test_two_components_are_oriented_separately():
    a = trimesh.creation.box(extents=[1, 1, 1])
    b = trimesh.creation.icosphere(subdivisions=1, radius=0.3)
    vertices = np.concatenate([a.vertices, b.vertices + [3.0, 0.0, 0.0]])
    faces = np.concatenate([a.faces, b.faces[:, ::-1] + len(a.vertices)])  # b inside out
    obj = from_mesh(vertices, faces, name="two")
    assert obj.watertight
    assert_allclose(obj.volume, 1.0 + b.volume, rtol=1e-12)
    assert obj.cleaning.reoriented_faces == len(b.faces)


def test_open_mesh_is_accepted_and_flagged():
    vertices, faces, _ = _torus()
    obj = from_mesh(vertices, faces[10:], name="open torus")
    assert not obj.watertight and obj.volume is None
    # an open part keeps the winding most of its area came with
    assert_array_equal(obj.faces, faces[10:])
    assert obj.cleaning.reoriented_faces == 0
    square = from_mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
                       [[0, 1, 2], [0, 3, 2], [2, 3, 4 - 4]], name="square")  # one duplicate
    assert not square.watertight and square.cleaning.dropped_duplicate == 1
    assert_allclose(square.face_normals, [[0, 0, 1], [0, 0, 1]], atol=1e-15)


def test_degenerate_duplicate_and_unreferenced_are_cleaned_and_counted():
    vertices = [*TETRA_V,
                [0.1, 0.0, 0.0],  # 4: same point as vertex 1 -> merged
                [5.0, 5.0, 5.0],  # 5: unreferenced
                [0.05, 0.0, 0.0]]  # 6: on the edge 0-1 -> a zero-area face
    faces = [
        [0, 2, 1], [0, 4, 3], [0, 3, 2], [1, 2, 3],  # the tetrahedron, vertex 4 for 1
        [0, 0, 3],  # repeated index
        [0, 1, 6],  # collinear: zero area
        [1, 4, 2],  # repeated index after merging 4 into 1
        [3, 2, 1],  # duplicate of [1, 2, 3] (other order and winding)
        [2, 3, 0],  # duplicate of [0, 3, 2] (rotated)
    ]
    obj = from_mesh(vertices, faces, name="dirty")
    assert obj.cleaning == CleaningReport(
        dropped_degenerate=3, dropped_duplicate=2, merged_vertices=1,
        dropped_unreferenced=2, reoriented_faces=0,
    )
    assert obj.n_vertices == 4 and obj.n_triangles == 4 and obj.watertight
    assert_allclose(obj.volume, 0.1**3 / 6, rtol=1e-12)
    assert len(vertices) == obj.n_vertices + 1 + 2  # V_in = V_out + merged + unreferenced


def test_near_zero_area_is_relative_to_the_object_size():
    sliver = [[0, 1, 2]]
    scale = 1e-3  # a 1 mm object
    thin = from_mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1e-6, 0]]) * scale, sliver,
                     name="thin")
    assert thin.n_triangles == 1  # area 5e-13 of the squared size: kept
    with pytest.raises(InvalidInput, match=r"nothing is left of the mesh after cleaning: all 1"):
        from_mesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1e-15, 0]]) * scale, sliver, name="x")


def test_negative_zero_merges_with_zero():
    obj = from_mesh([[0.0, 0.0, 0.0], [-0.0, 0.0, 0.0], [1, 0, 0], [0, 1, 0]],
                    [[0, 2, 3], [1, 2, 3]], name="z")
    assert obj.cleaning.merged_vertices == 1 and obj.cleaning.dropped_duplicate == 1


def test_integral_float_indices_are_accepted():
    obj = from_mesh(TETRA_V, np.array(TETRA_F, dtype=np.float64), name="t")
    assert obj.faces.dtype == np.int64 and obj.watertight


@pytest.mark.parametrize(
    ("vertices", "faces", "fragment"),
    [
        ([[0, 0], [1, 0], [0, 1], [1, 1]], [[0, 1, 2]],
         "expected `vertices` to have shape (V, 3), got (4, 2)"),
        ([[0, 0, 0], [1, 0]], [[0, 1, 2]], "expected `vertices` to be a list of [x, y, z] triples"),
        ([0, 1, 2], [[0, 1, 2]], "expected `vertices` to have shape (V, 3), got (3,)"),
        ([["a", "b", "c"]], [[0, 0, 0]], "expected `vertices` to be a list of [x, y, z] triples"),
        ([[0, 0, 0], [1, None, 0], [0, 1, 0]], [[0, 1, 2]], "vertex 1 has a non-finite"),
        ([[0, 0, 0], [1, 0, 0], [0, float("nan"), 0]], [[0, 1, 2]],
         "vertex 2 has a non-finite coordinate: [0.0, nan, 0.0]"),
        ([[0, 0, 0], [float("inf"), 0, 0], [0, 1, 0]], [[0, 1, 2]], "vertex 1 has a non-finite"),
        ([[0, 0, 0], [1, 0, 0], [0, 1e300, 0]], [[0, 1, 2]],
         "vertex 2 has a coordinate beyond ±1e+06 m"),
        ([], [[0, 1, 2]], "the mesh has no vertices"),
        (TETRA_V, [], "the mesh has no faces"),
        (TETRA_V, [[0, 1]], "expected `faces` to have shape (F, 3) (triangles), got (1, 2)"),
        (TETRA_V, [[0, 1, 2, 3]], "got (1, 4)"),
        (TETRA_V, [[0, 1, 2], [0, 1, 4]],
         "face 1 refers to a vertex outside 0..3: [0, 1, 4]"),
        (TETRA_V, [[0, 1, 2], [-1, 1, 2]], "face 1 refers to a vertex outside 0..3: [-1, 1, 2]"),
        (TETRA_V, [[0, 1, 2], [0, 1.5, 2]], "face 1 has a non-integer vertex index: [0.0, 1.5,"),
        (TETRA_V, [[0, 1, 2], [0, float("nan"), 2]], "face 1 has a non-integer vertex index"),
        (TETRA_V, [[True, False, True]], "got booleans"),
        (TETRA_V, [[0, 1, 2], [0, 1, 2**70]], "face 1 refers to a vertex outside 0..3"),
        (TETRA_V, [["0", "1", "2"]], "expected `faces` to be a list of [i, j, k] vertex index"),
        ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], [[0, 1, 2]],
         "nothing is left of the mesh after cleaning: all 1 faces were degenerate (1)"),
    ],
)
def test_malformed_meshes_are_refused_clearly(vertices, faces, fragment):
    with pytest.raises(InvalidInput) as info:
        from_mesh(vertices, faces, name="bad")
    assert fragment in str(info.value)


def test_triangle_limit():
    vertices, faces, _ = _torus()
    with pytest.raises(InvalidInput, match=f"the mesh has {len(faces)} triangles, more than "
                                           "the limit of 1000"):
        from_mesh(vertices, faces, name="t", max_triangles=1000)
    assert from_mesh(vertices, faces, name="t", max_triangles=len(faces)).watertight
    with pytest.raises(InvalidInput, match="max_triangles"):
        from_mesh(vertices, faces, name="t", max_triangles=0)


@pytest.mark.parametrize(
    ("friction", "fragment"),
    [(-0.1, "got -0.1"), (float("nan"), "got nan"), (float("inf"), "got inf"),
     ("0.5", "got str"), (None, "got NoneType"), (True, "got bool")],
)
def test_bad_friction_is_refused(friction, fragment):
    with pytest.raises(InvalidInput, match="expected `friction` to be") as info:
        from_mesh(TETRA_V, TETRA_F, name="t", friction=friction)
    assert fragment in str(info.value)


def test_friction_zero_is_allowed_and_numpy_scalars_work():
    assert from_mesh(TETRA_V, TETRA_F, name="t", friction=0).cone_half_angle == 0.0
    assert from_mesh(TETRA_V, TETRA_F, name="t", friction=np.float32(0.25)).friction == 0.25


@pytest.mark.parametrize(("name", "fragment"), [("", "non-empty"), ("  ", "non-empty"),
                                                (None, "got NoneType")])
def test_bad_names_are_refused(name, fragment):
    with pytest.raises(InvalidInput, match=fragment):
        from_mesh(TETRA_V, TETRA_F, name=name)


def test_the_model_is_read_only_and_does_not_alias_the_input():
    vertices = np.array(TETRA_V)
    obj = from_mesh(vertices, TETRA_F, name="t")
    vertices[0] = 9.0
    assert obj.vertices[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        obj.vertices[0, 0] = 1.0
    with pytest.raises(AttributeError):
        obj.friction = 2.0  # type: ignore[misc]


def test_transform_object_vertices():
    obj = from_mesh(TETRA_V, TETRA_F, name="t")
    pose = trimesh.transformations.rotation_matrix(0.7, [0, 0, 1])
    pose[:3, 3] = [1.0, 2.0, 3.0]
    expected = (pose @ np.c_[obj.vertices, np.ones(4)].T).T[:, :3]
    assert_allclose(transform_object_vertices(obj, pose), expected, atol=1e-15)
    with pytest.raises(InvalidInput, match=r"shape \(4, 4\), got \(3, 3\)"):
        transform_object_vertices(obj, np.eye(3))
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(InvalidInput, match="last row"):
        transform_object_vertices(obj, bad)


def test_sphere_tree_covers_the_object():
    vertices, faces, _ = _torus()
    obj = from_mesh(vertices, faces, name="t")
    tree = obj.tree
    leaves = tree.levels[-1]
    for leaf in range(tree.n_leaves):
        corners = obj.vertices[obj.faces[tree.leaf_triangles(leaf)]].reshape(-1, 3)
        assert (np.linalg.norm(corners - leaves.centers[leaf], axis=1)
                <= leaves.radii[leaf] + 1e-12).all()
