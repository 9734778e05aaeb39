"""The shared least-squares engine: every linear solver and the Schur elimination of dense tail variables
give the same Levenberg-Marquardt path on a small problem with a known minimiser."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hexframe.optim import LDL, Cholesky, LMSettings, check_jacobian, factorize, levenberg_marquardt
from hexframe.pardiso import Pardiso, available


def _chain(n: int = 40, seed: int = 0):
    """Points on a line pulled to spacing ``t`` (the last variable, shared by every residual) and towards
    targets: residuals x[i+1] - x[i] - t and 0.1 (x[i] - c[i]); sparse except the dense tail column t."""
    c = np.sort(np.random.default_rng(seed).uniform(0.0, 10.0, n))

    def fun(z):
        x, t = z[:-1], z[-1]
        r = np.concatenate([x[1:] - x[:-1] - t, 0.1 * (x - c)])
        i = np.arange(n - 1)
        rows = np.concatenate([i, i, i, n - 1 + np.arange(n)])
        cols = np.concatenate([i + 1, i, np.full(n - 1, n), np.arange(n)])
        vals = np.concatenate([np.ones(n - 1), -np.ones(n - 1), -np.ones(n - 1), np.full(n, 0.1)])
        return r, sp.csr_matrix((vals, (rows, cols)), shape=(2 * n - 1, n + 1))

    return fun, np.append(c + 0.3, 1.0)


def test_jacobian_of_the_test_problem():
    fun, z0 = _chain()
    assert check_jacobian(fun, z0) < 1e-8


@pytest.mark.parametrize("tail", [0, 1])
def test_linear_solvers_agree(tail):
    fun, z0 = _chain()
    out = {}
    for solver in ("ldl", "cholmod", "auto", "lu", "cg"):
        cfg = LMSettings(max_iter=50, solver=solver, dense_tail=tail, cg_rtol=1e-12, cg_maxiter=2000)
        out[solver] = levenberg_marquardt(fun, z0, settings=cfg)
    # the problem is linear least squares: the exact normal-equation solution is the minimiser
    r0, jac = fun(np.zeros_like(z0))
    exact = np.linalg.lstsq(jac.toarray(), -r0, rcond=None)[0]
    for solver, res in out.items():
        np.testing.assert_allclose(res.x, exact, atol=1e-6, err_msg=solver)
    np.testing.assert_allclose(out["ldl"].x, out["lu"].x, atol=1e-10)
    np.testing.assert_allclose(out["cholmod"].x, out["lu"].x, atol=1e-10)


def test_a_lazy_jacobian_gives_the_same_path_and_is_made_only_for_accepted_steps():
    """``fun`` may return the Jacobian as a function: the LM then makes it only for the trials it accepts, and
    follows the same path, bit for bit (from this start 4 of its 6 trials are refused)."""
    fun, z0 = _chain()
    made = []

    def lazy(z):
        r, jac = fun(z)
        return r, lambda: made.append(1) or jac

    trials = []
    cfg = LMSettings(max_iter=30, lam0=1e-12)
    eager = levenberg_marquardt(lambda z: trials.append(1) or fun(z), z0 * 3.0, settings=cfg)
    res = levenberg_marquardt(lazy, z0 * 3.0, settings=cfg)
    assert np.array_equal(res.x, eager.x) and res.history == eager.history
    assert len(made) == res.iterations + 1  # the start and each accepted step
    assert len(trials) > len(made)  # refused trials asked for residuals only


def test_bounds_hold():
    fun, z0 = _chain()
    lower = np.full(z0.size, -np.inf)
    lower[-1] = 2.0  # the spacing may not drop below 2 (the unconstrained minimiser has it near 0.25)
    res = levenberg_marquardt(fun, z0 + np.append(np.zeros(z0.size - 1), 1.5), lower=lower,
                              settings=LMSettings(max_iter=100))
    assert res.x[-1] == pytest.approx(2.0)



def _two_bars(span: float = 3.0):
    """A joint p (the 2 variables) between fixed ends (0, 0) and (span, 0), two bars of rest length 1:
    residuals |p - end| - 1. Past span 2 the bars cannot reach: the minimiser is the midpoint with both
    residuals span / 2 - 1 > 0, and there J^T J is singular across the line (a mechanism), where the true
    Hessian's curvature sum r_i d2 r_i is 2 (span / 2 - 1) / (span / 2); G holds it, two rows per bar."""
    ends = np.array([[0.0, 0.0], [span, 0.0]])

    def fun(p):
        d = p[None, :] - ends
        ln = np.linalg.norm(d, axis=1)
        return ln - 1.0, sp.csr_matrix(d / ln[:, None])

    def curvature(p):
        d = p[None, :] - ends
        ln = np.linalg.norm(d, axis=1)
        e = d / ln[:, None]
        normal = np.column_stack([-e[:, 1], e[:, 0]])  # d2 |d| = (I - e e^T) / |d| = n n^T / |d| in 2D
        return sp.csr_matrix(normal * np.sqrt(np.abs(ln - 1.0) / ln)[:, None])

    return fun, curvature


