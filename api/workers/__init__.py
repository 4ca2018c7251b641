"""Worker processes behind the API: a spawned child, its pipe, and a pool that watches it.

The engine workers (:mod:`api.engine`, the sessions) and the bulk workers
(:mod:`api.bulk`, body parsing, uploads and replays) are both a
:class:`~api.workers.pool.WorkerPool` of :class:`~api.workers.process.WorkerProcess`
children. A child runs ``main(conn)``, which prepares itself and then answers requests
with :func:`~api.workers.protocol.serve`, one at a time, in the order they came.

- :mod:`api.workers.protocol`: the typed requests and replies, their framing on the
  pipe, and the child's side (its :class:`~api.workers.protocol.Handler`);
- :mod:`api.workers.process`: one child seen from the API (requests from threads and
  coroutines, the reader thread, the waiters);
- :mod:`api.workers.pool`: the pool that watches its children and replaces the ones it
  loses, and the application's side of a pool (:class:`~api.workers.pool.PooledWorkers`,
  :class:`~api.workers.pool.NoWorkers`).
"""

from api.workers.pool import NoWorker, NoWorkers, PooledWorkers, WorkerPool
from api.workers.process import WorkerProcess, WorkerStalled, WorkerStopped
from api.workers.protocol import Emit, Handler, Request, child_setup, serve

__all__ = [
    "Emit",
    "Handler",
    "NoWorker",
    "NoWorkers",
    "PooledWorkers",
    "Request",
    "WorkerPool",
    "WorkerProcess",
    "WorkerStalled",
    "WorkerStopped",
    "child_setup",
    "serve",
]
