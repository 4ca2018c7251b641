"""``/v1/objects``: upload (JSON mesh or primitive, or a mesh file), list, get, delete."""

from __future__ import annotations

import dataclasses
import math
from pathlib import PurePath
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, Response, status

from api.bulk.messages import ObjectFromFile, ObjectFromJson
from api.deps import get_objects, get_settings
from api.problems import ApiProblem, problem_responses
from api.schemas.objects import (
    OBJECT_FILE_SCHEMA,
    CleaningOut,
    MeshOut,
    ObjectCreate,
    ObjectDetail,
    ObjectFileForm,
    ObjectList,
    ObjectOut,
)
from api.settings import Settings
from api.stores import ObjectCatalog, ObjectEntry
from api.uploads import (
    clean_name,
    file_type_of,
    is_json,
    media_type,
    read_multipart,
    unsupported_media,
)
from service.objects import SUPPORTED_FILE_TYPES, ObjectModel

__all__ = ["router"]

router = APIRouter(prefix="/objects", tags=["objects"])

_CREATE_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {
                "schema": {"$ref": "#/components/schemas/ObjectCreate"},
                "examples": ObjectCreate.openapi_examples(),
            },
            "multipart/form-data": {"schema": OBJECT_FILE_SCHEMA},
        },
    }
}


async def object_model(
    request: Request,
    objects: Annotated[ObjectCatalog, Depends(get_objects)],
    settings: Annotated[Settings, Depends(get_settings)],
) -> ObjectModel:
    """Dependency: the uploaded object, validated and built by a bulk worker
    (:mod:`api.bulk`) from the JSON body or the multipart file of ``POST /v1/objects``."""
    media = media_type(request)
    object_id = objects.new_id()
    limit = settings.max_triangles
    bulk = request.app.state.bulk
    if is_json(media) or not media:
        body = await request.body()
        if not body.strip():
            raise ApiProblem(
                400, "the request body is empty; expected a JSON object", slug="malformed-json"
            )
        return await bulk.call(ObjectFromJson(body, limit, object_id))
    if media == "multipart/form-data":
        upload = await read_multipart(request, ObjectFileForm)
        form: ObjectFileForm = upload.fields  # type: ignore[assignment]
        kind = file_type_of(upload.filename, form.file_type, SUPPORTED_FILE_TYPES)
        name = form.name or clean_name(PurePath(upload.filename).stem) or kind
        build = ObjectFromFile(upload.data, kind, name, form.friction, limit, object_id)
        return await bulk.call(build)
    raise unsupported_media(media, "application/json or multipart/form-data")


def object_out(entry: ObjectEntry, cls: type[ObjectOut] = ObjectOut, **extra) -> ObjectOut:
    """The reply for one catalog entry."""
    model = entry.model
    return cls(
        id=model.id,
        name=model.name,
        builtin=entry.builtin,
        source=model.source,
        created_at=entry.created_at,
        triangles=model.n_triangles,
        vertices=model.n_vertices,
        watertight=model.watertight,
        bounds=model.bounds.tolist(),
        friction=model.friction,
        cone_half_angle_deg=math.degrees(model.cone_half_angle),
        area=model.area,
        volume=model.volume,
        cleaning=CleaningOut(**dataclasses.asdict(model.cleaning)),
        **extra,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ObjectOut,
    summary="Upload an object (JSON mesh or primitive, or a mesh file)",
    responses=problem_responses(400, 401, 413, 415, 422),
    openapi_extra=_CREATE_BODY,
)
def create_object(
    model: Annotated[ObjectModel, Depends(object_model)],
    objects: Annotated[ObjectCatalog, Depends(get_objects)],
    response: Response,
) -> ObjectOut:
    """Validate, clean (merge duplicate vertices, drop degenerate and duplicate faces),
    wind outward, build the sphere tree and store. Friction μ defaults to 0.5.

    JSON: ``{"name", "friction"?, "mesh": {"vertices", "faces"}}`` or ``{"name",
    "friction"?, "primitive": {"type": "box" | "sphere" | "cylinder" | "capsule", ...}}``.
    Multipart: ``file`` (STL, OBJ, PLY, OFF, GLB, glTF; type from the extension or
    ``file_type``) with optional ``name`` and ``friction``.
    """
    entry = objects.add(model)
    response.headers["Location"] = f"/v1/objects/{entry.model.id}"
    return object_out(entry)


@router.get("", response_model=ObjectList, summary="List objects", responses=problem_responses(401))
def list_objects(objects: Annotated[ObjectCatalog, Depends(get_objects)]) -> ObjectList:
    """The demo objects first, then uploads, oldest first."""
    return ObjectList(items=[object_out(e) for e in objects.entries()])


@router.get(
    "/{object_id}",
    response_model=ObjectDetail,
    summary="Get an object",
    responses=problem_responses(401, 404, 422),
)
def get_object(
    object_id: str,
    objects: Annotated[ObjectCatalog, Depends(get_objects)],
    include_mesh: Annotated[bool, Query(description="add the cleaned mesh")] = False,
) -> ObjectDetail:
    entry = objects.get(object_id)
    mesh = None
    if include_mesh:
        mesh = MeshOut(vertices=entry.model.vertices.tolist(), faces=entry.model.faces.tolist())
    return object_out(entry, ObjectDetail, mesh=mesh)


@router.delete(
    "/{object_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="Delete an uploaded object",
    responses=problem_responses(401, 404, 409),
)
def delete_object(
    object_id: str, objects: Annotated[ObjectCatalog, Depends(get_objects)]
) -> Response:
    """Demo objects cannot be deleted (409)."""
    objects.delete(object_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
