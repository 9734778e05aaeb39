"""Envelope terms: node-angle gradients, the strut lengths' curvature, the Jacobian pattern, and cell windings."""

from __future__ import annotations

import numpy as np
import pytest

from hexframe import envelope as env


def _random_sectors(k: int, seed: int):
    """``k`` sectors of random points: x (3k, 3), triplets (k, 3)."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(3 * k, 3)), np.arange(3 * k).reshape(k, 3)


def test_angle_gradients_match_finite_differences():
    x, tri = _random_sectors(10, 1)
    theta, grad = env.angle_terms(x, tri)
    assert np.all((theta > 0) & (theta < np.pi))
    h = 1e-6
    for slot in range(3):
        for d in range(3):
            e = np.zeros_like(x)
            e[tri[:, slot], d] = h
            fd = (env.angle_terms(x + e, tri)[0] - env.angle_terms(x - e, tri)[0]) / (2 * h)
            np.testing.assert_allclose(grad[:, slot, d], fd, atol=1e-6)


def _hessian_fd(grad_fn, x: np.ndarray, nodes: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of ``grad_fn(x)`` ((t, 3) gradient over ``nodes`` (t,)): (3t, 3t)."""
    t = nodes.size
    out = np.zeros((3 * t, 3 * t))
    for col in range(3 * t):
        e = np.zeros_like(x)
        e[nodes[col // 3], col % 3] = h
        out[:, col] = (grad_fn(x + e) - grad_fn(x - e)).ravel() / (2 * h)
    return 0.5 * (out + out.T)


def test_length_curvature_is_the_weighted_length_hessian():
    rng = np.random.default_rng(6)
    x = rng.normal(size=(8, 3))
    struts = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [1, 2]])
    w = rng.uniform(0.0, 2.0, 5)
    v = env.length_curvature(x, struts, w)
    assert v.shape == (5, 2, 2, 3)
    for i in range(5):
        hess = _hessian_fd(lambda z, i=i: env.strut_terms(z, struts[i:i + 1])[1][0], x, struts[i])
        rows = v[i].reshape(2, 6)
        np.testing.assert_allclose(rows.T @ rows, w[i] * hess, atol=1e-7)
    x[3] = x[2]  # strut 1 of no length (a trial step may make one): no direction, its terms left out
    with np.errstate(all="raise"):
        v = env.length_curvature(x, struts, w)
    assert np.all(v[1] == 0.0) and np.all(np.isfinite(v))


def _pattern_case(seed: int):
    """Random rows of three nodes, a column map with held parameters (-1) and gradients."""
    rng = np.random.default_rng(seed)
    n, k = 12, 20
    nodes = np.stack([rng.choice(n, 3, replace=False) for _ in range(k)])
    column = np.arange(2 * n).reshape(n, 2)
    column[rng.random((n, 2)) < 0.3] = -1
    keep = column >= 0
    column[keep] = np.arange(int(keep.sum()))
    return rng, nodes, column, int(keep.sum()) + 1, rng.normal(size=(k, 3, 2))


def _dense_jacobian(nodes, grad, column, n_cols):
    """The Jacobian entry by entry: row i, the column of node nodes[i, j]'s parameter p gets grad[i, j, p]."""
    out = np.zeros((nodes.shape[0], n_cols))
    for i, row in enumerate(nodes):
        for j, node in enumerate(row):
            for p in range(2):
                if column[node, p] >= 0:
                    out[i, column[node, p]] += grad[i, j, p]
    return out


def test_jacobian_pattern_equals_the_entry_by_entry_jacobian():
    """The fixed-pattern assembly gives the Jacobian entry by entry, with held parameters (column -1) left out
    and an extra column shared by every row."""
    rng, nodes, column, n_cols, grad = _pattern_case(3)
    extra = rng.normal(size=nodes.shape[0])
    fast = env.JacobianPattern(nodes, column, n_cols, extra_col=n_cols - 1)(grad, extra)
    slow = _dense_jacobian(nodes, grad, column, n_cols)
    slow[:, n_cols - 1] += extra
    np.testing.assert_array_equal(fast.toarray(), slow)
    assert fast.has_sorted_indices


def test_jacobian_pattern_selects_rows():
    """``select`` fills only the chosen rows, as the whole pattern would; none, all, and an extra column
    (refused)."""
    _, nodes, column, n_cols, grad = _pattern_case(4)
    pattern = env.JacobianPattern(nodes, column, n_cols)
    full = _dense_jacobian(nodes, grad, column, n_cols)
    for rows in (np.array([0, 3, 4, 11, 19]), np.arange(0), np.arange(nodes.shape[0])):
        got = pattern.select(rows, grad[rows])
        want = np.zeros_like(full)
        want[rows] = full[rows]
        np.testing.assert_array_equal(got.toarray(), want)
        assert got.has_sorted_indices and got.shape == full.shape
    with pytest.raises(ValueError, match="extra column"):
        env.JacobianPattern(nodes, column, n_cols, extra_col=n_cols - 1).select(np.array([1]), grad[[1]])


def test_turn_windings_tell_a_folded_cell_from_a_simple_one():
    """Six left turns do not make a simple cell: a hexagon wound twice round (a folded cell, as a free
    boundary's relaxation once produced) has every corner-turn sine > 0 and winding 2."""
    simple = np.radians(np.arange(6) * 60.0)
    folded = np.radians(np.array([0.0, 125.0, 240.0, 365.0, 480.0, 605.0]))  # 720 degrees in six left turns
    uv = np.concatenate([np.column_stack([np.cos(a), np.sin(a)]) for a in (simple, folded)])
    cells = np.array([np.arange(6), np.arange(6, 12)])
    corners = env.corner_triplets(cells)
    sines, _ = env.turn_terms(uv, corners, gradients=False)
    assert np.all(sines > 0.0)
    np.testing.assert_allclose(env.turn_windings(uv, corners), [1.0, 2.0], atol=1e-12)


def test_chain_to_uv_is_the_chain_rule_per_row():
    """(k, t, 3) position gradients times the surface's derivatives at each row's nodes: d/du = g . S_u, d/dv =
    g . S_v, as a plain per-row matrix product gives them."""
    rng = np.random.default_rng(3)
    su, sv = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    nodes = rng.integers(0, 7, size=(5, 3))
    grad = rng.normal(size=(5, 3, 3))
    out = env.chain_to_uv(grad, nodes, su, sv)
    assert out.shape == (5, 3, 2)
    frames = np.stack([su, sv], axis=2)  # (n, 3, 2): d x / d (u, v) per node
    expected = np.array([[grad[k, t] @ frames[nodes[k, t]] for t in range(3)] for k in range(5)])
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=1e-14)


def test_component_helpers_match_numpy():
    """cross, dot and norm on component arrays against numpy on rows: cross is the same elementwise operations
    (so the same bits everywhere); dot and norm sum in the order this machine's numpy sums (equal to round-off
    wherever numpy's own order differs)."""
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    ca, cb = env.components(a), env.components(b)
    assert np.array_equal(np.column_stack(env.cross(ca, cb)), np.cross(a, b))
    np.testing.assert_allclose(env.dot(ca, cb), np.einsum("ij,ij->i", a, b), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(env.norm(ca), np.linalg.norm(a, axis=1), rtol=1e-15, atol=0)
