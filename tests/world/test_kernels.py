"""The floating-point kernels (`bbn.world.kernels`): what they compute, and the numpy internals they rely on."""

import numpy as np
import pytest

from bbn.world import kernels


def test_solve_gives_the_bits_of_numpy_linalg_solve():
    """`solve` calls the gufunc behind np.linalg.solve (a private numpy name): pin that it is the
    same routine, bit for bit, so a numpy that changes it is caught here."""
    rng = np.random.default_rng(0)
    M = np.eye(25) - 0.95 * rng.dirichlet(np.ones(25), size=(40, 25))
    b = rng.normal(size=(40, 25, 1))
    assert kernels._GUFUNC_SOLVE is not None, "numpy moved numpy.linalg._umath_linalg.solve"
    assert np.array_equal(kernels.solve(M, b), np.linalg.solve(M, b))


def test_solve_of_a_singular_system_raises():
    with pytest.raises(np.linalg.LinAlgError):
        kernels.solve(np.zeros((1, 3, 3)), np.ones((1, 3, 1)))


def test_matvec_is_the_matrix_product():
    rng = np.random.default_rng(1)
    P, V = rng.random((3, 10, 5)), rng.random((3, 5, 1))
    assert np.array_equal(kernels.matvec(P, V), P @ V)


def test_every_listed_kernel_exists():
    assert all(callable(getattr(kernels, name)) for name in kernels.KERNELS)
