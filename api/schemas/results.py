"""Schemas of a frame's result: the replies of ``/v1/validate``, the session frames
and streams, and ``/v1/replay``.

Replies are documented, not validated on the way out (the routes return the engine's
JSON as is): result objects may gain members, so they allow additional properties.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import Query
from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "Contact",
    "FrameResult",
    "GestureOut",
    "GraspPair",
    "Include",
    "MeshOut",
    "NearSegment",
    "ObjectState",
    "OpenModel",
    "PoseOut",
    "PostureOut",
    "TrackingOut",
    "wants_mesh",
]

#: The ``include`` query parameter of the routes that answer results: ``include=mesh``
#: adds each result's skinned hand (:class:`MeshOut`).
Include = Annotated[
    list[Literal["mesh"]] | None,
    Query(description="`mesh`: each result carries the skinned hand (`mesh`)"),
]


def wants_mesh(include: list[str] | None) -> bool:
    """``include`` (an :data:`Include` parameter) asks for the skinned mesh."""
    return include is not None and "mesh" in include


class OpenModel(BaseModel):
    """A reply object that may gain members."""

    model_config = ConfigDict(extra="allow")


class PoseOut(OpenModel):
    position: list[float] = Field(min_length=3, max_length=3)
    orientation: list[float] = Field(min_length=4, max_length=4, description="[x, y, z, w]")


class PostureOut(OpenModel):
    palm_length_mm: float = Field(description="wrist to the middle MCP joint (the unit below)")
    curl_deg: dict[str, float] = Field(description="total flexion of each finger, degrees")
    aperture: dict[str, float] = Field(description="thumb tip to each fingertip, palm lengths")
    thumb_opposition: float = Field(
        description="radial offset of the thumb tip past the index knuckle, palm lengths "
        "(negative: in front of the palm)"
    )
    pinch: bool = Field(description="the posture allows a pinch")
    power: bool = Field(description="the posture allows a grasp or a hold")


class GestureOut(OpenModel):
    label: str = Field(description="`grasp`, `pinch`, `hold` or `none`")
    mismatches: dict[str, int] = Field(description="Table 1 cells missed, per template")
    visibility: dict[str, dict[str, list[bool]]] = Field(
        description="per finger and segment, visible in [plane 1, plane 2]"
    )
    posture: PostureOut | None = Field(
        None, description="what the visibility cannot see; decides which gestures are possible"
    )
    reasons: list[str] = Field(default_factory=list, description="why the label is `none`")


class Contact(OpenModel):
    object_id: str
    finger: str
    segment: str | None = Field(description="`PP`, `MP`, `DP` (or null: the palm)")
    point: list[float] = Field(min_length=3, max_length=3, description="world, metres")
    normal: list[float] = Field(
        min_length=3, max_length=3, description="the object's outward surface normal"
    )
    depth: float = Field(description="penetration depth, metres")
    triangle_pairs: int


class NearSegment(OpenModel):
    object_id: str
    finger: str
    segment: str | None
    distance: float = Field(description="metres, below `contact_margin`")


class GraspPair(OpenModel):
    fingers: list[str]
    segments: list[str | None] = Field(default_factory=list)
    angles_deg: list[float] = Field(description="angle of the thumb–finger line to each normal")
    cone_deg: float = Field(description="friction cone half-angle, atan μ")
    inside: bool


class ObjectState(OpenModel):
    object_id: str
    held: bool
    pose: PoseOut


class TrackingOut(OpenModel):
    input: str | None = Field(
        None,
        description="`joints` (some orientation given), `positions` (positions only; "
        "frames derived), `landmarks` (MediaPipe) or `angles`; null for a frame without a "
        "hand",
    )
    layout: str | None = Field(
        None, description="`webxr`, `openxr`, `unity` or `mediapipe` (null for angles)"
    )
    inferred: list[str] = Field(
        default_factory=list,
        description="WebXR names of the joints the frame did not give, inferred from the "
        "session's last frame or the model's rest skeleton",
    )
    tracked: bool = Field(True, description="this frame had a hand (sessions)")
    since_tracked_ms: float | None = Field(
        None, description="sessions: since the previous frame with a hand"
    )
    filtered: bool | None = Field(
        None, description="sessions: the joint poses were smoothed (One Euro filter)"
    )


class MeshOut(OpenModel):
    """The skinned hand, when asked for (``include=mesh``)."""

    encoding: Literal["float32-le-base64"] = Field(
        description="the vertices as little-endian float32 x, y, z triples, in base64"
    )
    vertex_count: int = Field(description="vertices, in the hand model's order")
    vertices: str = Field(
        description="base64; the faces and each vertex's segment come from "
        "`GET /v1/hands/{id}?include_mesh=true`"
    )


class FrameResult(OpenModel):
    """The verdict on one frame, as :func:`service.results.frame_dict` writes it (fields
    may be added, never removed: ``docs/ARCHITECTURE.md``, "Adding a stage")."""

    frame: int
    timestamp_ms: float | None
    hand_state: str = Field(description="`free`, `manipulating` or `released`")
    gesture: GestureOut
    contacts: list[Contact]
    near: list[NearSegment] = Field(default_factory=list)
    grasp_pairs: list[GraspPair]
    rules: dict[str, bool] = Field(
        description="gesture_recognized, enough_contacts, thumb_distal_contact, friction_cone"
    )
    valid: bool
    reasons: list[str]
    objects: list[ObjectState]
    events: list[dict[str, Any]] = Field(
        default_factory=list,
        description="this frame's events: `grasp_start` {object_id}; `release` {object_id, "
        "reason: `fingers opened` | `let go` | `rules failed` | `tracking lost`}; "
        "`tracking_lost` {last_tracked_ms, gap_ms, released} (first, when a hand unseen for "
        "longer than `tracking_loss_ms` is given up); each with `timestamp_ms` and `frame`",
    )
    fit: dict[str, Any] | None = Field(
        None,
        description=(
            "the hand model fitted bone by bone to the tracked skeleton (null for `angles` "
            "hands, which use the model as it is): `residual_mm` (RMS over the tracked "
            "bones of tracked minus model bone length), `fingertip_mm` and `fingertips_mm` "
            "(each skinned fingertip's distance to its tracked tip joint; null when not "
            "tracked), `bones` (bones measured), `refitted` (this frame built a new model), "
            "`refits` (models built so far), `scale` (least-squares uniform scale of the "
            "tracked bones to the model's) and `applied_scale` (the same of the model in use)"
        ),
        examples=[
            {
                "scale": 1.02, "applied_scale": 1.03, "residual_mm": 0.46,
                "fingertip_mm": 0.72,
                "fingertips_mm": {"thumb": 0.3, "index": 0.72, "middle": 0.4, "ring": 0.5,
                                  "pinky": 0.2},
                "bones": 24, "refitted": False, "refits": 2,
            }
        ],
    )  # fmt: skip
    tracking: TrackingOut | None = Field(
        None,
        description="how the hand came in (form, layout, inferred joints) and, in sessions, "
        "whether it was tracked and smoothed",
    )
    stability: dict[str, Any] | None = Field(None, description="eq. 44 state (sessions)")
    mesh: MeshOut | None = Field(
        None,
        description="the skinned hand (null for a frame without a hand); only with "
        "`include=mesh`, and on the watch stream of a session",
    )
    timing_ms: dict[str, float] = Field(description="per stage and `total`, milliseconds")
