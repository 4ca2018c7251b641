"""A pool of worker processes that watches them and replaces the ones it loses.

What the pool watches:

- **Progress.** A worker with requests pending that has sent nothing for the request's
  timeout (``CGAHAND_ENGINE_TIMEOUT_S`` for frames; more for requests that carry
  models) is *stalled*: stopped (SIGSTOP), deadlocked or looping. The pool kills it;
  every request waiting on it fails with :class:`~api.workers.process.WorkerStalled`.
  Idle workers are pinged every second, so that a stopped idle worker is found too.
- **Death.** When a child's pipe closes (killed, crashed, out of memory) the requests
  waiting on it fail with :class:`~api.workers.process.WorkerStopped` at once, the
  pool's ``on_lost`` callback runs, and the pool starts a replacement in the
  background. Until it is ready, :meth:`WorkerPool.pick` skips it; with no worker
  ready it raises :class:`NoWorker` (a 503 problem with ``Retry-After``, the seconds a
  worker took to start).

The application sees a pool through :class:`PooledWorkers` (the engine and bulk pools
derive from it) or, when the work runs in the API process, :class:`NoWorkers`: the
same few members either way (``len``, ``wait_ready``, ``workers``, ``ready_count``,
``close``), which ``/readyz`` and the lifespan use.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import threading
import time
from collections.abc import Callable

from api.problems import ApiProblem
from api.workers.process import WorkerProcess

__all__ = ["NoWorker", "NoWorkers", "PooledWorkers", "WorkerPool"]

log = logging.getLogger("cgahand.workers")

PING_INTERVAL_S = 1.0
WATCH_INTERVAL_S = 0.1


class NoWorker(ApiProblem):
    """No worker of the pool can take work now (all are starting again)."""

    def __init__(self, what: str, retry_after_s: int) -> None:
        super().__init__(
            503,
            f"no {what} can take work right now (restarting); retry in {retry_after_s} s",
            slug="workers-unavailable",
            headers={"Retry-After": str(retry_after_s)},
        )
        self.what, self.retry_after_s = what, retry_after_s

    def __reduce__(self):
        return (type(self), (self.what, self.retry_after_s))


class WorkerPool:
    """``size`` workers running ``main``, watched and replaced (see the module notes).

    The constructor starts the processes; :meth:`wait_ready` waits for them.

    Parameters
    ----------
    size : int
        Number of workers, >= 1.
    main : callable
        The children's entry point.
    name : str
        Process name; also what the problems call the workers (``engine worker``).
    timeout_s : float
        Default request timeout.
    on_lost : callable, optional
        Called (from a pool thread) with each worker that died, once.
    """

    def __init__(
        self,
        size: int,
        main: Callable,
        name: str,
        *,
        timeout_s: float,
        on_lost: Callable[[WorkerProcess], None] | None = None,
    ) -> None:
        if size < 1:
            raise ValueError(f"expected at least one worker, got {size}")
        self.name = name
        self.what = name.removeprefix("cgahand-") + " worker"
        self.timeout_s = float(timeout_s)
        self.on_lost = on_lost
        self._main = main
        self._context = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()
        self._restarting: set[int] = set()
        self._closed = threading.Event()
        self._start_seconds = 5.0
        self._workers = [self._spawn() for _ in range(size)]
        self._watchdog = threading.Thread(target=self._watch, name=f"{name}-watchdog", daemon=True)

    def wait_ready(self) -> None:
        """Wait for every worker started by the constructor (they start in parallel, and
        alongside whatever the caller does meanwhile), then start watching them."""
        try:
            for worker in self._workers:
                worker.wait_ready()
                self._start_seconds = worker.start_seconds
        except BaseException:
            self.close()
            raise
        self._watchdog.start()

    def _spawn(self) -> WorkerProcess:
        worker = WorkerProcess(self._context, self._main, self.name, self.timeout_s)
        worker.on_exit = self._exited
        return worker

    def __len__(self) -> int:
        return len(self._workers)

    @property
    def workers(self) -> list[WorkerProcess]:
        """The current workers (a dead one until its replacement is ready)."""
        with self._lock:
            return list(self._workers)

    def ready_count(self) -> int:
        """Workers that can take work now (alive and not stalled)."""
        now = time.monotonic()
        return sum(w.alive and not w.stalled(now) for w in self.workers)

    @property
    def retry_after_s(self) -> int:
        """Seconds a worker took to start, rounded up: the wait for a replacement."""
        return max(1, math.ceil(self._start_seconds))

    def pick(self) -> WorkerProcess:
        """The ready worker with the least load; :class:`NoWorker` if there is none."""
        now = time.monotonic()
        with self._lock:
            ready = [w for w in self._workers if w.alive and not w.stalled(now)]
            if not ready:
                raise NoWorker(self.what, self.retry_after_s)
            return min(ready, key=lambda w: (w.load, w.pending))

    def _exited(self, worker: WorkerProcess) -> None:  # the worker's reader thread
        if self._closed.is_set():
            return
        log.warning(
            "%s (pid %s) %s; starting another",
            self.what,
            worker.pid,
            "stalled and was killed" if worker.was_stalled else "stopped",
        )
        if self.on_lost is not None:
            try:
                self.on_lost(worker)
            except Exception:
                log.exception("the on_lost callback of the %s pool failed", self.what)

    def _replace(self, index: int, old: WorkerProcess) -> None:
        try:
            old.close(timeout_s=1.0)
            while not self._closed.is_set():
                new = self._spawn()
                try:
                    new.wait_ready()
                except RuntimeError as exc:
                    log.error("%s: %s; trying again", self.what, exc)
                    new.kill()
                    new.close(timeout_s=1.0)
                    self._closed.wait(1.0)
                    continue
                if self._closed.is_set():
                    new.close()
                    return
                self._start_seconds = new.start_seconds
                with self._lock:
                    self._workers[index] = new
                log.info("%s %d ready again (pid %s)", self.what, index, new.pid)
                return
        finally:
            with self._lock:
                self._restarting.discard(index)

    def _watch(self) -> None:
        while not self._closed.wait(WATCH_INTERVAL_S):
            now = time.monotonic()
            for index, worker in enumerate(self.workers):
                if index in self._restarting:
                    continue
                if not worker.alive:
                    with self._lock:
                        self._restarting.add(index)
                    threading.Thread(
                        target=self._replace, args=(index, worker), daemon=True,
                        name=f"{self.name}-restart",
                    ).start()  # fmt: skip
                elif worker.stalled(now):
                    log.error(
                        "%s (pid %s) answered nothing for %.1f s; killing it",
                        self.what,
                        worker.pid,
                        now - worker.progress_at,
                    )
                    worker.kill(stalled=True)
                elif not worker.pending and now - worker.progress_at > PING_INTERVAL_S:
                    worker.ping()

    def close(self) -> None:
        """Stop every worker."""
        self._closed.set()
        for worker in self.workers:
            worker.close()


class PooledWorkers:
    """The application's side of a :class:`WorkerPool` (see the module notes): what it
    asks of every pool, delegated.

    Parameters
    ----------
    pool : WorkerPool
        Started (its constructor starts the processes).
    """

    def __init__(self, pool: WorkerPool) -> None:
        self.pool = pool

    def __len__(self) -> int:
        return len(self.pool)

    def wait_ready(self) -> None:
        """Wait for the workers the pool started."""
        self.pool.wait_ready()

    @property
    def workers(self) -> list[WorkerProcess]:
        return self.pool.workers

    def ready_count(self) -> int:
        """Workers that can take work now."""
        return self.pool.ready_count()

    @property
    def retry_after_s(self) -> int:
        return self.pool.retry_after_s

    def close(self) -> None:
        """Stop every worker."""
        self.pool.close()


class NoWorkers:
    """The same members as :class:`PooledWorkers` for work done in the API process:
    no worker, nothing to wait for or to stop."""

    def __len__(self) -> int:
        return 0

    def wait_ready(self) -> None:
        pass

    @property
    def workers(self) -> list[WorkerProcess]:
        return []

    def ready_count(self) -> int:
        return 0

    def close(self) -> None:
        pass
