"""The conformal embedding of Euclidean 3-space (eqs. 1 and 22) and basis constants."""

from __future__ import annotations

import numpy as np

from cga._validate import as_multivector, as_points
from cga.layout import N_BLADES

__all__ = ["E1", "E2", "E3", "E4", "E5", "basis_vector", "down", "e0", "einf", "up", "vectors"]


def basis_vector(k: int) -> np.ndarray:
    """The basis vector ``e_k`` (k = 1..5) as a read-only ``(32,)`` array."""
    if not 1 <= k <= 5:
        raise ValueError(f"expected a basis vector index 1..5, got {k}")
    v = np.zeros(N_BLADES)
    v[k] = 1.0
    v.setflags(write=False)
    return v


E1, E2, E3, E4, E5 = (basis_vector(k) for k in range(1, 6))
einf = E4 + E5  # e∞ = e+ + e−
e0 = 0.5 * (E5 - E4)  # e0 = ½(e− − e+); e0 · e∞ = −1
for _c in (einf, e0):
    _c.setflags(write=False)


def vectors(x: object) -> np.ndarray:
    """Euclidean vectors ``(..., 3)`` as grade-1 multivectors ``(..., 32)`` (no e0, e∞)."""
    x = as_points(x, "x")
    out = np.zeros(x.shape[:-1] + (N_BLADES,))
    out[..., 1:4] = x
    return out


def up(points: object) -> np.ndarray:
    """Conformal points ``X = x + ½|x|² e∞ + e0`` (eq. 1 / 22).

    Parameters
    ----------
    points : (..., 3) array_like

    Returns
    -------
    (..., 32) float64
        Null vectors normalised so that ``X · e∞ = −1``.
    """
    x = as_points(points)
    half = 0.5 * np.einsum("...i,...i->...", x, x)
    out = np.zeros(x.shape[:-1] + (N_BLADES,))
    out[..., 1:4] = x
    out[..., 4] = half - 0.5  # e4 coefficient: ½|x|² (from e∞) − ½ (from e0)
    out[..., 5] = half + 0.5
    return out


def down(X: object) -> np.ndarray:
    """Euclidean points ``(..., 3)`` of conformal points, dividing by ``−X · e∞``.

    Raises ValueError for a point at infinity (``X · e∞ = 0``).
    """
    X = as_multivector(X, "X")
    w = X[..., 5] - X[..., 4]  # −X · e∞
    if np.any(np.abs(w) <= 1e-300):
        raise ValueError("expected finite conformal points (X · e∞ ≠ 0), got a point at infinity")
    return X[..., 1:4] / w[..., None]
