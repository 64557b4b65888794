"""The elementwise small-matrix kernels the compiled programs use instead of LAPACK calls
(`cholesky`, `cholesky_solve`, `reciprocal_basis`), against NumPy's LAPACK-backed results."""

import jax
import numpy as np
import pytest

from gaitjax.dynamics.loads import reciprocal_basis
from gaitjax.kinematics.solve import cholesky, cholesky_solve


@pytest.mark.parametrize("condition", [1e1, 1e8])
def test_cholesky_and_its_solve_equal_lapack(condition):
    """A batch of 44 × 44 SPD matrices (the size of the whole body's Gram ``Nᵀ W N``) with
    eigenvalues spread over `condition`: ``L`` equals NumPy's factor to rounding times κ, is
    lower triangular, and the solve's residual is at rounding of ``‖A‖ ‖x‖``."""
    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.standard_normal((5, 44, 44)))[0]
    A = Q @ (np.geomspace(1.0, 1.0 / condition, 44)[:, None] * np.swapaxes(Q, 1, 2))
    A = 0.5 * (A + np.swapaxes(A, 1, 2))
    b = rng.standard_normal((5, 44))
    L = np.asarray(jax.jit(jax.vmap(cholesky))(A))
    x = np.asarray(jax.jit(jax.vmap(cholesky_solve))(L, b))
    assert np.all(np.triu(L, 1) == 0.0)
    np.testing.assert_allclose(L, np.linalg.cholesky(A), atol=1e-14 * np.sqrt(condition))
    residual = np.abs(np.einsum("bij,bj->bi", A, x) - b).max(axis=1)
    assert np.all(residual <= 1e-13 * np.linalg.norm(x, axis=1))
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-14 * condition, atol=0)


def test_reciprocal_basis_is_the_inverse_of_the_basis():
    """``eᵏ·e_l = δ_kl``: the rows of ``E⁻¹`` for ``E = [e₁ e₂ e₃]``, for oblique bases of any
    size and handedness (a body's non-orthonormal natural-coordinate basis)."""
    rng = np.random.default_rng(4)
    e = rng.standard_normal((50, 3, 3)) * rng.uniform(0.05, 2.0, (50, 1, 1))
    e[::2, 2] *= -1.0  # left-handed as well
    recip = np.asarray(jax.jit(reciprocal_basis)(e))
    np.testing.assert_allclose(recip, np.linalg.inv(np.swapaxes(e, 1, 2)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.einsum("bki,bli->bkl", recip, e), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
