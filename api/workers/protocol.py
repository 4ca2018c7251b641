"""What travels between the API process and a worker, and the worker's side of it.

A request is a frozen dataclass deriving from :class:`Request` (``Request[T]``: the
worker answers it with a ``T``); a worker's :class:`Handler` maps each request type
to the method that answers it. Every worker answers :class:`Ping`; :class:`Stop` ends
it. Back come, for each request, any number of :class:`Part` (a streaming answer: a
replay sends its results as it goes), then one :class:`Answer` or :class:`Failed`.

On the pipe a message is one pickle (protocol 5) and the buffers it sends out of
band: numpy arrays, and ``bytes`` fields of a request of at least
:data:`OUT_OF_BAND_BYTES` (a body, a file, a pickled model), so that they are written
from where they are, never copied into the pickle.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import pickle
import signal
import struct
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from api.problems import ApiProblem
from service.errors import EngineError, InvalidInput

__all__ = [
    "OUT_OF_BAND_BYTES",
    "Answer",
    "Emit",
    "Failed",
    "Handler",
    "Part",
    "Ping",
    "Request",
    "Stop",
    "child_setup",
    "message_frames",
    "no_parts",
    "out_of_band",
    "receive_message",
    "send_message",
    "serve",
]

log = logging.getLogger("cgahand.workers")

T = TypeVar("T")

#: Bytes fields at least this large travel beside the pickle, not copied into it.
OUT_OF_BAND_BYTES = 64 * 1024

Emit = Callable[[Any], None]
"""Sends one part of a streaming answer."""


class Request(Generic[T]):
    """Base of the requests to a worker; ``Request[T]`` is answered with a ``T``."""


@dataclass(frozen=True)
class Ping(Request[None]):
    """A sign of life, answered by every worker."""


@dataclass(frozen=True)
class Stop(Request[None]):
    """Ends the worker's request loop (no answer)."""


@dataclass(frozen=True)
class Answer:
    """A request's answer."""

    value: Any


@dataclass(frozen=True)
class Part:
    """One part of a streaming answer (any number of them before the answer)."""

    value: Any


@dataclass(frozen=True)
class Failed:
    """A request's failure: an engine error or problem as itself, anything else as a
    ``RuntimeError`` (the API side also fails waiters this way when a worker is lost)."""

    error: BaseException


def message_frames(message: object) -> list:
    """A message as pipe frames: ``[count + pickle, buffer, ...]`` (large buffers out
    of band, see the module notes)."""
    buffers: list[pickle.PickleBuffer] = []
    blob = pickle.dumps(message, protocol=5, buffer_callback=buffers.append)
    return [struct.pack("<I", len(buffers)) + blob, *(b.raw() for b in buffers)]


def send_message(conn, message: object) -> None:
    for frame in message_frames(message):
        conn.send_bytes(frame)


def receive_message(conn) -> Any:
    first = conn.recv_bytes()
    (count,) = struct.unpack_from("<I", first)
    buffers = [conn.recv_bytes() for _ in range(count)]
    return pickle.loads(memoryview(first)[4:], buffers=buffers)


def out_of_band(request: Request) -> Request:
    """``request`` with its large ``bytes`` fields marked to travel out of band (they
    arrive as ``bytes`` again)."""
    if not dataclasses.is_dataclass(request):
        return request
    large = {
        f.name: pickle.PickleBuffer(value)
        for f in dataclasses.fields(request)
        if isinstance(value := getattr(request, f.name), bytes | bytearray)
        and len(value) >= OUT_OF_BAND_BYTES
    }
    return dataclasses.replace(request, **large) if large else request


# -- the worker's side -------------------------------------------------------------------


class Handler:
    """A worker's answers: each request type to the method answering it, called as
    ``method(request, emit)`` (``emit`` sends a part of a streaming answer).

    Parameters
    ----------
    answers : mapping
        ``{request type: method}``.
    """

    def __init__(self, answers: Mapping[type[Request], Callable[[Any, Emit], Any]]) -> None:
        self._answers = dict(answers)

    def __call__(self, request: Request, emit: Emit | None = None) -> Any:
        """The answer to ``request`` (``emit``: for a streaming request)."""
        answer = self._answers.get(type(request))
        if answer is None:
            known = ", ".join(sorted(t.__name__ for t in self._answers))
            raise InvalidInput(f"expected a request of {known}, got {type(request).__name__}")
        return answer(request, emit or no_parts)


def no_parts(value: Any) -> None:
    """The ``emit`` of a request that does not stream."""
    raise RuntimeError("this request does not stream")


def child_setup(nice: int = 0) -> None:
    """What every child does first: leave SIGINT to the API process (it stops the
    children) and, for ``nice > 0``, run at a lower CPU priority."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice > 0:
        with contextlib.suppress(OSError):
            os.nice(nice)


def _reply(conn, reply: Answer | Failed) -> bool:
    """Send a reply; an unpicklable value is answered as a failure. False: pipe gone."""
    try:
        frames = message_frames(reply)
    except Exception as exc:  # the value would not pickle
        log.error("worker: an unpicklable reply: %s", exc)
        error = RuntimeError(f"worker: unpicklable reply ({type(exc).__name__})")
        frames = message_frames(Failed(error))
    try:
        for frame in frames:
            conn.send_bytes(frame)
    except OSError:
        return False
    return True


def _answer(handle: Callable[[Request, Emit], Any], request: Request, emit: Emit):
    """The reply to one request; None when the pipe broke while a part was sent."""
    try:
        return Answer(handle(request, emit))
    except (EngineError, ApiProblem) as exc:
        return Failed(exc)
    except OSError:
        return None
    except Exception as exc:
        log.error("worker: %s\n%s", exc, traceback.format_exc())
        return Failed(RuntimeError(f"worker: {type(exc).__name__}: {exc}"))


def serve(conn, handle: Callable[[Request, Emit], Any]) -> None:
    """A child's request loop: ``handle(request, emit)`` answers each request (a
    :class:`Handler`). Engine errors and problems go back as themselves; anything else
    is logged here and sent as a ``RuntimeError``. It ends on :class:`Stop` or when the
    pipe closes."""
    send_message(conn, Answer(os.getpid()))

    def emit(value: Any) -> None:
        send_message(conn, Part(value))

    while True:
        try:
            request = receive_message(conn)
        except (EOFError, OSError, KeyboardInterrupt):
            return
        if isinstance(request, Stop):
            return
        reply = Answer(None) if isinstance(request, Ping) else _answer(handle, request, emit)
        if reply is None or not _reply(conn, reply):
            return
