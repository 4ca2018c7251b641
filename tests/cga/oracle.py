"""The ``clifford`` package as the independent oracle (test-only dependency)."""

from __future__ import annotations

import numpy as np
from clifford.g3c import layout

__all__ = ["layout", "mv", "random_bivector", "random_motor", "random_multivectors", "value"]


def mv(x: np.ndarray):
    """A clifford MultiVector with the coefficients of one (32,) array."""
    return layout.MultiVector(value=np.asarray(x, dtype=np.float64).copy())


def value(m) -> np.ndarray:
    return np.asarray(m.value, dtype=np.float64)


def random_multivectors(rng: np.random.Generator, n: int | tuple[int, ...]) -> np.ndarray:
    shape = (n,) if isinstance(n, int) else n
    return rng.normal(size=shape + (32,))


def random_bivector(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    from cga.layout import GRADES

    return rng.normal(size=(n, 32)) * (GRADES == 2) * scale


def random_motor(rng: np.random.Generator, n: int, angle: np.ndarray | None = None) -> np.ndarray:
    import cga

    axis = rng.normal(size=(n, 3))
    if angle is None:
        angle = rng.uniform(-np.pi, np.pi, size=n)
    return cga.motor(cga.rotor(axis, angle), rng.normal(size=(n, 3)))
