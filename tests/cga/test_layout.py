"""The blade layout and the product table against clifford's g3c layout."""

import numpy as np
from numpy.testing import assert_allclose
from oracle import layout, mv, value

from cga.layout import (
    BLADE_MATRICES,
    BLADES,
    FROM_MATRIX,
    GP_INDEX,
    GP_SIGN,
    GRADES,
    TO_MATRIX,
    blade_index,
    product_tensor,
)


def test_blade_order_is_cliffords():
    assert [tuple(t) for t in layout.bladeTupList] == list(BLADES)
    assert GRADES.tolist() == [len(t) for t in layout.bladeTupList]


def test_every_basis_product_matches_clifford():
    eye = np.eye(32)
    for i in range(32):
        for j in range(32):
            expected = value(mv(eye[i]) * mv(eye[j]))
            k = int(np.flatnonzero(expected)[0])
            assert GP_INDEX[i, j] == k
            assert GP_SIGN[i, j] == expected[k]


def test_metric_signature():
    assert [GP_SIGN[k, k] for k in range(1, 6)] == [1, 1, 1, 1, -1]


def test_matrix_representation_reproduces_the_table():
    for i in range(32):
        for j in range(32):
            product = BLADE_MATRICES[i] @ BLADE_MATRICES[j]
            assert_allclose(product, GP_SIGN[i, j] * BLADE_MATRICES[GP_INDEX[i, j]], atol=1e-15)
    assert_allclose(TO_MATRIX @ FROM_MATRIX, np.eye(32), atol=1e-13)


def test_outer_table_is_the_grade_selection():
    outer = product_tensor("outer")
    eye = np.eye(32)
    for i in range(32):
        for j in range(32):
            expected = value(mv(eye[i]) ^ mv(eye[j]))
            assert_allclose(outer[i, j], expected, atol=0)


def test_blade_index_names():
    assert blade_index("1") == 0
    assert blade_index("e45") == 15
    assert blade_index("e12345") == 31
