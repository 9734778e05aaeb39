"""Residual blocks of the rationalisation solver, with analytic sparse Jacobians.

Variables: per node ``(u, v, h)``, the node's foot point on the surface and its signed offset along the unit
normal there, so the node sits at ``x = S(u, v) + h N(u, v)``; then the K targets. Ordering of the full vector
``z``: ``[u_0, v_0, h_0, u_1, ..., h_{n-1}, t_0, ..., t_{K-1}]``. ``(u, v)`` is the node's foot point (the normal
through it passes through the node) and ``|h|`` its deviation, as long as ``|h|`` stays below the surface's
radius of curvature.

Blocks (each returns ``r (k,)`` and the Jacobian's triplets ``rows, cols, vals`` over the full vector; see
:func:`assemble`):

* closeness ``w_s h_i``;
* movement ``w (x_i - anchor_i)`` (:func:`movement`), how far each node has moved from given positions;
* length ``w_L (|x_b - x_a| - t_{c(s)})``;
* node angle ``w_a (theta - clip(theta, lo, hi))`` for the angle ``theta`` (radians) between each pair of struts
  at a 3-strut node, zero inside the envelope ``[lo, hi]`` (a hinge);
* corner turn ``w_a max(t_min - tau, 0)`` (optional, :func:`turn`) for every cell corner, ``tau`` the sine of
  its turn about the cell's normal: a hinge that keeps the cells convex.

:func:`length_split`, :func:`angle_split` and :func:`turn_split` give a block's residuals from the positions
alone and its Jacobian triplets later, from the positions' derivatives, for a solver that needs the Jacobian
only at the points it accepts (the LM stages: ``solve._stage_fun``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .envelope import components, cross, dot, norm
from .envelope import length_curvature as env_length_curvature
from .metrics import node_struts

__all__ = ["Terms", "positions", "closeness", "movement", "length", "length_split", "length_curvature", "angle",
           "angle_split", "angle_values", "angle_triples", "turn", "turn_split", "turn_values", "assemble"]


def positions(surface, uvh: np.ndarray, derivatives: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Node positions and their derivatives.

    Parameters
    ----------
    surface : NurbsSurface
    uvh : (n, 3) float, foot parameters and normal offset (surface units)
    derivatives : bool, False for the positions alone (dx is None): with every h = 0 the surface's points, else
        from its first derivatives (the normal). With every h = 0 the derivatives too need only the first
        derivatives (the normal's enter dx times h)

    Returns
    -------
    x : (n, 3) float, ``S + h N``
    dx : (n, 3, 3) float, ``dx[:, :, 0] = dx/du``, ``[..., 1] = dx/dv``, ``[..., 2] = dx/dh = N``
    """
    u, v, h = uvh[:, 0], uvh[:, 1], uvh[:, 2]
    on_surface = not np.any(h)
    if not derivatives and on_surface:  # S + 0 N: the points, one spline evaluation instead of three
        return surface.evaluate(u, v, clamp=True), None
    # component arrays rather than (n, 3) rows, np.cross, np.linalg.norm and np.einsum: the same operations bit
    # for bit (envelope.norm and envelope.dot sum as those did), in half the time on the thesis case
    if not derivatives or on_surface:  # the same operations as below, so the same bits as with derivatives
        s, su, sv = surface.first_derivatives(u, v, clamp=True)
        nrm, _ = _unit_normal(components(su), components(sv))
        x = np.column_stack([s[:, k] + h * nrm[k] for k in range(3)])
        return x, (np.stack([su, sv, np.column_stack(nrm)], axis=2) if derivatives else None)
    s, su, sv, suu, suv, svv = surface.derivatives(u, v, clamp=True)
    c_u, c_v, c_uu, c_uv, c_vv = (components(d) for d in (su, sv, suu, suv, svv))
    nrm, ln = _unit_normal(c_u, c_v)
    n_u = [a + b for a, b in zip(cross(c_uu, c_v), cross(c_u, c_uv), strict=True)]
    n_v = [a + b for a, b in zip(cross(c_uv, c_v), cross(c_u, c_vv), strict=True)]
    p_u, p_v = dot(nrm, n_u), dot(nrm, n_v)
    x = np.empty_like(s)
    dx = np.empty(s.shape + (3,))
    for k in range(3):
        x[:, k] = s[:, k] + h * nrm[k]
        dx[:, k, 0] = su[:, k] + h * ((n_u[k] - nrm[k] * p_u) / ln)
        dx[:, k, 1] = sv[:, k] + h * ((n_v[k] - nrm[k] * p_v) / ln)
        dx[:, k, 2] = nrm[k]
    return x, dx


