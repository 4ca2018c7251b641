"""One worker process seen from the API: the child, its pipe, and who waits on it.

Requests (:class:`api.workers.protocol.Request`) are written under the worker's send
lock by whichever thread or coroutine makes them; a reader thread takes the replies
and hands each to the oldest waiter (a thread blocked in :meth:`WorkerProcess.call` or
a coroutine awaiting :meth:`WorkerProcess.call_async`, woken on its event loop). A
coroutine never blocks the event loop on the pipe: when the lock is busy or the
requests in flight already fill much of the pipe's buffer, it writes from a thread
instead. When the child's pipe closes, every waiter fails with
:class:`WorkerStopped` (:class:`WorkerStalled` if the pool killed it for making no
progress).
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import logging
import threading
import time
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

from api.workers.protocol import (
    Answer,
    Failed,
    Part,
    Ping,
    Request,
    Stop,
    message_frames,
    out_of_band,
    receive_message,
)

__all__ = ["START_TIMEOUT_S", "WorkerProcess", "WorkerStalled", "WorkerStopped"]

log = logging.getLogger("cgahand.workers")

T = TypeVar("T")

START_TIMEOUT_S = 120.0  # a cold start compiles the kernels
#: Bytes of requests in flight above which a coroutine writes from a thread (a pipe
#: holds about 200 KiB; a write past that blocks until the child reads).
ASYNC_WRITE_BYTES = 64 * 1024


class WorkerStopped(Exception):
    """The worker process ended (killed, crashed) before it answered."""


class WorkerStalled(WorkerStopped):
    """The worker made no progress within the request's timeout and was killed."""


class _Waiter:
    __slots__ = ("deliver", "nbytes", "streaming", "timeout_s")

    def __init__(self, deliver, nbytes: int, timeout_s: float, streaming: bool) -> None:
        self.deliver, self.nbytes = deliver, nbytes
        self.timeout_s, self.streaming = timeout_s, streaming


def _unpack(reply: Answer | Failed) -> Any:
    if isinstance(reply, Answer):
        return reply.value
    raise reply.error


def _settle(future: asyncio.Future, reply: Answer | Failed) -> None:
    if not future.done():  # the waiting coroutine may have been cancelled
        future.set_result(reply)


