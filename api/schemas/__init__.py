"""Pydantic request and response models of the HTTP API (no numpy below here)."""

from api.schemas.common import (
    Coordinate,
    FiniteFloat,
    Friction,
    ItemName,
    Matrix4,
    Quaternion,
    ResponseModel,
    StrictModel,
    Vec3,
)

__all__ = [
    "Coordinate",
    "FiniteFloat",
    "Friction",
    "ItemName",
    "Matrix4",
    "Quaternion",
    "ResponseModel",
    "StrictModel",
    "Vec3",
]