def _unit_normal(c_u: list[np.ndarray], c_v: list[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """``Su x Sv / |Su x Sv|`` as component arrays, and ``|Su x Sv|`` (n,)."""
    nn = cross(c_u, c_v)
    ln = norm(nn)
    return [c / ln for c in nn], ln


def angle_triples(n: int, struts: np.ndarray) -> np.ndarray:
    """(a, 3) int64 rows ``(i, j, k)``: node ``i`` and the far ends of two of its struts, for 3-strut nodes."""
    inc = node_struts(n, struts, 3)
    degree = np.bincount(struts.ravel(), minlength=n)
    idx = np.flatnonzero(degree == 3)
    s = inc[idx]
    a, b = struts[s, 0], struts[s, 1]
    other = np.where(a == idx[:, None], b, a)
    rows = [np.column_stack([idx, other[:, i], other[:, j]]) for i, j in ((0, 1), (1, 2), (0, 2))]
    return np.vstack(rows).astype(np.int64) if idx.size else np.zeros((0, 3), dtype=np.int64)


@dataclass(frozen=True)
class Terms:
    """Everything fixed during a solve: topology, weights, envelope.

    struts : (m, 2) int64; triples : (a, 3) int64 from :func:`angle_triples`; k : number of targets;
    w_close, w_length, w_angle : weights; angle_lo, angle_hi : the envelope's min and max angle (radians);
    corners : (6c, 3) int64 (previous, corner, next) of every cell corner (``envelope.corner_triplets``) and
    axes : (6c, 3) float, the unit normal each corner turns about, for the corner-turn hinges of :func:`turn`
    (None: no such hinges); turn_min : the smallest corner-turn sine they allow.
    """

    n: int
    struts: np.ndarray
    triples: np.ndarray
    k: int
    w_close: float = 1.0
    w_length: float = 1.0
    w_angle: float = 1.0
    angle_lo: float = np.pi / 3
    angle_hi: float = np.radians(165.0)
    corners: np.ndarray | None = None
    axes: np.ndarray | None = None
    turn_min: float = 0.0


def _node_cols(nodes: np.ndarray) -> np.ndarray:
    """(k, 3) column indices of (u, v, h) of ``nodes`` (k,)."""
    return 3 * nodes[:, None] + np.arange(3)[None, :]


def closeness(t: Terms, uvh: np.ndarray) -> tuple[np.ndarray, ...]:
    """``w_s h`` for every node: (n,) and its Jacobian."""
    n = t.n
    r = t.w_close * uvh[:, 2]
    return r, np.arange(n), 3 * np.arange(n) + 2, np.full(n, t.w_close)


def movement(x: np.ndarray, dx: np.ndarray, anchor: np.ndarray, weight: float) -> tuple[np.ndarray, ...]:
    """``weight (x_i - anchor_i)`` for every node, its three coordinates in turn: (3n,) and its Jacobian over the
    nodes' (u, v, h). ``x``, ``anchor`` (n, 3); ``dx`` (n, 3, 3) from :func:`positions`."""
    n = x.shape[0]
    r = weight * (x - anchor).ravel()
    rows = np.repeat(np.arange(3 * n), 3)
    cols = np.repeat(_node_cols(np.arange(n)), 3, axis=0).ravel()
    return r, rows, cols, weight * dx.ravel()


def length(t: Terms, x: np.ndarray, dx: np.ndarray, targets: np.ndarray, assignment: np.ndarray
           ) -> tuple[np.ndarray, ...]:
    """``w_L (L_s - t_{c(s)})`` for every strut: (m,) and its Jacobian."""
    r, jacobian = length_split(t, x, targets, assignment)
    return (r, *jacobian(dx))


def length_split(t: Terms, x: np.ndarray, targets: np.ndarray, assignment: np.ndarray
                 ) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, ...]]]:
    """:func:`length`'s residuals (m,), and a function of ``dx`` (n, 3, 3) for its Jacobian triplets (what the
    residuals were computed from is kept, not recomputed)."""
    a, b = t.struts[:, 0], t.struts[:, 1]
    d = x[b] - x[a]
    ln = np.linalg.norm(d, axis=1)
    e = d / np.maximum(ln, 1e-300)[:, None]
    w = t.w_length

    def jacobian(dx: np.ndarray) -> tuple[np.ndarray, ...]:
        ga = -w * np.einsum("si,sij->sj", e, dx[a])  # (m, 3) d r / d(u, v, h)_a
        gb = w * np.einsum("si,sij->sj", e, dx[b])
        m = a.size
        rows = np.repeat(np.arange(m), 7)
        cols = np.column_stack([_node_cols(a), _node_cols(b), 3 * t.n + assignment])
        vals = np.column_stack([ga, gb, np.full(m, -w)])
        return rows, cols.ravel(), vals.ravel()

    return w * (ln - targets[assignment]), jacobian


