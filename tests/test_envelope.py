"""Envelope terms: the signed sector angle of the exterior phases against the 3D angle, and its gradients."""

from __future__ import annotations

import numpy as np
import pytest

from hexframe import envelope as env


def _sector(theta: float, rise: float) -> np.ndarray:
    """Centre at the origin, struts of lengths 1 and 2 at ``theta`` apart in the xy plane, both rising ``rise``
    out of it (radians)."""
    a = np.array([np.cos(rise), 0.0, np.sin(rise)])
    b = 2.0 * np.array([np.cos(rise) * np.cos(theta), np.cos(rise) * np.sin(theta), np.sin(rise)])
    return np.array([[0.0, 0.0, 0.0], a, b])


def test_signed_angle_is_continuous_through_180_degrees_where_the_3d_angle_folds():
    tri, axis = np.array([[0, 1, 2]]), np.array([[0.0, 0.0, 1.0]])
    sweep = np.radians(np.linspace(150.0, 210.0, 121))
    signed = np.array([env.signed_angle_terms(_sector(t, 0.2), tri, axis)[0][0] for t in sweep])
    raw = np.array([env.angle_terms(_sector(t, 0.2), tri)[0][0] for t in sweep])
    assert np.all(np.diff(signed) > 0)  # monotone through pi: no jump
    assert raw.max() < np.pi and np.argmax(raw) == 60  # the 3D angle turns back at the projection's 180 degrees
    np.testing.assert_allclose(signed[60], np.pi)


def _random_sectors(k: int, seed: int):
    """``k`` sectors of random points (x (3k, 3), triplets (k, 3)) and random unit axes (k, 3)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(3 * k, 3))
    axis = rng.normal(size=(k, 3))
    return x, np.arange(3 * k).reshape(k, 3), axis / np.linalg.norm(axis, axis=1, keepdims=True)


def test_signed_angle_is_never_closer_to_90_degrees_than_the_3d_angle():
    x, tri, axis = _random_sectors(100, 0)
    phi, _ = env.signed_angle_terms(x, tri, axis)
    theta, _ = env.angle_terms(x, tri)
    folded = np.where(phi > np.pi, 2.0 * np.pi - phi, phi)  # the same sector measured in [0, pi]
    assert np.all(np.abs(folded - np.pi / 2) >= np.abs(theta - np.pi / 2) - 1e-12)


def test_signed_angle_gradients_match_finite_differences():
    x, tri, axis = _random_sectors(10, 1)
    _, grad = env.signed_angle_terms(x, tri, axis)
    h = 1e-6
    for slot in range(3):
        for d in range(3):
            e = np.zeros_like(x)
            e[tri[:, slot], d] = h
            fd = (env.signed_angle_terms(x + e, tri, axis)[0] - env.signed_angle_terms(x - e, tri, axis)[0]) / (2 * h)
            np.testing.assert_allclose(grad[:, slot, d], fd, atol=1e-6)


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
