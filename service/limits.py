"""Bounds on what the engine accepts, one place for every layer that checks them.

The object checks (:mod:`service.objects.validation`), the hand readers
(:mod:`service.hand.layouts`) and the API's schemas (:mod:`api.schemas.common`) all
refuse a coordinate beyond :data:`MAX_COORDINATE`.
"""

__all__ = ["MAX_COORDINATE"]

MAX_COORDINATE = 1e6
"""Largest accepted absolute coordinate or size, metres. Hand-held objects measure
centimetres to metres; a coordinate beyond a thousand kilometres is a unit or export
error, and refusing it keeps every later square and cross product far from overflow."""
