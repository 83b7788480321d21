"""Time derivatives of products and trigonometric functions ("jets").

A jet of order n is an array whose first axis holds a quantity and its first
n time derivatives: ``x[k] = d^k x / dt^k``. The inverse-dynamics map (eq 20)
needs D', D'', C', C'', J', J'' and W', W''; instead of differentiating each
formula by hand, the model writes each formula once in terms of these
operations and gets every derivative from the same code.

Both operations are written for the small sizes here (order <= 4, 2x2):
one einsum per product, and the sin/cos recursion vectorised over the
derivative index (``bench/controller_sample.py`` measures the effect).
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np


@lru_cache(maxsize=None)
def _leibniz_weights(n: int) -> np.ndarray:
    """T[k, j, i] = C(k, j) where i = k - j: (ab)^(k) = sum T[k,j,i] a^(j) b^(i)."""
    T = np.zeros((n, n, n))
    for k in range(n):
        for j in range(k + 1):
            T[k, j, k - j] = comb(k, j)
    return T


def leibniz(a: np.ndarray, b: np.ndarray, op=np.multiply) -> np.ndarray:
    """Jet of op(a, b) for op = np.multiply (elementwise, broadcasting) or
    np.matmul (matrix jet times vector jet): (ab)^(k) = sum_j C(k, j)
    a^(j) b^(k-j). Order: the lower of the two."""
    n = min(len(a), len(b))
    T = _leibniz_weights(n)
    if op is np.multiply:
        return np.einsum("kji,j...,i...->k...", T, a[:n], b[:n])
    if op is np.matmul and a.ndim == 3 and b.ndim == 2:
        return np.einsum("kji,jab,ib->ka", T, a[:n], b[:n])
    return np.stack([sum(comb(k, j) * op(a[j], b[k - j]) for j in range(k + 1))
                     for k in range(n)])


@lru_cache(maxsize=None)
def _sin_cos_weights(n: int) -> list[np.ndarray]:
    return [np.array([comb(k - 1, j) for j in range(k)], dtype=float) for k in range(n)]


def sin_cos(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jets of sin(u) and cos(u) from the jet of u (any trailing shape).

    From s' = c u' and c' = -s u' by Leibniz:
    s^(k) = sum_{j<k} C(k-1, j) c^(j) u^(k-j), and likewise for c."""
    n = len(u)
    s = np.empty(u.shape, dtype=float)
    c = np.empty(u.shape, dtype=float)
    s[0], c[0] = np.sin(u[0]), np.cos(u[0])
    weights = _sin_cos_weights(n)
    for k in range(1, n):
        uk = u[k:0:-1]                       # u^(k-j) for j = 0 .. k-1
        s[k] = np.einsum("j,j...->...", weights[k], c[:k] * uk)
        c[k] = -np.einsum("j,j...->...", weights[k], s[:k] * uk)
    return s, c


def derivative(x: np.ndarray) -> np.ndarray:
    """The jet of x' (one order less)."""
    return x[1:]


def constant(value, order: int) -> np.ndarray:
    """The jet of a constant: value, then zeros."""
    value = np.asarray(value, dtype=float)
    jet = np.zeros((order + 1,) + value.shape)
    jet[0] = value
    return jet