class WorkerProcess:
    """One child process and its pipe (see the module notes).

    Parameters
    ----------
    context : multiprocessing context
        ``spawn``.
    main : callable
        The child's entry point, ``main(conn)``, importable (it is pickled by name).
    name : str
        The process name (``cgahand-engine``, ``cgahand-bulk``).
    timeout_s : float
        Default timeout of a request (see :meth:`stalled`).

    Attributes
    ----------
    load : int
        What the owning pool balances on (its sessions, its jobs).
    models : set of str
        Keys of the models the child holds (the owning pool's bookkeeping).
    admin : threading.Lock
        Held by the owning pool around multi-request operations (a session's creation).
    """

    def __init__(self, context, main: Callable, name: str, timeout_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.load = 0
        self.models: set[str] = set()
        self.admin = threading.Lock()
        self.send_lock = threading.Lock()
        self._lock = threading.Lock()  # the waiters and the byte count
        self._waiters: collections.deque[_Waiter] = collections.deque()
        self._in_flight = 0
        self._dead = False
        self._stalled = False
        self.ready = False
        self.progress_at = time.monotonic()
        self.started_at = time.monotonic()
        self.start_seconds = 0.0
        self.on_exit: Callable[[WorkerProcess], None] | None = None
        parent, child = context.Pipe()
        self.process = context.Process(target=main, args=(child,), name=name, daemon=True)
        self.process.start()
        child.close()
        self.conn = parent
        self._reader = threading.Thread(target=self._read_loop, name=f"{name}-replies")
        self._reader.daemon = True

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Wait for the child's first message (it has warmed up), then start reading."""
        try:
            if not self.conn.poll(timeout_s):
                raise RuntimeError(f"a worker did not start within {timeout_s:g} s")
            receive_message(self.conn)
        except (EOFError, OSError) as exc:
            raise RuntimeError(f"a worker exited while starting ({exc})") from None
        self.start_seconds = time.monotonic() - self.started_at
        self.progress_at = time.monotonic()
        self._reader.start()
        self.ready = True

    @property
    def alive(self) -> bool:
        """Started, not dead, process running."""
        return self.ready and not self._dead and self.process.is_alive()

    @property
    def pending(self) -> int:
        return len(self._waiters)

    def stalled(self, now: float) -> bool:
        """Requests are pending and nothing came back for the oldest one's timeout
        (counted from its sending or the last message, whichever is later)."""
        with self._lock:
            if not self._waiters:
                return False
            timeout = self._waiters[0].timeout_s
        return now - self.progress_at > timeout

    @property
    def was_stalled(self) -> bool:
        """The pool killed it for making no progress."""
        return self._stalled

    def _read_loop(self) -> None:
        while True:
            try:
                reply = receive_message(self.conn)
            except (EOFError, OSError):
                break
            except Exception as exc:  # a reply that does not unpickle here
                log.error("worker reply could not be read: %s", exc)
                reply = Failed(RuntimeError(f"unreadable worker reply ({type(exc).__name__})"))
            self.progress_at = time.monotonic()
            with self._lock:
                if not self._waiters:
                    continue
                if isinstance(reply, Part):
                    waiter = self._waiters[0]
                else:
                    waiter = self._waiters.popleft()
                    self._in_flight -= waiter.nbytes
            waiter.deliver(reply)
        with self.send_lock, self._lock:
            self._dead = True
            waiters = list(self._waiters)
            self._waiters.clear()
            self._in_flight = 0
        if self._stalled:
            final = Failed(WorkerStalled("the worker made no progress in time and was restarted"))
        else:
            final = Failed(WorkerStopped("the worker stopped"))
        for waiter in waiters:
            waiter.deliver(final)
        if self.on_exit is not None:
            self.on_exit(self)

    def _write(self, blob: list, waiter: _Waiter) -> None:
        with self.send_lock:
            self._write_locked(blob, waiter)

    def _write_locked(self, frames: list, waiter: _Waiter) -> None:  # send_lock held
        if self._dead:
            raise WorkerStopped("the worker stopped")
        with self._lock:
            if not self._waiters:
                self.progress_at = time.monotonic()  # the timeout counts from now
            self._waiters.append(waiter)
            self._in_flight += waiter.nbytes
        try:
            for frame in frames:
                self.conn.send_bytes(frame)
        except OSError:
            pass  # the reader sees the broken pipe and fails the waiter

    def _request(self, request: Request, deliver, timeout_s, streaming) -> tuple:
        frames = message_frames(out_of_band(request))
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        nbytes = sum(memoryview(f).nbytes for f in frames)
        return frames, _Waiter(deliver, nbytes, timeout, streaming)

    def call(self, request: Request[T], *, timeout_s: float | None = None) -> T:
        """A request from a thread: blocks until the worker answers (or is lost)."""
        done: concurrent.futures.Future = concurrent.futures.Future()
        blob, waiter = self._request(request, done.set_result, timeout_s, False)
        self._write(blob, waiter)
        return _unpack(done.result())

    async def _write_async(self, blob: list, waiter: _Waiter) -> None:
        if self._in_flight + waiter.nbytes <= ASYNC_WRITE_BYTES and self.send_lock.acquire(
            blocking=False
        ):
            try:
                self._write_locked(blob, waiter)
            finally:
                self.send_lock.release()
        else:  # the pipe may be full or a thread is writing: never block the loop
            await asyncio.to_thread(self._write, blob, waiter)

    async def call_async(self, request: Request[T], *, timeout_s: float | None = None) -> T:
        """A request from a coroutine: the event loop goes on while the worker works."""
        loop = asyncio.get_running_loop()
        done = loop.create_future()

        def deliver(reply: Answer | Failed) -> None:
            loop.call_soon_threadsafe(_settle, done, reply)

        blob, waiter = self._request(request, deliver, timeout_s, False)
        await self._write_async(blob, waiter)
        return _unpack(await done)

    async def stream_async(
        self, request: Request, *, timeout_s: float | None = None
    ) -> AsyncIterator[tuple[bool, Any]]:
        """A streaming request: yields ``(False, part)`` for each part, then ``(True,
        value)`` for the answer (errors are raised)."""
        loop = asyncio.get_running_loop()
        replies: asyncio.Queue = asyncio.Queue()

        def deliver(reply: Answer | Failed | Part) -> None:
            loop.call_soon_threadsafe(replies.put_nowait, reply)

        blob, waiter = self._request(request, deliver, timeout_s, True)
        await self._write_async(blob, waiter)
        while True:
            reply = await replies.get()
            if isinstance(reply, Part):
                yield False, reply.value
            else:
                yield True, _unpack(reply)
                return

    def ping(self) -> None:
        """Ask for a sign of life without waiting for it (skipped while a thread writes)."""
        if self.send_lock.acquire(blocking=False):
            try:
                blob, waiter = self._request(Ping(), lambda reply: None, None, False)
                with contextlib.suppress(WorkerStopped):
                    self._write_locked(blob, waiter)
            finally:
                self.send_lock.release()

    def kill(self, *, stalled: bool = False) -> None:
        """SIGKILL the child; its waiters fail (with :class:`WorkerStalled` if
        ``stalled``)."""
        self._stalled = self._stalled or stalled
        with contextlib.suppress(ProcessLookupError, OSError, ValueError):
            self.process.kill()

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the child (it ends its loop; the reader then sees the pipe close)."""
        if self.ready and not self._dead:
            blob, waiter = self._request(Stop(), lambda reply: None, None, False)
            if self.send_lock.acquire(timeout=1.0):
                try:
                    with contextlib.suppress(WorkerStopped):
                        self._write_locked(blob, waiter)
                finally:
                    self.send_lock.release()
        self.process.join(timeout=timeout_s)
        if self.process.is_alive():
            self.kill()
            self.process.join(timeout=timeout_s)
        if self._reader.is_alive():
            self._reader.join(timeout=timeout_s)
        self.conn.close()
