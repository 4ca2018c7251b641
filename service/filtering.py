"""Per-session smoothing of tracked joint poses: the One Euro filter.

The One Euro filter (Casiez, Roussel, Vogel, "1€ filter: a simple speed-based low-pass
filter for noisy input in interactive systems", CHI 2012) is an exponential low-pass
whose cutoff rises with the signal's speed. For a sample ``x`` at ``Δt`` seconds after
the previous output ``x̂'``:

.. code-block:: text

    α(f) = r / (1 + r),  r = 2π f Δt          smoothing factor of cutoff f (Hz)
    ẋ  = (x − x̂') / Δt                         raw speed
    ẋ̂  = ẋ̂' + α(f_d) (ẋ − ẋ̂')                   speed, low-passed at d_cutoff f_d
    f  = f_min + β |ẋ̂|                          the adaptive cutoff
    x̂  = x̂' + α(f) (x − x̂')

A hand at rest is smoothed hard (cutoff ``f_min``: the jitter goes), a moving hand
lightly (``β`` trades jitter for lag). ``Δt`` is the real time between the frames'
timestamps, so dropped frames and uneven rates are handled as what they are.

Positions are filtered as 3-vectors (``|ẋ̂|`` the norm of the velocity). Rotations are
filtered on the rotation's logarithm: with ``d = log(q̂'⁻¹ q)`` (the rotation vector of
the step from the previous output to the sample, the shorter of ``±q``), the angular
velocity is ``d / Δt`` and the output ``q̂ = q̂' exp(α d)``, a geodesic step (a slerp)
of the fraction ``α`` toward the sample: no renormalisation, no hemisphere flip, and for
rotations about one axis exactly the scalar filter on the angle.

What is filtered
----------------
A hand is not 25 independent points. :func:`filter_hand` filters

* the **palm pose** ``P`` (:func:`palm_pose`: the wrist, its axes from the wrist and
  the finger metacarpals and MCP joints), as one rigid pose, and
* each joint's pose **relative to the palm**, ``L_j = P⁻¹ X_j`` (the articulation),

and returns ``X̂_j = P̂ L̂_j``. A rigid motion of the whole hand leaves ``L`` unchanged,
so it is lagged only as the palm is and the hand keeps its shape. Filtering the 25
world poses independently would not: during a turn the fingertips move faster than
the wrist, get a higher cutoff and lag less, and the hand bends around a held object
by millimetres.

Restarts: without a previous state, or more than ``restart_ms`` after it (a tracking
loss), the sample passes through unchanged and the speeds start at zero. The plain
filter then treats that first sample as exact and lets its noise decay with the time
constant of the cutoff (~10 frames at rest); here the smoothing factor of the n-th
sample after a start is at least ``1/n``, so the first samples are averaged (a running
mean) until the filter's own factor is larger. A sample at the timestamp of the
previous one is filtered over ``fallback_dt_ms`` (a client that repeats timestamps is
not frozen).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.errors import InvalidInput
from service.hand.joint_frames import palm_frame
from service.hand.joints import NUM_JOINTS, WRIST
from service.hand.transforms import invert_rigid, rotation_quaternions
from service.jit import kernel
from service.thresholds import Thresholds

__all__ = [
    "HandFilterState",
    "OneEuro",
    "filter_hand",
    "one_euro_rotations",
    "one_euro_vectors",
    "palm_pose",
    "smoothing_factor",
]


@dataclass(frozen=True)
class OneEuro:
    """The filter's parameters.

    Attributes
    ----------
    min_cutoff_hz : float
        Cutoff at rest, Hz (> 0).
    beta : float
        Cutoff added per m/s of speed, Hz·s/m (positions).
    beta_rotation : float
        Cutoff added per rad/s of angular speed, Hz·s/rad (orientations).
    d_cutoff_hz : float
        Cutoff of the speed estimate, Hz (> 0).
    """

    min_cutoff_hz: float = 1.0
    beta: float = 0.0
    beta_rotation: float = 0.0
    d_cutoff_hz: float = 1.0

    @classmethod
    def from_thresholds(cls, thresholds: Thresholds) -> OneEuro:
        return cls(
            min_cutoff_hz=thresholds.filter_min_cutoff_hz,
            beta=thresholds.filter_beta,
            beta_rotation=thresholds.filter_beta_rotation,
            d_cutoff_hz=thresholds.filter_d_cutoff_hz,
        )


def smoothing_factor(dt_s: float, cutoff_hz: np.ndarray | float) -> np.ndarray:
    """``α = r / (1 + r)``, ``r = 2π f Δt``: the exponential smoothing factor of a
    first-order low-pass of cutoff ``f`` sampled ``Δt`` apart (broadcast over ``f``)."""
    r = 2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64) * dt_s
    return r / (1.0 + r)


@kernel
def _alpha(dt: float, cutoff: float) -> float:
    r = 2.0 * math.pi * cutoff * dt
    return r / (1.0 + r)


@kernel
def _speed_and_alpha(delta, speed, out, i, dt, fmin, beta, fd, min_alpha):
    """Row ``i``: the new speed estimate (into ``out``) from the displacement ``delta``
    (3,), and the smoothing factor of the adaptive cutoff."""
    a_d = _alpha(dt, fd)
    s2 = 0.0
    for k in range(3):
        v = speed[i, k] + a_d * (delta[k] / dt - speed[i, k])
        out[i, k] = v
        s2 += v * v
    return max(_alpha(dt, fmin + beta * math.sqrt(s2)), min_alpha)


@kernel
def _vectors_kernel(previous, speed, sample, dt, fmin, beta, fd, min_alpha):
    n = previous.shape[0]
    out, speed_out, delta = np.empty((n, 3)), np.empty((n, 3)), np.empty(3)
    for i in range(n):
        for k in range(3):
            delta[k] = sample[i, k] - previous[i, k]
        a = _speed_and_alpha(delta, speed, speed_out, i, dt, fmin, beta, fd, min_alpha)
        for k in range(3):
            out[i, k] = previous[i, k] + a * delta[k]
    return out, speed_out


@kernel
def _hamilton(a0, a1, a2, a3, b0, b1, b2, b3):
    """The product ``a b`` of quaternions ``[x, y, z, w]``, as four numbers."""
    return (
        a3 * b0 + a0 * b3 + a1 * b2 - a2 * b1,
        a3 * b1 - a0 * b2 + a1 * b3 + a2 * b0,
        a3 * b2 + a0 * b1 - a1 * b0 + a2 * b3,
        a3 * b3 - a0 * b0 - a1 * b1 - a2 * b2,
    )


@kernel
def _rotations_kernel(previous, speed, sample, dt, fmin, beta, fd, min_alpha):
    n = previous.shape[0]
    out, speed_out, delta = np.empty((n, 4)), np.empty((n, 3)), np.empty(3)
    for i in range(n):
        p0, p1, p2, p3 = previous[i, 0], previous[i, 1], previous[i, 2], previous[i, 3]
        # the step from the previous output to the sample, the shorter of ±q
        r0, r1, r2, r3 = _hamilton(-p0, -p1, -p2, p3, sample[i, 0], sample[i, 1],
                                   sample[i, 2], sample[i, 3])  # fmt: skip
        if r3 < 0.0:
            r0, r1, r2, r3 = -r0, -r1, -r2, -r3
        sin_half = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        # log: axis × angle; angle / sin(θ/2) -> 2 as θ -> 0
        scale = 2.0 * math.atan2(sin_half, r3) / sin_half if sin_half > 1e-12 else 2.0
        delta[0], delta[1], delta[2] = scale * r0, scale * r1, scale * r2
        a = _speed_and_alpha(delta, speed, speed_out, i, dt, fmin, beta, fd, min_alpha)
        # exp of the step α δ, then previous · exp(α δ), renormalised (no drift)
        angle = a * math.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2)
        e = math.sin(0.5 * angle) / angle * a if angle > 1e-12 else 0.5 * a
        q0, q1, q2, q3 = _hamilton(p0, p1, p2, p3, e * delta[0], e * delta[1], e * delta[2],
                                   math.cos(0.5 * angle))  # fmt: skip
        norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q0 / norm, q1 / norm, q2 / norm, q3 / norm
    return out, speed_out


def one_euro_vectors(
    previous: np.ndarray,
    speed: np.ndarray,
    sample: np.ndarray,
    dt_s: float,
    params: OneEuro,
    min_alpha: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the filter on 3-vectors.

    Parameters
    ----------
    previous : (N, 3) float64
        The previous outputs.
    speed : (N, 3) float64
        The previous speed estimates (units per second).
    sample : (N, 3) float64
    dt_s : float
        Seconds since the previous sample (> 0).
    params : OneEuro
        ``beta`` is used.
    min_alpha : float
        A floor on the smoothing factor (the start-up average, see the module notes).

    Returns
    -------
    filtered : (N, 3) float64
    speed : (N, 3) float64
    """
    return _vectors_kernel(
        _rows(previous, 3), _rows(speed, 3), _rows(sample, 3), float(dt_s),
        params.min_cutoff_hz, params.beta, params.d_cutoff_hz, float(min_alpha),
    )  # fmt: skip


