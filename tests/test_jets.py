"""Jets (model/jets.py) against polynomials differentiated by numpy.polynomial:
the k-th derivative of a product of polynomial matrices, computed without
the Leibniz rule, at one instant."""

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from fjr_fmu.model.jets import constant, derivative, leibniz

T0 = 0.7
RNG = np.random.default_rng(20260603)


def _polynomials(shape, degree=5):
    """An array of random polynomials of the given shape."""
    polys = np.empty(shape, dtype=object)
    for index in np.ndindex(shape):
        polys[index] = Polynomial(RNG.uniform(-1, 1, degree + 1))
    return polys


def _jet(polys, order):
    """x[k] = d^k p / dt^k at T0, entry by entry."""
    return np.array([np.vectorize(lambda p: p.deriv(k)(T0), otypes=[float])(polys)
                     for k in range(order + 1)])


@pytest.mark.parametrize("shape_a, shape_b, op, product", [
    ((2, 2), (2, 2), np.matmul, lambda A, B: A @ B),          # matrix jet times matrix jet
    ((2,), (2,), np.matmul, lambda u, v: np.array(u @ v)),    # the jet of a dot product
    ((2, 2), (2,), np.matmul, lambda A, v: A @ v),            # matrix jet times vector jet
    ((2,), (2,), np.multiply, lambda u, v: u * v),            # elementwise
])
def test_the_jet_of_a_product_is_the_derivatives_of_the_product(shape_a, shape_b, op, product):
    # The polynomial product is formed first (object arrays of Polynomial),
    # then differentiated; coefficients and values are O(1), so rounding
    # alone separates the two: 1e-12.
    A, B = _polynomials(shape_a), _polynomials(shape_b)
    got = leibniz(_jet(A, 4), _jet(B, 6), op)          # order: the lower of the two
    np.testing.assert_allclose(got, _jet(product(A, B), 4), rtol=1e-12, atol=1e-12)


def test_the_jet_of_a_constant_is_its_value_then_zeros():
    M = np.array([[1.0, -2.0], [3.0, 0.5]])
    jet = constant(M, 3)
    assert jet.shape == (4, 2, 2)
    np.testing.assert_array_equal(jet[0], M)
    np.testing.assert_array_equal(jet[1:], 0.0)
    np.testing.assert_array_equal(constant(2, 0), [2.0])
    # a constant factor passes through every derivative: (M x)^(k) = M x^(k)
    x = _polynomials((2,))
    np.testing.assert_allclose(leibniz(constant(M, 4), _jet(x, 4), np.matmul),
                               _jet(x, 4) @ M.T, rtol=1e-12, atol=1e-12)


def test_the_jet_of_the_derivative_is_one_order_less():
    p = _polynomials((2,))
    np.testing.assert_allclose(derivative(_jet(p, 4)), _jet(np.vectorize(Polynomial.deriv)(p), 3),
                               rtol=1e-12, atol=1e-12)
