"""The collision kernel layer: compiled loops over contiguous arrays, no validation.

The modules of :mod:`service.collision` validate and convert their input and call
these kernels (:data:`service.jit.kernel`); the kernels call only each other:

* :mod:`~service.collision.kernels.broad`: tree descents, the hand's leaves and
  triangles near an object, the candidate triangle pairs;
* :mod:`~service.collision.kernels.narrow`: the staged CGA triangle–triangle test;
* :mod:`~service.collision.kernels.distance`: closest points, nearest triangles,
  signed distances and distance bounds;
* :mod:`~service.collision.kernels.contact`: per hand label depths and contact points;
* :mod:`~service.collision.kernels.padding`: the paddings every pruning bound is grown by;
* :mod:`~service.collision.kernels.passes`: the fused per-object passes a frame runs,
  made of the kernels above.

Arrays are handed to the kernels read-only (:func:`read_only`), so that each kernel
has one compiled version.
"""

import numpy as np

__all__ = ["read_only"]


def read_only(array, dtype=np.float64) -> np.ndarray:
    """``array`` as a contiguous read-only array of ``dtype`` (a view where possible)."""
    array = np.ascontiguousarray(array, dtype=dtype)
    if array.flags.writeable:
        array = array.view()
        array.flags.writeable = False
    return array
