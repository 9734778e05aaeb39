"""Fabrication data: cut list, node schedule and node types.

Node types: two nodes are of the same type when their strut direction sets match up to a rigid rotation within an
angular tolerance. A 3-strut node's directions are fixed, up to rotation, by its three pairwise angles and its
chirality (the sign of the triple product of the directions taken in a canonical order). The canonical order sorts
the struts by the angle *opposite* each (the angle between the other two), so the feature is the sorted angle
triple. Chirality is 0 (either hand fits) when the directions are coplanar within the tolerance, or when two
angles agree within the tolerance (such a node is its own mirror image). 2-strut nodes are typed by their one
angle. Grouping is deterministic leader clustering: nodes sorted by (degree, chirality, angles); the first
ungrouped node leads a type that takes every ungrouped node of its degree and chirality whose angles are all within
the tolerance of the leader's. Types are numbered by decreasing count (ties: lower leader id first).
"""

from __future__ import annotations

import numpy as np

from . import metrics
from .errors import MissingDependencyError, SettingsError
from .frame import Frame

__all__ = ["class_labels", "cut_list", "node_schedule", "node_types", "connector_mesh"]


def class_labels(k: int) -> list[str]:
    """Class labels A, B, ..., Z, AA, AB, ... for ``k`` length classes (ascending target order)."""
    out = []
    for i in range(int(k)):
        s, j = "", i
        while True:
            s = chr(ord("A") + j % 26) + s
            j = j // 26 - 1
            if j < 0:
                break
        out.append(s)
    return out


def cut_list(targets: np.ndarray, assignment: np.ndarray, lengths: np.ndarray) -> list[dict]:
    """What to order: one row per length class.

    Parameters
    ----------
    targets : (K,) float, mm, ascending
    assignment : (m,) int
    lengths : (m,) float, mm, actual strut lengths

    Returns
    -------
    list of dict
        ``label``, ``target`` (mm), ``count``, ``total_length`` (mm, count x target), ``min_actual``,
        ``max_actual`` (mm; NaN for an empty class).
    """
    targets = np.asarray(targets, dtype=np.float64)
    k = targets.size
    counts = np.bincount(assignment, minlength=k)
    lo = np.full(k, np.inf)
    hi = np.full(k, -np.inf)
    np.minimum.at(lo, assignment, lengths)
    np.maximum.at(hi, assignment, lengths)
    lo[counts == 0] = np.nan
    hi[counts == 0] = np.nan
    return [
        {"label": lab, "target": float(t), "count": int(c), "total_length": float(c * t),
         "min_actual": float(a), "max_actual": float(b)}
        for lab, t, c, a, b in zip(class_labels(k), targets, counts, lo, hi, strict=True)
    ]


def node_schedule(frame: Frame) -> dict[str, np.ndarray]:
    """Per node: its strut ids, unit strut directions and pairwise angles.

    Returns
    -------
    dict
        ``struts`` (n, 3) int (-1 padded, :func:`hexframe.metrics.node_struts` order), ``directions`` (n, 3, 3)
        float unit vectors from the node along each strut (NaN padded), ``angles`` (n, 3) float degrees
        (:func:`hexframe.metrics.node_angles`: struts (0, 1), (1, 2), (0, 2); NaN unless 3 struts),
        ``degree`` (n,) int.
    """
    n = frame.n_nodes
    inc = metrics.node_struts(n, frame.struts, 3)
    has = inc >= 0
    s = np.where(has, inc, 0)
    a, b = frame.struts[s, 0], frame.struts[s, 1]
    me = np.arange(n)[:, None]
    other = np.where(a == me, b, a)
    d = frame.nodes[other] - frame.nodes[:, None, :]
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    d[~has] = np.nan
    return {"struts": inc, "directions": d, "angles": metrics.node_angles(frame.nodes, frame.struts),
            "degree": frame.degree()}


