"""Collision detection between the hand and the objects.

Broad phase: layered bounding spheres (:mod:`service.collision.spheres`).
"""

from service.collision.spheres import (
    SphereLevel,
    SphereTree,
    SphereTreeRefitter,
    build_sphere_tree,
    candidate_triangle_pairs,
    overlapping_leaf_pairs,
    refit_sphere_tree,
    spheres_overlap,
)

__all__ = [
    "SphereLevel",
    "SphereTree",
    "SphereTreeRefitter",
    "build_sphere_tree",
    "candidate_triangle_pairs",
    "overlapping_leaf_pairs",
    "refit_sphere_tree",
    "spheres_overlap",
]
