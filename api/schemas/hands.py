"""Schemas of ``/v1/hands``."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from api.schemas.common import ResponseModel

__all__ = ["HAND_FILE_TYPES", "HandDetail", "HandList", "HandMesh", "HandOut", "RestJoint"]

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


class HandMesh(ResponseModel):
    """The skin of a hand model: what a result's skinned ``mesh`` moves (same vertex
    order), and which segment each vertex and triangle belongs to (a contact's
    ``finger`` and ``segment`` name one: ``thumb-DP``; ``palm``)."""

    vertices: list[list[float]] = Field(description="rest skin, model space, m")
    faces: list[list[int]] = Field(description="triangles (vertex indices), outward")
    labels: list[str] = Field(description="the segments: `palm`, then `<finger>-<PP|MP|DP>`")
    vertex_labels: list[int] = Field(description="each vertex's index into `labels`")
    face_labels: list[int] = Field(description="each triangle's index into `labels`")


class HandDetail(HandOut):
    """A hand model with its rest skeleton (and its skin, when asked for)."""

    rest_joints: dict[str, RestJoint]
    mesh: HandMesh | None = Field(None, description="with `?include_mesh=true`")


class HandList(ResponseModel):
    items: list[HandOut]
