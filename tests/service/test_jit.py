"""service.jit: the kernels compile (or load) before the first frame."""

from __future__ import annotations

from service.gesture.visibility import _id_buffer
from service.jit import warm_up


def test_warm_up_compiles_the_frame_kernels():
    seconds = warm_up()
    assert seconds > 0.0
    assert _id_buffer.signatures  # compiled for the engine's argument types
    assert warm_up() < 1.0  # the second time nothing is left to compile