def test_a_curvature_model_takes_lm_across_a_mechanism():
    """Gauss-Newton alone drives the joint onto the line, where J^T J turns singular across it: the steps
    across grow, are refused, the damping climbs, and the joint stops short of the midpoint (x = 1.594 after
    100 iterations). With the bars' curvature the same LM reaches the midpoint in a handful."""
    fun, curvature = _two_bars()
    cfg = LMSettings(max_iter=100, ftol=0.0, xtol=1e-12, gtol=1e-10)
    start = np.array([1.2, 0.9])
    plain = levenberg_marquardt(fun, start, settings=cfg)
    curved = levenberg_marquardt(fun, start, settings=cfg, curvature=curvature)
    np.testing.assert_allclose(curved.x, [1.5, 0.0], atol=1e-9)
    assert curved.converged and curved.iterations <= 10 and curved.cost == pytest.approx(0.25)
    assert abs(plain.x[0] - 1.5) > 1e-2 and plain.cost > 0.25 + 1e-3


@pytest.mark.parametrize("solver, kind", [
    ("ldl", LDL), ("cholmod", Cholesky),
    pytest.param("pardiso", Pardiso, marks=pytest.mark.skipif(not available(), reason="MKL is not installed here")),
])
def test_reused_factorization_updates_for_the_same_pattern(solver, kind):
    """ReusedFactorization keeps one factor and re-does only its numbers while the pattern stays (the same
    object, updated in place), and analyses anew for another pattern."""
    from hexframe.optim import ReusedFactorization, _upper

    rng = np.random.default_rng(0)

    def spd(seed):
        a = sp.random(120, 120, 0.03, random_state=seed)
        return (a @ a.T + 3.0 * sp.identity(120)).tocsc()

    a, b = spd(1), spd(2)
    rhs = rng.normal(size=120)
    factors = ReusedFactorization(solver)
    first = factors(_upper(a))
    assert isinstance(first, kind)
    scaled = a.copy()
    scaled.data *= rng.uniform(0.5, 1.5, scaled.nnz)
    same = (scaled + scaled.T + 3.0 * sp.identity(120)).tocsc()  # a's pattern, other values (not a multiple)
    assert factors(_upper(same)) is first  # same pattern: updated in place
    other = factors(_upper(b))  # another pattern: a new analysis
    assert other is not first and isinstance(other, kind)
    np.testing.assert_allclose(same @ first.solve(rhs), rhs, atol=1e-12)
    np.testing.assert_allclose(b @ other.solve(np.column_stack([rhs, 2 * rhs])), np.column_stack([rhs, 2 * rhs]),
                               atol=1e-12)


def test_factorize_picks_cholmod_for_large_systems_and_rejects_unknown_solvers(monkeypatch):
    import hexframe.optim as optim

    a = (sp.random(60, 60, 0.05, random_state=3) @ sp.random(60, 60, 0.05, random_state=3).T
         + sp.identity(60)).tocsc()
    rhs = np.arange(60.0)
    assert isinstance(factorize(a), LDL)
    monkeypatch.setattr(optim, "CHOLMOD_FROM", 50)
    big = factorize(a)
    assert isinstance(big, Cholesky)
    np.testing.assert_allclose(a @ big.solve(rhs), rhs, atol=1e-10)
    with pytest.raises(ValueError, match="solver"):
        factorize(a, "magic")


@pytest.mark.parametrize("upper", [True, False])
def test_shifted_matrix_adds_the_diagonal_even_where_none_is_stored(upper):
    from hexframe.optim import ShiftedMatrix

    a = sp.random(30, 30, 0.1, random_state=3)
    a = (a @ a.T).tocsc()
    a = sp.csc_matrix(a.toarray() * (np.arange(30) % 4 != 0)[:, None] * (np.arange(30) % 4 != 0)[None, :])
    assert np.count_nonzero(a.diagonal()) < 30  # every fourth row and column empty: no diagonal entry there
    shifted = ShiftedMatrix(a, upper)
    for shift in (np.linspace(1.0, 2.0, 30), np.full(30, 1e-3)):
        want = a.toarray() + np.diag(shift)
        got = shifted.with_shift(shift).toarray()
        np.testing.assert_array_equal(got, np.triu(want) if upper else want)


def test_gram_matrix_matches_the_sparse_products():
    from hexframe.optim import GramMatrix

    rng = np.random.default_rng(4)
    j = sp.random(50, 40, 0.08, random_state=5, format="csr")
    a = sp.random(70, 40, 0.12, random_state=6, format="csr")
    keep = np.arange(40) != 7  # column 7 empty in both: its diagonal entry is stored all the same
    j, a = (j @ sp.diags(keep * 1.0)).tocsr(), (a @ sp.diags(keep * 1.0)).tocsr()
    j.eliminate_zeros()
    a.eliminate_zeros()
    gram = GramMatrix([j, a])
    for w in (rng.uniform(0.0, 3.0, 70), np.zeros(70)):
        blocks = GramMatrix.canonical([j, a])
        assert gram.matches(blocks)
        got = gram.matrix(gram.values(blocks, [None, w])).toarray()
        want = (j.T @ j + a.T @ sp.diags(w) @ a).toarray()
        np.testing.assert_allclose(got, np.triu(want), atol=1e-13)
        d_j, d_a = gram.diagonals(blocks, [None, w])
        np.testing.assert_allclose(d_j, (j.T @ j).diagonal(), atol=1e-13)
        np.testing.assert_allclose(d_a, (a.T @ sp.diags(w) @ a).diagonal(), atol=1e-13)
    assert gram.matrix(np.zeros(gram.rows.size)).diagonal().size == 40
    assert gram.diagonal_positions.size == 40 and np.all(gram.rows[gram.diagonal_positions] == np.arange(40))
    row, col = np.argwhere(a.toarray() == 0.0)[0]
    wider = (a + sp.csr_matrix(([1.0], ([row], [col])), shape=a.shape)).tocsr()  # one entry more
    assert not gram.matches(GramMatrix.canonical([j, wider]))


