"""Schemas of ``/v1/hands``."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from api.schemas.common import ResponseModel

__all__ = ["HAND_FILE_TYPES", "HandDetail", "HandList", "HandOut", "RestJoint"]

HAND_FILE_TYPES = ("glb", "gltf")


class HandOut(ResponseModel):
    """A hand model: built in or uploaded."""

    id: str = Field(examples=["builtin-right"])
    name: str
    handedness: Literal["left", "right"]
    builtin: bool
    source: str = Field(examples=["builtin", "upload:glb"])
    created_at: str = Field(description="ISO 8601, UTC")
    joints: list[str] = Field(description="the skeleton's WebXR joint names, in order")
    vertices: int
    triangles: int
    bounds: list[list[float]] = Field(description="rest skin [[min], [max]], metres")


class RestJoint(ResponseModel):
    position: list[float] = Field(description="bind-pose joint position, model space, m")
    radius: float = Field(description="skin radius around the joint, m")


class HandDetail(HandOut):
    """A hand model with its rest skeleton."""

    rest_joints: dict[str, RestJoint]


class HandList(ResponseModel):
    items: list[HandOut]
