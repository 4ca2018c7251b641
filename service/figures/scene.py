"""A manipulation scene as the paper draws it: touching segments in red (Figs. 8–10)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from service.figures.mesh import SKIN, draw_mesh, figure_axes, save
from service.hand.model import HandModel
from service.hand.reader import hand_poses
from service.pipeline import PlacedObject
from service.results import FrameResult
from service.skinning import DEFAULT_METHOD, joint_motions, skin

__all__ = ["render_scene"]

TOUCH = (0.85, 0.12, 0.1)
OBJECT = (0.55, 0.62, 0.75)


def render_scene(
    out: str | Path,
    model: HandModel,
    hand: dict,
    objects: list[PlacedObject],
    result: FrameResult,
    method: str = DEFAULT_METHOD,
    title: str = "",
    views: tuple[tuple[float, float], ...] = ((15.0, -70.0), (60.0, 20.0)),
) -> Path:
    """Render the hand, its objects and the contacts of ``result`` from two views."""
    hp = hand_poses(model, hand)
    verts = skin(hp.model, joint_motions(hp.model, hp.poses), method)
    touching = {c.label for c in result.contacts}
    colours = np.tile(np.asarray(SKIN), (len(model.faces), 1))
    colours[np.isin(hp.model.face_labels, list(touching))] = TOUCH
    fig, axes = figure_axes(1, len(views), size=5.0)
    pieces = [(verts, hp.model.faces, colours)]
    for o in objects:
        v = o.model.vertices @ o.pose[:3, :3].T + o.pose[:3, 3]
        pieces.append((v, o.model.faces, OBJECT))
    allv = np.concatenate([p[0] for p in pieces])
    bounds = (allv.min(0), allv.max(0))
    for ax, view in zip(axes[0], views, strict=True):
        merged_v = np.concatenate([p[0] for p in pieces])
        offsets = np.cumsum([0] + [len(p[0]) for p in pieces[:-1]])
        merged_f = np.concatenate([p[1] + k for p, k in zip(pieces, offsets, strict=True)])
        merged_c = np.concatenate(
            [np.broadcast_to(np.asarray(p[2], dtype=float), (len(p[1]), 3)) for p in pieces]
        )
        draw_mesh(ax, merged_v, merged_f, merged_c, view=view, bounds=bounds)
    verdict = "valid" if result.valid else "invalid"
    touched = ", ".join(f"{c.finger} {c.segment or ''}".strip() for c in result.contacts) or "none"
    fig.suptitle(f"{title}\n{result.gesture.label}: {verdict}; touching: {touched}", fontsize=11)
    return save(fig, out)
