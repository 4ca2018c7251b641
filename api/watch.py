"""Viewers of live sessions: each result a session produces, sent to whoever watches it.

A viewer (``GET /viewer``) opens ``WS /v1/sessions/{id}/watch``
(:mod:`api.routers.watch`), which subscribes here; the frame handling
(:func:`api.frames.run_frame`) publishes every accepted frame's result of a watched
session, whichever client sent it (HTTP or the stream), with its skinned mesh. A
session nobody watches costs one dict lookup per frame.

A viewer must never slow the session down: publishing never blocks and never waits
for a viewer; each viewer has a short queue of results and, when it falls behind, the
oldest result it has not taken is dropped (a viewer wants the newest frame, not every
frame).

The registry is per API process (its engine workers included: their results pass
through it). Behind several replicas with the sessions in Redis, a viewer sees the
frames that reach its replica.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["Watchers"]


@dataclass(eq=False)
class _Viewer:
    loop: asyncio.AbstractEventLoop
    queue: asyncio.Queue

    def put(self, data: bytes) -> None:  # on the viewer's event loop
        if self.queue.full():
            self.queue.get_nowait()  # the oldest result waiting
        self.queue.put_nowait(data)


class Watchers:
    """The viewers of each session (see the module notes).

    Parameters
    ----------
    depth : int
        Results a viewer may have waiting before the oldest is dropped.
    """

    def __init__(self, depth: int = 4) -> None:
        if depth < 1:
            raise ValueError(f"expected a queue depth of at least 1, got {depth}")
        self.depth = depth
        self._viewers: dict[str, set[_Viewer]] = {}
        self._lock = threading.Lock()

    def watched(self, session_id: str) -> bool:
        """Someone watches the session (from any thread)."""
        return session_id in self._viewers

    def count(self, session_id: str) -> int:
        """How many viewers the session has."""
        with self._lock:
            return len(self._viewers.get(session_id, ()))

    def publish(self, session_id: str, data: bytes) -> int:
        """Send ``data`` (one result's JSON) to each viewer of the session, from any
        thread, without waiting; the number of viewers it went to."""
        with self._lock:
            viewers = tuple(self._viewers.get(session_id, ()))
        for viewer in viewers:
            try:
                viewer.loop.call_soon_threadsafe(viewer.put, data)
            except RuntimeError:  # its event loop closed: the viewer is gone
                pass
        return len(viewers)

    @contextmanager
    def subscribe(self, session_id: str) -> Iterator[asyncio.Queue]:
        """Watch a session from a coroutine: a queue of its results' JSON, for the
        ``with`` block."""
        viewer = _Viewer(asyncio.get_running_loop(), asyncio.Queue(self.depth))
        with self._lock:
            self._viewers.setdefault(session_id, set()).add(viewer)
        try:
            yield viewer.queue
        finally:
            with self._lock:
                viewers = self._viewers.get(session_id)
                if viewers is not None:
                    viewers.discard(viewer)
                    if not viewers:
                        del self._viewers[session_id]
