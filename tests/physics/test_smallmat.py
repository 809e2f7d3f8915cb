"""Small matrices in plain floats (offboard.physics.smallmat): correct products and inverses, in the stated order."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.physics.smallmat import inverse, mat_mul, mat_vec, rows

entries = st.floats(-10.0, 10.0, allow_nan=False)


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


@given(st.integers(1, 4).flatmap(lambda n: st.tuples(
    st.lists(st.lists(entries, min_size=n, max_size=n), min_size=n, max_size=n),
    st.lists(entries, min_size=n, max_size=n))))
def test_products_equal_numpys_to_rounding(case):
    a, v = case
    n = len(v)
    m = rows(a)
    got = np.array(mat_vec(m, v))
    scale = np.abs(np.array(a)) @ np.abs(np.array(v))  # each row's sum of |terms|: its rounding is relative to it
    assert np.all(np.abs(got - np.array(a) @ np.array(v)) <= 4 * n * 2.0**-52 * scale + 1e-300)
    A = np.array(a)
    assert np.all(np.abs(np.array(mat_mul(m, m)) - A @ A) <= 4 * n * 2.0**-52 * (np.abs(A) @ np.abs(A)) + 1e-300)


def test_a_row_is_summed_even_terms_then_odd_terms():
    # left to right, 1e16 + 1 rounds to 1e16 and the row gives 1.0; (p0 + p2) + (p1 + p3) gives 2.0
    assert mat_vec(((1.0, 1.0, 1.0, 1.0),), (1e16, 1.0, -1e16, 1.0)) == (2.0,)
    assert mat_vec(((1.0, 1.0, 1.0),), (1e16, 1.0, -1e16)) == (1.0,)  # (p0 + p2) + p1
    zero = mat_vec(((1.0, -1.0),), (-0.0, 0.0))[0]  # both products are -0.0
    assert _bits(zero) == _bits(0.0)


@given(st.integers(1, 4).flatmap(lambda n: st.lists(st.lists(entries, min_size=n, max_size=n), min_size=n,
                                                     max_size=n)))
def test_inverse_inverts_a_well_conditioned_matrix(a):
    m = np.array(a) + 25.0 * np.eye(len(a))  # diagonally dominant: well conditioned
    inv = np.array(inverse(m))
    assert np.allclose(inv @ m, np.eye(len(a)), rtol=0.0, atol=1e-13)
    assert np.allclose(inv, np.linalg.inv(m), rtol=1e-12, atol=1e-15)


def test_inverse_pivots_on_the_largest_entry():
    a = ((0.0, 2.0, 0.0), (4.0, 0.0, 1.0), (0.0, 0.0, 0.5))  # a zero on the diagonal: rows must swap
    assert np.allclose(np.array(inverse(a)) @ np.array(a), np.eye(3), rtol=0.0, atol=1e-15)


@given(st.tuples(*(st.floats(1e-6, 1e6),) * 4))
def test_a_diagonal_inverse_is_the_correctly_rounded_reciprocal(d):
    inv = inverse(np.diag(d))
    for i in range(4):
        for j in range(4):
            assert _bits(inv[i][j]) == _bits(1.0 / d[i] if i == j else 0.0)


@pytest.mark.parametrize("bad, match", [
    (((1.0, 2.0), (2.0, 4.0)), "singular"),
    (((1.0, 0.0), (0.0, 1e-14)), "singular"),
    (((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), "square"),
    (((1.0, math.nan), (0.0, 1.0)), "non-finite"),
    (((1.0, math.inf), (0.0, 1.0)), "non-finite"),
    ((), "rows of one"),
    (((1.0, 2.0), (1.0,)), "rows of one"),
])
def test_inverse_refuses_what_it_cannot_invert(bad, match):
    with pytest.raises(ValueError, match=match):
        inverse(bad)
