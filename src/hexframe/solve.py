"""Rationalisation: move a frame's nodes so that every strut takes one of K standard lengths.

``rationalize(frame, surface, lengths=K, tol=0.1, boundary="slide", method="solve")`` returns a
:class:`Rationalization`. Two methods:

``solve`` (default)
    A constrained least-squares solve. Variables: each node's foot point ``(u, v)`` and normal offset ``h``
    (``x = S(u, v) + h N``, see :mod:`hexframe.solve_terms`) and the K targets. Minimise ``sum h^2`` (closeness to
    the surface) subject to ``|x_a - x_b| = t_{class}`` for every strut, node angles inside the envelope (hinge
    residuals, with a small margin) and foot points inside the domain (bounds). Solved by bounded sparse
    Levenberg-Marquardt (:mod:`hexframe.optim`) with continuation on the length weight, the strut-to-class
    assignment revisited between stages (each strut to its nearest target), then a Gauss-Newton polish that
    meets the length constraints to ``precision`` (minimum-norm steps in the Marquardt metric). A pass that
    folds a cell restarts the passes from the input with corner-turn hinges holding every cell convex. The
    first pass that misses from a start inside the envelope is followed by an interior-point pass from that
    start, every strut's band, node angle and cell corner a constraint (:mod:`hexframe.solve_lifted`); on a
    free frame of 3,000 nodes or more that starts inside the envelope (a sliding one: half a degree inside it,
    see :func:`start_angles`), its lengths not yet within the tolerance of their targets, it is the first
    pass.
``thesis``
    The seed's particle-spring release (Appendix III), see :mod:`hexframe.release`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from . import metrics
from .checks import angle_range, positive_int, positive_number
from .cluster import CLUSTER_METHODS, Clustering, cluster, cover_count
from .envelope import corner_triplets
from .errors import SettingsError
from .frame import Frame
from .interior import IPSettings, interior_point
from .optim import LMSettings, factorize, levenberg_marquardt, resolve_solver
from .relax import held_parameters, relax
from .solve_lifted import (
    SCALE_SHARE,
    WIDE_SCALE_SHARE,
    corner_limit,
    corner_turn_values,
    corner_turns,
    lifted_pass,
    scale_is_bounded,
    target_mean,
)
from .solve_terms import (
    Terms,
    angle,
    angle_split,
    angle_triples,
    angle_values,
    assemble,
    closeness,
    length,
    length_curvature,
    length_split,
    positions,
    turn_split,
)

__all__ = ["Rationalization", "rationalize", "METHODS", "BOUNDARY_MODES", "slide_roles", "immovable_struts",
           "immovable_reason", "start_angles", "START_ROOM"]

log = logging.getLogger("hexframe")

METHODS = ("solve", "thesis")
BOUNDARY_MODES = ("fixed", "slide", "free")


@dataclass(frozen=True, eq=False)
class Rationalization:
    """The result of :func:`rationalize`.

    frame : Frame, the released frame (uv = the nodes' foot points on the surface)
    targets : (K,) float, the standard lengths, ascending, surface units
    assignment : (m,) int64, each strut's class (index into ``targets``)
    report : dict, JSON-serialisable figures (see docs/rationalize.md)
    deviation : (n,) float, each node's distance to the surface
    displacement : (n, 3) float, each node's movement from the input frame
    length_error : (m,) float, ``L - targets[assignment]``
    """

    frame: Frame
    targets: np.ndarray
    assignment: np.ndarray
    report: dict[str, Any]
    deviation: np.ndarray = field(repr=False)
    displacement: np.ndarray = field(repr=False)
    length_error: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("targets", "assignment", "deviation", "displacement", "length_error"):
            a = np.array(getattr(self, name), copy=True)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def converged(self) -> bool:
        """True when every strut is within tolerance and the envelope holds."""
        return bool(self.report["converged"])

    def __repr__(self) -> str:  # the figures a notebook wants at a glance; the arrays and report are attributes
        r = self.report
        targets = ", ".join(f"{t:.3f}" for t in self.targets)
        return (f"Rationalization(frame={self.frame!r}, method={r['method']!r}, boundary={r['boundary']!r}, "
                f"targets=[{targets}], max |L - t| {r['max_length_error']:.3g} (tol {r['tol']:g}), deviation max "
                f"{r['deviation_max']:.3g}, envelope {'held' if r['envelope_ok'] else 'missed'}, "
                f"converged={self.converged})")


def slide_roles(frame: Frame, surface) -> np.ndarray:
    """Which parameters of each boundary node may move in ``slide`` mode: (n, 2) bool (u free, v free).

    The same iso-lines as relaxation's (:func:`hexframe.relax.held_parameters`): a boundary node slides along
    its boundary iso-line, corners and boundary nodes on no iso-line are fixed. Interior rows are False (not
    boundary nodes). One definition for both, so that a frame relaxed with a sliding boundary can be
    rationalised with the same one (an earlier copy here read the iso-lines from the extreme u, v of the
    current boundary nodes, and after relaxation held 25 of the thesis case's 94 boundary nodes fixed).
    """
    return np.asarray(frame.boundary, dtype=bool)[:, None] & ~held_parameters(frame, surface, "slide")


def immovable_struts(frame: Frame, surface, boundary: str) -> np.ndarray:
    """Struts whose two end nodes ``boundary`` holds in place entirely (no parameter free): their lengths cannot
    change, so each needs a target within tol of its present length. (m,) bool."""
    held = held_parameters(frame, surface, boundary).all(axis=1)  # both (u, v) held (h is then held too)
    return held[np.asarray(frame.struts)].all(axis=1)


def _pins(stuck_lengths: np.ndarray, lengths, tol: float, cluster_method: str, targets) -> np.ndarray:
    """Targets to hold for the struts that cannot change length (:func:`immovable_struts`): the fewest that
    put each of them within ``tol`` (a cover), when the targets are clustered (not given, not ``cover``) and
    fewer than K are needed; otherwise none (and a failure report says how many would be)."""
    if targets is not None or cluster_method == "cover" or not stuck_lengths.size:
        return np.zeros(0)
    pins = cluster(stuck_lengths, None, "cover", tol).targets
    return pins if pins.size < int(lengths) else np.zeros(0)


def immovable_reason(report: dict) -> str | None:
    """What the struts between held nodes cost a solve (from its report): None when there are none, else how
    many targets they need (when more than K) or hold, and how many that leaves the other struts."""
    stuck, pins, k = report.get("immovable_struts", 0), report.get("pinned_targets", []), report["k"]
    if not stuck:
        return None
    head = (f"{stuck} strut(s) join two nodes the {report['boundary']!r} boundary holds in place, so their lengths "
            "cannot change")
    if not pins:
        return f"{head}, and they alone need {report['immovable_targets']} targets ({k} asked for)"
    held = ", ".join(f"{p:.3f}" for p in pins)
    return (f"{head}: {len(pins)} of the {k} targets are held at their lengths ({held} mm), leaving "
            f"{k - len(pins)} for the other {sum(report['counts']) - stuck:,} struts")


def _check_settings(frame, lengths, tol, boundary, method, cluster_method, targets, angles, precision):
    if not isinstance(frame, Frame):
        raise SettingsError(f"frame: expected a hexframe.Frame, got {type(frame).__name__}")
    if method not in METHODS:
        raise SettingsError(f"method: unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if boundary not in BOUNDARY_MODES:
        raise SettingsError(f"boundary: unknown mode {boundary!r}; choose one of {', '.join(BOUNDARY_MODES)}")
    if cluster_method not in CLUSTER_METHODS:
        raise SettingsError(
            f"cluster: unknown method {cluster_method!r}; choose one of {', '.join(CLUSTER_METHODS)}")
    t = positive_number(tol, "tol")
    if targets is None and cluster_method != "cover":
        positive_int(lengths, "lengths", what="a positive whole number of targets")
    if targets is not None:
        tg = np.asarray(targets, dtype=np.float64).ravel()
        if tg.size == 0 or not np.all(np.isfinite(tg)) or np.any(tg <= 0):
            raise SettingsError(f"targets: expected positive finite lengths, got {targets!r}")
    angle_range(angles)
    p = float(precision)
    if not np.isfinite(p) or p <= 0 or p > t:
        raise SettingsError(f"precision: expected a positive number no larger than tol={t:g}, got {precision!r}")
    if frame.n_struts == 0:
        raise SettingsError("frame: has no struts to rationalise")
    return t


def _fewest(lengths0: np.ndarray, lengths, tol: float, cluster_method: str, targets, pins: np.ndarray):
    """K for clustering ``lengths0``, or fewer where they already fit fewer targets within ``tol``: the ``pins``
    and the cover count of the lengths no pin puts within ``tol`` (an even frame asked for K = 3 gets the one
    length it needs, not three coinciding ones). K itself with given targets or ``cover``."""
    if targets is not None or cluster_method == "cover":
        return lengths
    rest = lengths0[np.abs(lengths0[:, None] - pins[None, :]).min(axis=1) > tol] if pins.size else lengths0
    return min(int(lengths), pins.size + cover_count(rest, tol))


def _initial_clustering(lengths0, lengths, tol, cluster_method, targets, pins=None, stuck=None) -> Clustering:
    """The starting targets (ascending) and assignment: clustered (the ``pins``, and the lengths of the struts
    that are not ``stuck`` clustered into the remaining targets), or the given ``targets``."""
    pinned = pins is not None and pins.size > 0
    if targets is None and not pinned:
        return cluster(lengths0, None if cluster_method == "cover" else int(lengths), cluster_method, tol)
    if targets is None and int(lengths) == pins.size:  # the pins put every length within tol
        tg, method = np.sort(pins), "pinned"
    elif targets is None:
        rest = cluster(lengths0[~stuck], int(lengths) - pins.size, cluster_method, tol)
        tg, method = np.sort(np.concatenate([pins, rest.targets])), f"{rest.method} + pinned"
    else:
        tg, method = np.sort(np.asarray(targets, dtype=np.float64).ravel()), "given"
    assign = np.argmin(np.abs(lengths0[:, None] - tg[None, :]), axis=1).astype(np.int64)  # ties: first target
    return Clustering(tg, assign, np.append(tg, tg[-1]), method)


def _nearest(values: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Index of the nearest target for each value, (m,) int64 (targets ascending)."""
    i = np.clip(np.searchsorted(targets, values), 1, max(targets.size - 1, 1))
    if targets.size == 1:
        return np.zeros(values.size, dtype=np.int64)
    left = np.abs(values - targets[i - 1]) <= np.abs(values - targets[i])
    return np.where(left, i - 1, i).astype(np.int64)


_TIGHTEN_ABOVE = 1e-3  # worst deviation (surface units) above which rationalize spends the tolerance on it
_TIGHTEN_ITER = 300  # interior-point iterations at most for it
# a node offset below this share of the median strut is on the surface (the interior-point pass's start)
_ON_SURFACE = 1e-9
# the round on the surface also weighs how far the nodes move, by w_m^2 = _MOVEMENT / n (solve_lifted), where
# the start's lengths nearly fit its targets (_fits_nearly: rms misfit at most _MOVEMENT_FIT of the mean strut).
# Without it the round moved relaxed frames' nodes 6-18 mm (the thesis case 18.2 mm on 51 mm struts); with it
# 0.001-0.6 mm. From raw grids, where every node must move, it crawled (10^5 nodes: 287 iterations against 25).
# With the round's band narrowed to keep each class within tol (solve_lifted.MOVING_BAND_SHARE) _MOVEMENT = 10
# missed its end on hex 10 x 10 K = 3 and the vault 20 x 80 (the round without it then moved them 33 / 61 mm);
# 3 met it everywhere measured: the 10^5-node cached relaxation 18 iterations (13 at 10 with the band at
# tol / 2, 2K variations on smaller frames), vault 77 (55), thesis hex 70 x 70 45 (38); docs/rationalize.md,
# sessions 20 and 21
_MOVEMENT = 3.0
_MOVEMENT_FIT = 0.02
_LIFTED_ITER = 400  # interior-point iterations at most per round of the interior-point pass (hex 50 x 97: 65, 28)
# nodes from which a free frame inside the envelope starts with the interior-point pass: on held-scale
# relaxations of 3,321-9,898 nodes the first LM pass missed on 5 of 6 (thesis hex 30 x 60 to 50 x 97, K = 2, 3;
# hypar 25 x 100), where the interior-point pass after it gave the result (first: the same result 25-70 s
# sooner), and on the sixth (vault 20 x 80) the interior-point pass met the band on the surface in 6 s against
# 57 s. Below, the LM pass often meets it on the surface (thesis hex 15 x 30, 25 x 50, K = 3) where the
# interior-point pass ends 2.5-4.2 mm off (docs/rationalize.md, session 15)
_LIFTED_FIRST_FROM = 3_000
# degrees: a sliding frame of _LIFTED_FIRST_FROM nodes or more starts with the interior-point pass when its node
# angles all lie at least half this inside the envelope, and ``start_angles`` narrows a relaxation's envelope by
# it for such a frame, sliding or free. From a relaxation at the envelope's own bounds the pass crawls (thesis
# hex 70 x 70 slide, K = 3: 422 iterations, 253 s, 2.14 mm off), from one held 1 degree inside it meets the
# bands on the surface in 32 (12.9 s; the LM pass from the usual relaxation: 305 iterations, 81.2 s);
# docs/rationalize.md, session 17. Free, held scale, K = 3: hex 45 x 90 / 50 x 97 / 55 x 105 59 / 44 / 39
# iterations against 197 / 195 / 151 (docs/rationalize.md, session 23)
START_ROOM = 1.0
# a free interior-point pass whose best result (tightened) leaves a node more than this many tolerances off the
# surface is run once more from its start with the scale held within WIDE_SCALE_SHARE (solve_lifted)
_WIDEN_ABOVE = 10.0
_STAGE_FTOL = 1e-10  # a stage stops when an iteration lowers its cost by less than this fraction (unless given)
DEFAULT_SCHEDULE = (
    # (length weight, angle weight, on surface, share of max_iter[, ftol, default 1e-10])
    # the soft first stage also crawls once its cost has fallen ~2,000-fold (thesis K = 3 slide: 63.7 -> 0.033 in
    # 18 iterations, then 0.033 -> 0.013 in 32 more, to its iteration cap); stopped at 0.1 % as the next one:
    # 29 frames (docs/rationalize.md, session 26) 5,423 -> 4,867 iterations, every one converged as before
    (0.01, 50.0, True, 0.2, 1e-3),
    # the on-surface fit at full length weight crawls in plateaus (dynamic assignment) once it has done its job;
    # stopping it at a relative decrease of 0.1 %: thesis K = 3 slide 154 -> 124 iterations, K = 2 slide 7 -> 3
    # passes (deviation max 1.5 -> 0.96 mm), K = 1 free from the raw grid deviation max 7.6 -> 3.8 mm
    (1.0, 50.0, True, 0.2, 1e-3),
    (1.0, 50.0, False, 0.2),
    (10.0, 50.0, False, 0.2),
    (10.0, 500.0, False, 0.2),
)


class _Problem:
    """The free variables of a solve and the map between them and the full vector ``[uvh (3n), targets (K)]``."""

    def __init__(self, frame: Frame, surface, k: int, boundary: str, held_targets: np.ndarray, on_surface: bool):
        n = frame.n_nodes
        self.n, self.k, self.surface = n, k, surface
        free = np.ones((n, 3), dtype=bool)
        b = frame.boundary
        if boundary == "fixed":
            free[b] = False
        elif boundary == "slide":
            roles = slide_roles(frame, surface)
            free[b, :2] = roles[b]
            free[b, 2] = False
        if on_surface:
            free[:, 2] = False
        self.node_free = free
        mask = np.concatenate([free.ravel(), ~np.asarray(held_targets, dtype=bool)])
        self.free_idx = np.flatnonzero(mask)
        self.colmap = np.full(mask.size, -1, dtype=np.int64)
        self.colmap[self.free_idx] = np.arange(self.free_idx.size)
        (u0, u1), (v0, v1) = surface.domain
        lo = np.tile([u0, v0, -np.inf], n)
        hi = np.tile([u1, v1, np.inf], n)
        lo = np.concatenate([lo, np.full(k, 1e-9)])
        hi = np.concatenate([hi, np.full(k, np.inf)])
        self.lower, self.upper = lo[self.free_idx], hi[self.free_idx]

    def full(self, z0: np.ndarray, zr: np.ndarray) -> np.ndarray:
        z = z0.copy()
        z[self.free_idx] = zr
        return z

    def split(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return z[: 3 * self.n].reshape(self.n, 3), z[3 * self.n:]


def _assign(x: np.ndarray, struts: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Each strut's nearest target, (m,) int64."""
    order = np.argsort(targets, kind="stable")
    return order[_nearest(metrics.lengths(x, struts), targets[order])]


def _stage_fun(prob: _Problem, terms: Terms, z0: np.ndarray, assignment: np.ndarray | None):
    """Residuals over the free variables and their Jacobian as a function, made only for the trials the LM
    accepts (the thesis K = 3 slide case refuses 46 of its 117 trials); ``assignment=None``: nearest target,
    re-chosen per call."""
    def fun(zr: np.ndarray):
        uvh, tg = prob.split(prob.full(z0, zr))
        # on the surface the points alone (one spline evaluation); off it the normals need the derivatives anyway
        x, dx = positions(prob.surface, uvh, derivatives=bool(np.any(uvh[:, 2])))
        a = _assign(x, terms.struts, tg) if assignment is None else assignment
        close = closeness(terms, uvh)
        halves = [length_split(terms, x, tg, a)]
        if terms.triples.shape[0] and terms.w_angle > 0:
            halves.append(angle_split(terms, x))
        if terms.corners is not None and terms.w_angle > 0:
            halves.append(turn_split(terms, x))

        def jacobian():  # on the surface this evaluates the points once more, with their first derivatives
            d = positions(prob.surface, uvh)[1] if dx is None else dx
            blocks = [close] + [(r, *rows_cols_vals(d)) for r, rows_cols_vals in halves]
            return assemble(blocks, prob.free_idx.size, prob.colmap)[1]

        return np.concatenate([close[0]] + [r for r, _ in halves]), jacobian
    return fun


def _hinge_rows(repair: Terms, x: np.ndarray, dx: np.ndarray, held: np.ndarray, slack: float
                ) -> tuple[np.ndarray, ...]:
    """The active node-angle hinges of ``repair`` (inner bounds, weight in mm per radian) among the angles being
    repaired, as equations ``(r, rows, cols, vals)`` numbered from 0 over those angles only. ``held`` (a,) bool
    is updated in place: every angle more than ``slack`` radians beyond an inner bound (outside the envelope)
    joins it and stays, so that a repaired angle is not pushed back out by the next length step."""
    r, rows, cols, vals = angle(repair, x, dx)
    held |= np.abs(r) > repair.w_angle * slack
    act = np.flatnonzero(held & (r != 0.0))
    renum = np.full(r.size, -1, dtype=np.int64)
    renum[act] = np.arange(act.size)
    keep = renum[rows] >= 0
    return r[act], renum[rows[keep]], cols[keep], vals[keep]


def _polish(prob: _Problem, z: np.ndarray, struts: np.ndarray, assignment: np.ndarray, precision: float,
            repair: Terms | None = None, slack: float = 0.0, max_steps: int = 30) -> tuple[np.ndarray, int]:
    """Gauss-Newton on the length equations, targets held: minimum-norm steps (Marquardt metric).

    With ``repair`` (the solve's inner angle bounds and a weight in mm per radian), every node angle that is or
    gets outside the envelope (more than ``slack`` radians beyond an inner bound) joins the equations, pulled to
    its inner bound, and steps are accepted by the worst of the length error and how far any angle is outside
    the envelope (mm): a pass that ends with a few angles just outside, or whose length steps would push some
    out, is restored without giving up the lengths (the system stays underdetermined, 3 unknowns per node).
    While no angle leaves the envelope it is the lengths alone.
    """
    t1 = Terms(prob.n, struts, np.zeros((0, 3), dtype=np.int64), prob.k)
    steps = 0
    no_rows = (np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    held = np.zeros(0 if repair is None else repair.triples.shape[0], dtype=bool)  # the angles being repaired

    def hinges(x, dx, mask):
        return no_rows if repair is None else _hinge_rows(repair, x, dx, mask, slack)

    def outside(x):  # how far the worst angle lies outside the envelope (beyond slack past an inner bound), mm
        if repair is None:
            return 0.0
        theta = angle_values(repair, x, None)[0]
        viol = repair.w_angle * np.abs(theta - np.clip(theta, repair.angle_lo, repair.angle_hi))
        return max(np.max(viol, initial=0.0) - repair.w_angle * slack, 0.0)

    def worst_at(zz):  # the merit: worst length error, or how far an angle is outside the envelope (mm); values
        ut, tt = prob.split(zz)  # only (at 2e4 nodes the trials with derivatives took 8 of the polish's 12.5 s)
        xt, _ = positions(prob.surface, ut, derivatives=False)
        err = np.max(np.abs(metrics.lengths(xt, struts) - tt[assignment]), initial=0.0)
        return max(err, outside(xt))

    for steps in range(1, max_steps + 1):
        uvh, tg = prob.split(z)
        x, dx = positions(prob.surface, uvh)
        r, rows, cols, vals = length(t1, x, dx, tg, assignment)
        ra, rowa, cola, vala = hinges(x, dx, held)
        violation = outside(x)
        if np.max(np.abs(r)) <= 1e-2 * precision and violation == 0.0:
            return z, steps - 1
        zr = z[prob.free_idx]
        movable = ~((zr <= prob.lower) | (zr >= prob.upper))
        cmap = prob.colmap.copy()
        cmap[prob.free_idx[~movable]] = -1
        cmap[3 * prob.n:] = -1  # targets held: the equations' Jacobian stays as sparse as the strut graph
        worst = max(np.max(np.abs(r)), violation)
        r, jac = assemble([(r, rows, cols, vals), (ra, rowa, cola, vala)], prob.free_idx.size, cmap)
        colsq = np.asarray(jac.multiply(jac).sum(axis=0)).ravel()
        dinv = np.where(colsq > 0, 1.0 / np.maximum(colsq, 1e-300), 0.0)
        a = (jac @ sp.diags(dinv) @ jac.T).tocsc()
        a = a + sp.identity(a.shape[0], format="csc") * (1e-12 * max(a.diagonal().max(initial=0.0), 1e-300))
        y = factorize(a).solve(-r)
        dz = dinv * (jac.T @ y)
        step = 1.0
        for _ in range(12):  # backtrack: accept the first step that lowers the worst error
            trial = z.copy()
            trial[prob.free_idx] = np.clip(zr + step * dz, prob.lower, prob.upper)
            if worst_at(trial) < worst:
                break
            step *= 0.5
        else:
            return z, steps  # no progress possible from here
        z = trial
    return z, steps


def _foot_offsets(frame: Frame, surface) -> np.ndarray:
    """(n, 3) the solver's node variables (u, v, h) for ``frame``: its foot parameters and each node's offset
    along the normal there (0 on the surface)."""
    uvh = np.column_stack([frame.uv, np.zeros(frame.n_nodes)])
    x0, dx0 = positions(surface, uvh)
    uvh[:, 2] = np.einsum("ij,ij->i", frame.nodes - x0, dx0[:, :, 2])
    return uvh


def _convex_cells(frame: Frame, surface, margin: float) -> dict[str, Any]:
    """The corner-turn hinges' part of :class:`Terms` for ``frame``'s cells: their corners, the unit surface
    normal at each cell's mean foot point (what ``metrics.quality`` projects the cell along) for each of its
    corners, and the smallest turn sine, sin(margin degrees)."""
    cuv = frame.uv[frame.cells].mean(axis=1)
    nrm = surface.normal(cuv[:, 0], cuv[:, 1], clamp=True)
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return {"corners": corner_triplets(frame.cells), "axes": np.repeat(nrm, frame.cells.shape[1], axis=0),
            "turn_min": float(np.sin(np.radians(margin)))}


def _solve(frame: Frame, surface, clus: Clustering, *, boundary: str, held_targets: np.ndarray,
           angles: tuple[float, float], margin: float, precision: float, max_iter: int, reassign: bool,
           schedule, convex: bool, callback) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """Run the continuation stages and the polish; returns x (n,3), uv (n,2), targets, assignment, figures.
    ``convex``: the stages also hold every cell corner convex (:func:`hexframe.solve_terms.turn`)."""
    n, k = frame.n_nodes, clus.k
    uvh = _foot_offsets(frame, surface)
    z = np.concatenate([uvh.ravel(), clus.targets.astype(np.float64)])
    assignment = clus.assignment.copy()
    lo, hi = np.radians(angles[0] + margin), np.radians(angles[1] - margin)
    triples = angle_triples(n, frame.struts)
    cells = _convex_cells(frame, surface, margin) if convex and frame.n_cells else {}
    iters, stages = 0, []
    for si, (w_len, w_ang, on_surface, share, *rest) in enumerate(schedule):
        ftol = float(rest[0]) if rest else _STAGE_FTOL
        prob = _Problem(frame, surface, k, boundary, held_targets, bool(on_surface))
        terms = Terms(n, frame.struts, triples, k, 1.0, float(w_len), float(w_ang), float(lo), float(hi), **cells)
        if reassign and w_len > 1.0:  # stiff stages: freeze the assignment (nearest target now) to stay smooth
            uvh_, tg_ = prob.split(z)
            assignment = _assign(positions(surface, uvh_, derivatives=False)[0], frame.struts, tg_)
        dynamic = reassign and w_len <= 1.0
        fun = _stage_fun(prob, terms, z, None if dynamic else assignment)
        cb = None if callback is None else (
            lambda it, cost, _s=si: callback({"stage": _s, "iteration": it, "cost": cost}))
        # a stage is done once every residual is below ``precision`` (cost <= precision^2 / 2): no node is then
        # further than that from the surface nor any length further off than precision / w_len; polishing on to
        # round-off took the last 20 of 172 iterations of the thesis case's K = 3 solve
        settings = LMSettings(max_iter=max(1, int(round(share * max_iter))), ftol=ftol, xtol=1e-12, gtol=1e-12,
                              lam0=1e-7, dense_tail=int(np.count_nonzero(~held_targets)),
                              cost_target=0.5 * precision**2)
        res = levenberg_marquardt(fun, z[prob.free_idx], lower=prob.lower, upper=prob.upper, callback=cb,
                                  settings=settings)
        z = prob.full(z, res.x)
        iters += res.iterations
        stages.append({"length_weight": float(w_len), "angle_weight": float(w_ang), "on_surface": bool(on_surface),
                       "iterations": res.iterations, "cost": res.cost, "reason": res.reason})
        log.debug("rationalize stage %d: %d iterations, cost %.3e, %s", si, res.iterations, res.cost, res.reason)
    prob = _Problem(frame, surface, k, boundary, held_targets, False)
    uvh, tg = prob.split(z)
    if reassign and schedule[-1][0] <= 1.0:
        assignment = _assign(positions(surface, uvh, derivatives=False)[0], frame.struts, tg)
    repair = Terms(n, frame.struts, triples, k, 1.0, 1.0, float(np.mean(tg)), float(lo), float(hi))
    z, polish_steps = _polish(prob, z, frame.struts, assignment, precision, repair, np.radians(margin))
    uvh, tg = prob.split(z)
    x, _ = positions(surface, uvh, derivatives=False)
    # what factorises the LM's damped normal equations at this size (their sparse block: the free targets are
    # eliminated densely)
    solver = resolve_solver("auto", int(prob.free_idx.size) - int(np.count_nonzero(~held_targets)))
    info = {"iterations": iters, "polish_steps": polish_steps, "stages": stages, "linear_solver": solver}
    return x, uvh[:, :2].copy(), tg.copy(), assignment, info


def _inside(frame: Frame, surface, angles: tuple[float, float]) -> bool:
    """Whether ``frame`` passes the envelope with every node angle strictly inside ``angles``."""
    q = metrics.quality(frame, surface, angles)
    return bool(q["ok"] and angles[0] < q["angle_min"] and q["angle_max"] < angles[1])


def _starts_lifted(frame: Frame, surface, boundary: str, angles: tuple[float, float]) -> bool:
    """Whether a large frame's first pass may be the interior-point one: a free frame strictly inside the
    envelope, a sliding one with every node angle at least half of ``START_ROOM`` inside it."""
    if boundary == "free":
        return _inside(frame, surface, angles)
    room = 0.5 * START_ROOM
    return boundary == "slide" and _inside(frame, surface, (angles[0] + room, angles[1] - room))


def start_angles(n_nodes: int, boundary: str, angles: tuple[float, float]) -> tuple[float, float]:
    """The node-angle envelope (degrees) to relax a frame of ``n_nodes`` in before :func:`rationalize` with
    ``boundary`` and ``angles``: narrowed by ``START_ROOM`` for a sliding or free frame large enough to start
    with the interior-point pass, so that the pass starts with room; ``angles`` otherwise (also when narrowing
    would leave less than the 2 degrees a relaxation needs)."""
    large = n_nodes >= _LIFTED_FIRST_FROM and boundary in ("slide", "free")
    if large and angles[1] - angles[0] >= 2 + 2 * START_ROOM:
        return float(angles[0]) + START_ROOM, float(angles[1]) - START_ROOM
    return float(angles[0]), float(angles[1])


def _fits_nearly(lengths: np.ndarray, clus: Clustering) -> bool:
    """Whether ``lengths`` (m,) nearly fit ``clus``'s targets already: their rms misfit is at most
    ``_MOVEMENT_FIT`` of their mean (a relaxation's: 0.2-0.5 %; a raw grid's: 10-14 %)."""
    misfit = lengths - clus.targets[clus.assignment]
    return bool(np.sqrt(np.mean(misfit**2)) <= _MOVEMENT_FIT * float(lengths.mean()))


def _lifted(frame: Frame, surface, clus: Clustering, *, boundary: str, held_targets: np.ndarray, tol: float,
            angles: tuple[float, float], max_iter: int, scale_share: float = SCALE_SHARE, callback=None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict] | None:
    """The interior-point pass (:mod:`hexframe.solve_lifted`) from ``frame`` with ``clus``'s targets and
    assignment: x (n, 3), uv (n, 2), targets, assignment and figures as :func:`_solve`'s, or None when
    ``frame`` is not strictly inside the envelope. A free boundary holds the free targets' mean within
    ``scale_share`` of its start. ``callback`` as rationalize's (stage "interior point")."""
    n, k = frame.n_nodes, clus.k
    uvh = _foot_offsets(frame, surface)
    prob = _Problem(frame, surface, k, boundary, held_targets, False)
    # a start on the surface, the scale not bounded: the pass's first round stays on it (lifted_pass). With the
    # scale bounded (a free boundary, free targets) that round mostly missed: eight held-scale free frames took
    # 5.5 % longer in all with it, up to 14 % (docs/rationalize.md, session 19), so those keep the lifted rounds
    surface_prob, hold_scale, moving = None, boundary == "free", 0.0
    lengths = metrics.strut_lengths(frame)
    on_surface = np.abs(uvh[:, 2]).max() <= _ON_SURFACE * float(np.median(lengths))
    if on_surface and not scale_is_bounded(prob, hold_scale):
        surface_prob = _Problem(frame, surface, k, boundary, held_targets, True)
        if _fits_nearly(lengths, clus):
            moving = np.sqrt(_MOVEMENT / n)
    z = np.concatenate([uvh.ravel(), clus.targets.astype(np.float64)])
    cells = _convex_cells(frame, surface, 0.0)
    terms = Terms(n, frame.struts, angle_triples(n, frame.struts), k, corners=cells["corners"], axes=cells["axes"])
    cb = None if callback is None else (
        lambda it, cost: callback({"stage": "interior point", "iteration": it, "cost": cost}))
    out = lifted_pass(prob, terms, z, clus.assignment, tol=tol, angles=angles, max_iter=max_iter,
                      hold_scale=hold_scale, scale_share=scale_share, surface_prob=surface_prob,
                      surface_movement=moving, callback=cb)
    if out is None:
        return None
    uvh, tg = prob.split(out[0])
    x, _ = positions(surface, uvh, derivatives=False)
    info = {"iterations": out[1]["iterations"], "polish_steps": 0, "stages": [{"interior_point": out[1]}],
            "linear_solver": out[1]["linear_solver"]}
    return x, uvh[:, :2].copy(), tg.copy(), clus.assignment.copy(), info


def _tighten(frame: Frame, surface, targets: np.ndarray, assignment: np.ndarray, *, boundary: str,
             held_targets: np.ndarray, band: float, angles: tuple[float, float], max_iter: int,
             convex: Frame | None = None, mean_bounds: tuple[float, float] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict] | None:
    """Spend the tolerance on the surface: minimise sum h^2 (the nodes' offsets from their foot points) with
    every strut within ``band`` of its target and every node angle inside ``angles``, by a primal-dual interior
    point from the solve's result (:mod:`hexframe.interior`); targets move too unless held, the assignment stays.

    After an interior-point pass it also keeps that pass's bounds: ``mean_bounds``, the targets' strut-weighted
    mean; ``convex``, the pass's start, from which every cell corner's turn bound is measured as the pass
    measures it (:func:`hexframe.solve_lifted.corner_limit`). Without the corner turns the tightening of hex
    50 x 97's interior-point pass brought every node onto the surface but folded a cell; measured from the
    tightening's own start, they let each tightening turn corners 0.02 further (81 corners of thesis hex
    40 x 80, convex at the start, came out reflex to a turn sine of -0.039); held after the LM passes, they
    cost those tightenings their reach (thesis num = 20, K = 1 slide: 40.4 -> 12.9 mm, short of the tenfold
    cut it makes without). The length constraints' curvature is modelled (its positive semidefinite
    Gauss-Newton part): without it the steps along the curved band were cut to 1e-2 and 300 iterations left
    the thesis grid at num = 20, K = 1 slide at 4.2 mm (19.97 before), with it 0.34 mm in 194 (session 4).
    Returns x (n, 3), uv (n, 2), targets and figures, or None when the result is not strictly inside those
    constraints (nothing to start from)."""
    n, k = frame.n_nodes, targets.size
    uvh = _foot_offsets(frame, surface)
    z = np.concatenate([uvh.ravel(), np.asarray(targets, dtype=np.float64)])
    prob = _Problem(frame, surface, k, boundary, held_targets, False)
    cells = _convex_cells(convex, surface, 0.0) if convex is not None else {}
    terms = Terms(n, frame.struts, angle_triples(n, frame.struts), k, **cells)
    m, a = frame.n_struts, terms.triples.shape[0]
    turn_hi = corner_limit(terms, convex.nodes) if convex is not None else np.zeros(0)
    mean_lo, mean_hi = ([], []) if mean_bounds is None else ([mean_bounds[0]], [mean_bounds[1]])
    c_lo = np.concatenate([np.full(m, -band), np.full(a, np.radians(angles[0])), np.full(turn_hi.size, -np.inf),
                           mean_lo])
    c_hi = np.concatenate([np.full(m, band), np.full(a, np.radians(angles[1])), turn_hi, mean_hi])

    last = {}
    layouts: tuple[dict, dict, dict] = ({}, {}, {})  # the CSR orders of J, A and G (their patterns are fixed)

    def at(zr):  # node variables, targets and positions at zr (the curvature model re-uses fun's)
        if "zr" not in last or not np.array_equal(last["zr"], zr):
            uvh_, tg_ = prob.split(prob.full(z, zr))
            last.update(zr=zr.copy(), uvh=uvh_, tg=tg_, xdx=positions(surface, uvh_))
        return last["uvh"], last["tg"], last["xdx"]

    def fun(zr):
        uvh_, tg_, (x, dx) = at(zr)
        r, jac = assemble([closeness(terms, uvh_)], prob.free_idx.size, prob.colmap, layouts[0])
        blocks = [length(terms, x, dx, tg_, assignment), angle_values(terms, x, dx)]
        blocks += [corner_turns(terms, x, dx)] if convex is not None else []
        blocks += [target_mean(n, assignment, tg_)] if mean_bounds is not None else []  # last in c
        c, con = assemble(blocks, prob.free_idx.size, prob.colmap, layouts[1])
        return r, jac, c, con

    def values(zr):  # the same values without Jacobians
        uvh_, tg_ = prob.split(prob.full(z, zr))
        x, _ = positions(surface, uvh_, derivatives=False)
        lens = metrics.lengths(x, frame.struts)
        turns = [corner_turn_values(terms, x)] if convex is not None else []
        mean = [target_mean(n, assignment, tg_)[0]] if mean_bounds is not None else []
        return closeness(terms, uvh_)[0], np.concatenate([lens - tg_[assignment], angle_values(terms, x, None)[0],
                                                          *turns, *mean])

    def curvature(zr, y):  # G with G^T G = |y_s| d2L_s, positive semidefinite (solve_terms.length_curvature)
        _, _, (x, dx) = at(zr)
        rows, cols, vals = length_curvature(terms, x, dx, np.abs(y[:m]))
        return assemble([(np.zeros(2 * m), rows, cols, vals)], prob.free_idx.size, prob.colmap, layouts[2])[1]

    zr = z[prob.free_idx]
    c = values(zr)[1]
    if not np.all((c > c_lo) & (c < c_hi)):
        return None
    # the first barrier weight: the cost per constraint side (mu0 unbounded, so interior_point's cap sets it;
    # 100 times that: K = 1 free 0.70 -> 1.95 mm)
    settings = IPSettings(max_iter=max_iter, mu0=np.inf, mu_min=(1e-4 * band) ** 2, tol=1e-3, solver="cholesky")
    res = interior_point(fun, zr, c_lo, c_hi, lower=prob.lower, upper=prob.upper, settings=settings,
                         curvature=curvature, values=values)
    uvh, tg = prob.split(prob.full(z, res.x))
    x, _ = positions(surface, uvh, derivatives=False)
    info = {"iterations": res.iterations, "reason": res.reason, "offset_max_before": float(np.abs(z[2:3 * n:3]).max()),
            "offset_max_after": float(np.abs(uvh[:, 2]).max()),
            "linear_solver": resolve_solver(settings.solver, zr.size, steady=True)}
    return x, uvh[:, :2].copy(), tg.copy(), info


def _relaxed_input(frame: Frame, surface, boundary: str, angles: tuple[float, float], max_iter: int, next_pass: int,
                   callback, tol: float, target_length: float | None = None, fit: int | None = None
                   ) -> tuple[Frame | None, dict]:
    """The input relaxed on the surface for a pass to start from (:func:`hexframe.relax`, ``equalize``,
    ``max_iter`` iterations at most): the relaxed frame, or None where it misses the envelope or (given ``fit``)
    its lengths need more than ``fit`` targets within ``tol``; and a record for the report (the pass it starts,
    None if not used; its iterations, whether it met the envelope, the targets its lengths need, seconds)."""
    rel = relax(frame, surface, "equalize", boundary, angles=angles, max_iter=max_iter, target_length=target_length,
                callback=None if callback is None else (
                    lambda it, cost: callback({"stage": "relaxed start", "iteration": it, "cost": cost})))
    needed = cover_count(metrics.strut_lengths(rel.frame), tol)
    ok = rel.report["envelope_ok"] and (fit is None or needed <= fit)
    record = {"from_pass": next_pass if ok else None, "iterations": rel.report["iterations"],
              "envelope_ok": rel.report["envelope_ok"], "lengths_needed": needed, "seconds": rel.report["seconds"]}
    return (rel.frame if ok else None), record


def _compact(targets: np.ndarray, assignment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop empty classes and sort targets ascending, renumbering the assignment."""
    used = np.unique(assignment)
    tg = targets[used]
    order = np.argsort(tg, kind="stable")
    remap = np.full(targets.size, -1, dtype=np.int64)
    remap[used[order]] = np.arange(used.size)
    return tg[order], remap[assignment]


def _report(frame0: Frame, frame: Frame, surface, targets, assignment, tol, angles, extra) -> tuple[dict, ...]:
    lens = metrics.strut_lengths(frame)
    err = lens - targets[assignment]
    aerr = np.abs(err)
    _, _, dev = surface.closest_point(frame.nodes)
    disp = frame.nodes - frame0.nodes
    q = metrics.quality(frame, surface, angles)
    within = aerr <= tol
    worst = np.argsort(-aerr, kind="stable")[:10]
    counts = np.bincount(assignment, minlength=targets.size)
    rep = {
        "k": int(targets.size),
        "targets": [float(t) for t in targets],
        "counts": [int(c) for c in counts],
        "tol": float(tol),
        "max_length_error": float(aerr.max()),
        "mean_length_error": float(aerr.mean()),
        "within_tol": float(within.mean()),
        "struts_outside_tol": int((~within).sum()),
        "worst_struts": [{"strut": int(s), "error": float(err[s])} for s in worst if not within[s]],
        "variations": metrics.variations(lens, tol),
        "deviation_mean": float(dev.mean()),
        "deviation_max": float(dev.max()),
        "displacement": metrics.displacement(frame.nodes, frame0.nodes),
        # the cells' total area, at the start and now: a free boundary may shrink the frame
        "cell_area_start": metrics.cell_area(frame0),
        "cell_area": metrics.cell_area(frame),
        "angle_min": q["angle_min"],
        "angle_max": q["angle_max"],
        "quality": q,
        "envelope_ok": bool(q["ok"]),
    }
    rep.update(extra)
    return rep, err, dev, disp


def rationalize(
    frame: Frame,
    surface,
    lengths: int | None = 3,
    tol: float = 0.1,
    boundary: str = "slide",
    *,
    method: str = "solve",
    cluster: str = "kmeans",
    targets=None,
    fix_targets: bool = False,
    angles: tuple[float, float] = metrics.DEFAULT_ANGLES,
    max_iter: int | None = None,
    callback: Callable[[dict], None] | None = None,
    precision: float = 1e-4,
    margin: float = 1.0,
    reassign: bool = True,
    schedule=None,
    restarts: int = 6,
    tighten: bool = True,
    relaxed_start: bool | None = None,
) -> Rationalization:
    """Bring every strut of ``frame`` to one of K standard lengths, keeping the nodes near ``surface``.

    Parameters
    ----------
    frame : Frame, nodes on (or near) the surface
    surface : NurbsSurface
    lengths : int
        K, the number of standard lengths (ignored with ``cluster="cover"`` or given ``targets``): at most K —
        fewer where the lengths of a pass's start already fit fewer targets within ``tol``.
    tol : float
        Every strut must end within ``tol`` of its target (surface units; default 0.1 mm).
    boundary : {"fixed", "slide", "free"}
        Boundary nodes: unmoved; on their boundary iso-line (corners fixed); anywhere in the domain. The
        ``thesis`` method fixes the seed's own boundary and ignores this.
    method : {"solve", "thesis"}
    cluster : {"kmeans", "sort", "range", "cover"}
        How the initial targets are chosen (:func:`hexframe.cluster.cluster`).
    targets : (K,) float, optional
        Given stock lengths (instead of clustering); held fixed with ``fix_targets=True``.
    fix_targets : bool
        Hold the targets; otherwise the solver moves them with the nodes.
    angles : (min, max) degrees, the node-angle envelope
    max_iter : int, optional
        ``solve``: Levenberg-Marquardt iterations over all stages of one pass (default 250); ``thesis``: sweeps
        (default 20000).
    callback : callable, optional
        Called with a progress dict (stage, iteration, cost) after every iteration; stage is the schedule's
        stage index, "relaxed start" in a relaxation of the input (see ``relaxed_start``) or "interior point"
        in the interior-point pass (see ``restarts``).
    precision : float
        ``solve``: the polish drives every ``|L - t|`` below ``precision`` (default 1e-4, surface units).
    margin : float
        ``solve``: the envelope is solved for ``[min + margin, max - margin]`` degrees.
    reassign : bool
        ``solve``: in the soft stages (length weight <= 1) every strut takes its nearest target at every
        evaluation; each stiffer stage starts from the nearest targets and holds them (otherwise the initial
        clustering's assignment is kept throughout).
    schedule : sequence of (length weight, angle weight, on_surface, share of max_iter[, ftol]), optional
        ``solve``: the continuation stages (default ``DEFAULT_SCHEDULE``); closeness has weight 1. The optional
        fifth entry is the stage's ftol: it stops when an iteration lowers its cost by less than this fraction
        (default 1e-10); every stage also stops once its cost is at most ``precision**2 / 2``.
    restarts : int
        ``solve``: when a pass misses the tolerance or the envelope — or meets them with a worst deviation
        above ``precision`` that still falls by more than 5% from feasible pass to feasible pass — run the
        schedule again from its result (re-clustering its lengths) up to this many times; the best pass is
        returned. The first pass that misses from an input outside the quality envelope is followed, if
        another pass is allowed, by one from the input relaxed on the surface (:func:`hexframe.relax`,
        ``equalize``, the same boundary and angles, one pass's iteration budget) where that relaxation meets
        the envelope (``report["relaxed_start"]``: the pass it starts, None if it was not used; its iterations,
        which ``report["iterations"]`` counts too; whether it met the envelope; ``lengths_needed``, the cover
        count of its lengths at ``tol``; None if no relaxation ran). The
        first pass that folds a cell (self-intersecting or inverted) is followed, if another pass is allowed,
        by one from the input (or its relaxation) instead, and from then on every stage holds each cell corner
        convex (``report["convex_cells_from_pass"]``, None if no pass did). The first pass that misses
        otherwise (no fold, or after the convex pass) from a start (the input or its relaxation) strictly inside
        the envelope is followed, if another pass is allowed, by an interior-point pass from that start
        (:mod:`hexframe.solve_lifted`: every strut within half of ``tol`` of its target plus a shared excess
        driven to 0 — 0.35 ``tol`` in a round that weighs the nodes' movement, so that each class spans at most
        0.95 ``tol`` —, every node angle inside ``angles`` and every cell corner's turn as constraints, the sum of
        squared offsets from the surface minimised; with a free boundary the free targets' strut-weighted mean
        stays within 1 % of its start). Its report is ``report["interior_point_pass"]`` (None if none ran) and
        the pass's record in ``report["stages"]`` when it is the best; a feasible interior-point pass is
        tightened and ends the passes — unless, with a free boundary, it leaves a node more than 10 ``tol`` off
        the surface: then it runs once more from the same start with the mean held within 5 %, and the better
        of the two is kept (``report["wider_scale"]``: that pass, its result and whether it was adopted; None
        if it did not run). With a free boundary, a start strictly inside the envelope whose lengths
        do not fit their targets yet and 3,000 nodes or more, the interior-point pass is the first (there the
        first LM pass missed on 5 of the 6 frames measured, docs/rationalize.md); so it is with a sliding
        boundary from a start with every node angle half of ``START_ROOM`` inside the envelope (a
        relaxation in :func:`start_angles`: hex 70 x 70, 12.9 s against 81.2 s for the LM pass).
        With a free boundary (clustered targets, or one given target) the input is relaxed first (with
        ``target_length`` the target if it is held) — a converged free relaxation makes every length equal on
        the surface, which one target fits — unless its lengths already fit K targets (one for ``cover`` or a
        given target) within ``tol``; the first pass starts from the relaxation where that meets the envelope
        and its lengths fit those targets, from the input otherwise. See ``relaxed_start``.
    tighten : bool
        ``solve``: when a pass meets the tolerance and the envelope but leaves a node more than 1e-3 off the
        surface, spend the tolerance on the surface: minimise the nodes' offsets with every strut within
        ``tol - precision`` of its target and every node angle inside ``angles`` (a primal-dual interior point;
        the assignment stays, the targets move unless held). It runs on the first such pass (no more passes
        if it brings every node within 1e-3), on the wider-scale interior-point pass (see ``restarts``) and,
        if a later pass is better, on the best one. Kept when it
        lowers the worst deviation; ``report["tighten"]`` says what it did (``after_pass``: which pass). The
        lengths then sit anywhere within the tolerance, not at the targets exactly.
    relaxed_start : bool, optional
        ``solve``: None (the default) relaxes the input where ``restarts`` says (a free boundary; a sliding
        one from outside the envelope with K > 1, before the first pass; and after a first pass missed from
        outside the envelope); True starts the first pass from the input relaxed, whatever K and the boundary
        (from the input itself where the relaxation misses the envelope); False never relaxes (every pass
        starts from the input or from the last pass).

    Returns
    -------
    Rationalization

    Raises
    ------
    SettingsError
        Unknown method, cluster or boundary mode; non-positive ``tol`` or K; bad targets or angles;
        ``method="thesis"`` on a frame without the seed grid.
    """
    t_start = time.perf_counter()
    t = _check_settings(frame, lengths, tol, boundary, method, cluster, targets, angles, precision)
    if relaxed_start not in (None, True, False):
        raise SettingsError(f"relaxed_start: expected None, True or False, got {relaxed_start!r}")
    lens0 = metrics.strut_lengths(frame)
    stuck = immovable_struts(frame, surface, boundary) if method == "solve" else np.zeros(lens0.size, dtype=bool)
    pins = _pins(lens0[stuck], lengths, t, cluster, targets)

    def clustering(lens: np.ndarray) -> Clustering:  # solve: at most K targets, no more than the lengths need
        return _initial_clustering(lens, _fewest(lens, lengths, t, cluster, targets, pins), t, cluster, targets,
                                   pins, stuck)

    clus = clustering(lens0) if method == "solve" else _initial_clustering(lens0, lengths, t, cluster, targets,
                                                                           pins, stuck)
    if method == "thesis":
        from .release import release

        if targets is not None:
            mids = 0.5 * (clus.targets[1:] + clus.targets[:-1])
            edges = np.concatenate([[-np.inf], mids, [np.inf]])
        else:
            edges = clus.edges

        out = release(frame, surface, clus.targets, edges, max_sweeps=20000 if max_iter is None else int(max_iter),
                      callback=callback)
        nodes = out["nodes"]
        uv, _, _ = surface.closest_point(nodes)
        new = frame.with_nodes(nodes, uv)
        tg, assign = _compact(clus.targets, out["assignment"])
        extra = {"method": "thesis", "cluster": clus.method, "boundary": "seed (pairs not released fixed)",
                 "iterations": out["sweeps"], "solver_converged": out["converged"], "reason": out["reason"],
                 "released_struts": int(out["released"].sum())}
    else:
        current, clus_a, best, last_dev, total_iters = frame, clus, None, None, 0
        convex_from = None  # the pass from which the stages hold every cell convex
        origin, clus_origin = frame, clus  # where restarts from the input start, and its clustering
        # the relaxation's record; whether a relaxed start was considered (False: never one)
        relaxed, input_checked = None, relaxed_start is False
        budget = 250 if max_iter is None else int(max_iter)
        tightened, tightened_pass = {"ran": False}, None
        one = np.size(targets) == 1 if targets is not None else lengths == 1 and cluster != "cover"
        # the targets a free relaxation's lengths must fit: K; 1 for one given target or for cover; None (no
        # relaxed start by default) for several given targets
        asked = 1 if one or (targets is None and cluster == "cover") else (lengths if targets is None else None)

        def clustered(start: Frame) -> tuple[Frame, Clustering]:  # a relaxed start and its starting targets
            return start, clustering(metrics.strut_lengths(start))

        free_first = (relaxed_start is None and boundary == "free" and asked is not None
                      and cover_count(lens0, t) > asked)
        # a sliding frame outside the envelope (the seed's grid), K > 1: the passes start from its relaxation, as
        # they did after a first pass missed, and as hexframe run does (thesis K = 3 slide from twelve starts
        # moved by 1e-13: 118-387 iterations from the grid, the relaxation's 87 + 97 every time; K = 2 mean
        # 6.8 s against 10.0). One length stays with the grid: from the relaxation it ended 4.3-4.4 mm off the
        # surface at num = 20 and 30, from the grid on it (docs/rationalize.md, session 18)
        slide_first = (relaxed_start is None and boundary == "slide" and not one
                       and not metrics.quality(frame, surface, angles)["ok"])
        if relaxed_start or free_first or slide_first:
            # a free boundary: the relaxation makes every length equal on the surface where it converges, which
            # one target fits (and so K): the passes start from it where it did (it met the envelope and its
            # lengths fit the targets asked), otherwise from the input
            given = float(np.ravel(targets)[0]) if one and targets is not None and fix_targets else None
            start, relaxed = _relaxed_input(frame, surface, boundary, angles, budget, 1, callback, t, given,
                                            asked if free_first else None)
            total_iters, input_checked = relaxed["iterations"], True
            if start is not None:
                current, clus_a = origin, clus_origin = clustered(start)

        def held_for(tg_c: np.ndarray) -> np.ndarray:  # the targets a solve keeps: all if fixed, else the pins
            return np.full(tg_c.size, True) if fix_targets else np.isin(tg_c, pins)

        # the pass chosen to be the interior-point one (solve_lifted); the start of each that ran, by pass; the
        # record of its run with the wider scale (None: none)
        lifted_at, lifted_starts, widened = None, {}, None
        if frame.n_nodes >= _LIFTED_FIRST_FROM and _starts_lifted(origin, surface, boundary, angles):
            # unless the start already fits its targets (a one-length relaxation: the LM pass only polishes it,
            # 0.2 s against 1.4 s on dome hex 40 x 40)
            misfit = metrics.strut_lengths(origin) - clus_origin.targets[clus_origin.assignment]
            lifted_at = 0 if np.abs(misfit).max() > t else None

        def tighten_entry(entry) -> tuple[dict, tuple]:
            """Spend the tolerance on the surface from a pass's ``entry`` (merit, frame, targets, assignment,
            figures, pass index): the record and the entry, replaced by the result if that is better."""
            nonlocal total_iters
            merit, cand, tg_c, assign_c, info_c, att = entry
            start = lifted_starts.get(att)  # an interior-point pass's: its corner-turn and scale bounds are kept
            out = _tighten(cand, surface, tg_c, assign_c, boundary=boundary, held_targets=held_for(tg_c),
                           band=t - precision, angles=angles, max_iter=_TIGHTEN_ITER, convex=start,
                           mean_bounds=None if start is None else info_c["stages"][0]["interior_point"]["mean_bounds"])
            done = {"ran": out is not None, "deviation_max_before": float(merit[2]), "after_pass": att + 1}
            if out is None:
                done["reason"] = "the best pass is not strictly inside the band and the envelope"
                return done, entry
            new_c = frame.with_nodes(out[0], out[1])
            tg_t, assign_t = _compact(out[2], assign_c)  # the targets, ascending again: free ones may cross
            rep_t = _report(frame, new_c, surface, tg_t, assign_t, t, angles, {})[0]
            better = rep_t["struts_outside_tol"] == 0 and rep_t["envelope_ok"] and rep_t["deviation_max"] < merit[2]
            done.update(out[3], deviation_max_after=rep_t["deviation_max"], adopted=bool(better))
            total_iters += out[3]["iterations"]
            if better:
                return done, ((False, 0, rep_t["deviation_max"]), new_c, tg_t, assign_t, info_c, att)
            return done, entry

        def tighten_best() -> dict:
            """:func:`tighten_entry` on the best pass so far; ``best`` takes the result if better."""
            nonlocal best
            done, best = tighten_entry(best)
            return done

        for attempt in range(int(restarts) + 1):
            solved = None
            if attempt == lifted_at:
                solved = _lifted(current, surface, clus_a, boundary=boundary, held_targets=held_for(clus_a.targets),
                                 tol=t, angles=angles, max_iter=_LIFTED_ITER,
                                 scale_share=SCALE_SHARE if widened is None else WIDE_SCALE_SHARE, callback=callback)
                if solved is not None:
                    lifted_starts[attempt] = current
            if solved is None:
                solved = _solve(
                    current, surface, clus_a, boundary=boundary, held_targets=held_for(clus_a.targets), angles=angles,
                    margin=margin, precision=precision, max_iter=budget,
                    reassign=reassign, schedule=DEFAULT_SCHEDULE if schedule is None else tuple(schedule),
                    convex=convex_from is not None, callback=callback)
            x, uv, tg_all, assign_all, info = solved
            total_iters += info["iterations"]
            runs = attempt + 1
            cand = frame.with_nodes(x, uv)
            tg_c, assign_c = _compact(tg_all, assign_all)
            rep_c = _report(frame, cand, surface, tg_c, assign_c, t, angles, {})[0]
            q = rep_c["quality"]
            folded = q["self_intersecting_cells"] + q["inverted_cells"]
            # infeasible first, then the count of what misses (struts, angles, folded cells), then the deviation
            merit = (not (rep_c["struts_outside_tol"] == 0 and rep_c["envelope_ok"]),
                     rep_c["struts_outside_tol"] + q["angle_violations"] + folded, rep_c["deviation_max"])
            before, entry = best, (merit, cand, tg_c, assign_c, info, attempt)
            if best is None or merit < best[0]:
                best = entry
            if attempt in lifted_starts and widened is not None:  # the wider scale's pass: tightened, then compared
                done = {"ran": False}
                if tighten and not merit[0] and merit[2] > _TIGHTEN_ABOVE:
                    done, entry = tighten_entry(entry)
                best = entry if entry[0] < before[0] else before
                widened.update(converged=not entry[0][0], deviation_max=float(entry[0][2]), adopted=best is entry)
                if best is entry:
                    tightened, tightened_pass = done, attempt
                break
            if not merit[0]:  # feasible: go on only while the worst deviation still falls by more than 5%
                if merit[2] <= precision or (last_dev is not None and merit[2] >= 0.95 * last_dev):
                    break
                if attempt in lifted_starts:  # its deviation is already least for its band: the tightening's turn
                    if tighten and tightened_pass is None and merit[2] > _TIGHTEN_ABOVE and best[5] == attempt:
                        tightened, tightened_pass = tighten_best(), attempt
                    if (best[0][2] > _WIDEN_ABOVE * t and attempt < int(restarts)
                            and info["stages"][0]["interior_point"]["mean_bounds"] is not None):
                        # still far off the surface: once more from its start, the scale held less tightly
                        widened = {"pass": attempt + 2, "scale_share": WIDE_SCALE_SHARE,
                                   "deviation_max_before": float(best[0][2])}
                        lifted_at, current, clus_a = attempt + 1, origin, clus_origin
                        continue
                    break
                # the first feasible pass off the surface: the tightening may bring it on (then no more passes)
                if tighten and tightened_pass is None and merit[2] > _TIGHTEN_ABOVE and best[5] == attempt:
                    tightened, tightened_pass = tighten_best(), attempt
                    if best[0][2] <= _TIGHTEN_ABOVE:
                        break
                last_dev = merit[2]
            if merit[0] and not input_checked and attempt < int(restarts):
                # the first pass to miss: from an input outside the envelope, start again from the input relaxed
                # on the surface (lengths equal, the envelope met), as hexframe run does
                input_checked = True
                if not metrics.quality(frame, surface, angles)["ok"]:
                    start, relaxed = _relaxed_input(frame, surface, boundary, angles, budget, attempt + 2, callback,
                                                    t)
                    total_iters += relaxed["iterations"]
                    if start is not None:
                        current, clus_a = origin, clus_origin = clustered(start)
                        if folded and convex_from is None:
                            convex_from = attempt + 1
                        continue
            if folded and convex_from is None and attempt < int(restarts):
                # a cell folded over (node angles cannot see it: a reflex corner of 200 degrees has a node angle
                # of 160): start again from the input, the stages now holding every cell convex
                convex_from, current, clus_a = attempt + 1, origin, clus_origin
                continue
            if merit[0] and lifted_at is None and attempt < int(restarts) and _inside(origin, surface, angles):
                # the first pass to miss from a start inside the envelope without folding a cell (or after the
                # convex pass): one interior-point pass from that start, every strut's band, node angle and cell
                # corner a constraint (hex 50 x 97, K = 3 free, a held-scale relaxation: 7 LM passes missed in
                # 216 s; now the second pass, this one, meets it in 65 + 28 iterations, 131 s for the whole run)
                lifted_at, current, clus_a = attempt + 1, origin, clus_origin
                continue
            # warm restart from this result: re-cluster its lengths (or keep the given targets)
            current = cand
            lens_c = metrics.strut_lengths(cand)
            if targets is None:
                clus_a = clustering(lens_c)
            else:
                clus_a = _initial_clustering(lens_c, lengths, t, cluster, clus.targets if fix_targets else tg_c)
        if tighten and not best[0][0] and best[0][2] > _TIGHTEN_ABOVE and best[5] != tightened_pass:
            tightened = tighten_best()  # the best pass is another than the one tightened (or none was)
        _, new, tg, assign, info, attempt = best
        extra = {"method": "solve", "cluster": clus.method, "boundary": boundary, **info,
                 "iterations": total_iters, "passes": runs, "best_pass": attempt + 1, "tighten": tightened,
                 "convex_cells_from_pass": None if convex_from is None else convex_from + 1,
                 "interior_point_pass": min(lifted_starts) + 1 if lifted_starts else None,
                 "wider_scale": widened,
                 "relaxed_start": relaxed,
                 "immovable_struts": int(stuck.sum()),
                 "immovable_targets": cover_count(lens0[stuck], t),
                 "pinned_targets": [float(p) for p in pins]}
    report, err, dev, disp = _report(frame, new, surface, tg, assign, t, angles, extra)
    met = report["struts_outside_tol"] == 0 and report["envelope_ok"]
    if method == "thesis":
        report["converged"] = bool(met and out["converged"])
    else:
        report["converged"] = bool(met)
        if met:
            report["reason"] = "every strut within tol and the envelope holds"
        else:
            why = []
            if report["struts_outside_tol"]:
                why.append(f"{report['struts_outside_tol']} strut(s) outside tol "
                           f"(worst {report['max_length_error']:.4g})")
            if not report["envelope_ok"]:
                why.append("quality envelope violated")
            held = immovable_reason(report)
            if held:
                why.append(held)
            report["reason"] = "; ".join(why)
    report["seconds"] = time.perf_counter() - t_start
    log.info("rationalize(%s): K=%d, max |L-t| %.3g, deviation max %.3g, %s", method, tg.size,
             report["max_length_error"], report["deviation_max"], report["reason"])
    return Rationalization(new, tg, assign, report, dev, disp, err)
