"""MKL's PARDISO through ctypes: exact solves of symmetric positive definite systems, the same bits on every
factorisation, clear errors, and the size at which "cholesky" and "auto" pick it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hexframe import optim, pardiso

pytestmark = pytest.mark.skipif(not pardiso.available(), reason="MKL is not installed here")


def _spd(n: int, seed: int) -> sp.csc_matrix:
    a = sp.random(n, n, 8.0 / n, random_state=seed)
    return (a @ a.T + sp.identity(n)).tocsc()


@pytest.mark.parametrize("upper", [True, False])
def test_solves_match_a_dense_solve_for_one_and_several_right_hand_sides(upper):
    a = _spd(300, 1)
    rhs = np.random.default_rng(2).normal(size=(300, 3))
    factor = pardiso.Pardiso(sp.triu(a).tocsc() if upper else a, upper=upper)
    dense = np.linalg.solve(a.toarray(), rhs)
    np.testing.assert_allclose(factor.solve(rhs), dense, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(factor.solve(rhs[:, 0]), dense[:, 0], rtol=1e-10, atol=1e-12)
    assert factor.solve(rhs[:, 0]).shape == (300,)


def test_update_refactorises_other_values_and_repeats_bit_for_bit():
    a = _spd(400, 3)
    up = sp.triu(a).tocsc()
    rhs = np.linspace(-1.0, 1.0, 400)
    factor = pardiso.Pardiso(up, upper=True)
    first = factor.solve(rhs)
    scaled = up.copy()
    scaled.data *= np.random.default_rng(4).uniform(1.0, 2.0, scaled.nnz)
    scaled.setdiag(scaled.diagonal() + 10.0)
    assert factor.update(scaled) is factor
    full = scaled + sp.triu(scaled, 1).T
    np.testing.assert_allclose(full @ factor.solve(rhs), rhs, atol=1e-10)
    # the same matrix factorised again, by this object or a new one, gives the same bits (CNR mode)
    factor.update(up)
    assert np.array_equal(factor.solve(rhs), first)
    assert np.array_equal(pardiso.Pardiso(up, upper=True).solve(rhs), first)


def test_an_indefinite_matrix_or_a_missing_diagonal_is_refused():
    a = _spd(50, 5).tolil()
    a[7, 7] = -100.0
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        pardiso.Pardiso(a.tocsc())
    hole = sp.csc_matrix(np.array([[2.0, 1.0], [1.0, 0.0]]))
    hole.eliminate_zeros()
    with pytest.raises(ValueError, match="diagonal"):
        pardiso.Pardiso(hole)


def test_cholesky_and_auto_take_pardiso_from_its_sizes_on(monkeypatch):
    """PARDISO from PARDISO_FROM unknowns for a steady pattern (analysed once), from PARDISO_FRESH_FROM for one
    factorisation or patterns analysed anew; CHOLMOD below, and where MKL is missing."""
    a = _spd(120, 6)
    up = sp.triu(a).tocsc()
    monkeypatch.setattr(optim, "CHOLMOD_FROM", 100)
    monkeypatch.setattr(optim, "PARDISO_FROM", 100)
    assert isinstance(optim.factorize(a, "cholesky"), optim.Cholesky)  # fresh: below PARDISO_FRESH_FROM
    assert isinstance(optim.ReusedFactorization("auto")(up), optim.Cholesky)
    reused = optim.ReusedFactorization("auto", steady=True)
    first = reused(up)
    assert isinstance(first, pardiso.Pardiso)
    again = up.copy()
    again.data *= 3.0
    assert reused(again) is first  # same pattern: numbers only
    np.testing.assert_allclose(3.0 * (a @ first.solve(np.ones(120))), np.ones(120), atol=1e-10)
    monkeypatch.setattr(optim, "PARDISO_FRESH_FROM", 100)
    assert isinstance(optim.factorize(a, "cholesky"), pardiso.Pardiso)
    assert isinstance(optim.ReusedFactorization("auto")(up), pardiso.Pardiso)
    monkeypatch.setattr(pardiso, "available", lambda: False)  # no MKL: CHOLMOD, and a clear error if asked for
    assert isinstance(optim.factorize(a, "cholesky"), optim.Cholesky)
    assert isinstance(optim.ReusedFactorization("auto", steady=True)(up), optim.Cholesky)
    with pytest.raises(RuntimeError, match="MKL"):
        optim.factorize(a, "pardiso")
