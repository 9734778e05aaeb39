"""The seed's particle-spring "release" (its Appendix III), reproduced faithfully as the baseline.

Readings (docs/rationalize.md lists them with the seed's lines):

* A sweep is one Processing frame: ``display()`` re-creates every spring, so a spring's ``len`` (which picks its
  class) is its length at the start of the sweep; then ``release()`` runs. ``calcpos`` is off during release
  (otherwise ``display()`` would put the nodes back on the surface).
* ``release()`` visits ``p = 1 .. num - 2`` (the seed's literal ``p < 49`` for ``num = 50``) and
  ``q = (p % 2) * 2 + 1, +4, ... < num - 2`` and acts when ``1 < p < num - 2`` and ``0 < q < num - 2``. Per pair:
  class of spring1, ``move(n[p][q])``, ``spring1.changeLength(r)``; the same for spring3 and spring2; then
  ``move(n[p][q+1])``. spring1 joins ``(p, q)-(p-1, q-1)``, spring3 ``(p, q)-(p+1, q-1)``, spring2
  ``(p, q)-(p, q+1)``.
* ``calcVal`` sets the global ``r`` to class k's target when ``len >= edge_k`` and ``edge_k < edge_{k+1}``; the
  calls run in ascending k, so the last match wins (the highest class whose lower edge the length reaches).
  When no class matches, ``r`` keeps its previous value (the previous spring's, in loop order; 0 before any).
* ``changeLength(t)``: ``g = |L - t| / L / 2``; ``L < t``: each end moves away from the other by ``g (b - a)``;
  ``L > t``: towards; ``L == t``: both ends' pending moves are reset to zero. Moves accumulate in ``n_dir`` and
  are applied (and reset) by ``move()``.
* Nodes that are not in a released pair never move (the seed's fixed boundary). Springs that release()
  changes but display() does not draw (spring2 at ``q = num - 3``) are kept, with their far node ("phantom",
  not a frame node) at its seed grid position on the surface.
* The seed's floats are 32-bit; we compute in float64.

Pairs in one row ``p`` touch disjoint nodes and read only nodes of rows ``p - 1`` and ``p + 1`` that the row
does not move, so a row is processed as one vectorised step; rows run in the seed's order.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from .errors import SettingsError
from .frame import Frame

__all__ = ["release", "seed_pairs", "spring_classes"]

log = logging.getLogger("hexframe")


def seed_pairs(num: int) -> list[tuple[int, np.ndarray]]:
    """The released pairs per row, in the seed's order: ``[(p, q array), ...]``."""
    rows = []
    for p in range(1, num - 1):
        q = np.arange((p % 2) * 2 + 1, num - 2, 4)
        if 1 < p < num - 2:
            q = q[(q > 0) & (q < num - 2)]
            if q.size:
                rows.append((p, q))
    return rows


