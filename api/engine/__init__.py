"""Sessions' engines, in the API process or spread over engine worker processes.

One uvicorn process serves the API, but a frame's engine work holds the GIL for most of
a millisecond, so one process computes one frame at a time. With
``CGAHAND_ENGINE_WORKERS`` = N > 0 the sessions' engines live in N worker processes
(:class:`~api.engine.pool.EnginePool`): frames of different workers run in parallel;
the API process only parses, routes and relays. With 0 (the default on one core) they
are :class:`service.pipeline.Session` objects in the API process
(:class:`~api.engine.sessions.LocalEngines`). Either way the API holds an
:class:`~api.engine.sessions.EngineSession` per session.

What crosses the pipe (:mod:`api.engine.messages`): the catalogs' prepared hands and
objects once per worker (pickled, each as its model, and prepared again as it is
unpickled; a worker keeps one for its next sessions, within a budget, until the API
frees it), the session's settings
at creation, then per frame the validated frame as a plain dict one way and the result
as JSON bytes the other. Engine errors (``InvalidInput``, ``NotFound``) come back as
themselves; anything else is logged by the worker and raised here as a ``RuntimeError``.

- :mod:`api.engine.messages`: the typed requests and replies;
- :mod:`api.engine.worker`: the worker process (:class:`~api.engine.worker.EngineHandler`);
- :mod:`api.engine.sessions`: the :class:`~api.engine.sessions.EngineSession`
  interface, its in-process implementation and the errors of a lost session;
- :mod:`api.engine.pool`: the pool and its :class:`~api.engine.pool.RemoteSession`.

The package imports none of its modules: import them by name.
"""
