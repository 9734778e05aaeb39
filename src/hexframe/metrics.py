"""Measures of a frame: strut lengths and their variations, deviation, node angles, planarity, cell areas,
cell validity.

Pure functions over arrays. Lengths are in the surface's units (mm by default), angles in degrees.
"""

from __future__ import annotations

import numpy as np

from .checks import angle_range, positive_number
from .frame import Frame

__all__ = [
    "strut_lengths",
    "lengths",
    "variations",
    "variation_groups",
    "distinct_lengths",
    "length_stats",
    "histogram",
    "deviation",
    "displacement",
    "node_struts",
    "node_angles",
    "planarity",
    "cell_areas",
    "cell_area",
    "cell_validity",
    "quality",
    "DEFAULT_ANGLES",
]

DEFAULT_ANGLES = (60.0, 165.0)  # the quality envelope's node-angle range, degrees


def lengths(nodes: np.ndarray, struts: np.ndarray) -> np.ndarray:
    """Euclidean strut lengths; nodes (n, 3), struts (m, 2) -> (m,)."""
    d = nodes[struts[:, 1]] - nodes[struts[:, 0]]
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def strut_lengths(frame: Frame) -> np.ndarray:
    """(m,) strut lengths of ``frame``, in its units."""
    return lengths(frame.nodes, frame.struts)


def variation_groups(values: np.ndarray, tol: float = 0.1) -> np.ndarray:
    """Start index (into the sorted values) of each group of the greedy cover; (K,) int.

    Greedy from the shortest: a group takes every value within ``tol`` of its first. This is the exact minimum
    number of groups each spanning at most ``tol`` (any cover must start a new group at the first value beyond
    each greedy group's reach).
    """
    t = positive_number(tol, "tol")
    s = np.sort(np.asarray(values, dtype=np.float64).ravel())
    starts = []
    i = 0
    while i < s.size:
        starts.append(i)
        i = int(np.searchsorted(s, s[i] + t, side="right"))
    return np.asarray(starts, dtype=np.int64)


def variations(values: np.ndarray, tol: float = 0.1) -> int:
    """Exact minimum number of groups into which ``values`` split with max - min <= ``tol`` in each."""
    return int(variation_groups(values, tol).size)


def distinct_lengths(values: np.ndarray, tol: float = 0.1) -> int:
    """Number of distinct values after rounding to multiples of ``tol`` (a cruder count than variations)."""
    t = positive_number(tol, "tol")
    return int(np.unique(np.round(np.asarray(values, dtype=np.float64) / t)).size)


def length_stats(values: np.ndarray, tol: float = 0.1) -> dict[str, float | int]:
    """count, mean, std, min, max, range, variations and distinct lengths (at ``tol``) of a set of lengths."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        return {"count": 0, "mean": 0.0, "std": 0.0, "min": 0.0, "max": 0.0, "range": 0.0,
                "variations": 0, "distinct": 0}
    return {
        "count": int(v.size),
        "mean": float(v.mean()),
        "std": float(v.std()),
        "min": float(v.min()),
        "max": float(v.max()),
        "range": float(np.ptp(v)),
        "variations": variations(v, tol),
        "distinct": distinct_lengths(v, tol),
    }


def histogram(values: np.ndarray, bins: int | np.ndarray = 50) -> tuple[np.ndarray, np.ndarray]:
    """Histogram data: counts (b,) and bin edges (b + 1,)."""
    return np.histogram(np.asarray(values, dtype=np.float64), bins=bins)


def deviation(nodes: np.ndarray, surface) -> np.ndarray:
    """(n,) distance of each node to its closest surface point, in surface units."""
    return surface.closest_point(nodes)[2]


def displacement(nodes: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """Movement from ``reference`` (n, 3): the seed's mean of |dx|, |dy|, |dz|, plus mean and max distance."""
    d = np.asarray(nodes, dtype=np.float64) - np.asarray(reference, dtype=np.float64)
    dist = np.linalg.norm(d, axis=1)
    return {
        "mean_abs_xyz": float(np.abs(d).mean()) if d.size else 0.0,
        "mean": float(dist.mean()) if dist.size else 0.0,
        "max": float(dist.max()) if dist.size else 0.0,
    }


def node_struts(n_nodes: int, struts: np.ndarray, max_degree: int = 3) -> np.ndarray:
    """Strut ids at each node in ascending order, (n, max_degree) int64, padded with -1.

    Nodes with more than ``max_degree`` struts keep the first ``max_degree``.
    """
    m = struts.shape[0]
    node = struts.ravel()  # half-edges: strut k appears at 2k and 2k + 1
    sid = np.repeat(np.arange(m, dtype=np.int64), 2)
    order = np.lexsort((sid, node))
    node, sid = node[order], sid[order]
    first = np.searchsorted(node, np.arange(n_nodes))
    rank = np.arange(node.size) - first[node]
    out = np.full((n_nodes, max_degree), -1, dtype=np.int64)
    keep = rank < max_degree
    out[node[keep], rank[keep]] = sid[keep]
    return out


