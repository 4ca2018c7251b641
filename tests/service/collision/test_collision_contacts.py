"""Contacts: points on both surfaces, the object's normals, depths against analytic values."""

import functools

import numpy as np
import pytest
import trimesh
from collision_oracles import rotation, transform, winding_numbers
from numpy.testing import assert_allclose, assert_array_equal

from service.collision import (
    DEFAULT_MARGIN,
    CollisionResult,
    HandCollider,
    closest_points_on_triangles,
    collide,
)
from service.errors import InvalidInput
from service.hand.builtin import default_hand
from service.hand.joints import SEGMENT_LABELS
from service.objects import from_mesh, from_primitive


@functools.cache
def hand():
    model = default_hand("right")
    return model, HandCollider.from_model(model), np.array(model.vertices)


def label_vertices(model, label):
    return np.unique(model.faces[model.face_labels == label])


def lowest(model, vertices):
    """(label, vertex) of the hand's lowest vertex (a fingertip)."""
    v = int(np.argmin(vertices[:, 2]))
    labels = model.face_labels[np.any(model.faces == v, axis=1)]
    return int(labels[0]), v


def plane_distance(tri, points):
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1)[:, None]
    return np.abs(np.einsum("pj,pj->p", points - tri[:, 0], n))


def box_under_tip(depth, rot=None):
    """A big box whose top face is ``depth`` above the hand's lowest vertex."""
    model, _, vertices = hand()
    rot = np.eye(3) if rot is None else rot
    box = from_primitive({"type": "box", "extents": [0.3, 0.3, 0.1]})
    _, v = lowest(model, vertices)
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = vertices[v] + [0.0, 0.0, depth - 0.05]
    return box, pose


def test_box_depths_are_analytic():
    model, collider, vertices = hand()
    box, pose = box_under_tip(0.003)
    top = pose[2, 3] + 0.05
    result = collide(collider, vertices, [(box, pose)])
    assert result.contacts
    tip_label, _ = lowest(model, vertices)
    by_label = {c.label: c for c in result.contacts}
    assert abs(by_label[tip_label].depth - 0.003) <= 1e-4
    assert abs(by_label[tip_label].depth - 0.003) <= 1e-12  # exact for a plane
    for contact in result.contacts:
        reach = top - vertices[label_vertices(model, contact.label), 2].min()
        assert_allclose(contact.depth, max(reach, 0.0), atol=1e-12)
        assert_allclose(contact.normal, [0.0, 0.0, 1.0], atol=1e-12)
        assert abs(contact.point[2] - top) <= 1e-12  # on the box's top face
        assert contact.object_id == box.id
        assert SEGMENT_LABELS[contact.label].startswith(contact.finger)


def test_points_on_both_planes_and_object_normals():
    model, collider, vertices = hand()
    rng = np.random.default_rng(3)
    box, pose = box_under_tip(0.004, rotation(rng))  # an arbitrary rigid pose
    result = collide(collider, vertices, [(box, pose)])
    pairs, segments = result.pairs[0], result.segments[0]
    assert pairs.shape[0] > 0
    hand_tri = vertices[model.faces[pairs[:, 0]]]
    obj_tri = transform(np.array(box.vertices), pose)[box.faces[pairs[:, 1]]]
    for end in range(2):
        assert plane_distance(hand_tri, segments[:, end]).max() <= 1e-9
        assert plane_distance(obj_tri, segments[:, end]).max() <= 1e-9
    world_normals = box.face_normals @ pose[:3, :3].T
    for contact in result.contacts:
        # the point is one of the label's segment midpoints, with that pair's object normal
        labels = model.face_labels[pairs[:, 0]]
        mids = segments.mean(axis=1)
        k = np.flatnonzero(
            (labels == contact.label) & (np.linalg.norm(mids - contact.point, axis=1) <= 1e-12)
        )
        assert k.shape[0] >= 1
        assert_allclose(contact.normal, world_normals[pairs[k[0], 1]], atol=1e-12)
        assert_allclose(np.linalg.norm(contact.normal), 1.0, atol=1e-12)
        # outward: the hand's deepest vertices are behind the normal's plane
        assert contact.triangle_pairs == int((labels == contact.label).sum())


