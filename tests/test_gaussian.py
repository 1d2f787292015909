"""Shared Gaussian helpers of the filters (``filters/gaussian.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from bearingsonly.filters.gaussian import safe_cholesky


def test_jitter_goes_only_to_the_matrix_that_needs_it():
    good = np.array([[4.0, 1.0], [1.0, 3.0]])
    # Rank 1, positive semi-definite: LAPACK's Cholesky fails on it.
    singular = np.array([[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(singular)
    batch = np.stack([good, singular, good])
    L = safe_cholesky(batch)
    # The healthy members keep the factor they have alone, bit for bit (the whole
    # batch used to get the jitter when one member failed).
    assert np.array_equal(L[0], np.linalg.cholesky(good))
    assert np.array_equal(L[2], np.linalg.cholesky(good))
    # The singular one is factored with the first jitter, 1e-12 of its largest variance
    # (1): L Lᵀ = singular + 1e-12 I, to the rounding of 1 + 1e-12 (~1e-16).
    np.testing.assert_allclose(L[1] @ L[1].T - singular, 1e-12 * np.eye(2), rtol=0,
                               atol=1e-15)


def test_not_positive_definite_and_not_finite_are_errors():
    with pytest.raises(ValueError, match="not positive definite"):
        safe_cholesky(np.array([[1.0, 0.0], [0.0, -1.0]]))
    with pytest.raises(ValueError, match="NaN or inf"):
        safe_cholesky(np.array([[np.nan, 0.0], [0.0, 1.0]]))


def test_a_batch_of_healthy_matrices_is_numpys_factor():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((5, 4, 4))
    P = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(4)
    assert np.array_equal(safe_cholesky(P), np.linalg.cholesky(P))
