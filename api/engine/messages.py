"""The requests an engine worker answers, and what they answer with.

Each is a :class:`api.workers.protocol.Request` (``Request[T]``: answered with a
``T``); the worker's :class:`api.engine.worker.EngineHandler` has one method for each.
Models travel once per worker (:class:`AddModel`), kept under a key the pool chose;
sessions name them by key. The worker keeps a model no session uses for the next
session (within a budget), until the pool says the API freed it (:class:`DropModel`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from api.engine.sessions import FrameJson
from api.workers.protocol import Request
from service.thresholds import Thresholds

__all__ = [
    "AddModel",
    "CreateSession",
    "DropModel",
    "DropSession",
    "FrameReply",
    "GetSummary",
    "RunFrame",
]


@dataclass(frozen=True)
class AddModel(Request[None]):
    """Keep a model under ``key``: ``blob`` is the pickle of a
    :class:`service.prepared.PreparedHand` or a :class:`service.objects.ObjectModel`
    (either prepares itself again as it is unpickled: ready for a session's first
    frame)."""

    key: str
    blob: bytes


@dataclass(frozen=True)
class CreateSession(Request[None]):
    """A new engine session ``session`` on models the worker has.

    Attributes
    ----------
    session : str
    hand : str
        The key of its prepared hand.
    objects : tuple of (str, (4, 4) float64)
        The key of each object and its pose.
    method : str
        The skinning method.
    thresholds : Thresholds
    """

    session: str
    hand: str
    objects: tuple[tuple[str, np.ndarray], ...]
    method: str
    thresholds: Thresholds


@dataclass(frozen=True)
class FrameReply:
    """A frame's result (and mesh) as JSON bytes, and the frames the session has
    processed."""

    json: FrameJson
    frames: int


@dataclass(frozen=True)
class RunFrame(Request[FrameReply]):
    """One validated frame (a plain dict) through ``session``; ``extra`` keys are
    added to its result; ``mesh``: the skinned mesh's JSON as well."""

    session: str
    frame: dict[str, Any]
    extra: dict[str, Any] | None = None
    mesh: bool = False


@dataclass(frozen=True)
class GetSummary(Request[dict]):
    """The summary of ``session`` (:meth:`service.pipeline.Session.summary`)."""

    session: str


@dataclass(frozen=True)
class DropSession(Request[list[str]]):
    """Forget ``session``; answered with the keys of the models the worker dropped
    (unused ones beyond its budget, oldest first)."""

    session: str


@dataclass(frozen=True)
class DropModel(Request[list[str]]):
    """The API freed the model ``key``: drop it now if no session uses it, else once
    none does; answered with the keys dropped now."""

    key: str
