"""The skinning figure renders, and its panels show the methods' differences."""

import numpy as np
import pytest
import trimesh

from service.errors import InvalidInput
from service.export import mesh_bytes
from service.figures.skinning import render_skinning, skinned_subject
from service.skinning import skin


@pytest.mark.parametrize("subject", ["finger", "hand"])
def test_skinning_figure_is_a_png_with_distinct_panels(subject, tmp_path):
    import matplotlib.image as mpimg

    out = render_skinning(tmp_path / "skinning.png", subject=subject)
    image = mpimg.imread(out)
    assert image.shape[0] > 400 and image.shape[1] > 600
    h, w = image.shape[0] // 2, image.shape[1] // 4  # rigid, lbs, cga, cor
    panels = [
        image[r * h : (r + 1) * h, c * w : (c + 1) * w, :3] for r in range(2) for c in range(4)
    ]
    assert all(p.std() > 0.02 for p in panels)  # something is drawn in every panel
    assert np.abs(panels[1] - panels[2]).mean() > 1e-3  # lbs and cga differ
    assert np.abs(panels[1] - panels[3]).mean() > 1e-3  # lbs and cor differ


def test_finger_subject_bends_both_joints():
    model, motions = skinned_subject("finger", 90.0)
    tip = skin(model, motions, "cga")[-1]  # the far cap centre
    # two 90° bends: the last bone points back along −x
    assert tip[0] < 0.06 and tip[1] > 0.02


@pytest.mark.parametrize("kind", ["ply", "glb", "obj", "stl"])
def test_export_round_trips(kind):
    model, motions = skinned_subject("hand", 90.0)
    verts = skin(model, motions, "cga")
    data = mesh_bytes(verts, model.faces, kind)
    mesh = trimesh.load(
        trimesh.util.wrap_as_stream(data), file_type=kind, force="mesh", process=False
    )
    assert len(mesh.faces) == len(model.faces)
    assert np.allclose(
        np.sort(mesh.vertices[:, 0])[[0, -1]], np.sort(verts[:, 0])[[0, -1]], atol=1e-6
    )


def test_export_refuses_unknown_types():
    with pytest.raises(InvalidInput, match="export type"):
        mesh_bytes(np.zeros((3, 3)), np.array([[0, 1, 2]]), "fbx")
