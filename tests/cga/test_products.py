"""Products and involutions against clifford, on random full multivectors."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose
from oracle import mv, random_motor, random_multivectors, value

import cga
from cga.layout import GRADES

BINARY = {
    "geometric_product": lambda a, b: a * b,
    "outer_product": lambda a, b: a ^ b,
    "left_contraction": lambda a, b: a.lc(b),
    "inner_product": lambda a, b: a | b,
    "regressive_product": lambda a, b: a.vee(b),
    "meet": lambda a, b: a.vee(b),
}
UNARY = {
    "reverse": lambda a: ~a,
    "grade_involution": lambda a: a.gradeInvol(),
    "conjugate": lambda a: a.conjugate(),
    "dual": lambda a: a.dual(),
}


@pytest.mark.parametrize("name", sorted(BINARY))
@pytest.mark.parametrize("n", [1, 1000])
def test_binary_products_match_clifford(name, n, rng):
    a = random_multivectors(rng, n)
    b = random_multivectors(rng, n)
    ours = getattr(cga, name)(a, b)
    ref = np.array([value(BINARY[name](mv(x), mv(y))) for x, y in zip(a, b, strict=True)])
    assert_allclose(ours, ref, atol=1e-11, rtol=0)


@pytest.mark.parametrize("name", sorted(UNARY))
@pytest.mark.parametrize("n", [1, 1000])
def test_unary_operations_match_clifford(name, n, rng):
    a = random_multivectors(rng, n)
    ours = getattr(cga, name)(a)
    ref = np.array([value(UNARY[name](mv(x))) for x in a])
    assert_allclose(ours, ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize("n", [1, 1000])
def test_scalar_product_and_norm_match_clifford(n, rng):
    a = random_multivectors(rng, n)
    b = random_multivectors(rng, n)
    assert_allclose(
        cga.scalar_product(a, b),
        [value(mv(x) * mv(y))[0] for x, y in zip(a, b, strict=True)],
        atol=1e-11,
    )
    assert_allclose(cga.norm(a), [abs(mv(x)) for x in a], atol=1e-12)


def test_right_contraction_is_grade_r_minus_s(rng):
    for r in range(6):
        for s in range(6):
            a = cga.grade(random_multivectors(rng, 5), r)
            b = cga.grade(random_multivectors(rng, 5), s)
            expected = cga.grade(cga.geometric_product(a, b), r - s) if r >= s else 0 * a
            assert_allclose(cga.right_contraction(a, b), expected, atol=1e-12)


def test_inner_product_treats_scalars_as_zero(rng):
    a = random_multivectors(rng, 4)
    scalar = np.zeros(32)
    scalar[0] = 2.5
    assert_allclose(cga.inner_product(scalar, a), 0.0, atol=0)
    assert_allclose(cga.left_contraction(scalar, a), 2.5 * a, atol=1e-14)


def test_matrix_path_equals_the_product_table(rng):
    a = random_multivectors(rng, 300)
    b = random_multivectors(rng, 300)
    assert_allclose(
        cga.geometric_product(a, b), cga.product_table_product(a, b, "geometric"), atol=1e-12
    )


def test_dual_and_undual_are_inverse(rng):
    a = random_multivectors(rng, 50)
    assert_allclose(cga.undual(cga.dual(a)), a, atol=1e-14)
    assert_allclose(cga.geometric_product(cga.I5, cga.I5)[0], -1.0)


def test_inverse_of_versors_and_blades(rng):
    M = random_motor(rng, 20)
    one = np.zeros(32)
    one[0] = 1
    assert_allclose(
        cga.geometric_product(cga.inverse(M), M), np.broadcast_to(one, M.shape), atol=1e-12
    )
    blades = cga.outer_product(cga.up(rng.normal(size=(20, 3))), cga.einf + 0.3 * cga.E1)
    inv = cga.inverse(blades)
    ref = np.array([value(mv(x).inv()) for x in blades])
    assert_allclose(inv, ref, atol=1e-10)


def test_inverse_refuses_null_and_general_multivectors(rng):
    with pytest.raises(ValueError, match="null or zero"):
        cga.inverse(cga.up([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="versor or blade"):
        cga.inverse(random_multivectors(rng, 1)[0])


def test_normalize_gives_unit_norm(rng):
    M = 3.0 * random_motor(rng, 10)
    assert_allclose(cga.norm(cga.normalize(M)), 1.0, atol=1e-14)
    with pytest.raises(ValueError, match="nonzero norm"):
        cga.normalize(cga.up([1.0, 0.0, 0.0]))


def test_grade_selection(rng):
    a = random_multivectors(rng, 3)
    total = sum(cga.grade(a, k) for k in range(6))
    assert_allclose(total, a, atol=0)
    assert_allclose(cga.grade(a, (1, 3)), a * np.isin(GRADES, (1, 3)), atol=0)
    with pytest.raises(ValueError, match="between 0 and 5"):
        cga.grade(a, 6)


finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
multivector = arrays(np.float64, (32,), elements=finite)


@given(multivector, multivector, multivector)
def test_geometric_product_is_associative(a, b, c):
    left = cga.geometric_product(cga.geometric_product(a, b), c)
    right = cga.geometric_product(a, cga.geometric_product(b, c))
    scale = 1 + np.abs(a).max() * np.abs(b).max() * np.abs(c).max()
    assert_allclose(left, right, atol=1e-9 * scale * 32 * 32)


@given(multivector, multivector, multivector)
def test_geometric_product_distributes(a, b, c):
    left = cga.geometric_product(a, b + c)
    right = cga.geometric_product(a, b) + cga.geometric_product(a, c)
    scale = 1 + np.abs(a).max() * (np.abs(b).max() + np.abs(c).max())
    assert_allclose(left, right, atol=1e-12 * scale * 32)


@given(multivector, multivector)
def test_outer_product_is_the_grade_sum_part(a, b):
    ours = cga.outer_product(a, b)
    expected = sum(
        cga.grade(cga.geometric_product(cga.grade(a, r), cga.grade(b, s)), r + s)
        for r in range(6)
        for s in range(6 - r)
    )
    assert_allclose(ours, expected, atol=1e-9 * (1 + np.abs(a).max() * np.abs(b).max()))


def test_eq_35_pseudoscalar_erratum():
    """e1∧e2∧e3∧e0∧e∞ = −I5, but the geometric product e1e2e3e0e∞ is −e123 − I5."""
    e123 = cga.outer_product(cga.outer_product(cga.E1, cga.E2), cga.E3)
    wedge = cga.outer_product(cga.outer_product(e123, cga.e0), cga.einf)
    product = cga.geometric_product(cga.geometric_product(e123, cga.e0), cga.einf)
    assert_allclose(wedge, -cga.I5, atol=1e-15)
    assert_allclose(product, -cga.I5 - e123, atol=1e-15)
