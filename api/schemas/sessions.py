"""Schemas of ``/v1/sessions`` and ``/v1/replay``."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, StringConstraints

from api.schemas.common import ResponseModel, StrictModel
from api.schemas.frames import (
    EXAMPLE_FRAME,
    EXAMPLE_OBJECTS,
    MAX_FRAME_OBJECTS,
    FrameIn,
    ObjectPlacement,
    Skinning,
    ThresholdsIn,
)
from api.schemas.results import FrameResult, OpenModel, PoseOut
from service.skinning import DEFAULT_METHOD

__all__ = [
    "MAX_REPLAY_FRAMES_SCHEMA",
    "ObjectPoseOut",
    "ReplayHeader",
    "ReplayRequest",
    "ReplayResult",
    "SessionCreate",
    "SessionDetail",
    "SessionOut",
    "SessionSettings",
    "SessionSummary",
]

#: Schema-level cap of a JSON replay; CGAHAND_MAX_REPLAY_FRAMES (413) is the real one.
MAX_REPLAY_FRAMES_SCHEMA = 10_000_000

HandId = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200)]


class SessionSettings(StrictModel):
    """A hand model, a skinning method, thresholds and the objects in the scene."""

    model: HandId | None = Field(
        None,
        description="hand model id (GET /v1/hands); default the built-in hand of `handedness`",
    )
    handedness: Literal["left", "right"] | None = Field(
        None, description="picks the built-in hand when `model` is not given (default right)"
    )
    skinning: Skinning = DEFAULT_METHOD
    thresholds: ThresholdsIn | None = None
    objects: list[ObjectPlacement] = Field(default_factory=list, max_length=MAX_FRAME_OBJECTS)


class SessionCreate(SessionSettings):
    """``POST /v1/sessions``."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"model": "builtin-right", "skinning": "cor", "objects": EXAMPLE_OBJECTS},
                {
                    "handedness": "left",
                    "skinning": "dqs",
                    "thresholds": {"min_contacts": 2, "hysteresis_frames": 5},
                    "objects": [{"object_id": "demo-cuboid"}],
                },
            ]
        }
    )


class ObjectPoseOut(ResponseModel):
    object_id: str
    pose: PoseOut


class SessionOut(ResponseModel):
    """A session's settings and lifetime."""

    session_id: str
    model: str = Field(description="the hand model id")
    handedness: Literal["left", "right"]
    skinning: str
    thresholds: dict[str, bool | int | float] = Field(
        description="every threshold, defaults filled"
    )
    objects: list[ObjectPoseOut] = Field(description="the objects as created")
    created_at: str = Field(description="ISO 8601, UTC")
    expires_at: str = Field(description="ISO 8601, UTC; each frame pushes it back by `ttl_s`")
    ttl_s: float
    frames: int = Field(description="frames processed so far")
    stream: str = Field(description="the WebSocket path of the session")


class SessionSummary(OpenModel):
    """What happened over a session or a replay."""

    frames: int
    frames_valid: int
    hand_state: str
    events: list[dict[str, Any]] = Field(description="every grasp_start / release, in order")
    time_to_grasp_ms: float | None = Field(description="first frame to the first grasp_start")
    contacts_per_segment: dict[str, int] = Field(
        description="frames with a contact, per `finger-segment`"
    )
    held: list[str]
    objects: list[dict[str, Any]] = Field(description="current object poses")
    mean_timing_ms: dict[str, float]


class SessionDetail(SessionOut):
    """``GET /v1/sessions/{id}``: the session and its summary (with the event log)."""

    summary: SessionSummary


class ReplayHeader(SessionSettings):
    """The settings of a replay (JSON body fields, or the first line of a JSONL file)."""


class ReplayRequest(SessionSettings):
    """``POST /v1/replay`` as JSON: the settings and the recorded frames, in order."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "model": "builtin-right",
                    "objects": EXAMPLE_OBJECTS,
                    "frames": [
                        {**EXAMPLE_FRAME, "timestamp_ms": 0.0},
                        {**EXAMPLE_FRAME, "timestamp_ms": 11.1},
                    ],
                }
            ]
        }
    )

    frames: list[FrameIn] = Field(
        min_length=1,
        max_length=MAX_REPLAY_FRAMES_SCHEMA,
        fail_fast=True,  # validated up to the first invalid frame
        description="at most CGAHAND_MAX_REPLAY_FRAMES (413 beyond)",
    )


class ReplayResult(ResponseModel):
    """Per-frame results (unless `include_frames=false`) and the summary."""

    model: str
    handedness: str
    skinning: str
    thresholds: dict[str, bool | int | float]
    frames: list[FrameResult] | None
    summary: SessionSummary
