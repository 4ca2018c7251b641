"""Building blocks shared by the request and response schemas.

Request models derive from :class:`StrictModel`: unknown fields are refused, floats
must be finite (pydantic accepts NaN and infinity unless told not to, and Python's
``json`` parses the ``NaN``/``Infinity`` literals), numbers are not coerced from
strings or booleans, every list has a length limit, names have no control characters.
Fixed-length vectors are ``list[float]`` with ``min_length == max_length`` (not tuples: OpenAPI 3.1
``prefixItems`` renders badly in Swagger UI and the errors are clearer).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from service.limits import MAX_COORDINATE

__all__ = [
    "NAME_PATTERN",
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

#: A name: no control character (C0, DEL, C1), NUL included.
NAME_PATTERN = r"^[^\x00-\x1f\x7f-\x9f]*$"


class StrictModel(BaseModel):
    """Base of request bodies: no extra fields, finite floats, no coercion."""

    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, strict=True, str_strip_whitespace=True
    )


class ResponseModel(BaseModel):
    """Base of replies (documented, not validated against clients)."""

    model_config = ConfigDict(extra="forbid")


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)]
Vec3 = Annotated[
    list[Coordinate],
    Field(min_length=3, max_length=3, description="[x, y, z], metres", examples=[[0.0, 1.2, -0.3]]),
]
Quaternion = Annotated[
    list[Annotated[float, Field(ge=-2.0, le=2.0, allow_inf_nan=False)]],
    Field(
        min_length=4,
        max_length=4,
        description="[x, y, z, w] (WebXR order), unit",
        examples=[[0.0, 0.0, 0.0, 1.0]],
    ),
]
Matrix4 = Annotated[
    list[Coordinate],
    Field(
        min_length=16,
        max_length=16,
        description="4×4 rigid transform, 16 numbers in column-major order (WebXR)",
    ),
]
Friction = Annotated[
    float,
    Field(
        ge=0.0,
        le=100.0,
        allow_inf_nan=False,
        description="Coulomb friction coefficient μ (cone half-angle atan μ)",
    ),
]
ItemName = Annotated[
    str,
    StringConstraints(strip_whitespace=True, min_length=1, max_length=200, pattern=NAME_PATTERN),
]
