import numpy as np
from numpy.testing import assert_allclose

from service.hand.fit import fit_scale
from service.hand.joints import FINGERS
from service.hand.kinematics import angles_to_poses
from service.hand.pose import JointPoses


def test_recovers_a_uniform_scale(right_hand):
    poses = right_hand.scaled(1.1).bind
    fit = fit_scale(right_hand, poses)
    assert_allclose(fit.scale, 1.1, atol=1e-12)
    assert_allclose([fit.finger_scales[f] for f in FINGERS], 1.1, atol=1e-12)
    assert_allclose(fit.residual_m, 0.0, atol=1e-12)
    assert fit.bones == 24


def test_scale_is_pose_independent_and_skips_missing(right_hand):
    wrist = np.eye(4)
    wrist[:3, 3] = [0.3, 1.2, -0.4]
    poses = angles_to_poses(right_hand.scaled(0.9), {"index": {"pip_flexion": 70}}, wrist)
    poses = poses.copy()
    poses[9] = np.nan  # index tip not tracked
    fit = fit_scale(right_hand, JointPoses(matrices=poses, radii=np.full(25, np.nan)))
    assert_allclose(fit.scale, 0.9, atol=1e-12)
    assert fit.bones == 23


def test_least_squares_with_noise(right_hand):
    rng = np.random.default_rng(11)
    poses = right_hand.scaled(1.05).bind.copy()
    poses[:, :3, 3] += rng.normal(scale=5e-4, size=(25, 3))
    fit = fit_scale(right_hand, poses)
    assert abs(fit.scale - 1.05) < 0.02
    assert 0 < fit.residual_m < 2e-3
