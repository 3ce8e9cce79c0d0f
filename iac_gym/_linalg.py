"""Small dense linear algebra for the compiled hot path (no allocation, no LAPACK call overhead)."""

from .engine.cache import jit


@jit(inline="always")
def lu_factor(M, piv):
    """In-place LU factorisation with partial pivoting of the square matrix M; pivots into piv."""
    n = M.shape[0]
    for c in range(n):
        p = c
        for i in range(c + 1, n):
            if abs(M[i, c]) > abs(M[p, c]):
                p = i
        piv[c] = p
        if p != c:
            for j in range(n):
                tmp = M[c, j]
                M[c, j] = M[p, j]
                M[p, j] = tmp
        inv = 1.0 / M[c, c]
        for i in range(c + 1, n):
            M[i, c] *= inv
            f = M[i, c]
            for j in range(c + 1, n):
                M[i, j] -= f * M[c, j]


@jit(inline="always")
def lu_solve(LU, piv, x):
    """Solve in place with a factorisation from ``lu_factor``: x <- M^-1 x."""
    n = LU.shape[0]
    for c in range(n):
        p = piv[c]
        if p != c:
            tmp = x[c]
            x[c] = x[p]
            x[p] = tmp
    for i in range(n):
        s = x[i]
        for j in range(i):
            s -= LU[i, j] * x[j]
        x[i] = s
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * x[j]
        x[i] = s / LU[i, i]


@jit(inline="always")
def quadratic_form(M, x):
    """x^T M x with M (n, n); x may be longer than n (only its first n entries are read)."""
    n = M.shape[0]
    c = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += M[i, j] * x[j]
        c += x[i] * acc
    return c
