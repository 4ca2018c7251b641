"""Manipulated objects: validated, cleaned, preprocessed triangle meshes."""

from service.limits import MAX_COORDINATE
from service.objects.cleaning import CleaningReport
from service.objects.model import ObjectModel, transform_object_vertices
from service.objects.sources import (
    DEFAULT_FRICTION,
    DEFAULT_MAX_TRIANGLES,
    PRIMITIVE_TYPES,
    SUPPORTED_FILE_TYPES,
    from_file,
    from_mesh,
    from_primitive,
)

__all__ = [
    "DEFAULT_FRICTION",
    "DEFAULT_MAX_TRIANGLES",
    "MAX_COORDINATE",
    "PRIMITIVE_TYPES",
    "SUPPORTED_FILE_TYPES",
    "CleaningReport",
    "ObjectModel",
    "from_file",
    "from_mesh",
    "from_primitive",
    "transform_object_vertices",
]
