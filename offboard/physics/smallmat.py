"""Small dense matrices in plain Python floats, in a fixed order of operations (no BLAS, no LAPACK).

numpy's ``@``, ``np.dot`` and ``np.linalg`` hand even a 4 × 4 product to the BLAS library, whose kernel is chosen
per CPU (OpenBLAS: ``OPENBLAS_CORETYPE``); kernels sum in different orders and with or without fused
multiply-adds, so the same product differs in its last bits from one machine to another. The control cycle's
matrices are at most 4 × 4: here every sum runs left to right over tuples of floats, so a result depends only on
its inputs (IEEE 754 double arithmetic), whatever the CPU.

Matrices are tuples of rows. Nothing here knows a frame or a unit: the caller's names say them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["Matrix", "inverse", "mat_mul", "mat_vec", "rows"]

Matrix = tuple[tuple[float, ...], ...]


def rows(a: Sequence[Sequence[float]]) -> Matrix:
    """``a`` (nested sequences or a 2-d array) as a tuple of rows of Python floats.

    Raises
    ------
    ValueError
        If ``a`` is empty or its rows are not all of one length.
    """
    out = tuple(tuple(float(x) for x in r) for r in a)
    if not out or not out[0] or any(len(r) != len(out[0]) for r in out):
        raise ValueError(f"a matrix needs rows of one non-zero length, got {[len(r) for r in out]}")
    return out


def mat_vec(a: Matrix, v: Sequence[float]) -> tuple[float, ...]:
    """The product a v, each row's sum in one fixed order: two accumulators, one for the even-indexed products and
    one for the odd-indexed, each summed left to right, then added; a zero result is +0.0.

    For four terms this is ``(p0 + p2) + (p1 + p3)``, the order in which OpenBLAS's Haswell and SkylakeX ``dgemv``
    kernels (numpy's ``@`` of a 4 × 4 matrix and a vector) sum a row: the golden recordings were made with one of
    them, so the motor model's wrench keeps their bits. Measured: the same bits as numpy's ``@`` under both
    kernels on 80 000 random rows of 4 (and not under Sandybridge's, which sums left to right). For other lengths
    no kernel's order is claimed; the order is fixed all the same.
    """
    out = []
    for r in a:
        even = 0.0
        for j in range(0, len(r), 2):
            even += r[j] * v[j]
        odd = 0.0
        for j in range(1, len(r), 2):
            odd += r[j] * v[j]
        out.append(even + odd)
    return tuple(out)


def mat_mul(a: Matrix, b: Matrix) -> Matrix:
    """The product a b, each element summed as in :func:`mat_vec`."""
    cols = tuple(zip(*b, strict=True))
    return tuple(mat_vec(cols, r) for r in a)


def inverse(a: Sequence[Sequence[float]]) -> Matrix:
    """The inverse of a square matrix by Gauss–Jordan elimination with partial pivoting.

    The pivot of each column is the first row (from the diagonal down) of largest magnitude. Rows whose entry in
    the pivot column is exactly zero are left untouched, so a diagonal matrix gives exactly ``1 / a_ii`` (the
    correctly rounded reciprocal), as LAPACK does.

    Raises
    ------
    ValueError
        If ``a`` is not square or not finite, or a pivot is zero or below 1e-13 of the largest entry of ``a``
        (singular, or too close to it to invert in double precision).
    """
    m = [list(r) for r in rows(a)]
    n = len(m)
    if any(len(r) != n for r in m):
        raise ValueError(f"only a square matrix has an inverse, got {n} rows of {len(m[0])}")
    if not all(math.isfinite(x) for r in m for x in r):
        raise ValueError("cannot invert a matrix with a non-finite entry")
    scale = max(abs(x) for r in m for x in r)
    inv = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(m[i][k]))  # max() keeps the first of equals
        if not abs(m[p][k]) > 1e-13 * scale:
            raise ValueError(f"the matrix is singular (pivot {m[p][k]!r} in column {k}, largest entry {scale!r})")
        if p != k:
            m[k], m[p] = m[p], m[k]
            inv[k], inv[p] = inv[p], inv[k]
        piv = m[k][k]
        m[k] = [x / piv for x in m[k]]
        inv[k] = [x / piv for x in inv[k]]
        for i in range(n):
            f = m[i][k]
            if i == k or f == 0.0:
                continue
            m[i] = [x - f * y for x, y in zip(m[i], m[k], strict=True)]
            inv[i] = [x - f * y for x, y in zip(inv[i], inv[k], strict=True)]
    return tuple(tuple(r) for r in inv)