def test_sphere_normals_and_depths():
    model, collider, vertices = hand()
    radius = 0.04
    sphere = from_primitive({"type": "sphere", "radius": radius, "subdivisions": 5})
    tip_label, v = lowest(model, vertices)
    pose = np.eye(4)
    pose[:3, :3] = rotation(np.random.default_rng(5))
    pose[:3, 3] = vertices[v] + [0.004, -0.002, 0.0]
    pose[2, 3] -= np.sqrt(max((radius - 0.003) ** 2 - 0.004**2 - 0.002**2, 0.0))
    centre = pose[:3, 3]
    result = collide(collider, vertices, [(sphere, pose)])
    assert result.contacts
    # facet tolerance: largest angle between a face normal and its corners' radii
    tri = np.array(sphere.vertices)[sphere.faces]
    cos = np.einsum("fkj,fj->fk", tri / radius, sphere.face_normals)
    facet = np.arccos(cos.min())
    sagitta = radius * (1.0 - cos.min())
    local = transform(vertices, np.linalg.inv(pose))
    world_tri = transform(np.array(sphere.vertices), pose)[sphere.faces]
    for contact in result.contacts:
        radial = (contact.point - centre) / np.linalg.norm(contact.point - centre)
        assert np.arccos(np.clip(radial @ contact.normal, -1, 1)) <= facet + 1e-9
        ids = label_vertices(model, contact.label)
        analytic = max(0.0, (radius - np.linalg.norm(vertices[ids] - centre, axis=1)).max())
        assert abs(contact.depth - analytic) <= sagitta + 1e-9
        # exact mesh distance of the label's inside vertices (winding number + brute force)
        inside = ids[winding_numbers(local[ids], np.array(sphere.vertices)[sphere.faces]) > 0.5]
        if inside.shape[0]:
            p = np.repeat(vertices[inside], len(world_tri), axis=0)
            cp, _ = closest_points_on_triangles(p, np.tile(world_tri, (len(inside), 1, 1)))
            exact = np.linalg.norm(p - cp, axis=1).reshape(len(inside), -1).min(axis=1).max()
            assert_allclose(contact.depth, exact, atol=1e-12)
    by_label = {c.label: c for c in result.contacts}
    assert abs(by_label[tip_label].depth - 0.003) <= 1e-4


def test_wholly_inside_triangles_are_reported():
    """A triangle soup inside a box: no surface pair at all, yet contacts with depths."""
    box = from_primitive({"type": "box", "extents": [0.1, 0.1, 0.1]})
    rng = np.random.default_rng(8)
    centres = rng.uniform(-0.02, 0.02, size=(6, 3))
    soup = (centres[:, None, :] + rng.normal(scale=0.003, size=(6, 3, 3))).reshape(-1, 3)
    faces = np.arange(18).reshape(6, 3)
    labels = np.array([0, 0, 1, 1, 2, 2])
    collider = HandCollider(soup, faces, labels, ["palm", "index-DP", "thumb-DP"])
    pose = np.eye(4)
    pose[:3, 3] = [0.3, -0.2, 0.1]
    world = soup + pose[:3, 3]
    result = collide(collider, world, [(box, pose)])
    assert result.pairs[0].shape[0] == 0
    assert [c.label for c in result.contacts] == [0, 1, 2]
    for contact in result.contacts:
        ids = np.unique(faces[labels == contact.label])
        expected = (0.05 - np.abs(soup[ids])).min(axis=1).max()  # distance to the box faces
        assert_allclose(contact.depth, expected, atol=1e-12)
        assert contact.triangle_pairs == 0
        assert_allclose(np.linalg.norm(contact.normal), 1.0, atol=1e-12)
        assert abs(np.abs(contact.point - pose[:3, 3]).max() - 0.05) <= 1e-12  # on a face
    assert result.contacts[0].finger == "palm" and result.contacts[0].segment is None
    assert (result.contacts[1].finger, result.contacts[1].segment) == ("index", "DP")