def _features(sched: dict[str, np.ndarray], tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) sorted angle features (NaN padded) and (n,) chirality in {-1, 0, 1}."""
    n = sched["degree"].size
    deg = sched["degree"]
    feat = np.full((n, 3), np.nan)
    chir = np.zeros(n, dtype=np.int64)
    three = deg == 3
    if np.any(three):
        ang = sched["angles"][three]  # (k, 3): pairs (0,1), (1,2), (0,2)
        opposite = ang[:, [1, 2, 0]]  # opposite strut 0 is (1,2), strut 1 is (0,2), strut 2 is (0,1)
        order = np.argsort(opposite, axis=1, kind="stable")
        f = np.take_along_axis(opposite, order, axis=1)
        d = np.take_along_axis(sched["directions"][three], order[:, :, None], axis=1)
        det = np.linalg.det(d)
        c = np.sign(det).astype(np.int64)
        mirror = (np.abs(det) < np.sin(np.radians(tol))) | (np.diff(f, axis=1) <= tol).any(axis=1)
        c[mirror] = 0
        feat[three] = f
        chir[three] = c
    two = deg == 2
    if np.any(two):
        d = sched["directions"][two]
        cos = np.clip(np.einsum("ij,ij->i", d[:, 0], d[:, 1]), -1.0, 1.0)
        feat[two, 0] = np.degrees(np.arccos(cos))
    return feat, chir


def node_types(frame: Frame, tol: float = 0.5) -> dict:
    """Group the nodes into types (see the module notes).

    Parameters
    ----------
    frame : Frame
    tol : float > 0, degrees
        Angular tolerance: a node joins a type when each of its angles is within ``tol`` of the type leader's.

    Returns
    -------
    dict
        ``labels`` (n,) int type index per node (0 = the most common type), ``count`` int, ``by_degree``
        {str(degree): number of types}, ``types`` list of dict (``type``, ``degree``, ``count``, ``angles``
        (leader's sorted angles, degrees), ``chirality``, ``leader`` node id), ``tolerance`` (degrees).
    """
    tol = float(tol)
    if not np.isfinite(tol) or tol <= 0:
        raise SettingsError(f"node tolerance: expected a positive angle in degrees, got {tol!r}")
    sched = node_schedule(frame)
    deg = sched["degree"]
    feat, chir = _features(sched, tol)
    key = np.nan_to_num(feat, nan=-1.0)
    order = np.lexsort((key[:, 2], key[:, 1], key[:, 0], chir, deg))
    raw = np.full(deg.size, -1, dtype=np.int64)
    leaders = []
    pending = order
    while pending.size:  # one pass per type, vectorised over the nodes
        lead = pending[0]
        same = (deg[pending] == deg[lead]) & (chir[pending] == chir[lead])
        same &= (np.abs(key[pending] - key[lead]) <= tol).all(axis=1)
        raw[pending[same]] = len(leaders)
        leaders.append(int(lead))
        pending = pending[~same]
    counts = np.bincount(raw, minlength=len(leaders))
    rank_order = sorted(range(len(leaders)), key=lambda t: (-counts[t], leaders[t]))
    rank = np.empty(len(leaders), dtype=np.int64)
    rank[rank_order] = np.arange(len(leaders))
    labels = rank[raw] if raw.size else raw
    types = []
    for t in rank_order:
        lead = leaders[t]
        dg = int(deg[lead])
        types.append({"type": int(rank[t]) + 1, "degree": dg, "count": int(counts[t]),
                      "angles": [float(a) for a in feat[lead][: 3 if dg == 3 else (1 if dg == 2 else 0)]],
                      "chirality": int(chir[lead]), "leader": lead})
    by_degree: dict[str, int] = {}
    for t in types:
        by_degree[str(t["degree"])] = by_degree.get(str(t["degree"]), 0) + 1
    return {"labels": labels, "count": len(types), "by_degree": by_degree, "types": types, "tolerance": tol}


def connector_mesh(directions: np.ndarray, hub_radius: float, arm_radius: float, arm_length: float):
    """An illustrative connector solid: a spherical hub and one cylindrical arm along each strut direction,
    united into one watertight mesh (trimesh with the manifold3d boolean engine). Sizing the real connector is
    the engineer's job; this is for visual checks and 3D-printed models.

    Parameters
    ----------
    directions : (k, 3) float, unit vectors from the node along its struts (NaN rows ignored)
    hub_radius, arm_radius, arm_length : float, mm

    Returns
    -------
    trimesh.Trimesh, centred on the node at the origin, mm

    Raises
    ------
    MissingDependencyError
        trimesh or manifold3d missing.
    """
    try:
        import manifold3d  # noqa: F401  (the boolean engine trimesh uses)
        import trimesh
        from trimesh.creation import cylinder, icosphere
    except ImportError:
        raise MissingDependencyError("connector solids need trimesh and manifold3d: pip install 'hexframe[solids]'") \
            from None
    d = np.asarray(directions, dtype=np.float64)
    d = d[np.isfinite(d).all(axis=1)]
    parts = [icosphere(subdivisions=2, radius=hub_radius)]
    parts += [cylinder(radius=arm_radius, segment=[np.zeros(3), v * arm_length], sections=24) for v in d]
    return trimesh.boolean.union(parts, engine="manifold")
