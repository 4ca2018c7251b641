"""Triangles as CGA records (eqs. 22–26): three points, three edge lines and a plane."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cga._validate import as_array
from cga.embedding import einf, up
from cga.products import outer_product

__all__ = ["Triangle"]


@dataclass(frozen=True)
class Triangle:
    """A batch of triangles ABC in CGA form.

    Attributes
    ----------
    vertices : (..., 3, 3) float64
        Euclidean A, B, C.
    points : (..., 3, 32) float64
        Conformal A, B, C (eq. 22).
    edges : (..., 3, 32) float64
        Edge lines ``L_AB, L_BC, L_AC = A∧B∧e∞, B∧C∧e∞, A∧C∧e∞`` (eqs. 23–25).
    plane : (..., 32) float64
        ``P_ABC = A∧B∧C∧e∞`` (eq. 26); its normal is along ``(B − A) × (C − A)``.
    """

    vertices: np.ndarray
    points: np.ndarray
    edges: np.ndarray
    plane: np.ndarray

    @classmethod
    def from_vertices(cls, vertices: object) -> Triangle:
        """Build the records of ``(..., 3, 3)`` vertex arrays in one batch."""
        v = as_array(vertices, "vertices", (3, 3))
        X = up(v)
        A, B, C = X[..., 0, :], X[..., 1, :], X[..., 2, :]
        AB, BC, AC = outer_product(A, B), outer_product(B, C), outer_product(A, C)
        edges = outer_product(np.stack([AB, BC, AC], axis=-2), einf)
        plane = outer_product(outer_product(AB, C), einf)
        return cls(vertices=v, points=X, edges=edges, plane=plane)

    def __len__(self) -> int:
        return self.vertices.shape[0] if self.vertices.ndim > 2 else 1
