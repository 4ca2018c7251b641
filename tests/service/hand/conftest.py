"""Fixtures of the hand tests: the built-in hands and the WebXR generic hand asset."""

from pathlib import Path

import pytest

from service.hand.builtin import default_hand
from service.hand.gltf import load_gltf

ASSET = Path(__file__).resolve().parents[2] / "data" / "webxr-generic-hand" / "right.glb"


@pytest.fixture(scope="session")
def right_hand():
    return default_hand("right")


@pytest.fixture(scope="session")
def left_hand():
    return default_hand("left")


@pytest.fixture(scope="session")
def glb_bytes() -> bytes:
    return ASSET.read_bytes()


@pytest.fixture(scope="session")
def gltf_hand(glb_bytes):
    return load_gltf(glb_bytes, "right")
