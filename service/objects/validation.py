"""Boundary checks for uploaded objects: arrays, friction, names and limits.

Every check raises :class:`service.errors.InvalidInput` with a message that says what
was expected and what came (naming the first offending vertex or face).
"""

import math
import re
from numbers import Real

import numpy as np

from service.errors import InvalidInput
from service.limits import MAX_COORDINATE

__all__ = [
    "check_faces",
    "check_friction",
    "check_max_triangles",
    "check_name",
    "check_vertices",
]


_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")


def check_name(name) -> str:
    """The object's name, a non-empty string (surrounding blanks removed) without
    control characters."""
    if not isinstance(name, str):
        raise InvalidInput(f"expected `name` to be a string, got {type(name).__name__}")
    name = name.strip()
    if not name:
        raise InvalidInput("expected a non-empty `name`")
    if _CONTROL.search(name):
        raise InvalidInput("expected `name` without control characters (NUL, tab, ...)")
    return name


def check_friction(friction) -> float:
    """The Coulomb friction coefficient μ, a finite number >= 0."""
    if isinstance(friction, bool) or not isinstance(friction, Real):
        raise InvalidInput(
            f"expected `friction` to be a number >= 0, got {type(friction).__name__}"
        )
    value = float(friction)
    if not math.isfinite(value) or value < 0.0:
        raise InvalidInput(f"expected `friction` to be a finite number >= 0, got {value}")
    return value


def check_max_triangles(max_triangles) -> int:
    """The triangle limit, a positive integer."""
    if (isinstance(max_triangles, bool) or not isinstance(max_triangles, int | np.integer)
            or max_triangles < 1):
        raise InvalidInput(
            f"expected `max_triangles` to be a positive integer, got {max_triangles!r}"
        )
    return int(max_triangles)


def _as_array(value, name: str, what: str) -> np.ndarray:
    try:
        array = np.asarray(value)
    except (ValueError, TypeError, OverflowError) as exc:
        raise InvalidInput(f"expected `{name}` to be a list of {what}: {exc}") from None
    if array.dtype == object:
        try:
            array = array.astype(np.float64)
        except (ValueError, TypeError, OverflowError):
            raise InvalidInput(f"expected `{name}` to be a list of {what}, got non-numbers") \
                from None
    if array.dtype.kind not in "biuf":
        raise InvalidInput(
            f"expected `{name}` to be a list of {what}, got values of type {array.dtype}"
        )
    return array


def check_vertices(vertices) -> np.ndarray:
    """Vertex positions as a fresh ``(V, 3) float64`` array, ``V >= 1``.

    Parameters
    ----------
    vertices : array_like, (V, 3)
        ``[x, y, z]`` triples, metres, finite, ``|coordinate| <= MAX_COORDINATE``.

    Returns
    -------
    (V, 3) float64
    """
    array = _as_array(vertices, "vertices", "[x, y, z] triples")
    if array.size == 0:
        raise InvalidInput("the mesh has no vertices")
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidInput(f"expected `vertices` to have shape (V, 3), got {array.shape}")
    if array.dtype.kind == "b":
        raise InvalidInput("expected `vertices` to be numbers, got booleans")
    array = np.array(array, dtype=np.float64)
    finite = np.isfinite(array).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise InvalidInput(
            f"vertex {bad} has a non-finite coordinate: {array[bad].tolist()}"
        )
    far = np.abs(array).max(axis=1) > MAX_COORDINATE
    if far.any():
        bad = int(np.flatnonzero(far)[0])
        raise InvalidInput(
            f"vertex {bad} has a coordinate beyond ±{MAX_COORDINATE:g} m "
            f"(implausible for a hand-held object): {array[bad].tolist()}"
        )
    return array


def check_faces(faces, n_vertices: int, max_triangles: int) -> np.ndarray:
    """Triangles as a fresh ``(F, 3) int64`` array of valid vertex indices, ``F >= 1``.

    Parameters
    ----------
    faces : array_like, (F, 3)
        Vertex index triples; integral floats (``2.0``) are accepted.
    n_vertices : int
        ``V``; indices must lie in ``0 .. V - 1``.
    max_triangles : int
        Largest accepted ``F``.

    Returns
    -------
    (F, 3) int64
    """
    array = _as_array(faces, "faces", "[i, j, k] vertex index triples")
    if array.size == 0:
        raise InvalidInput("the mesh has no faces")
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidInput(
            f"expected `faces` to have shape (F, 3) (triangles), got {array.shape}"
        )
    if array.shape[0] > max_triangles:
        raise InvalidInput(
            f"the mesh has {array.shape[0]} triangles, more than the limit of {max_triangles}"
        )
    if array.dtype.kind == "b":
        raise InvalidInput("expected integer vertex indices in `faces`, got booleans")
    if array.dtype.kind == "f":
        whole = np.isfinite(array) & (array == np.round(array))
        if not whole.all():
            row = int(np.flatnonzero(~whole.all(axis=1))[0])
            raise InvalidInput(
                f"face {row} has a non-integer vertex index: {array[row].tolist()}"
            )
    bad = (array < 0) | (array >= n_vertices)
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise InvalidInput(
            f"face {row} refers to a vertex outside 0..{n_vertices - 1}: "
            f"{[int(i) for i in array[row]]}"
        )
    return np.array(array, dtype=np.int64)