def _angles(t: Terms, x: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every node angle theta (a,) with the unit struts, their lengths and cosines it was computed from."""
    i, j, k = t.triples[:, 0], t.triples[:, 1], t.triples[:, 2]
    # component arrays gathered from contiguous columns rather than (a, 3) rows: the same operations bit for bit
    # (envelope.norm and envelope.dot sum as np.linalg.norm and np.einsum did)
    cols = components(x)
    d1 = [xk[j] - xk[i] for xk in cols]
    d2 = [xk[k] - xk[i] for xk in cols]
    l1, l2 = np.maximum(norm(d1), 1e-300), np.maximum(norm(d2), 1e-300)
    u1, u2 = [dk / l1 for dk in d1], [dk / l2 for dk in d2]
    c = np.clip(dot(u1, u2), -1.0, 1.0)
    return np.arccos(c), np.column_stack(u1), np.column_stack(u2), l1, l2, c


def _angle_jacobian(t: Terms, dx: np.ndarray, act: np.ndarray, parts, weight: float) -> tuple[np.ndarray, ...]:
    """Jacobian triplets of ``weight * theta`` for the angles ``act`` (rows numbered as the angles)."""
    _, u1, u2, l1, l2, c = (p[act] for p in parts)
    i, j, k = t.triples[act, 0], t.triples[act, 1], t.triples[act, 2]
    # d theta / d c = -1 / sin(theta), bounded away from the straight and folded angles
    scale = -weight / np.maximum(np.sqrt(1.0 - c * c), 1e-3)
    g1 = (u2 - c[:, None] * u1) / l1[:, None] * scale[:, None]  # d r / d x_j
    g2 = (u1 - c[:, None] * u2) / l2[:, None] * scale[:, None]  # d r / d x_k
    gi = -(g1 + g2)
    vi = np.einsum("si,sij->sj", gi, dx[i])
    vj = np.einsum("si,sij->sj", g1, dx[j])
    vk = np.einsum("si,sij->sj", g2, dx[k])
    rows = np.repeat(act, 9)
    cols = np.column_stack([_node_cols(i), _node_cols(j), _node_cols(k)])
    vals = np.column_stack([vi, vj, vk])
    return rows, cols.ravel(), vals.ravel()


def length_curvature(t: Terms, x: np.ndarray, dx: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, ...]:
    """A positive semidefinite model of ``sum_s weight_s d2 L_s`` (weight >= 0, (m,)) over the full vector, as
    ``G^T G``: each strut length's Hessian through the positions' first derivatives only, ``J^T (I - e e^T) / L
    J`` (the Gauss-Newton part; the positions' own curvature left out), two rows of G per strut
    (:func:`hexframe.envelope.length_curvature`). G's triplets ``rows, cols, vals`` (the pattern does not depend
    on x or the weights)."""
    a, b = t.struts[:, 0], t.struts[:, 1]
    v = env_length_curvature(x, t.struts, weight)  # (m, 2 terms, 2 nodes, 3)
    vals = np.concatenate([np.einsum("mti,mij->mtj", v[:, :, 0], dx[a]),
                           np.einsum("mti,mij->mtj", v[:, :, 1], dx[b])], axis=2)  # (m, 2, 6)
    cols = np.concatenate([_node_cols(a), _node_cols(b)], axis=1)  # (m, 6)
    rows = np.repeat(np.arange(2 * a.size), 6)
    return rows, np.repeat(cols, 2, axis=0).ravel(), vals.ravel()


def angle(t: Terms, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, ...]:
    """Hinge on each node angle outside ``[lo, hi]``: (a,) and its Jacobian."""
    r, jacobian = angle_split(t, x)
    return (r, *jacobian(dx))


def angle_split(t: Terms, x: np.ndarray) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, ...]]]:
    """:func:`angle`'s residuals (a,), and a function of ``dx`` for its Jacobian triplets (see
    :func:`length_split`)."""
    parts = _angles(t, x)
    theta = parts[0]
    viol = theta - np.clip(theta, t.angle_lo, t.angle_hi)
    act = np.flatnonzero(viol != 0.0)  # Jacobian rows only where the hinge is active (elsewhere they are zero)
    return t.w_angle * viol, lambda dx: _angle_jacobian(t, dx, act, parts, t.w_angle)


def angle_values(t: Terms, x: np.ndarray, dx: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Every node angle (radians, (a,)) and its Jacobian (the envelope as constraints); ``dx=None``: the angles
    alone, as a 1-tuple."""
    parts = _angles(t, x)
    if dx is None:
        return (parts[0],)
    return (parts[0], *_angle_jacobian(t, dx, np.arange(parts[0].size), parts, 1.0))


