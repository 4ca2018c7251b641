"""Bulk work off the API process: large bodies, uploads and replays.

What would hold the API process's GIL (and its event loop) for long, or grow its memory
by many times a body, runs in ``CGAHAND_BULK_WORKERS`` worker processes (default 1;
an :class:`api.workers.pool.WorkerPool` at a lower CPU priority):

- a JSON body over :data:`api.bodies.INLINE_BYTES` validated against its schema;
- object uploads (their JSON body or their file's bytes) to their
  :class:`~service.objects.ObjectModel`, and glTF/GLB hand uploads to their
  :class:`~service.hand.HandModel` (which the catalog prepares);
- replays: the recording parsed and kept in the worker (its settings come back, so
  that the API resolves the hand and the objects), then run there on the catalog's
  prepared hand and objects, the results sent back in parts as they are computed
  (:mod:`api.routers.replay`).

- :mod:`api.bulk.messages`: the typed requests and replies;
- :mod:`api.bulk.worker`: the worker process and the handler answering them;
- :mod:`api.bulk.pool`: :class:`~api.bulk.pool.BulkPool`, and
  :class:`~api.bulk.pool.LocalBulk` (``CGAHAND_BULK_WORKERS`` = 0: the same handler
  in the API process's thread pool).

The package imports none of its modules: import them by name.
"""
