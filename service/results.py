"""The record of one frame's verdict, and every JSON form the engine replies with.

:class:`FrameResult` is what :func:`service.pipeline.validate_frame` and
:meth:`service.pipeline.Session.process` return; :func:`frame_dict` (also
:meth:`FrameResult.as_dict`) is the reply the API sends. The records it is made of
(the gesture and its posture, contacts, near segments, grasp pairs, the fit) are
shaped here too, and nowhere else: :func:`gesture_dict`, :func:`posture_dict`,
:func:`contact_dict`, :func:`near_dict`, :func:`grasp_pair_dict`, :func:`fit_dict`;
:func:`pose_dict` is the JSON form of a rigid pose. Lengths the JSON gives in
millimetres and the rounding of angles and timings are decided here.
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass, field

import numpy as np

from service.hand.joints import FINGERS
from service.hand.transforms import rotation_quaternions
from service.rules import GraspPair, RulesResult

__all__ = [
    "MESH_ENCODING",
    "NO_HAND_REASON",
    "FrameResult",
    "contact_dict",
    "fit_dict",
    "frame_dict",
    "gesture_dict",
    "grasp_pair_dict",
    "mesh_dict",
    "near_dict",
    "pose_dict",
    "posture_dict",
]

#: The reason a frame without a hand gives.
NO_HAND_REASON = "no hand tracked in this frame (tracking lost)"


@dataclass
class FrameResult:
    """Everything one frame produced (see :func:`frame_dict` for the JSON form).

    ``gesture`` is a :class:`service.gesture.GestureResult` (None for a frame without a
    hand), ``contacts`` and ``near`` hold :class:`service.collision.Contact` and
    :class:`service.collision.NearSegment` records, ``fit`` a
    :class:`service.hand.fit.FitReport` (None when the model was used as it is),
    ``objects`` the placed objects' JSON (``object_id``, ``held``, ``pose``), ``skin``
    the skinned vertices ``(V, 3)`` (None for a frame without a hand; only
    :func:`mesh_dict` puts them in JSON, when a client asks for them).
    """

    frame: int
    timestamp_ms: float | None
    hand_state: str
    gesture: object | None
    contacts: list
    near: list
    rules: RulesResult
    per_object: dict[str, RulesResult]
    objects: list[dict]
    timing_ms: dict[str, float]
    fit: object | None = None
    events: list[dict] = field(default_factory=list)
    stability: dict | None = None
    tracking: dict | None = None
    skin: np.ndarray | None = field(default=None, repr=False)  # (V, 3) skinned vertices

    @property
    def valid(self) -> bool:
        return self.rules.valid

    def as_dict(self, mesh: bool = False) -> dict:
        """:func:`frame_dict` of this result."""
        return frame_dict(self, mesh)


def frame_dict(result: FrameResult, mesh: bool = False) -> dict:
    """The JSON form of one frame's result (the HTTP contract's result record), with
    the skinned vertices as its last member ``mesh`` (:func:`mesh_dict`) when
    ``mesh``."""
    out = {
        "frame": result.frame,
        "timestamp_ms": result.timestamp_ms,
        "hand_state": result.hand_state,
        "gesture": gesture_dict(result.gesture),
        "contacts": [contact_dict(c) for c in result.contacts],
        "near": [near_dict(n) for n in result.near],
        "grasp_pairs": [grasp_pair_dict(p) for p in result.rules.grasp_pairs],
        "rules": result.rules.flags(),
        "valid": result.valid,
        "reasons": list(result.rules.reasons),
        "objects": result.objects,
        "events": result.events,
        "fit": None if result.fit is None else fit_dict(result.fit),
        "stability": result.stability,
        "tracking": result.tracking,
        "timing_ms": {k: round(v, 4) for k, v in result.timing_ms.items()},
    }
    if mesh:
        out["mesh"] = mesh_dict(result.skin)
    return out


#: How :func:`mesh_dict` encodes the vertices.
MESH_ENCODING = "float32-le-base64"


def mesh_dict(skin: np.ndarray | None) -> dict | None:
    """The result's ``mesh``: the skinned vertices ``(V, 3)`` as little-endian float32
    ``x, y, z`` triples in base64 (12 bytes a vertex before base64, against about 60 as
    JSON numbers; float32 keeps 0.01 mm at arm's length), in the model's vertex order
    (its faces: ``GET /v1/hands/{id}?include_mesh=true``). None without a hand."""
    if skin is None:
        return None
    data = np.ascontiguousarray(skin, dtype="<f4").tobytes()
    return {
        "encoding": MESH_ENCODING,
        "vertex_count": len(skin),
        "vertices": base64.b64encode(data).decode("ascii"),
    }


def pose_dict(matrix: np.ndarray) -> dict[str, list[float]]:
    """``{"position": [x, y, z], "orientation": [x, y, z, w]}`` of a rigid matrix."""
    matrix = np.asarray(matrix, dtype=np.float64)
    q = rotation_quaternions(np.ascontiguousarray(matrix[None, :3, :3]))[0]
    return {"position": [float(x) for x in matrix[:3, 3]], "orientation": [float(x) for x in q]}


def gesture_dict(g) -> dict:
    """The result's ``gesture`` (``g`` a GestureResult, or None for a frame without a
    hand)."""
    if g is None:
        return {"label": "none", "mismatches": {}, "visibility": {}, "posture": None,
                "reasons": [NO_HAND_REASON]}  # fmt: skip
    return {
        "label": g.label,
        "mismatches": dict(g.mismatches),
        "visibility": g.visibility,
        "posture": posture_dict(g.posture),
        "reasons": list(g.reasons),
    }


def posture_dict(p) -> dict:
    """A :class:`service.gesture.Posture` (degrees rounded to 0.1°, apertures and the
    opposition to 0.001 palm lengths, the palm length in millimetres to 0.01)."""
    return {
        "palm_length_mm": round(1e3 * p.palm_length_m, 2),
        "curl_deg": {f: round(v, 1) for f, v in p.curl_deg.items()},
        "aperture": {f: round(v, 3) for f, v in p.aperture.items()},
        "thumb_opposition": round(p.thumb_opposition, 3),
        "pinch": p.pinch,
        "power": p.power,
        "untracked": list(p.untracked),
    }


def _vec(x: np.ndarray) -> list[float]:
    return [float(v) for v in x]


def contact_dict(c) -> dict:
    """A :class:`service.collision.Contact`."""
    return {
        "object_id": c.object_id,
        "finger": c.finger,
        "segment": c.segment,
        "point": _vec(c.point),
        "normal": _vec(c.normal),
        "depth": float(c.depth),
        "triangle_pairs": int(c.triangle_pairs),
    }


def near_dict(n) -> dict:
    """A :class:`service.collision.NearSegment`."""
    return {
        "object_id": n.object_id,
        "finger": n.finger,
        "segment": n.segment,
        "distance": float(n.distance),
    }


def grasp_pair_dict(p: GraspPair) -> dict:
    """A thumb–finger pair and its friction-cone test (degrees to 0.001°)."""
    return {
        "fingers": list(p.fingers),
        "segments": list(p.segments),
        "angles_deg": [round(a, 3) for a in p.angles_deg],
        "cone_deg": round(p.cone_deg, 3),
        "inside": p.inside,
    }


def _mm(x: float) -> float | None:
    return round(1e3 * x, 4) if math.isfinite(x) else None


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def fit_dict(report) -> dict:
    """A :class:`service.hand.fit.FitReport`: millimetres, ``None`` where nothing was
    measured."""
    return {
        "scale": _finite(report.scale),
        "applied_scale": _finite(report.applied_scale),
        "residual_mm": _mm(report.residual_m),
        "fingertip_mm": _mm(report.fingertip_m),
        "fingertips_mm": {
            f: _mm(float(d)) for f, d in zip(FINGERS, report.fingertips_m, strict=True)
        },
        "bones": report.bones,
        "refitted": report.refitted,
        "refits": report.refits,
    }
