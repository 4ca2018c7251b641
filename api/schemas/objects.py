"""Schemas of ``/v1/objects``: uploads (JSON mesh or primitive, multipart file), replies."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, model_validator

from api.schemas.common import (
    Friction,
    ItemName,
    ResponseModel,
    StrictModel,
    Vec3,
)
from service.limits import MAX_COORDINATE
from service.objects import SUPPORTED_FILE_TYPES

__all__ = [
    "MAX_MESH_TRIANGLES",
    "MAX_MESH_VERTICES",
    "BoxSpec",
    "CapsuleSpec",
    "CleaningOut",
    "CylinderSpec",
    "MeshIn",
    "MeshOut",
    "ObjectCreate",
    "ObjectDetail",
    "ObjectFileForm",
    "ObjectList",
    "ObjectOut",
    "PrimitiveSpec",
    "SphereSpec",
]

#: Schema-level caps; the configured CGAHAND_MAX_TRIANGLES (checked by the engine)
#: is normally far below, and the body size limit below that.
MAX_MESH_VERTICES = 5_000_000
MAX_MESH_TRIANGLES = 5_000_000

Size = Annotated[
    float, Field(gt=0.0, le=MAX_COORDINATE, allow_inf_nan=False, description="metres, > 0")
]
VertexIndex = Annotated[int, Field(ge=0, le=2**31 - 1)]
Face = Annotated[
    list[VertexIndex], Field(min_length=3, max_length=3, description="[i, j, k] vertex indices")
]


class MeshIn(StrictModel):
    """A triangle mesh, object frame, metres. Cleaned and wound outward on upload.

    The lists are validated up to their first invalid item (``fail_fast``): a body of a
    million wrong vertices costs one error, not a million.
    """

    vertices: list[Vec3] = Field(min_length=3, max_length=MAX_MESH_VERTICES, fail_fast=True)
    faces: list[Face] = Field(min_length=1, max_length=MAX_MESH_TRIANGLES, fail_fast=True)


class BoxSpec(StrictModel):
    """A box centred at the origin, edges along the axes."""

    type: Literal["box"]
    extents: Annotated[
        list[Size], Field(min_length=3, max_length=3, description="edge lengths [x, y, z], metres")
    ]


class SphereSpec(StrictModel):
    """An icosphere (``20 · 4^subdivisions`` triangles) centred at the origin."""

    type: Literal["sphere"]
    radius: Size
    subdivisions: int = Field(3, ge=0, le=6)


class CylinderSpec(StrictModel):
    """A cylinder along Z centred at the origin; ``height`` is the full length."""

    type: Literal["cylinder"]
    radius: Size
    height: Size
    sections: int = Field(32, ge=3, le=256)


class CapsuleSpec(StrictModel):
    """A capsule along Z; ``height`` is the cylindrical part (total ``height + 2 r``)."""

    type: Literal["capsule"]
    radius: Size
    height: Size
    sections: int = Field(32, ge=3, le=256)


PrimitiveSpec = Annotated[
    BoxSpec | SphereSpec | CylinderSpec | CapsuleSpec, Field(discriminator="type")
]

_EXAMPLES: dict[str, dict[str, Any]] = {
    "box": {
        "summary": "The paper's cuboid (60 × 60 × 120 mm)",
        "value": {
            "name": "cuboid",
            "friction": 0.5,
            "primitive": {"type": "box", "extents": [0.06, 0.06, 0.12]},
        },
    },
    "sphere": {
        "summary": "A sphere, r = 30 mm",
        "value": {"name": "ball", "primitive": {"type": "sphere", "radius": 0.03}},
    },
    "cylinder": {
        "summary": "A cylinder, r = 20 mm, h = 150 mm",
        "value": {
            "name": "bottle",
            "friction": 0.4,
            "primitive": {"type": "cylinder", "radius": 0.02, "height": 0.15, "sections": 32},
        },
    },
    "mesh": {
        "summary": "A raw mesh (a tetrahedron, 5 cm)",
        "value": {
            "name": "tetrahedron",
            "friction": 0.6,
            "mesh": {
                "vertices": [[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]],
                "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            },
        },
    },
}


class ObjectCreate(StrictModel):
    """JSON upload: exactly one of ``mesh`` and ``primitive``."""

    model_config = ConfigDict(
        json_schema_extra={"examples": [e["value"] for e in _EXAMPLES.values()]}
    )

    name: ItemName | None = Field(None, description="default: the primitive type, or 'mesh'")
    friction: Friction = 0.5
    mesh: MeshIn | None = None
    primitive: PrimitiveSpec | None = None

    @model_validator(mode="after")
    def _exactly_one_shape(self) -> ObjectCreate:
        if (self.mesh is None) == (self.primitive is None):
            raise ValueError("expected exactly one of `mesh` and `primitive`")
        return self

    @staticmethod
    def openapi_examples() -> dict[str, dict[str, Any]]:
        return _EXAMPLES


class ObjectFileForm(StrictModel):
    """The non-file fields of a multipart upload (form values arrive as strings)."""

    model_config = ConfigDict(strict=False)

    name: ItemName | None = None
    friction: Friction = 0.5
    file_type: Literal[SUPPORTED_FILE_TYPES] | None = None  # type: ignore[valid-type]


OBJECT_FILE_SCHEMA: dict[str, Any] = {
    "title": "ObjectFileUpload",
    "type": "object",
    "required": ["file"],
    "properties": {
        "file": {
            "type": "string",
            "format": "binary",
            "description": "STL (ASCII or binary), OBJ, PLY, OFF, GLB or self-contained glTF",
        },
        "name": {
            "type": "string",
            "maxLength": 200,
            "description": "default: the file name without extension",
            "examples": ["mug"],
        },
        "friction": {
            "type": "number",
            "minimum": 0,
            "maximum": 100,
            "default": 0.5,
            "examples": [0.5],
        },
        "file_type": {
            "type": "string",
            "enum": list(SUPPORTED_FILE_TYPES),
            "description": "default: from the file name's extension",
        },
    },
}


class CleaningOut(ResponseModel):
    """What cleaning changed on upload."""

    dropped_degenerate: int
    dropped_duplicate: int
    merged_vertices: int
    dropped_unreferenced: int
    reoriented_faces: int


class ObjectOut(ResponseModel):
    """An object as the service holds it (after cleaning)."""

    id: str = Field(examples=["demo-cuboid"])
    name: str
    builtin: bool = Field(description="a demo object, always present, not deletable")
    source: str = Field(examples=["primitive:box", "mesh", "file:stl"])
    created_at: str = Field(description="ISO 8601, UTC")
    triangles: int
    vertices: int
    watertight: bool
    bounds: list[list[float]] = Field(description="[[min x, y, z], [max x, y, z]], metres")
    friction: float
    cone_half_angle_deg: float = Field(
        description="friction cone half-angle, atan μ, from the normal, degrees"
    )
    area: float = Field(description="m²")
    volume: float | None = Field(description="m³; null unless watertight")
    cleaning: CleaningOut


class MeshOut(ResponseModel):
    """The cleaned mesh: ``vertices`` (V, 3) metres, ``faces`` (F, 3), outward winding."""

    vertices: list[list[float]]
    faces: list[list[int]]


class ObjectDetail(ObjectOut):
    """An object, with its mesh when asked for (``?include_mesh=true``)."""

    mesh: MeshOut | None = None


class ObjectList(ResponseModel):
    items: list[ObjectOut]