def test_gram_matrix_in_parts_sums_the_same(monkeypatch):
    """Above GRAM_SPLIT_FROM pairs the sum runs in GRAM_PARTS parts of GRAM_BLOCK-pair blocks on threads: the
    same matrix to round-off, and the same bits on every call (the parts are fixed)."""
    from hexframe import optim

    j = sp.random(400, 300, 0.05, random_state=7, format="csr")
    a = sp.random(500, 300, 0.04, random_state=8, format="csr")
    w = np.random.default_rng(9).uniform(0.0, 2.0, 500)
    blocks = optim.GramMatrix.canonical([j, a])
    whole = optim.GramMatrix([j, a]).values(blocks, [None, w])
    monkeypatch.setattr(optim, "GRAM_SPLIT_FROM", 1)
    for parts, block in ((2, 97), (3, 1000), (2, 2**22), (5, 10)):
        monkeypatch.setattr(optim, "GRAM_PARTS", parts)
        monkeypatch.setattr(optim, "GRAM_BLOCK", block)
        gram = optim.GramMatrix([j, a])
        split = gram.values(blocks, [None, w])
        np.testing.assert_allclose(split, whole, rtol=1e-13, atol=1e-13)
        np.testing.assert_array_equal(gram.values(blocks, [None, w]), split)
    want = (j.T @ j + a.T @ sp.diags(w) @ a).toarray()
    np.testing.assert_allclose(gram.matrix(split).toarray(), np.triu(want), atol=1e-12)


def _grid_with_hub(k: int) -> sp.csc_matrix:
    """A k x k grid Laplacian plus one variable coupled to every other (a shared length), SPD."""
    lap1 = sp.diags([-np.ones(k - 1), 2.0 * np.ones(k), -np.ones(k - 1)], [-1, 0, 1])
    lap = sp.kronsum(lap1, lap1).tocsc()
    n = k * k
    hub = sp.csc_matrix(np.full((1, n), 0.01))
    return sp.bmat([[lap + 0.1 * sp.identity(n), hub.T], [hub, sp.csc_matrix([[n * 1e-3 + 1.0]])]]).tocsc()


def test_nested_dissection_orders_a_separator_last_and_the_hub_after_it():
    from scipy.sparse.csgraph import connected_components

    from hexframe.optim import _upper, nested_dissection

    k = 30
    a = _grid_with_hub(k)
    p = nested_dissection(_upper(a))
    n = k * k
    assert np.array_equal(np.sort(p), np.arange(n + 1))  # a permutation
    assert p[-1] == n  # the dense row (coupled to every variable) comes last
    # nested dissection: the last ~k grid vertices are the top-level separator, whose removal splits the grid
    rest = np.setdiff1d(np.arange(n), p[-1 - 2 * k:-1])
    grid = a[:n, :n][rest][:, rest]
    assert connected_components(grid, directed=False)[0] >= 2
    # the natural order's last 2k vertices (two grid rows) do not split it
    natural = np.arange(n - 2 * k)
    assert connected_components(a[:n, :n][natural][:, natural], directed=False)[0] == 1


def test_reused_factorization_offers_large_cholmod_factors_a_nested_dissection(monkeypatch):
    import hexframe.optim as optim

    a = _grid_with_hub(20)
    rhs = np.linspace(-1.0, 1.0, a.shape[0])
    calls = []
    real = optim.nested_dissection
    monkeypatch.setattr(optim, "nested_dissection", lambda u: calls.append(u.shape) or real(u))
    monkeypatch.setattr(optim, "METIS_FROM", 100)
    up = optim._upper(a)
    amd = optim.ReusedFactorization("cholmod")(up)
    assert not calls  # the default ordering is CHOLMOD's own
    reused = optim.ReusedFactorization("cholmod", steady=True)
    first = reused(up)
    assert calls == [a.shape]
    np.testing.assert_allclose(a @ first.solve(rhs), rhs, atol=1e-10)
    np.testing.assert_allclose(first.solve(rhs), amd.solve(rhs), atol=1e-10)
    again = up.copy()
    again.data *= 2.0
    assert reused(again) is first and calls == [a.shape]  # same pattern: no new dissection
    np.testing.assert_allclose(2.0 * (a @ first.solve(rhs)), rhs, atol=1e-10)
