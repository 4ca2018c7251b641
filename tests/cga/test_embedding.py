"""The conformal embedding (eq. 1 / 22) against clifford and against its own inverse."""

import numpy as np
import pytest
from clifford.g3c import down as clifford_down
from clifford.g3c import up as clifford_up
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose
from oracle import layout, value

import cga


def test_up_matches_clifford(rng):
    x = rng.normal(size=(100, 3))
    e1, e2, e3 = (layout.blades[k] for k in ("e1", "e2", "e3"))
    ref = np.array([value(clifford_up(p[0] * e1 + p[1] * e2 + p[2] * e3)) for p in x])
    assert_allclose(cga.up(x), ref, atol=1e-12)
    back = np.array([value(clifford_down(layout.MultiVector(value=X.copy())))[1:4] for X in ref])
    assert_allclose(cga.down(ref), back, atol=1e-12)


def test_points_are_null_and_normalised(rng):
    X = cga.up(rng.normal(size=(50, 3)))
    assert_allclose(cga.scalar_product(X, X), 0.0, atol=1e-12)
    assert_allclose(cga.scalar_product(X, cga.einf), -1.0, atol=1e-12)
    assert_allclose(cga.scalar_product(cga.e0, cga.einf), -1.0, atol=0)


def test_inner_product_of_points_is_half_squared_distance(rng):
    a, b = rng.normal(size=(2, 40, 3))
    d2 = np.sum((a - b) ** 2, axis=-1)
    assert_allclose(cga.scalar_product(cga.up(a), cga.up(b)), -0.5 * d2, atol=1e-12)


@given(arrays(np.float64, (3,), elements=st.floats(-1e4, 1e4, allow_nan=False)))
def test_up_down_round_trip(x):
    assert_allclose(cga.down(cga.up(x)), x, atol=1e-12 * (1 + np.abs(x).max() ** 2))


def test_down_accepts_any_weight(rng):
    x = rng.normal(size=(5, 3))
    assert_allclose(cga.down(-3.5 * cga.up(x)), x, atol=1e-12)


def test_down_refuses_points_at_infinity():
    with pytest.raises(ValueError, match="point at infinity"):
        cga.down(cga.einf)
