"""``/v1/hands``: the built-in hands and uploaded skinned glTF/GLB hands."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Query, Request, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from api.bulk.messages import HandFromFile
from api.deps import get_hands
from api.problems import problem_responses
from api.schemas.common import NAME_PATTERN
from api.schemas.hands import (
    HAND_FILE_TYPES,
    HandDetail,
    HandList,
    HandMesh,
    HandOut,
    RestJoint,
)
from api.stores import HandCatalog, HandEntry
from api.uploads import file_type_of, media_type, unsupported_media
from service.hand import JOINT_NAMES
from service.hand.joints import SEGMENT_LABELS

__all__ = ["router"]

router = APIRouter(prefix="/hands", tags=["hands"])


def require_multipart(request: Request) -> None:
    """Dependency: 415 unless the body is ``multipart/form-data``."""
    media = media_type(request)
    if media != "multipart/form-data":
        raise unsupported_media(media, "multipart/form-data (file, handedness, name)")


def _sniff(data: bytes) -> str | None:
    if data[:4] == b"glTF":
        return "glb"
    if data.lstrip()[:1] == b"{":
        return "gltf"
    return None


def hand_out(entry: HandEntry, cls: type[HandOut] = HandOut, **extra) -> HandOut:
    """The reply for one catalog entry."""
    model = entry.model
    bounds = [model.vertices.min(axis=0).tolist(), model.vertices.max(axis=0).tolist()]
    return cls(
        id=model.id,
        name=model.name,
        handedness=model.handedness,
        builtin=entry.builtin,
        source=entry.source,
        created_at=entry.created_at,
        joints=list(JOINT_NAMES),
        vertices=model.num_vertices,
        triangles=model.triangles,
        bounds=bounds,
        **extra,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=HandOut,
    summary="Upload a skinned glTF/GLB hand",
    dependencies=[Depends(require_multipart)],
    responses=problem_responses(400, 401, 413, 415, 422),
)
async def create_hand(
    request: Request,
    file: Annotated[
        UploadFile,
        File(
            description="GLB, or glTF with embedded buffers; "
            "skin joints named after the WebXR joints"
        ),
    ],
    handedness: Annotated[Literal["left", "right"], Form(examples=["right"])],
    hands: Annotated[HandCatalog, Depends(get_hands)],
    response: Response,
    name: Annotated[
        str | None,
        Form(
            min_length=1,
            max_length=200,
            pattern=NAME_PATTERN,
            examples=["generic right hand"],
            description="no control characters",
        ),
    ] = None,
) -> HandOut:
    """The hand's rest skin is baked from its skin; weights are reduced to 4 per vertex.
    (The file is read by a bulk worker, :mod:`api.bulk`.)"""
    data = await file.read()
    filename = file.filename or ""
    explicit = None if "." in filename else _sniff(data)
    kind = file_type_of(filename, explicit, HAND_FILE_TYPES)
    hand_id = hands.new_id()
    model = await request.app.state.bulk.call(HandFromFile(data, handedness, name, hand_id))
    entry = await run_in_threadpool(hands.add, data, kind, handedness, name=name, model=model)
    response.headers["Location"] = f"/v1/hands/{entry.model.id}"
    return hand_out(entry)


@router.get(
    "", response_model=HandList, summary="List hand models", responses=problem_responses(401)
)
def list_hands(hands: Annotated[HandCatalog, Depends(get_hands)]) -> HandList:
    """The built-in hands (``builtin-left``, ``builtin-right``) first, then uploads."""
    return HandList(items=[hand_out(e) for e in hands.entries()])


@router.get(
    "/{hand_id}",
    response_model=HandDetail,
    summary="Get a hand model",
    responses=problem_responses(401, 404, 422),
)
def get_hand(
    hand_id: str,
    hands: Annotated[HandCatalog, Depends(get_hands)],
    include_mesh: Annotated[
        bool, Query(description="add the skin: rest vertices, faces, segment labels")
    ] = False,
) -> HandDetail:
    """The hand's rest skeleton; with ``include_mesh=true`` its skin too, which the
    ``mesh`` of results (``include=mesh``) gives skinned frame by frame."""
    entry = hands.get(hand_id)
    positions = entry.model.rest_positions().tolist()
    radii = entry.model.joint_radius.tolist()
    rest = {
        name: RestJoint(position=p, radius=r)
        for name, p, r in zip(JOINT_NAMES, positions, radii, strict=True)
    }
    mesh = None
    if include_mesh:
        model = entry.model
        mesh = HandMesh(
            vertices=model.vertices.tolist(),
            faces=model.faces.tolist(),
            labels=list(SEGMENT_LABELS),
            vertex_labels=model.vertex_labels.tolist(),
            face_labels=model.face_labels.tolist(),
        )
    return hand_out(entry, HandDetail, rest_joints=rest, mesh=mesh)


@router.delete(
    "/{hand_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    summary="Delete an uploaded hand model",
    responses=problem_responses(401, 404, 409),
)
def delete_hand(hand_id: str, hands: Annotated[HandCatalog, Depends(get_hands)]) -> Response:
    """Built-in hands cannot be deleted (409)."""
    hands.delete(hand_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
