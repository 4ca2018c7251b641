"""Every public function: batched results equal the per-element loop (0, 1, 3 leading
axes), and bad shapes or non-finite input raise ValueError saying what was expected."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracle import random_motor

import cga

SHAPES = [(), (4,), (2, 3, 2)]


def _mv(rng, shape):
    return rng.normal(size=shape + (32,))


def _pts(rng, shape):
    return rng.normal(size=shape + (3,))


def _motor(rng, shape):
    n = int(np.prod(shape, dtype=int))
    return random_motor(rng, max(n, 1))[:n].reshape(shape + (32,)) if n else np.zeros((0, 32))


def _bivector(rng, shape):
    return cga.log(_motor(rng, shape)) + 0.1 * cga.grade(_mv(rng, shape), 2)


# name -> (function, argument makers)
CASES = {
    "geometric_product": (cga.geometric_product, (_mv, _mv)),
    "outer_product": (cga.outer_product, (_mv, _mv)),
    "left_contraction": (cga.left_contraction, (_mv, _mv)),
    "inner_product": (cga.inner_product, (_mv, _mv)),
    "scalar_product": (cga.scalar_product, (_mv, _mv)),
    "meet": (cga.meet, (_mv, _mv)),
    "reverse": (cga.reverse, (_mv,)),
    "dual": (cga.dual, (_mv,)),
    "norm": (cga.norm, (_mv,)),
    "up": (cga.up, (_pts,)),
    "down": (lambda x: cga.down(cga.up(x)), (_pts,)),
    "line_through": (cga.line_through, (_pts, _pts)),
    "plane_through": (cga.plane_through, (_pts, _pts, _pts)),
    "sphere_through": (cga.sphere_through, (_pts, _pts, _pts, _pts)),
    "translator": (cga.translator, (_pts,)),
    "exp": (cga.exp, (_bivector,)),
    "log": (cga.log, (_motor,)),
    "apply_versor": (cga.apply_versor, (_motor, _mv)),
    "transform_points": (cga.transform_points, (_motor, _pts)),
    "motor_to_matrix4": (cga.motor_to_matrix4, (_motor,)),
    "motor_to_dual_quaternion": (cga.motor_to_dual_quaternion, (_motor,)),
    "rotor_to_matrix": (cga.rotor_to_matrix, (_motor,)),
    "line_direction_moment": (
        lambda a, b: cga.line_direction_moment(cga.line_through(a, b)),
        (_pts, _pts),
    ),
    "point_pair_points": (lambda a, b: cga.point_pair_points(cga.point_pair(a, b)), (_pts, _pts)),
    "line_sphere": (
        lambda a, b, c: cga.line_sphere(cga.line_through(a, b), cga.sphere(c, 1.0)).hit,
        (_pts, _pts, _pts),
    ),
    "segment_triangle": (
        lambda p, q, a, b, c: cga.segment_triangle(p, q, np.stack([a, b, c], -2)),
        (_pts, _pts, _pts, _pts, _pts),
    ),
}


def _as_tuple(x):
    return x if isinstance(x, tuple) else (x,)


@pytest.mark.parametrize("shape", SHAPES, ids=str)
@pytest.mark.parametrize("name", sorted(CASES))
def test_batch_equals_loop(name, shape, rng):
    fn, makers = CASES[name]
    args = [make(rng, shape) for make in makers]
    batched = _as_tuple(fn(*args))
    for index in np.ndindex(*shape):
        single = _as_tuple(fn(*[a[index] for a in args]))
        for b, s in zip(batched, single, strict=True):
            assert_allclose(np.asarray(b)[index], s, atol=1e-12)


@pytest.mark.parametrize("name", ["geometric_product", "outer_product", "meet", "exp", "log"])
def test_empty_batches(name, rng):
    fn, makers = CASES[name]
    out = _as_tuple(fn(*[make(rng, (0,)) for make in makers]))
    assert all(np.asarray(o).shape[0] == 0 for o in out)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: cga.geometric_product(np.zeros(31), np.zeros(32)),
            r"`a` to have shape \(\.\.\., 32\), got \(31,\)",
        ),
        (lambda: cga.reverse(np.zeros((3, 4))), r"shape \(\.\.\., 32\), got \(3, 4\)"),
        (lambda: cga.up(np.zeros((5, 2))), r"`points` to have shape \(\.\.\., 3\), got \(5, 2\)"),
        (lambda: cga.up([[np.nan, 0, 0]]), "finite"),
        (lambda: cga.outer_product(np.full(32, np.inf), np.zeros(32)), "`a` to be finite"),
        (lambda: cga.rotor([0, 0, 0], 1.0), "nonzero `axis`"),
        (lambda: cga.rotor([0, 0, 1], np.nan), "`angle` to be finite"),
        (lambda: cga.translator([1.0, 2.0]), r"`t` to have shape \(\.\.\., 3\)"),
        (lambda: cga.log(np.zeros(32)), "nonzero"),
        (lambda: cga.sphere_center_radius(np.zeros((2, 3))), "32"),
        (lambda: cga.transform_points(np.zeros(32), np.zeros((2, 3))), "nonzero rotor part"),
    ],
)
def test_bad_input_raises_a_clear_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_non_numeric_input_is_a_type_error():
    with pytest.raises(TypeError, match="array of numbers"):
        cga.up([["a", "b", "c"]])
