"""Frames through a session, for every entry point that runs them.

``POST /v1/sessions/{id}/frames`` (the route and its fast path,
:mod:`api.fast_frames`) and the WebSocket stream run a validated frame through a live
session with :func:`run_frame` / :func:`run_frame_async`: the result's JSON bytes, as
the engine wrote them, with the skinned mesh when the client asks for it
(``include=mesh``); each result of a session someone watches (:mod:`api.watch`) goes
to its viewers too, with the mesh. A replay, in a bulk worker (:mod:`api.bulk`) or the local
``cgahand replay`` (:mod:`api.replay_cli`), runs a whole recording through a fresh
engine session with :func:`replay_results`.

Errors: a frame that moves an object the session does not have is a 422
(``InvalidInput``), not a 404 (the session exists); a session whose engine worker
stopped stays a 404 (:class:`api.engine.sessions.EngineLost`); a replayed frame the
engine refuses is a 422 naming the frame (and its line).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from api.engine.sessions import EngineLost, FrameJson
from api.replay_input import ReplayInput
from api.schemas.frames import FrameIn
from api.sessions import SessionEntry
from api.watch import Watchers
from service.errors import EngineError, InvalidInput, NotFound
from service.pipeline import Session
from service.results import FrameResult

__all__ = ["replay_results", "run_frame", "run_frame_async"]


@contextmanager
def _frame_errors() -> Iterator[None]:
    """A frame moving an unknown object is a 422; a lost engine worker stays a 404."""
    try:
        yield
    except EngineLost:  # the session's engine worker stopped: the session is gone
        raise
    except NotFound as exc:  # the session exists; the frame names a foreign object
        raise InvalidInput(str(exc)) from None


def _answer(entry: SessionEntry, out: FrameJson, mesh: bool, watchers: Watchers | None) -> bytes:
    """The client's answer (the mesh only if asked for); the viewers' copy sent."""
    full = out.with_mesh()
    if out.mesh is not None and watchers is not None and watchers.watched(entry.id):
        watchers.publish(entry.id, full)
    return full if mesh else out.result


def run_frame(
    entry: SessionEntry,
    frame: FrameIn,
    extra: dict | None = None,
    *,
    mesh: bool = False,
    watchers: Watchers | None = None,
) -> bytes:
    """One frame through the session (from a thread): the result's JSON, ``extra``
    keys added, with its ``mesh`` when ``mesh``; the session's viewers in ``watchers``
    get the result with its mesh."""
    watched = watchers is not None and watchers.watched(entry.id)
    with _frame_errors():
        out = entry.process_json(frame.engine_frame(), extra, mesh or watched)
    return _answer(entry, out, mesh, watchers)


async def run_frame_async(
    entry: SessionEntry,
    frame: FrameIn,
    extra: dict | None = None,
    *,
    mesh: bool = False,
    watchers: Watchers | None = None,
) -> bytes:
    """:func:`run_frame` from a coroutine: a session in an engine worker is awaited on
    the event loop; one in this process runs in the thread pool."""
    watched = watchers is not None and watchers.watched(entry.id)
    with _frame_errors():
        out = await entry.process_json_async(frame.engine_frame(), extra, mesh or watched)
    return _answer(entry, out, mesh, watchers)


def replay_results(session: Session, recording: ReplayInput) -> Iterator[FrameResult]:
    """The result of each frame of ``recording`` through ``session``, in order.

    Raises
    ------
    InvalidInput
        For a frame the engine refuses, naming it (``frame i (line n): ...``); the
        frames before it were processed.
    """
    for i, frame in enumerate(recording.frames):
        try:
            result = session.process(frame.engine_frame())
        except EngineError as exc:
            raise InvalidInput(f"{recording.where(i)}: {exc}") from None
        yield result
