"""Compiled loops for the per-frame hot paths: numba's ``njit`` with cgahand's settings.

The engine's per-frame kernels (the gesture ID buffer, the collision broad phase, the
narrow phase and the surface distances) walk trees and triangles one element at a
time; written as numpy array programs they spend most of a frame in the call overhead
of hundreds of small array operations. :data:`kernel` compiles such loops to machine
code:

* ``cache=True``: compiled code is kept on disk (``__pycache__`` beside the module,
  or ``NUMBA_CACHE_DIR``), so only the first start after an install compiles;
* ``nogil=True``: a kernel releases the GIL, so the server's threads run frames of
  different sessions in parallel;
* ``error_model="numpy"``: a division by zero gives ``inf``/``nan`` as in numpy
  (the kernels guard every division whose result they use);
* no ``fastmath``: floating point as written, so a kernel gives the same numbers as
  the formula it implements, in the order the code states it.

Kernels take contiguous float64 / int64 arrays (one compiled version each); the
Python function that calls a kernel validates and converts its input first.

This module imports numba alone: every kernel module imports it, so it imports nothing
of cgahand (the warm-up that compiles the kernels is :func:`service.warmup.warm_up`).
"""

from __future__ import annotations

import numba

__all__ = ["inline_kernel", "kernel"]

kernel = numba.njit(cache=True, nogil=True, error_model="numpy")
"""Decorator: compile a function of scalars and arrays (see the module notes)."""


inline_kernel = numba.njit(inline="always", cache=True, nogil=True, error_model="numpy")
"""Decorator: a small compiled helper that numba inlines into the kernels calling it
(a call to a function of many array arguments costs more than a few lines of
arithmetic in a per-vertex loop); called from Python, it runs as a :data:`kernel`."""
