"""Gesture recognition (the paper's §3.2 and Table 1): grasp, pinch, hold or none.

The hand's thumb, index and middle segments are projected onto two orthogonal planes
of the hand frame; which of them are visible, matched against Table 1, names the
gesture. See :mod:`service.gesture.recognition` for the planes and the reading of the
table, :mod:`service.gesture.visibility` for the ID buffer and
:mod:`service.gesture.templates` for the table and the matching rule.
"""

from service.gesture.frame import (
    VIEWS,
    anatomical_coordinates,
    hand_frame,
    tilted_view,
    view_coordinates,
)
from service.gesture.recognition import (
    DEFAULT_MAX_MISMATCHES,
    DEFAULT_THRESHOLD,
    PLANES,
    GestureResult,
    recognize,
    segment_fractions,
)
from service.gesture.templates import GESTURES, TABLE_1, match, pattern_dict, template_array
from service.gesture.visibility import DEFAULT_RESOLUTION, LabelCoverage, rasterize_labels

__all__ = [
    "DEFAULT_MAX_MISMATCHES",
    "DEFAULT_RESOLUTION",
    "DEFAULT_THRESHOLD",
    "GESTURES",
    "PLANES",
    "TABLE_1",
    "VIEWS",
    "GestureResult",
    "LabelCoverage",
    "anatomical_coordinates",
    "hand_frame",
    "match",
    "pattern_dict",
    "rasterize_labels",
    "recognize",
    "segment_fractions",
    "template_array",
    "tilted_view",
    "view_coordinates",
]