def node_angles(nodes: np.ndarray, struts: np.ndarray) -> np.ndarray:
    """The three angles between pairs of struts at each 3-strut node, in degrees.

    Returns
    -------
    (n, 3) float
        Columns: angle between the node's struts (0, 1), (1, 2) and (0, 2) in the order of
        :func:`node_struts`; rows of nodes with fewer or more than 3 struts are NaN.
    """
    n = nodes.shape[0]
    inc = node_struts(n, struts, 3)
    degree = np.bincount(struts.ravel(), minlength=n)
    out = np.full((n, 3), np.nan)
    ok = (degree == 3)
    if not np.any(ok):
        return out
    idx = np.flatnonzero(ok)
    s = inc[idx]  # (k, 3) strut ids
    a, b = struts[s, 0], struts[s, 1]
    other = np.where(a == idx[:, None], b, a)
    d = nodes[other] - nodes[idx][:, None, :]
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    for col, (i, j) in enumerate(((0, 1), (1, 2), (0, 2))):
        c = np.clip(np.einsum("ij,ij->i", d[:, i], d[:, j]), -1.0, 1.0)
        out[idx, col] = np.degrees(np.arccos(c))
    return out


def planarity(nodes: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(c,) largest distance of a cell's six nodes from their least-squares plane, in surface units."""
    if cells.shape[0] == 0:
        return np.zeros(0)
    p = nodes[cells]  # (c, 6, 3)
    p = p - p.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(p, full_matrices=False)
    normal = vt[:, -1, :]
    return np.abs(np.einsum("cij,cj->ci", p, normal)).max(axis=1)


def cell_areas(nodes: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(c,) area of each cell's polygon, in surface units squared: the norm of its vector area
    ``1/2 sum p_i x p_(i+1)``, exact for a planar cell and never more than the area of a curved one's spanning
    surface. Their sum is how much of the surface a frame covers (a free boundary can shrink it)."""
    if cells.shape[0] == 0:
        return np.zeros(0)
    p = nodes[cells]  # (c, 6, 3)
    return 0.5 * np.linalg.norm(np.cross(p, np.roll(p, -1, axis=1)).sum(axis=1), axis=1)


def cell_area(frame: Frame) -> float:
    """The total of ``frame``'s :func:`cell_areas`, in its units squared."""
    return float(cell_areas(frame.nodes, frame.cells).sum())


def _segments_cross(p1, p2, q1, q2) -> np.ndarray:
    """Proper crossing of 2D segments p1p2 and q1q2, each (k, 2) -> (k,) bool."""

    def orient(a, b, c):
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def cell_validity(nodes: np.ndarray, cells: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverted and self-intersecting cells.

    Each cell is projected on the plane normal to ``normals`` (the surface normal at the cell, (c, 3)); it is
    *inverted* when its signed area about that normal is not positive (cells are listed counter-clockwise),
    *self-intersecting* when two of its non-adjacent sides cross.

    Returns
    -------
    inverted : (c,) bool, self_intersecting : (c,) bool
    """
    c = cells.shape[0]
    if c == 0:
        return np.zeros(0, bool), np.zeros(0, bool)
    nrm = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(nrm, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(nrm, e1)
    p = nodes[cells] - nodes[cells].mean(axis=1, keepdims=True)
    xy = np.stack([np.einsum("cij,cj->ci", p, e1), np.einsum("cij,cj->ci", p, e2)], axis=2)  # (c, 6, 2)
    nxt = np.roll(xy, -1, axis=1)
    area = 0.5 * np.sum(xy[..., 0] * nxt[..., 1] - nxt[..., 0] * xy[..., 1], axis=1)
    inverted = area <= 0
    crossing = np.zeros(c, dtype=bool)
    for i in range(6):
        for j in range(i + 2, 6):
            if i == 0 and j == 5:
                continue  # adjacent through the wrap-around
            crossing |= _segments_cross(xy[:, i], nxt[:, i], xy[:, j], nxt[:, j])
    return inverted, crossing


def quality(frame: Frame, surface, angles: tuple[float, float] = DEFAULT_ANGLES) -> dict:
    """The quality envelope of DESIGN.md: node angles in ``angles``, valid cells, nodes inside the domain.

    Returns a dict with ``angle_min``, ``angle_max`` (degrees, over 3-strut nodes), ``angle_violations`` (nodes
    with an angle outside the range), ``inverted_cells``, ``self_intersecting_cells``, ``outside_domain``
    (nodes whose uv leaves the domain) and ``ok``.
    """
    lo, hi = angle_range(angles)
    ang = node_angles(frame.nodes, frame.struts)
    finite = np.isfinite(ang)
    bad_angle = (finite & ((ang < lo) | (ang > hi))).any(axis=1)
    if frame.n_cells:
        cuv = frame.uv[frame.cells].mean(axis=1)
        normals = surface.normal(cuv[:, 0], cuv[:, 1], clamp=True)
        inverted, crossing = cell_validity(frame.nodes, frame.cells, normals)
    else:
        inverted = crossing = np.zeros(0, dtype=bool)
    (u0, u1), (v0, v1) = surface.domain
    eps = 1e-9 * max(1.0, abs(u1 - u0), abs(v1 - v0))
    uv = frame.uv
    outside = (uv[:, 0] < u0 - eps) | (uv[:, 0] > u1 + eps) | (uv[:, 1] < v0 - eps) | (uv[:, 1] > v1 + eps)
    out = {
        "angle_min": float(np.nanmin(ang)) if finite.any() else float("nan"),
        "angle_max": float(np.nanmax(ang)) if finite.any() else float("nan"),
        "angle_range": [lo, hi],
        "angle_violations": int(bad_angle.sum()),
        "inverted_cells": int(inverted.sum()),
        "self_intersecting_cells": int(crossing.sum()),
        "outside_domain": int(outside.sum()),
    }
    out["ok"] = not (out["angle_violations"] or out["inverted_cells"] or out["self_intersecting_cells"]
                     or out["outside_domain"])
    return out
