"""``POST /v1/validate``: one frame, stateless, with the session settings inline."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends

from api.bodies import json_body, json_request_body
from api.deps import get_hands, get_objects
from api.problems import problem_responses
from api.responses import JsonBytesResponse
from api.scene import resolve_scene
from api.schemas.frames import ValidateRequest
from api.schemas.results import FrameResult, Include, wants_mesh
from api.stores import HandCatalog, ObjectCatalog
from service.pipeline import validate_frame

__all__ = ["router"]

router = APIRouter(tags=["frames"])


@router.post(
    "/validate",
    response_model=FrameResult,
    response_class=JsonBytesResponse,
    summary="Validate one frame (stateless)",
    responses=problem_responses(400, 401, 404, 413, 422),
    openapi_extra=json_request_body(ValidateRequest),
)
def validate(
    body: Annotated[ValidateRequest, Depends(json_body(ValidateRequest))],
    hands: Annotated[HandCatalog, Depends(get_hands)],
    objects: Annotated[ObjectCatalog, Depends(get_objects)],
    include: Include = None,
) -> JsonBytesResponse:
    """Decide whether the hand grasps, pinches or holds any of ``objects``.

    ``model`` defaults to the built-in hand of ``hand.handedness``; ``skinning`` to
    ``cor``; ``thresholds`` are any subset (e.g. ``{"min_contacts": 2}``). Without
    history, ``hand_state`` is ``manipulating`` when the frame is valid, else ``free``.
    Unknown hand or object ids are a 404 naming the id. ``include=mesh`` adds the
    skinned hand (``mesh``).
    """
    scene = resolve_scene(
        hands,
        objects,
        model=body.model,
        handedness=body.hand.handedness,
        skinning=body.skinning,
        thresholds=body.thresholds,
        placements=body.objects,
    )
    result = validate_frame(
        scene.hand,
        body.hand.model_dump(exclude_none=True),
        scene.objects,
        scene.skinning,
        scene.thresholds,
        timestamp_ms=body.timestamp_ms,
    )
    return JsonBytesResponse(result.as_dict(wants_mesh(include)))
