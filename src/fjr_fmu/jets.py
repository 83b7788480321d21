"""Time derivatives of products and trigonometric functions ("jets").

A jet of order n is an array whose first axis holds a quantity and its first
n time derivatives: ``x[k] = d^k x / dt^k``. The inverse-dynamics map (eq 20)
needs D', D'', C', C'', J', J'' and W', W''; instead of differentiating each
formula by hand, the model writes each formula once in terms of these
operations and gets every derivative from the same code.
"""

from __future__ import annotations

from math import comb

import numpy as np


def leibniz(a: np.ndarray, b: np.ndarray, op=np.multiply) -> np.ndarray:
    """Jet of op(a, b) for a bilinear ``op`` (product, matmul):
    (ab)^(k) = sum_j C(k, j) a^(j) b^(k-j). Order: the lower of the two."""
    n = min(len(a), len(b))
    return np.stack([sum(comb(k, j) * op(a[j], b[k - j]) for j in range(k + 1))
                     for k in range(n)])


def sin_cos(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jets of sin(u) and cos(u) from the jet of u (any trailing shape).

    From s' = c u' and c' = -s u' by Leibniz:
    s^(k) = sum_{j<k} C(k-1, j) c^(j) u^(k-j), and likewise for c."""
    s = np.empty_like(u, dtype=float)
    c = np.empty_like(u, dtype=float)
    s[0], c[0] = np.sin(u[0]), np.cos(u[0])
    for k in range(1, len(u)):
        s[k] = sum(comb(k - 1, j) * c[j] * u[k - j] for j in range(k))
        c[k] = -sum(comb(k - 1, j) * s[j] * u[k - j] for j in range(k))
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