def one_euro_rotations(
    previous: np.ndarray,
    speed: np.ndarray,
    sample: np.ndarray,
    dt_s: float,
    params: OneEuro,
    min_alpha: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the filter on orientations, on the rotation's logarithm.

    Parameters
    ----------
    previous : (N, 4) float64
        The previous outputs, unit quaternions ``[x, y, z, w]``.
    speed : (N, 3) float64
        The previous angular velocity estimates (rad/s, in the previous output's frame).
    sample : (N, 4) float64
        Unit quaternions (either sign).
    dt_s : float
        Seconds since the previous sample (> 0).
    params : OneEuro
        ``beta_rotation`` is used.
    min_alpha : float
        A floor on the smoothing factor.

    Returns
    -------
    filtered : (N, 4) float64
        ``previous · exp(α log(previous⁻¹ sample))``.
    speed : (N, 3) float64
    """
    return _rotations_kernel(
        _rows(previous, 4), _rows(speed, 3), _rows(sample, 4), float(dt_s),
        params.min_cutoff_hz, params.beta_rotation, params.d_cutoff_hz, float(min_alpha),
    )  # fmt: skip


def _rows(x: np.ndarray, width: int) -> np.ndarray:
    """``x`` as a contiguous float64 ``(N, width)`` array (what the kernels take)."""
    out = np.ascontiguousarray(x, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != width:
        raise ValueError(f"expected an array of shape (N, {width}), got {out.shape}")
    return out


@kernel
def _compose(positions, orientations):
    """Joint poses ``(25, 4, 4)`` from the palm (row 0) and the joints relative to it
    (rows 1–25): positions ``(26, 3)``, unit quaternions ``(26, 4)``."""
    n = positions.shape[0]
    parts = np.zeros((n, 4, 4))
    for i in range(n):
        x, y, z, w = orientations[i, 0], orientations[i, 1], orientations[i, 2], orientations[i, 3]
        parts[i, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
        parts[i, 0, 1] = 2.0 * (x * y - z * w)
        parts[i, 0, 2] = 2.0 * (x * z + y * w)
        parts[i, 1, 0] = 2.0 * (x * y + z * w)
        parts[i, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
        parts[i, 1, 2] = 2.0 * (y * z - x * w)
        parts[i, 2, 0] = 2.0 * (x * z - y * w)
        parts[i, 2, 1] = 2.0 * (y * z + x * w)
        parts[i, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
        for k in range(3):
            parts[i, k, 3] = positions[i, k]
        parts[i, 3, 3] = 1.0
    out = np.zeros((n - 1, 4, 4))
    for j in range(1, n):
        for r in range(4):
            for c in range(4):
                acc = 0.0
                for k in range(4):
                    acc += parts[0, r, k] * parts[j, k, c]
                out[j - 1, r, c] = acc
    return out


def palm_pose(poses: np.ndarray, handedness: str) -> np.ndarray:
    """The hand's rigid base: the palm frame of the joint positions.

    :func:`service.hand.joint_frames.palm_frame` (origin the wrist, axes from the wrist
    and the finger metacarpals and MCP joints, which move together); the wrist joint's
    own pose when the palm spans no frame (joints within 1 mm of each other).

    Parameters
    ----------
    poses : (25, 4, 4) float64
    handedness : {"left", "right"}

    Returns
    -------
    (4, 4) float64
        Palm frame -> world.
    """
    try:
        return palm_frame(poses[:, :3, 3], handedness)
    except InvalidInput:
        return np.array(poses[WRIST], dtype=np.float64)


@dataclass(frozen=True)
class HandFilterState:
    """What the filter keeps between frames (small and picklable).

    Row 0 is the palm pose (world); rows 1–25 the joints relative to the palm.

    Attributes
    ----------
    timestamp_ms : float
        The last sample's time.
    positions : (26, 3) float64
    orientations : (26, 4) float64
        Unit quaternions ``[x, y, z, w]``.
    velocity : (26, 3) float64
        m/s.
    angular_velocity : (26, 3) float64
        rad/s.
    samples : int
        Samples since the (re)start; 1 means this one passed through unfiltered.
    """

    timestamp_ms: float
    positions: np.ndarray
    orientations: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    samples: int = 1


def _decompose(poses: np.ndarray, handedness: str) -> np.ndarray:
    """The palm pose and the joints relative to it, ``(26, 4, 4)``."""
    palm = palm_pose(poses, handedness)
    out = np.empty((NUM_JOINTS + 1, 4, 4))
    out[0] = palm
    out[1:] = invert_rigid(palm) @ poses
    return out


def filter_hand(
    state: HandFilterState | None,
    poses: np.ndarray,
    timestamp_ms: float,
    params: OneEuro,
    handedness: str,
    *,
    restart_ms: float,
    fallback_dt_ms: float = 1000.0 / 90.0,
) -> tuple[np.ndarray, HandFilterState]:
    """Filter one frame of joint poses; the state is not modified (a new one is returned).

    Parameters
    ----------
    state : HandFilterState or None
        The previous frame's state (None: start).
    poses : (25, 4, 4) float64
        This frame's joint poses (rigid), WebXR order.
    timestamp_ms : float
        Not before ``state.timestamp_ms``.
    params : OneEuro
    handedness : {"left", "right"}
    restart_ms : float
        A gap longer than this restarts the filter (the sample passes through).
    fallback_dt_ms : float
        The interval used when the timestamp repeats the previous one.

    Returns
    -------
    poses : (25, 4, 4) float64
        The filtered joint poses.
    state : HandFilterState
    """
    parts = _decompose(np.asarray(poses, dtype=np.float64), handedness)
    positions = np.ascontiguousarray(parts[:, :3, 3])
    orientations = rotation_quaternions(np.ascontiguousarray(parts[:, :3, :3]))
    if state is None or timestamp_ms - state.timestamp_ms > restart_ms:
        zero = np.zeros((NUM_JOINTS + 1, 3))
        fresh = HandFilterState(float(timestamp_ms), positions, orientations, zero, zero)
        return np.array(poses, dtype=np.float64), fresh
    dt_ms = timestamp_ms - state.timestamp_ms
    dt_s = 1e-3 * (dt_ms if dt_ms > 0 else fallback_dt_ms)
    warm = 1.0 / (state.samples + 1)  # the n-th sample weighs at least 1/n: a running mean
    positions, velocity = one_euro_vectors(
        state.positions, state.velocity, positions, dt_s, params, warm
    )
    orientations, angular = one_euro_rotations(
        state.orientations, state.angular_velocity, orientations, dt_s, params, warm
    )
    new = HandFilterState(
        float(timestamp_ms), positions, orientations, velocity, angular, state.samples + 1
    )
    return _compose(positions, orientations), new