def spring_classes(lens: np.ndarray, edges: np.ndarray, r_prev: float, targets: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """The seed's ``calcVal`` over a sequence of springs (in loop order).

    Returns the rest length ``r`` used for each spring, its class index (-1 when ``r`` was carried over from
    before the sequence), and the last ``r``.
    """
    k = targets.size
    cls = np.full(lens.size, -1, dtype=np.int64)
    for c in range(k):  # ascending: the last match wins
        hit = (lens >= edges[c]) & (edges[c] < edges[c + 1])
        cls[hit] = c
    # carry the previous value forward where no class matched
    pos = np.where(cls >= 0, np.arange(lens.size), -1)
    last = np.maximum.accumulate(pos)
    src = np.where(last >= 0, cls[np.maximum(last, 0)], -1)
    r = np.where(src >= 0, targets[np.maximum(src, 0)], r_prev)
    r_last = float(r[-1]) if r.size else r_prev
    return r, src, r_last


def _change(pos, ndir, a, b, t):
    """Vectorised ``Spring.changeLength(t)`` for springs a-b (index arrays without repeats)."""
    d = pos[b] - pos[a]
    actual = np.linalg.norm(d, axis=1)
    g = (np.abs(actual - t) / actual / 2.0)[:, None]
    shorter = (actual < t)[:, None]
    longer = (actual > t)[:, None]
    step = g * d
    ndir[a] += np.where(shorter, -step, 0.0) + np.where(longer, step, 0.0)
    ndir[b] += np.where(shorter, step, 0.0) + np.where(longer, -step, 0.0)
    eq = actual == t
    ndir[a[eq]] = 0.0
    ndir[b[eq]] = 0.0


def _move(pos, ndir, a) -> float:
    """``Node.move()`` for nodes a; returns the largest move."""
    d = ndir[a]
    pos[a] += d
    ndir[a] = 0.0
    return float(np.max(np.linalg.norm(d, axis=1), initial=0.0))


def release(frame: Frame, surface, targets: np.ndarray, edges: np.ndarray, *, max_sweeps: int = 20000,
            move_tol: float = 1e-6, callback: Callable[[dict], None] | None = None) -> dict:
    """Run the seed's release on a ``layout="thesis"`` frame until the moves vanish.

    Parameters
    ----------
    frame : Frame with ``grid`` and ``params["num"]``
    surface : NurbsSurface (places the phantom nodes)
    targets : (K,) float, the rest lengths ``av, av1, av2, ...``
    edges : (K + 1,) float, the class ranges ``range1, range2, ...`` (lower edge of each class, then the top)
    max_sweeps : int, cap on sweeps (Processing frames)
    move_tol : float, stop when no node moves farther than this in a sweep (surface units)
    callback : callable, optional, ``callback({"sweep": i, "max_move": d})`` after every sweep

    Returns
    -------
    dict with ``nodes`` (n, 3), ``assignment`` (m,) (class of each strut at the last sweep; struts the release
    does not touch take their nearest target), ``released`` (m,) bool, ``sweeps``, ``converged``, ``reason``.

    Raises
    ------
    SettingsError
        When the frame is not a ``thesis`` layout frame.
    """
    if frame.layout != "thesis" or frame.grid is None or "num" not in frame.params:
        raise SettingsError("method 'thesis': needs a frame from tessellate(surface, layout='thesis') (seed grid)")
    num = int(frame.params["num"])
    targets = np.asarray(targets, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.float64)
    n = frame.n_nodes
    index = np.full((num, num), -1, dtype=np.int64)
    index[frame.grid[:, 0], frame.grid[:, 1]] = np.arange(n)
    rows = seed_pairs(num)
    # phantom nodes: grid points the release touches that the frame does not hold
    need = set()
    for p, q in rows:
        for dp, dq in ((0, 0), (0, 1), (-1, -1), (1, -1)):
            for qq in q + dq:
                if index[p + dp, qq] < 0:
                    need.add((p + dp, int(qq)))
    extra = sorted(need)
    pos = np.array(frame.nodes, dtype=np.float64)
    if extra:
        g = np.array(extra, dtype=np.int64)
        index[g[:, 0], g[:, 1]] = n + np.arange(len(extra))
        pu = 0.25 + 0.5 * (g[:, 0] + 0.5) / (num - 1)
        pv = 0.25 + 0.5 * g[:, 1] / (num - 1)
        (u0, u1), (v0, v1) = surface.domain
        uv = np.column_stack([u0 + (u1 - u0) * (pu - 0.25) / 0.5, v0 + (v1 - v0) * (pv - 0.25) / 0.5])
        pos = np.vstack([pos, surface.evaluate(uv[:, 0], uv[:, 1], clamp=True)])
    ndir = np.zeros_like(pos)
    # per row: first nodes A, second nodes B, spring1 ends C1, spring3 ends C3
    steps = [(index[p, q], index[p, q + 1], index[p - 1, q - 1], index[p + 1, q - 1]) for p, q in rows]
    # springs in loop order (per pair: spring1, spring3, spring2)
    sa = np.concatenate([np.repeat(a, 3) for a, _, _, _ in steps])
    sb = np.concatenate([np.column_stack([c1, c3, b]).ravel() for a, b, c1, c3 in steps])
    sizes = [3 * a.size for a, _, _, _ in steps]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    r_prev = 0.0
    src = np.full(sa.size, -1, dtype=np.int64)
    converged, reason, sweep = False, "sweep limit", 0
    for sweep in range(1, max_sweeps + 1):
        lens = np.linalg.norm(pos[sb] - pos[sa], axis=1)  # display(): springs re-created, len = current length
        r, src, r_prev = spring_classes(lens, edges, r_prev, targets)
        biggest = 0.0
        for (a, b, c1, c3), o in zip(steps, offsets[:-1], strict=True):
            rr = r[o:o + 3 * a.size].reshape(-1, 3)
            biggest = max(biggest, _move(pos, ndir, a))
            _change(pos, ndir, a, c1, rr[:, 0])
            biggest = max(biggest, _move(pos, ndir, a))
            _change(pos, ndir, a, c3, rr[:, 1])
            biggest = max(biggest, _move(pos, ndir, a))
            _change(pos, ndir, a, b, rr[:, 2])
            biggest = max(biggest, _move(pos, ndir, b))
        if callback is not None:
            callback({"sweep": sweep, "max_move": biggest})
        if biggest <= move_tol:
            converged, reason = True, f"moves below {move_tol:g} (equilibrium)"
            break
    # classes of the frame's struts: match each strut to its spring by its (lower, upper) node pair
    total = pos.shape[0]
    skey = np.minimum(sa, sb) * total + np.maximum(sa, sb)
    fkey = frame.struts[:, 0] * total + frame.struts[:, 1]
    order = np.argsort(skey, kind="stable")
    at = np.clip(np.searchsorted(skey[order], fkey), 0, max(skey.size - 1, 0))
    spring_of = np.where(skey[order][at] == fkey, order[at], -1) if skey.size else np.full(fkey.size, -1)
    lens_f = np.linalg.norm(pos[frame.struts[:, 1]] - pos[frame.struts[:, 0]], axis=1)
    nearest = np.argmin(np.abs(lens_f[:, None] - targets[None, :]), axis=1).astype(np.int64)
    released = spring_of >= 0
    assignment = nearest.copy()
    cls = np.where(released, src[np.maximum(spring_of, 0)], -1)
    assignment[cls >= 0] = cls[cls >= 0]
    log.debug("seed release: %s after %d sweeps", reason, sweep)
    return {"nodes": pos[:n].copy(), "assignment": assignment, "released": released, "sweeps": sweep,
            "converged": converged, "reason": reason, "phantoms": len(extra)}