def turn_values(t: Terms, x: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every cell corner's turn sine ``tau = ((x_c - x_p) x (x_n - x_c)) . n / (|x_c - x_p| |x_n - x_c|)`` (6c,),
    with the two sides and their lengths it was computed from. Cells are listed counter-clockwise about the
    surface normal, so a convex corner has tau > 0. tau > 0 at every corner holds each cell convex, simple and
    upright (as seen along its normal), which node angles alone do not: a reflex corner of 200 degrees has a
    node angle of 160. With node angles in [60, 165] degrees, |tau| of a planar cell's corner is at least
    sin 15 degrees, so a corner cannot turn reflex without first leaving the angle envelope."""
    p, c, n = t.corners[:, 0], t.corners[:, 1], t.corners[:, 2]
    # component arrays gathered from contiguous columns rather than (6c, 3) rows, np.cross, np.linalg.norm and
    # np.einsum: the same operations bit for bit (envelope.norm and envelope.dot sum as those did), in 0.25-0.3x
    # the time
    cols = components(x)
    a = [xk[c] - xk[p] for xk in cols]
    b = [xk[n] - xk[c] for xk in cols]
    # 1e-150: the product stays a positive double
    l1, l2 = np.maximum(norm(a), 1e-150), np.maximum(norm(b), 1e-150)
    cr, ax = cross(a, b), t.axes.T
    tau = dot(cr, ax) / (l1 * l2)
    return tau, np.column_stack(a), np.column_stack(b), l1, l2


def turn(t: Terms, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, ...]:
    """Hinge ``w_a max(turn_min - tau, 0)`` on every cell corner (:func:`turn_values`): (6c,) and its Jacobian
    (rows only where the hinge is active)."""
    r, jacobian = turn_split(t, x)
    return (r, *jacobian(dx))


def turn_split(t: Terms, x: np.ndarray) -> tuple[np.ndarray, Callable[[np.ndarray], tuple[np.ndarray, ...]]]:
    """:func:`turn`'s residuals (6c,), and a function of ``dx`` for its Jacobian triplets (see
    :func:`length_split`)."""
    tau, e1, e2, l1, l2 = turn_values(t, x)
    w = t.w_angle
    act = np.flatnonzero(tau < t.turn_min)

    def jacobian(dx: np.ndarray) -> tuple[np.ndarray, ...]:
        s1, s2, m1, m2, ta, ax = e1[act], e2[act], l1[act], l2[act], tau[act], t.axes[act]
        # d tau / d e1 and d e2, with e1 = x_c - x_p, e2 = x_n - x_c; the residual is -w tau
        a, b, q = list(s1.T), list(s2.T), list(ax.T)
        ll, t1, t2 = m1 * m2, ta / m1**2, ta / m2**2
        g1 = np.column_stack([-w * (ck / ll - t1 * ak) for ck, ak in zip(cross(b, q), a, strict=True)])
        g2 = np.column_stack([-w * (ck / ll - t2 * bk) for ck, bk in zip(cross(q, a), b, strict=True)])
        p, c, n = t.corners[act, 0], t.corners[act, 1], t.corners[act, 2]
        vals = np.column_stack([np.einsum("si,sij->sj", -g1, dx[p]), np.einsum("si,sij->sj", g1 - g2, dx[c]),
                                np.einsum("si,sij->sj", g2, dx[n])])
        cols = np.column_stack([_node_cols(p), _node_cols(c), _node_cols(n)])
        return np.repeat(act, 9), cols.ravel(), vals.ravel()

    return w * np.maximum(t.turn_min - tau, 0.0), jacobian


def assemble(blocks: list[tuple[np.ndarray, ...]], ncols: int, colmap: np.ndarray | None = None,
             layout: dict | None = None) -> tuple[np.ndarray, sp.csr_matrix]:
    """Stack blocks ``(r, rows, cols, vals)`` into ``r`` and a CSR Jacobian.

    ``colmap`` (ncols_full,) int64 maps full columns to the free variables' columns (-1: held, dropped);
    ``ncols`` is the number of columns after mapping. ``layout``: a dict the caller keeps between calls whose
    blocks keep their rows and columns (an interior point's): the CSR order of the entries is found on the first
    call and re-used while every block's rows and columns match it (checked), so later calls only gather the
    values (the same matrix; the lifted pass's constraint blocks at 1e5 nodes: 0.0115 s a call against 0.151).
    """
    if layout is not None and _same_layout(layout, blocks, ncols, colmap):
        vals = np.concatenate([b[3] for b in blocks])[layout["order"]]
        jac = sp.csr_matrix((vals, layout["indices"], layout["indptr"]), shape=layout["shape"])
        return np.concatenate([b[0] for b in blocks]), jac
    rs, rr, cc, vv = [], [], [], []
    off = 0
    for r, rows, cols, vals in blocks:
        rs.append(r)
        rr.append(rows + off)
        cc.append(cols)
        vv.append(vals)
        off += r.size
    rows, cols, vals = np.concatenate(rr), np.concatenate(cc), np.concatenate(vv)
    keep = None
    if colmap is not None:
        cols = colmap[cols]
        keep = cols >= 0
        rows, cols, vals = rows[keep], cols[keep], vals[keep]
    jac = sp.csr_matrix((vals, (rows, cols)), shape=(off, ncols))
    if layout is not None and jac.nnz == rows.size:  # no duplicates: the CSR values are the triplets, sorted
        order = np.lexsort((cols, rows))  # row by row, columns ascending: scipy's canonical CSR order
        if keep is not None:
            order = np.flatnonzero(keep)[order]  # positions in the unmapped triplets
        layout.clear()
        layout.update(order=order, indices=jac.indices.copy(), indptr=jac.indptr.copy(),
                      shape=jac.shape, ncols=ncols, colmap=colmap,
                      patterns=[(b[0].size, b[1].copy(), b[2].copy()) for b in blocks])
    return np.concatenate(rs), jac


def _same_layout(layout: dict, blocks, ncols: int, colmap) -> bool:
    """Whether ``blocks`` have the rows and columns (and the mapping) ``layout`` was found for."""
    if "patterns" not in layout or layout["ncols"] != ncols or layout["colmap"] is not colmap \
            or len(layout["patterns"]) != len(blocks):
        return False
    return all(size == b[0].size and np.array_equal(rows, b[1]) and np.array_equal(cols, b[2])
               for (size, rows, cols), b in zip(layout["patterns"], blocks, strict=True))
