"""Residual terms of the quality envelope and of strut lengths, with analytic derivatives.

Each function returns values and their gradients with respect to the node positions involved, as dense
per-row arrays ``(k, t, d)`` (row, node slot, coordinate) together with the node ids ``(k, t)``. The caller
chains 3D gradients to surface parameters with :func:`chain_to_uv` and assembles sparse Jacobians with a
:class:`JacobianPattern`. Lengths in surface units (mm), angles in radians.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .metrics import node_struts

__all__ = [
    "angle_triplets",
    "sector_orientation",
    "corner_triplets",
    "strut_terms",
    "angle_terms",
    "length_curvature",
    "turn_terms",
    "chain_to_uv",
    "JacobianPattern",
    "components",
    "cross",
    "dot",
    "norm",
]


def components(a: np.ndarray) -> list[np.ndarray]:
    """The three columns of ``a`` (n, 3), each contiguous: vectors as component arrays, on which the terms here
    compute (the same operations as on (n, 3) rows, in a fraction of the time)."""
    return [np.ascontiguousarray(a[:, k]) for k in range(3)]


def cross(a: list[np.ndarray], b: list[np.ndarray]) -> list[np.ndarray]:
    """``a x b`` for vectors given as component arrays, computed as np.cross computes it (the same bits)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def dot(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """``a . b`` (n,) for component arrays, summed (x + z) + y as np.einsum sums a row's three products (the same
    bits as ``np.einsum("ij,ij->i", ...)`` on the rows)."""
    return (a[0] * b[0] + a[2] * b[2]) + a[1] * b[1]


def norm(a: list[np.ndarray]) -> np.ndarray:
    """``|a|`` (n,) for component arrays, summed (x + y) + z as np.linalg.norm sums (the same bits as
    ``np.linalg.norm(rows, axis=1)``)."""
    return np.sqrt((a[0] * a[0] + a[1] * a[1]) + a[2] * a[2])


def angle_triplets(n_nodes: int, struts: np.ndarray) -> np.ndarray:
    """The node angles of every 3-strut node as (centre, end j, end k); (3 t, 3) int64.

    Rows follow :func:`hexframe.metrics.node_angles`: for each 3-strut node, its strut pairs (0, 1), (1, 2),
    (0, 2) in :func:`hexframe.metrics.node_struts` order.
    """
    inc = node_struts(n_nodes, struts, 3)
    degree = np.bincount(struts.ravel(), minlength=n_nodes)
    idx = np.flatnonzero(degree == 3)
    s = inc[idx]
    a, b = struts[s, 0], struts[s, 1]
    other = np.where(a == idx[:, None], b, a)  # (t, 3) neighbours
    pairs = ((0, 1), (1, 2), (0, 2))
    out = np.stack([np.column_stack([idx, other[:, i], other[:, j]]) for i, j in pairs], axis=1)
    return out.reshape(-1, 3).astype(np.int64)


def sector_orientation(x: np.ndarray, normals: np.ndarray, triplets: np.ndarray) -> np.ndarray:
    """Which way round each node angle of :func:`angle_triplets` runs: (k,) float, +1 or -1.

    For a triplet (i, j, k) with third neighbour l, +1 when turning counter-clockwise about ``normals[i]`` from
    j reaches k before l (the angle's sector, the one without l, runs counter-clockwise from j to k), else -1.
    A sector with ``o * ((x_j - x_i) x (x_k - x_i)) . n_i < 0`` is reflex (more than 180 degrees).
    """
    i, j, k = triplets[:, 0], triplets[:, 1], triplets[:, 2]
    pairs = triplets.reshape(-1, 3, 3)  # per node: (0, 1), (1, 2), (0, 2) of its three neighbours
    nb = np.stack([pairs[:, 0, 1], pairs[:, 0, 2], pairs[:, 1, 2]], axis=1)  # neighbours 0, 1, 2
    third = nb[:, [2, 0, 1]].reshape(-1)  # the neighbour outside each pair
    n = normals[i] / np.linalg.norm(normals[i], axis=1, keepdims=True)

    def polar(t):
        d = x[t] - x[i]
        d = d - np.einsum("ij,ij->i", d, n)[:, None] * n
        e1 = x[j] - x[i]
        e1 = e1 - np.einsum("ij,ij->i", e1, n)[:, None] * n
        e2 = np.cross(n, e1)
        return np.mod(np.arctan2(np.einsum("ij,ij->i", d, e2), np.einsum("ij,ij->i", d, e1)), 2 * np.pi)

    return np.where(polar(k) < polar(third), 1.0, -1.0)


def corner_triplets(cells: np.ndarray) -> np.ndarray:
    """Every corner of every cell as (previous, corner, next) node ids; (6 c, 3) int64."""
    prev = np.roll(cells, 1, axis=1)
    nxt = np.roll(cells, -1, axis=1)
    return np.stack([prev, cells, nxt], axis=2).reshape(-1, 3).astype(np.int64)


def strut_terms(x: np.ndarray, struts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strut lengths and their gradients.

    Parameters
    ----------
    x : (n, 3) float, node positions (mm)
    struts : (m, 2) int

    Returns
    -------
    length : (m,) float, mm
    grad : (m, 2, 3) float, d length / d x of node a and node b
    """
    d = x[struts[:, 1]] - x[struts[:, 0]]
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    e = d / np.maximum(length, 1e-300)[:, None]
    return length, np.stack([-e, e], axis=1)


def length_curvature(x: np.ndarray, struts: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``weight_s d2 L_s`` (weight >= 0, (m,)) as rank-one terms: ``sum_t v_t v_t^T`` with v (m, 2, 2, 3), term t
    (the two unit vectors e_1, e_2 normal to the strut), then node a and node b, then x, y, z.
    d2 L / d(a, b)^2 = [[P, -P], [-P, P]] with P = (I - e e^T) / L = (e_1 e_1^T + e_2 e_2^T) / L."""
    # component arrays rather than (m, 3) rows and np.cross: the same operations, bit for bit (the strut's length
    # as np.einsum summed it, e_1's norm as np.linalg.norm did), in 0.6x the time
    d = [c[struts[:, 1]] - c[struts[:, 0]] for c in components(x)]
    length = np.sqrt(dot(d, d))
    # a strut of (next to) no length, as a trial step may make one, has no direction and an unbounded Hessian:
    # its terms are left out (zero rows), which keeps the model finite and semidefinite
    void = length <= 1e-12 * max(float(length.max(initial=0.0)), 1.0)
    safe = np.where(void, 1.0, length)
    e = [np.where(void, float(k == 0), dk / safe) for k, dk in enumerate(d)]
    # e_1: e crossed with the axis it is least aligned with (never parallel), e_2 = e x e_1; e x (the axis k)
    # has components (0, e_z, -e_y), (-e_z, 0, e_x) or (e_y, -e_x, 0)
    axis = np.argmin(np.abs(np.stack(e, axis=1)), axis=1)
    zero = np.zeros_like(e[0])
    c = [np.choose(axis, [zero, -e[2], e[1]]), np.choose(axis, [e[2], zero, -e[0]]),
         np.choose(axis, [-e[1], e[0], zero])]
    size = norm(c)
    e1 = [ck / size for ck in c]
    e2 = cross(e, e1)
    scale = np.where(void, 0.0, np.sqrt(weight / safe))
    v = np.empty((struts.shape[0], 2, 2, 3))
    for k in range(3):
        v[:, 0, 1, k] = e1[k] * scale
        v[:, 1, 1, k] = e2[k] * scale
    v[:, :, 0] = -v[:, :, 1]
    return v


def angle_terms(x: np.ndarray, triplets: np.ndarray, gradients: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Angles at ``triplets[:, 0]`` between the struts to ``triplets[:, 1]`` and ``triplets[:, 2]``.

    Parameters
    ----------
    x : (n, 3) float, node positions
    triplets : (k, 3) int, (centre, j, k)
    gradients : bool, False for the angles alone (the same values; grad is None)

    Returns
    -------
    theta : (k,) float, radians in [0, pi]
    grad : (k, 3, 3) float, d theta / d x of the centre, j and k
    """
    # component arrays (x, y, z) rather than (k, 3) rows: the same operations in 0.4x the time (the dot
    # product summed in the order np.einsum summed it here, (x + z) + y, so the results are the same bit for bit)
    t0, t1, t2 = triplets[:, 0], triplets[:, 1], triplets[:, 2]
    cols = components(x)
    a = [xd[t1] - xd[t0] for xd in cols]
    b = [xd[t2] - xd[t0] for xd in cols]
    la = np.maximum(norm(a), 1e-150)
    lb = np.maximum(norm(b), 1e-150)
    ea = [ad / la for ad in a]
    eb = [bd / lb for bd in b]
    c = dot(ea, eb)
    s = norm(cross(ea, eb))  # accurate near 0 and pi, where sqrt(1 - c^2) is not
    theta = np.arctan2(s, c)
    if not gradients:
        return theta, None
    s = np.maximum(s, 1e-12)
    qa, qb = la * s, lb * s
    grad = np.empty((triplets.shape[0], 3, 3))
    for d in range(3):
        ga = -(eb[d] - c * ea[d]) / qa
        gb = -(ea[d] - c * eb[d]) / qb
        grad[:, 0, d], grad[:, 1, d], grad[:, 2, d] = -(ga + gb), ga, gb
    return theta, grad


def turn_terms(uv: np.ndarray, triplets: np.ndarray, gradients: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Sine of the turn at each cell corner in the parameter plane (positive: a left, convex turn).

    ``s = (e1 x e2) / (|e1| |e2|)`` with ``e1 = corner - previous`` and ``e2 = next - corner``; cells are listed
    counter-clockwise in (u, v), so a convex, non-inverted cell has every ``s > 0``.

    Parameters
    ----------
    uv : (n, 2) float
    triplets : (k, 3) int, (previous, corner, next)
    gradients : bool, False for the sines alone (the same values; grad is None)

    Returns
    -------
    s : (k,) float in [-1, 1]
    grad : (k, 3, 2) float, d s / d uv of previous, corner and next
    """
    # component arrays gathered from contiguous columns rather than (k, 2) rows: the same operations, bit for
    # bit, in 0.56x the time (and the values alone in 0.6x again at 1e5 nodes)
    u, v = np.ascontiguousarray(uv[:, 0]), np.ascontiguousarray(uv[:, 1])
    i0, i1, i2 = triplets[:, 0], triplets[:, 1], triplets[:, 2]
    e1u, e1v = u[i1] - u[i0], v[i1] - v[i0]
    e2u, e2v = u[i2] - u[i1], v[i2] - v[i1]
    n1 = np.maximum(e1u * e1u + e1v * e1v, 1e-300)  # coincident corners (a trial step) give s = 0
    n2 = np.maximum(e2u * e2u + e2v * e2v, 1e-300)
    den = np.sqrt(n1) * np.sqrt(n2)
    s = (e1u * e2v - e1v * e2u) / den
    if not gradients:
        return s, None
    a1, a2 = s / n1, s / n2
    g1u, g1v = e2v / den - a1 * e1u, -e2u / den - a1 * e1v  # d s / d e1
    g2u, g2v = -e1v / den - a2 * e2u, e1u / den - a2 * e2v  # d s / d e2
    grad = np.empty((triplets.shape[0], 3, 2))
    grad[:, 0, 0], grad[:, 0, 1] = -g1u, -g1v
    grad[:, 1, 0], grad[:, 1, 1] = g1u - g2u, g1v - g2v
    grad[:, 2, 0], grad[:, 2, 1] = g2u, g2v
    return s, grad


def turn_windings(uv: np.ndarray, triplets: np.ndarray) -> np.ndarray:
    """How many times each cell winds round in the parameter plane: the sum of its corners' signed turn angles
    over 2 pi, (c,) float (1 for a simple counter-clockwise cell). ``triplets`` (6 c, 3) from
    :func:`corner_triplets`. Every corner turn sine > 0 (:func:`turn_terms`) does not exclude a cell wound
    twice (six left turns summing to 720 degrees, a folded cell); this does.
    """
    e1 = uv[triplets[:, 1]] - uv[triplets[:, 0]]
    e2 = uv[triplets[:, 2]] - uv[triplets[:, 1]]
    turn = np.arctan2(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0], np.einsum("ij,ij->i", e1, e2))
    return turn.reshape(-1, 6).sum(axis=1) / (2.0 * np.pi)


def chain_to_uv(grad: np.ndarray, nodes: np.ndarray, su: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Turn gradients with respect to positions (k, t, 3) into gradients with respect to (u, v) (k, t, 2).

    ``su``, ``sv`` (n, 3) are the surface's first derivatives at every node; ``nodes`` (k, t) the node ids.
    """
    # component arrays rather than an einsum over gathered (k, t, 3) rows: 0.25x the time on the thesis case,
    # 0.7x at 1e5 nodes (where the gathers are bound by memory), and dot sums as the einsum did: the same bits
    out = np.empty(nodes.shape + (2,))
    g = [grad[..., 0], grad[..., 1], grad[..., 2]]
    for j, s in enumerate((su, sv)):
        out[..., j] = dot(g, [s[:, k][nodes] for k in range(3)])
    return out


class JacobianPattern:
    """A Jacobian whose sparsity never changes, analysed once: one row per gradient row of ``nodes`` (k, t),
    columns from ``column`` (n, 2) (held parameters, -1, left out) and, optionally, one entry per row in column
    ``extra_col`` (a variable every row depends on). Calling it with the gradients gives the CSR matrix with no
    COO round trip (3 assemblies took 5 ms of a relaxation iteration's 8 at 1e3 nodes that way)."""

    def __init__(self, nodes: np.ndarray, column: np.ndarray, n_cols: int, extra_col: int | None = None):
        k = nodes.shape[0]
        self._per, self._extra = nodes.shape[1], extra_col is not None  # t: nodes per row
        col = column[nodes].ravel()  # (k t 2,)
        row = np.repeat(np.arange(k), col.size // max(k, 1))
        pos = np.flatnonzero(col >= 0)
        row, col = row[pos], col[pos]
        if extra_col is not None:
            pos = np.concatenate([pos, 2 * nodes.size + np.arange(k)])
            row = np.concatenate([row, np.arange(k)])
            col = np.concatenate([col, np.full(k, extra_col)])
        order = np.lexsort((col, row))
        row, col = row[order], col[order]
        if np.any((np.diff(row) == 0) & (np.diff(col) == 0)):
            raise ValueError("JacobianPattern: a row has two entries in one column")
        self._take = pos[order]
        self._indices = col.astype(np.int32)
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=k))]).astype(np.int32)
        self.shape = (k, n_cols)

    def __call__(self, grad_uv: np.ndarray, extra: np.ndarray | None = None) -> sp.csr_matrix:
        """The Jacobian from ``grad_uv`` (k, t, 2) (and ``extra`` (k,), the ``extra_col`` entries)."""
        data = grad_uv.ravel() if extra is None else np.concatenate([grad_uv.ravel(), extra])
        return sp.csr_matrix((data[self._take], self._indices.copy(), self._indptr.copy()), shape=self.shape)

    def select(self, rows: np.ndarray, grad_uv: np.ndarray) -> sp.csr_matrix:
        """The Jacobian (k, n) with only ``rows`` (ascending, (a,) int) filled, from their gradients ``grad_uv``
        (a, t, 2); the other rows empty (hinges: rows only where violated). Patterns without ``extra_col``.
        The same rows as calling the pattern with every row's gradients."""
        if self._extra:
            raise ValueError("JacobianPattern.select: not for a pattern with an extra column")
        counts = np.diff(self._indptr)[rows]
        total = int(counts.sum())
        shift = np.repeat(self._indptr[rows] - (np.cumsum(counts) - counts), counts)
        at = shift + np.arange(total)  # the selected rows' entries in the pattern's arrays
        take = self._take[at] - np.repeat((rows - np.arange(rows.size)) * 2 * self._per, counts)
        indptr = np.zeros(self.shape[0] + 1, dtype=np.int32)
        indptr[rows + 1] = counts
        return sp.csr_matrix((grad_uv.ravel()[take], self._indices[at], np.cumsum(indptr, dtype=np.int32)),
                             shape=self.shape)
