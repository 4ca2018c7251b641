"""The skinning comparison of the paper's Figs. 3–5: no blending, LBS and CGA side by side,
and CGA's rotations about optimised centres of rotation (``cor``) beside them.

Rows are bend angles, columns methods. The subject is a finger-like tube on three
joints (both inner joints bent) or the built-in hand with every finger's PIP and DIP
flexed (the PIP range ends at 110°, so the hand's largest bend is 110°).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from service.figures.mesh import draw_mesh, figure_axes, save
from service.hand.builtin import default_hand
from service.hand.joints import NUM_JOINTS
from service.hand.kinematics import angles_to_poses
from service.hand.model import HandModel
from service.hand.synthetic import tube_model
from service.skinning import joint_motions, skin

__all__ = ["METHOD_TITLES", "render_skinning", "skinned_subject"]

METHOD_TITLES = {
    "rigid": "no blending",
    "lbs": "linear blending",
    "cga": "CGA motor blending",
    "cor": "CGA, centres of rotation",
}
_FINGER_JOINTS = (0.0, 0.045, 0.07)


def _bend_about_z(pivot: np.ndarray, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    m = np.eye(4)
    m[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    m[:3, 3] = pivot - m[:3, :3] @ pivot
    return m


def skinned_subject(subject: str, degrees: float) -> tuple[HandModel, np.ndarray]:
    """The model and its joint motions ``(25, 4, 4)`` for one panel of the figure."""
    if subject == "finger":
        model = tube_model(_FINGER_JOINTS, 0.09, radius=0.009, blend=0.008)
        motions = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
        motions[1] = _bend_about_z(np.array([_FINGER_JOINTS[1], 0, 0]), degrees)
        motions[2] = motions[1] @ _bend_about_z(np.array([_FINGER_JOINTS[2], 0, 0]), degrees)
        return model, motions
    if subject == "hand":
        model = default_hand("right")
        pip = min(degrees, 110.0)
        angles = {
            f: {"pip_flexion": pip, "dip_flexion": min(degrees, 90.0)}
            for f in ("index", "middle", "ring", "pinky")
        }
        return model, joint_motions(model, angles_to_poses(model, angles))
    raise ValueError(f"expected subject 'finger' or 'hand', got {subject!r}")


def _focus(model: HandModel, skinned: np.ndarray) -> np.ndarray:
    """Vertices to frame: the whole tube, or the hand's little finger, which the view
    from the ulnar side shows in profile."""
    if model.id == "tube":
        return np.ones(len(skinned), dtype=bool)
    from service.hand.joints import SEGMENT_LABELS

    first = SEGMENT_LABELS.index("pinky-PP")  # seen from the ulnar side
    return (model.vertex_labels >= first) & (model.vertex_labels < first + 3)


def render_skinning(
    out: str | Path,
    subject: str = "finger",
    angles: tuple[float, ...] = (90.0, 120.0),
    methods: tuple[str, ...] = ("rigid", "lbs", "cga", "cor"),
) -> Path:
    """Render the comparison grid to a PNG and return its path."""
    fig, axes = figure_axes(len(angles), len(methods), size=3.6)
    # the finger bends in the model's xy plane; the hand's fingers curl toward −y
    view = (0.0, -90.0) if subject == "finger" else (0.0, 0.0)
    for r, degrees in enumerate(angles):
        model, motions = skinned_subject(subject, degrees)
        panels = [skin(model, motions, m) for m in methods]
        focus = _focus(model, panels[0])
        lo = np.min([p[focus].min(0) for p in panels], axis=0)
        hi = np.max([p[focus].max(0) for p in panels], axis=0)
        for c, (method, verts) in enumerate(zip(methods, panels, strict=True)):
            ax = axes[r][c]
            draw_mesh(ax, verts, model.faces, view=view, bounds=(lo, hi))
            shown = min(degrees, 110.0) if subject == "hand" else degrees
            ax.set_title(f"{METHOD_TITLES.get(method, method)}, {shown:g}°", fontsize=10)
    return save(fig, out)