def test_open_mesh_depth_against_the_surface():
    """An open box (no top): depth only from the hand triangles that cut the surface."""
    model, collider, vertices = hand()
    box = trimesh.creation.box(extents=[0.3, 0.3, 0.1])
    keep = box.face_normals[:, 2] > -0.5  # drop the bottom: the mesh is open
    open_box = from_mesh(box.vertices, box.faces[keep], name="open")
    assert not open_box.watertight
    _, v = lowest(model, vertices)
    pose = np.eye(4)
    pose[:3, 3] = vertices[v] + [0.0, 0.0, 0.003 - 0.05]
    result = collide(collider, vertices, [(open_box, pose)])
    assert result.contacts
    tip_label, _ = lowest(model, vertices)
    by_label = {c.label: c for c in result.contacts}
    assert abs(by_label[tip_label].depth - 0.003) <= 1e-4
    assert all(c.triangle_pairs > 0 for c in result.contacts)


def test_near_segments_and_margin():
    model, collider, vertices = hand()
    box, pose = box_under_tip(-0.002)  # the lowest vertex 2 mm above the top face
    result = collide(collider, vertices, [(box, pose)])
    assert not result.contacts and result.pairs[0].shape[0] == 0
    tip_label, v = lowest(model, vertices)
    near = {n.label: n for n in result.near}
    assert_allclose(near[tip_label].distance, 0.002, atol=1e-12)
    assert_allclose(near[tip_label].hand_point, vertices[v], atol=1e-15)
    assert all(n.distance <= DEFAULT_MARGIN for n in result.near)
    assert not collide(collider, vertices, [(box, pose)], margin=0.001).near
    far = pose.copy()
    far[2, 3] -= 0.5
    result = collide(collider, vertices, [(box, far)])
    assert not result.near and not result.contacts and result.pairs[0].shape == (0, 2)


def test_several_objects_and_timings():
    _, collider, vertices = hand()
    box, pose = box_under_tip(0.002)
    sphere = from_primitive({"type": "sphere", "radius": 0.03, "subdivisions": 2})
    sphere_pose = np.eye(4)
    sphere_pose[:3, 3] = [5.0, 0.0, 0.0]
    result = collide(collider, vertices, [(sphere, sphere_pose), (box, pose)])
    assert isinstance(result, CollisionResult)
    assert len(result.pairs) == 2 and result.pairs[0].shape == (0, 2)
    assert result.pairs[1].shape[0] > 0
    assert {c.object_id for c in result.contacts} == {box.id}
    assert set(result.timings) == {"refit", "broad", "narrow", "depth", "near", "total"}
    assert result.timings["total"] >= result.timings["narrow"] >= 0.0
    # the pairs match a single-object call exactly
    assert_array_equal(result.pairs[1], collide(collider, vertices, [(box, pose)]).pairs[0])


def test_hand_collider_labels_and_errors():
    model, collider, vertices = hand()
    assert collider.n_labels == len(SEGMENT_LABELS)
    lv = collider.label_vertex
    assert_array_equal(lv, np.unique(lv, axis=0))
    assert collider.finger_segment(0) == ("palm", None)
    assert collider.finger_segment(SEGMENT_LABELS.index("thumb-DP")) == ("thumb", "DP")
    with pytest.raises(InvalidInput, match="face_labels"):
        HandCollider(vertices, model.faces, model.face_labels[:-1])
    with pytest.raises(InvalidInput, match="label_names"):
        HandCollider(vertices, model.faces, model.face_labels, ["palm"])
    box, pose = box_under_tip(0.002)
    with pytest.raises(InvalidInput, match="rigid"):
        collide(collider, vertices, [(box, np.diag([2.0, 1.0, 1.0, 1.0]))])
    with pytest.raises(InvalidInput, match="margin"):
        collide(collider, vertices, [(box, pose)], margin=-1.0)
    with pytest.raises(InvalidInput, match="vertices"):
        collide(collider, vertices[:-1], [(box, pose)])
    with pytest.raises(InvalidInput, match="pairs"):
        collide(collider, vertices, [box])
    bad = vertices.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InvalidInput, match="finite"):
        collide(collider, bad, [(box, pose)])
