"""Fixtures of the gesture tests: the built-in hands posed by the presets."""

import pytest

from service.hand.builtin import default_hand
from service.hand.kinematics import angles_to_poses, load_preset
from service.skinning import joint_motions, skin


@pytest.fixture(scope="session")
def right_hand():
    return default_hand("right")


@pytest.fixture(scope="session")
def left_hand():
    return default_hand("left")


def posed(model, preset: str, wrist=None):
    """``(skinned vertices, joint poses)`` of a model in a preset pose."""
    poses = angles_to_poses(model, load_preset(preset)["angles"], wrist)
    return skin(model, joint_motions(model, poses), "cga"), poses


@pytest.fixture(scope="session")
def pose_of(right_hand):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = posed(right_hand, name)
        return cache[name]

    return get


@pytest.fixture(scope="session")
def poser():
    """The :func:`posed` helper, for other models and wrist poses."""
    return posed
