"""The paddings that keep rounding from dropping a pair or a triangle it should keep.

Every bound the broad phase and the distance queries prune with is grown a little
beyond its exact value, so that a pair at exactly the bound (a touching pair, a
triangle tied for nearest) is kept whatever the rounding of the arithmetic that led
to it. One place for them, so that the broad phase, the distance kernels and the
tables they read pad alike.
"""

__all__ = ["GROW", "PAD", "REACH_PAD", "SLAB_GROW"]

GROW = 1.0 + 1e-12
"""Relative padding of a radius or a distance (a square root and a few products)."""
PAD = 1e-15
"""Absolute padding, metres."""
SLAB_GROW = 1.0 + 1e-9
"""Relative padding of a slab's half-height, a disc and a pruning radius (sums of
three products each, and their maxima)."""
REACH_PAD = 1e-12
"""Absolute padding of a pruning radius, metres."""
