"""The requests a bulk worker answers, and what they answer with.

Each is a :class:`api.workers.protocol.Request` (``Request[T]``: answered with a
``T``); the worker's :class:`api.bulk.worker.BulkHandler` has one method for each.
Bytes fields (a body, a file) travel beside the pickle, never copied into it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from api.replay_input import ReplayForm
from api.schemas.sessions import SessionSettings
from api.workers.protocol import Request
from service.hand import HandModel
from service.objects import ObjectModel
from service.pipeline import PlacedObject
from service.prepared import PreparedHand
from service.thresholds import Thresholds

__all__ = [
    "DropReplay",
    "HandFromFile",
    "ObjectFromFile",
    "ObjectFromJson",
    "ParseReplay",
    "ParsedReplay",
    "RunReplay",
    "ValidateBody",
]


@dataclass(frozen=True)
class ValidateBody(Request[Any]):
    """A JSON body validated against ``model`` (a pydantic model class): the validated
    model (a valid frame or session body is small), or the 400/422 problem (``loc``
    prefixed with ``prefix``)."""

    model: type
    data: bytes | str
    prefix: tuple[str | int, ...] = ()


@dataclass(frozen=True)
class ObjectFromJson(Request[ObjectModel]):
    """An object upload's JSON body (a mesh or a primitive) to its model: cleaned, its
    sphere tree built (it prepares its collision structures again as it is unpickled)."""

    body: bytes
    max_triangles: int
    object_id: str


@dataclass(frozen=True)
class ObjectFromFile(Request[ObjectModel]):
    """A mesh file's bytes (``kind``: STL, OBJ, PLY, OFF, GLB or glTF) to its model."""

    data: bytes
    kind: str
    name: str
    friction: float | None
    max_triangles: int
    object_id: str


@dataclass(frozen=True)
class HandFromFile(Request[HandModel]):
    """A glTF/GLB hand upload's bytes to its model (the catalog prepares it)."""

    data: bytes
    handedness: str
    name: str | None
    hand_id: str


@dataclass(frozen=True)
class ParsedReplay:
    """A recording parsed and kept in the worker under ``job``: its settings (for the
    API to resolve the hand and the objects), the handedness its frames say, and how
    many frames it has."""

    job: str
    settings: SessionSettings
    handedness: str | None
    frames: int


@dataclass(frozen=True)
class ParseReplay(Request[ParsedReplay]):
    """A replay's body parsed and validated (:func:`api.replay_input.parse_replay`)."""

    kind: str
    data: bytes
    form: ReplayForm | None
    limit: int


@dataclass(frozen=True)
class RunReplay(Request[dict]):
    """The recording ``job`` through a fresh session on the catalog's prepared hand and
    objects (each prepared again as it is unpickled in the worker): its results in
    parts (comma-separated JSON bytes, none when not ``include_frames``; each with its
    skinned mesh when ``include_mesh``) as they are computed, then the session's
    summary."""

    job: str
    hand: PreparedHand
    objects: tuple[PlacedObject, ...]
    method: str
    thresholds: Thresholds
    include_frames: bool
    include_mesh: bool = False


@dataclass(frozen=True)
class DropReplay(Request[None]):
    """Forget the recording ``job`` (its run will not come)."""

    job: str
