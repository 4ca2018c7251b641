"""The One Euro filter: its closed forms on steps and ramps, rotations on the geodesic,
the palm decomposition that keeps the hand's shape, restarts and the start-up average."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from service.filtering import (
    HandFilterState,
    OneEuro,
    filter_hand,
    one_euro_rotations,
    one_euro_vectors,
    palm_pose,
    smoothing_factor,
)
from service.hand.builtin import default_hand
from service.hand.kinematics import angles_to_poses
from service.hand.transforms import invert_rigid
from service.scenarios import load_scenario
from service.thresholds import Thresholds

DT = 1.0 / 90.0
HAND = default_hand("right")
POSES = angles_to_poses(HAND, load_scenario("9b").hand["angles"])


def _alpha(cutoff: float, dt: float = DT) -> float:
    r = 2 * math.pi * cutoff * dt
    return r / (1 + r)


def test_the_smoothing_factor_is_that_of_a_first_order_low_pass():
    assert smoothing_factor(DT, 1.0) == pytest.approx(_alpha(1.0), abs=1e-15)
    # r / (1 + r) = Δt / (Δt + τ) with τ = 1 / (2π f)
    tau = 1 / (2 * math.pi * 3.0)
    assert smoothing_factor(0.02, 3.0) == pytest.approx(0.02 / (0.02 + tau), abs=1e-15)
    assert_allclose(smoothing_factor(DT, np.array([0.0, 1e9])), [0.0, 1.0], atol=1e-6)


def test_a_step_decays_as_the_closed_form():
    """β = 0: an exponential smoother, ``y_n = 1 − (1 − α)^n`` after a unit step."""
    params = OneEuro(min_cutoff_hz=2.0, beta=0.0, d_cutoff_hz=1.0)
    a = _alpha(2.0)
    y, v = np.zeros((1, 3)), np.zeros((1, 3))
    out = []
    for _ in range(40):
        y, v = one_euro_vectors(y, v, np.ones((1, 3)), DT, params)
        out.append(y[0, 0])
    n = np.arange(1, 41)
    assert_allclose(out, 1 - (1 - a) ** n, atol=1e-12)


def test_a_ramp_lags_as_the_closed_form():
    """β = 0 on ``x_n = v n Δt`` from rest: ``y_n = v Δt (n − (1 − α)/α (1 − (1 − α)^n))``,
    a steady lag of ``(1 − α)/α`` samples."""
    params = OneEuro(min_cutoff_hz=1.5, beta=0.0)
    a, speed = _alpha(1.5), 0.3
    y, v = np.zeros((1, 3)), np.zeros((1, 3))
    out = []
    for n in range(1, 301):
        y, v = one_euro_vectors(y, v, np.full((1, 3), speed * n * DT), DT, params)
        out.append(y[0, 2])
    n = np.arange(1, 301)
    expected = speed * DT * (n - (1 - a) / a * (1 - (1 - a) ** n))
    assert_allclose(out, expected, atol=1e-12)


@pytest.mark.parametrize("speed", [0.05, 0.3, 1.0])
def test_the_adaptive_cutoff_settles_where_the_closed_form_says(speed):
    """β > 0 on a ramp: at steady state the speed estimate is ``v/α`` (it is taken against
    the lagging output), so α solves ``α = k(f + βv/α) / (1 + k(f + βv/α))``,
    ``k = 2πΔt``, i.e. ``(1 + kf) α² + k(βv − f) α − kβv = 0``."""
    f, beta = 1.0, 20.0
    params = OneEuro(min_cutoff_hz=f, beta=beta, d_cutoff_hz=1.0)
    y, v = np.zeros((1, 3)), np.zeros((1, 3))
    for n in range(1, 90 * 20):
        x = np.array([[speed * n * DT, 0.0, 0.0]])
        y, v = one_euro_vectors(y, v, x, DT, params)
    k = 2 * math.pi * DT
    qa, qb, qc = 1 + k * f, k * (beta * speed - f), -k * beta * speed
    a = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    lag = (x[0, 0] - y[0, 0]) / (speed * DT)
    assert lag == pytest.approx((1 - a) / a, abs=1e-6)
    assert_allclose(v[0], [speed / a, 0.0, 0.0], atol=1e-6)


def _quat(axis, angle) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(axis, float) * angle).as_quat()


def test_a_rotation_about_one_axis_is_the_scalar_filter_on_its_angle():
    params = OneEuro(min_cutoff_hz=1.5, beta=0.0)
    a, rate = _alpha(1.5), math.radians(90.0)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q, w = np.array([[0.0, 0.0, 0.0, 1.0]]), np.zeros((1, 3))
    angles = []
    for n in range(1, 151):  # up to 150°: the rotation vector does not wrap
        q, w = one_euro_rotations(q, w, _quat(axis, rate * n * DT)[None], DT, params)
        rv = Rotation.from_quat(q[0]).as_rotvec()
        assert_allclose(np.cross(rv, axis), 0.0, atol=1e-12)  # about the same axis
        angles.append(rv @ axis)
    n = np.arange(1, 151)
    expected = rate * DT * (n - (1 - a) / a * (1 - (1 - a) ** n))
    assert_allclose(angles, expected, atol=1e-12)
    # with an adaptive cutoff too: the same as the vector filter on [θ, 0, 0]
    params = OneEuro(min_cutoff_hz=1.0, beta=5.0, beta_rotation=5.0)
    q, w = np.array([[0.0, 0.0, 0.0, 1.0]]), np.zeros((1, 3))
    y, v = np.zeros((1, 3)), np.zeros((1, 3))
    for n in range(1, 151):
        theta = rate * n * DT
        q, w = one_euro_rotations(q, w, _quat(axis, theta)[None], DT, params)
        y, v = one_euro_vectors(y, v, np.array([[theta, 0.0, 0.0]]), DT, params)
        assert Rotation.from_quat(q[0]).as_rotvec() @ axis == pytest.approx(y[0, 0], abs=1e-12)
        assert_allclose(w[0], v[0, 0] * axis, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    st.floats(0.0, 3.1),
    st.floats(0.0, 3.1),
    st.floats(0.1, 50.0),
)
def test_a_rotation_step_lies_on_the_geodesic_to_the_sample(a1, a2, t1, t2, cutoff):
    """Whatever the sign of the sample's quaternion, the output is a unit quaternion on
    the shorter arc from the previous output to the sample."""
    if np.linalg.norm(a1) < 1e-3 or np.linalg.norm(a2) < 1e-3:
        return
    prev = _quat(np.array(a1) / np.linalg.norm(a1), t1)[None]
    sample = _quat(np.array(a2) / np.linalg.norm(a2), t2)[None]
    params = OneEuro(min_cutoff_hz=cutoff, beta=0.0)
    for signed in (sample, -sample):
        out, _ = one_euro_rotations(prev, np.zeros((1, 3)), signed, DT, params)
        assert np.linalg.norm(out) == pytest.approx(1.0, abs=1e-12)
        r_prev, r_out, r_sample = (Rotation.from_quat(x[0]) for x in (prev, out, sample))
        whole = (r_prev.inv() * r_sample).magnitude()
        part = (r_prev.inv() * r_out).magnitude() + (r_out.inv() * r_sample).magnitude()
        assert part == pytest.approx(whole, abs=1e-9)
        assert (r_prev.inv() * r_out).magnitude() == pytest.approx(_alpha(cutoff) * whole, abs=1e-9)


def _rigid(angle_deg: float, axis, shift) -> np.ndarray:
    g = np.eye(4)
    g[:3, :3] = Rotation.from_rotvec(np.radians(angle_deg) * np.asarray(axis, float)).as_matrix()
    g[:3, 3] = shift
    return g


PARAMS = OneEuro.from_thresholds(Thresholds())


def test_a_hand_at_rest_is_left_as_it_is():
    state, out = None, None
    for i in range(20):
        out, state = filter_hand(state, POSES, i * 1e3 * DT, PARAMS, "right", restart_ms=400)
        assert_allclose(out, POSES, atol=1e-12)
    assert state.samples == 20


def test_a_rigid_motion_moves_the_whole_hand_rigidly():
    """A hand moving as one body: every joint lags by the same rigid transform (the
    palm's), so the hand keeps its shape; the wrist's lag is the ramp's closed form."""
    params = OneEuro(min_cutoff_hz=1.0, beta=0.0, beta_rotation=0.0)
    a, speed = _alpha(1.0), 0.2
    state = None
    for i in range(60):  # at rest first: past the start-up average
        _, state = filter_hand(state, POSES, i * 1e3 * DT, params, "right", restart_ms=400)
    for n in range(1, 121):
        g = _rigid(0.3 * n, [0, 1, 0], [speed * n * DT, 0.0, 0.0])
        moved = g @ POSES
        out, state = filter_hand(state, moved, (59 + n) * 1e3 * DT, params, "right",
                                 restart_ms=400)  # fmt: skip
        lag = out @ invert_rigid(moved)  # the same rigid transform for every joint
        assert_allclose(lag, np.broadcast_to(lag[0], lag.shape), atol=1e-12)
    # the palm's origin (the wrist) follows the translation ramp's closed form, to the
    # rotation's share (the turn is about the palm's own axes, its origin stays)
    palm = palm_pose(POSES, "right")
    expected = speed * DT * (n - (1 - a) / a * (1 - (1 - a) ** n))
    wrist = out[0, :3, 3] - POSES[0, :3, 3]
    rotation_shift = (lag[0, :3, :3] @ g[:3, :3] - g[:3, :3]) @ palm[:3, 3]
    assert wrist[0] - rotation_shift[0] == pytest.approx(expected, abs=1e-9)


def test_a_restart_after_a_gap_passes_the_sample_through():
    noisy = POSES.copy()
    noisy[:, :3, 3] += 0.002
    state = None
    for i in range(10):
        _, state = filter_hand(state, POSES, i * 10.0, PARAMS, "right", restart_ms=400)
    out, kept = filter_hand(state, noisy, 90.0 + 400.0, PARAMS, "right", restart_ms=400)
    assert kept.samples == 11 and not np.allclose(out, noisy, atol=1e-4)  # filtered
    out, fresh = filter_hand(state, noisy, 90.0 + 400.5, PARAMS, "right", restart_ms=400)
    assert fresh.samples == 1 and fresh.timestamp_ms == 490.5
    assert_allclose(out, noisy, atol=0)
    assert_allclose(fresh.velocity, 0.0, atol=0)


def test_the_first_samples_are_averaged():
    """After a start the n-th sample weighs at least 1/n: two samples give their mean
    (the plain filter would keep the first one at weight 1 − α)."""
    shifted = POSES.copy()
    shifted[:, :3, 3] += [0.002, 0.0, 0.0]
    _, state = filter_hand(None, POSES, 0.0, PARAMS, "right", restart_ms=400)
    out, state = filter_hand(state, shifted, 1e3 * DT, PARAMS, "right", restart_ms=400)
    assert_allclose(out[:, :3, 3], POSES[:, :3, 3] + [0.001, 0.0, 0.0], atol=1e-12)
    assert state.samples == 2


def test_the_state_is_not_modified_and_a_repeated_timestamp_is_not_frozen():
    _, state = filter_hand(None, POSES, 0.0, PARAMS, "right", restart_ms=400)
    copy = HandFilterState(**{k: np.copy(v) for k, v in vars(state).items()})
    moved = _rigid(0.0, [0, 1, 0], [0.01, 0, 0]) @ POSES
    out, _ = filter_hand(state, moved, 0.0, PARAMS, "right", restart_ms=400, fallback_dt_ms=10.0)
    for name, value in vars(copy).items():
        assert_allclose(getattr(state, name), value, atol=0)
    # filtered over the fallback interval: moved part of the way, as the closed form says
    assert 0.0 < out[0, 0, 3] - POSES[0, 0, 3] < 0.01
    again, _ = filter_hand(state, moved, 10.0, PARAMS, "right", restart_ms=400)
    assert_allclose(out, again, atol=1e-15)


def test_filtered_poses_are_rigid():
    rng = np.random.default_rng(3)
    state = None
    for i in range(50):
        noisy = POSES.copy()
        noisy[:, :3, :3] = (
            Rotation.from_rotvec(rng.normal(0, 0.03, (25, 3))).as_matrix() @ noisy[:, :3, :3]
        )
        out, state = filter_hand(state, noisy, i * 11.1, PARAMS, "right", restart_ms=400)
        r = out[:, :3, :3]
        assert_allclose(np.swapaxes(r, 1, 2) @ r, np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
        assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_the_palm_pose_is_the_palm_frame_or_the_wrist_when_degenerate():
    palm = palm_pose(POSES, "right")
    assert_allclose(palm[:3, 3], POSES[0, :3, 3], atol=0)
    moved = _rigid(30.0, [1, 0, 0], [0.1, 0.2, 0.3]) @ POSES
    assert_allclose(palm_pose(moved, "right"), moved[0] @ invert_rigid(POSES[0]) @ palm, atol=1e-12)
    flat = np.tile(np.eye(4), (25, 1, 1))  # every joint at one point: no palm plane
    flat[0, :3, 3] = [1.0, 2.0, 3.0]
    flat[1:, :3, 3] = [1.0, 2.0, 3.0]
    assert_allclose(palm_pose(flat, "right"), flat[0], atol=0)


def test_the_warm_up_compiles_the_filter_for_the_session_path():
    """A session's first frames find the filter's kernels compiled: filtering after
    ``service.warmup.warm_up`` adds no signature."""
    from service import filtering
    from service.hand.transforms import rotation_quaternions
    from service.warmup import warm_up

    warm_up()
    kernels = [rotation_quaternions, filtering._vectors_kernel,
               filtering._rotations_kernel, filtering._compose]  # fmt: skip
    before = [list(k.signatures) for k in kernels]
    assert all(before)
    noisy = POSES.copy()
    noisy[:, :3, 3] += 1e-3
    _, state = filter_hand(None, POSES, 0.0, PARAMS, "left", restart_ms=400)
    filter_hand(state, noisy, 11.1, PARAMS, "left", restart_ms=400)
    assert [list(k.signatures) for k in kernels] == before
