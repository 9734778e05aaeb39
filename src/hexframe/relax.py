"""Relaxation on the surface: nodes move in (u, v), so they stay exactly on the surface (x = S(u, v)).

Two methods:

``thesis``
    The seed's ``D_R()`` (Appendix IV): each updated node's (u, v) becomes the average of its three
    neighbours' (u, v), weighted by the three strut lengths, iterated to its fixed point (see docs/relax.md for
    every reading of the seed made).
``equalize``
    A bounded Levenberg-Marquardt least-squares fit of every strut length to one common length (a free
    variable, or the user's ``target_length``) over the parameters of every movable node, with the quality
    envelope (node angles, convex and non-inverted cells, nodes inside the domain): a feasibility phase (hinges,
    and where they stall a lifted interior-point phase one) and an exterior-penalty warm start reach it, a
    primal-dual interior point (:mod:`hexframe.interior`) then holds it as constraints while the lengths are
    equalised, bounds keep the domain.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from . import envelope as env
from . import metrics, pardiso
from .checks import angle_range, positive_int, positive_number
from .errors import SettingsError
from .frame import Frame
from .interior import IPSettings, interior_point
from .metrics import DEFAULT_ANGLES
from .optim import LMResult, LMSettings, levenberg_marquardt, resolve_solver

__all__ = ["relax", "RelaxResult", "METHODS", "BOUNDARY_MODES", "held_parameters"]

log = logging.getLogger("hexframe")

METHODS = ("equalize", "thesis")
BOUNDARY_MODES = ("fixed", "slide", "free")

_DIRECT_LIMIT = 5_000  # unknowns: above this the damped normal equations are solved by CG, not sparse LU
_CG_RTOL = 3e-2  # relative residual of the inexact (CG) steps: 1e-3 costs twice the time for the same progress
# warm start: weights of the exterior envelope penalty, in turn. One stage: (0.3, 1, 3, 10) spent 33 of 76 LM
# iterations at 1e5 nodes (50 s) on the heavier three for 5 interior-point iterations; a lighter single weight
# (0.2, 0.3) let the thesis case's free boundary shrink the frame to half its strut length (docs/relax.md)
_PENALTY_WEIGHTS = (0.5,)
_FEASIBILITY_FTOL = 1e-6  # the feasibility phase's stall test (ftol 1e-3 stopped it short on hex 30 x 15 free)
# iterations at most of the feasibility hinges before the lifted phase takes over (the thesis case needs 11-15;
# from a nudged slide result they once crawled through all 300 of the budget, still outside)
_FEASIBILITY_ITER = 100
_PENALTY_ITER = 60  # iterations at most per warm-start penalty weight
# barrier parameter of the interior-point phase, first and last, times the squared mean strut length (so
# 10.5 and 1e-8 mm^2 on the thesis case; the first is capped by the cost per slack). 4e-3 against 4e-4: thesis
# fixed / slide 66 / 81 iterations against 69 / 87 (std 3.164 / 0.321 mm against 3.186 / 0.330), 15 frames
# 796 iterations against 909, the 10^5-node fixed run 185 against 193 (docs/relax.md, session 23)
_MU0 = 4e-3
_MU_MIN = 4e-12
# the interior point stops at mu_min once a Newton step would lower the cost by less than this fraction: 1e-4
# took the fixed thesis case from 37 interior iterations to 251 for std 3.239 -> 3.237 mm
_IP_TOL = 1e-3
_BACK_OFF = 0.9  # fraction of the way to the envelope's edge where the interior-point phase starts


@dataclass(frozen=True, eq=False)
class RelaxResult:
    """The outcome of :func:`relax`.

    frame : Frame, the relaxed frame (nodes on the surface, same topology and row numbers)
    report : dict, JSON-serialisable summary (before/after lengths, angles, envelope, iterations, timing)
    movement : (n,) float, 3D distance each node moved (surface units)
    history : list of float, the optimiser's cost after each accepted iteration (all phases)
    """

    frame: Frame
    report: dict[str, Any]
    movement: np.ndarray
    history: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        m = np.array(self.movement, dtype=np.float64, copy=True)
        m.setflags(write=False)
        object.__setattr__(self, "movement", m)

    def __repr__(self) -> str:  # the figures a notebook wants at a glance; the arrays and report are attributes
        r, (b, a) = self.report, (self.report["before"], self.report["after"])
        return (f"RelaxResult(frame={self.frame!r}, method={r['method']!r}, boundary={r['boundary']!r}, "
                f"std {b['std']:.4g} -> {a['std']:.4g}, variations at {r['tol']:g}: {b['variations']} -> "
                f"{a['variations']}, node angles {a['angle_min']:.1f}-{a['angle_max']:.1f} deg, envelope "
                f"{'held' if r['envelope_ok'] else 'missed'}, converged={bool(r['converged'])}, "
                f"{r['iterations']} iterations)")


# ----------------------------------------------------------------------------------------------- settings
def _check_angles(angles) -> tuple[float, float]:
    lo, hi = angle_range(angles)
    if hi - lo < 2.0:
        raise SettingsError(f"angles: the range {angles!r} is narrower than 2 degrees; no honeycomb fits it")
    return lo, hi


def _check_warm_starts(warm_starts, span: float) -> tuple[float, ...]:
    try:
        if isinstance(warm_starts, str | bytes):
            raise TypeError
        out = tuple(float(m) for m in warm_starts)
    except (TypeError, ValueError):
        raise SettingsError(f"warm_starts: expected a sequence of margins in degrees, got {warm_starts!r}") from None
    if not out or not all(math.isfinite(m) and 0.0 <= m < 0.5 * span for m in out):
        raise SettingsError(f"warm_starts: expected one or more margins in [0, {0.5 * span:g}) degrees (half the "
                            f"angle range), got {warm_starts!r}")
    return out


# ----------------------------------------------------------------------------------------------- boundary
def held_parameters(frame: Frame, surface, boundary: str) -> np.ndarray:
    """Which node parameters a relaxation holds: (n, 2) bool, columns u and v.

    ``fixed``: both parameters of every boundary node. ``free``: none. ``slide``: a boundary node holds the
    parameter that puts it on its boundary iso-line and slides along the other; a node on two iso-lines
    (a corner) holds both. The iso-lines are the domain's edges for layout "hex" (u = u0, u = u1, v = v0,
    v = v1, within 1e-9 of the domain size) and, for layout "thesis", the seed grid's extreme columns and
    rows: a boundary node in the first or last grid column p holds u, in the first or last row q holds v.
    A boundary node on no iso-line (a frame from elsewhere) holds both.
    """
    if boundary not in BOUNDARY_MODES:
        raise SettingsError(f"boundary: unknown mode {boundary!r}; choose one of {', '.join(BOUNDARY_MODES)}")
    n = frame.n_nodes
    b = np.asarray(frame.boundary, dtype=bool)
    if boundary == "free":
        return np.zeros((n, 2), dtype=bool)
    if boundary == "fixed":
        return np.column_stack([b, b])
    if frame.layout == "thesis" and frame.grid is not None:
        p, q = frame.grid[:, 0], frame.grid[:, 1]
        on_u = b & ((p == p.min()) | (p == p.max()))
        on_v = b & ((q == q.min()) | (q == q.max()))
    else:
        (u0, u1), (v0, v1) = surface.domain
        eu = 1e-9 * max(1.0, abs(u1 - u0))
        ev = 1e-9 * max(1.0, abs(v1 - v0))
        u, v = frame.uv[:, 0], frame.uv[:, 1]
        on_u = b & ((np.abs(u - u0) <= eu) | (np.abs(u - u1) <= eu))
        on_v = b & ((np.abs(v - v0) <= ev) | (np.abs(v - v1) <= ev))
    lost = b & ~on_u & ~on_v
    corner = on_u & on_v
    return np.column_stack([on_u | corner | lost, on_v | corner | lost])


# ----------------------------------------------------------------------------------------------- thesis
def _thesis_sets(frame: Frame) -> tuple[np.ndarray, np.ndarray, str]:
    """The nodes the seed's D_R() updates and their three neighbours: (k,) and (k, 3) node ids, a rule name.

    Raises SettingsError for frames not of layout "thesis" (no seed grid to read the rule from).
    """
    if frame.layout == "thesis" and frame.grid is not None:
        p, q = frame.grid[:, 0].astype(np.int64), frame.grid[:, 1].astype(np.int64)
        num = int(frame.params["num"]) if "num" in frame.params else int(p.max()) + 2
        size = max(num, int(p.max()) + 2, int(q.max()) + 2)
        index = np.full((size, size), -1, dtype=np.int64)
        index[p, q] = np.arange(frame.n_nodes)
        # D_R(): p = 1..num-2, q = (p % 2) * 2 + 1 step 4 below num - 1, with p > 1, p < num-2, q < num-3, q > 0
        first = (q - (p % 2) * 2 - 1) % 4 == 0
        sel = first & (p > 1) & (p < num - 2) & (q < num - 3) & (q > 0) & (q < num - 1)
        mov = np.flatnonzero(sel)
        pm, qm = p[mov], q[mov]
        nbr = np.column_stack([index[pm - 1, qm - 1], index[pm, qm + 1], index[pm + 1, qm - 1]])
        if np.any(nbr < 0):
            bad = int(mov[np.argmax((nbr < 0).any(axis=1))])
            raise SettingsError(f"method 'thesis': node {bad} (grid {frame.grid[bad].tolist()}) lacks a neighbour")
        return mov, nbr, "seed D_R(): grid nodes (p, q) of the loop, neighbours (p-1,q-1), (p,q+1), (p+1,q-1)"
    raise SettingsError(
        f"method 'thesis': the seed's D_R() is defined on its own grid (layout 'thesis', with grid indices); "
        f"this frame has layout {frame.layout!r}. Use method='equalize', or tessellate with layout='thesis'"
    )


def _relax_thesis(frame: Frame, surface, max_iter: int, xtol: float, callback) -> dict[str, Any]:
    mov, nbr, rule = _thesis_sets(frame)
    uv = np.array(frame.uv, dtype=np.float64)
    x = surface.evaluate(uv[:, 0], uv[:, 1])  # calcpos() of every node
    converged, reason, it, step = False, "iteration limit", 0, float("inf")
    for it in range(1, max_iter + 1):
        if mov.size == 0:
            converged, reason, it = True, "no node to move", 0
            break
        # L1..L3 from the positions before the sweep (display() recomputes them after D_R())
        lengths = np.linalg.norm(x[nbr] - x[mov][:, None, :], axis=2)  # (k, 3)
        new = np.einsum("kj,kjc->kc", lengths, uv[nbr]) / lengths.sum(axis=1)[:, None]
        step = float(np.max(np.abs(new - uv[mov])))
        uv[mov] = new
        x[mov] = surface.evaluate(new[:, 0], new[:, 1])
        if callback is not None:
            callback(it, step)
        if step <= xtol:
            converged, reason = True, f"largest uv move {step:.1e} below {xtol:.0e}"
            break
    return {"uv": uv, "nodes": x, "iterations": it, "converged": converged, "reason": reason,
            "moved_nodes": int(mov.size), "rule": rule, "last_uv_move": step, "phases": []}


# ----------------------------------------------------------------------------------------------- equalize
@dataclass(frozen=True)
class _Problem:
    """The equalize least-squares problem over the free node parameters (and the common length)."""

    surface: Any
    uv0: np.ndarray  # (n, 2)
    free: np.ndarray  # (n, 2) bool
    column: np.ndarray  # (n, 2) int, variable of each parameter or -1
    struts: np.ndarray
    tri_angle: np.ndarray  # (k, 3) node angles (centre, j, k)
    orient: np.ndarray  # (k,) +-1, see envelope.sector_orientation
    tri_turn: np.ndarray  # (6c, 3) cell corners (previous, corner, next)
    n_var: int
    target: float | None
    scale: float  # mm: the starting mean strut length (residual units)
    lo: float  # radians: the envelope
    hi: float
    margin: float  # radians: how far inside the envelope the feasibility phase aims
    length_jac: env.JacobianPattern  # every strut (and the common length's column)
    envelope_jac: env.JacobianPattern  # every node angle, then every corner turn
    curvature_jac: env.JacobianPattern  # two rows per strut (its length's curvature, see curvature())
    last: dict = field(default_factory=dict, repr=False)  # see _surface_at

    def uv(self, x: np.ndarray) -> np.ndarray:
        uv = self.uv0.copy()
        uv[self.free] = x[: self.n_var - (1 if self.target is None else 0)]
        return uv

    def _surface_at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """uv (n, 2) at ``x`` and the surface's points and first derivatives there (n, 3) each; the last ``x``'s
        kept, since the interior point asks for the curvature model where it last evaluated the problem."""
        if "x" not in self.last or not np.array_equal(self.last["x"], x):
            uv = self.uv(x)
            self.last.update(x=x.copy(), at=(uv, *self.surface.first_derivatives(uv[:, 0], uv[:, 1], clamp=True)))
        return self.last["at"]

    def _measure(self, x: np.ndarray, exterior: str | None = None) -> dict[str, Any]:
        """Positions, node angles and corner turns at ``x`` with their gradients (lengths: :meth:`_lengths`).

        ``exterior``: how the exterior phases (feasibility, warm start), which may leave the envelope, measure
        node angles. ``"fold"``: a sector found reflex (its struts turn the other way about the normal Su x Sv) measures
        2 pi - theta, so that hinges outside the envelope pull it back instead of pushing it further. Only the
        exterior phases (feasibility, warm start) fold: the test flips where a sector's projection passes 180
        degrees, and on a curved surface the 3D angle there is well below 180 (struts rising out of the tangent
        plane), so folding makes the angle jump (160 -> 200 degrees measured on the thesis surface) and the
        earlier barrier phase stalled on it. Inside the envelope the corner-turn terms already keep cells convex, and
        the raw 3D angle (what ``metrics.quality`` checks) is smooth. ``None``: the 3D angle.
        """
        uv, s, su, sv = self._surface_at(x)
        theta, g_ang = env.angle_terms(s, self.tri_angle)
        if exterior == "fold":
            centre = self.tri_angle[:, 0]
            a = s[self.tri_angle[:, 1]] - s[centre]
            b = s[self.tri_angle[:, 2]] - s[centre]
            reflex = self.orient * np.einsum("ij,ij->i", np.cross(a, b), np.cross(su[centre], sv[centre])) < 0
            theta = np.where(reflex, 2.0 * np.pi - theta, theta)
            g_ang = np.where(reflex[:, None, None], -g_ang, g_ang)
        turn, g_turn = env.turn_terms(uv, self.tri_turn)
        return {"uv": uv, "s": s, "su": su, "sv": sv, "theta": theta, "g_ang": g_ang,
                "turn": turn, "g_turn": g_turn}

    def feasibility(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """Hinges pulling every angle into [lo + margin, hi - margin] and every corner turn above sin(margin)."""
        return self._hinges(self._measure(x, "fold"), self.scale, self.margin)

    def _hinges(self, d: dict[str, Any], weight: float, margin: float) -> tuple[np.ndarray, sp.csr_matrix]:
        """Hinges ``weight (violation)`` pulling angles into [lo + margin, hi - margin] and corner turns above
        sin(margin); rows for every angle and corner, Jacobian rows only where violated."""
        theta, turn = d["theta"], d["turn"]
        lo, hi, tmin = self.lo + margin, self.hi - margin, math.sin(margin)
        r_ang = weight * (np.maximum(lo - theta, 0.0) + np.maximum(theta - hi, 0.0))
        act = np.flatnonzero((theta < lo) | (theta > hi))
        g_ang = env.chain_to_uv(d["g_ang"][act], self.tri_angle[act], d["su"], d["sv"])
        g_ang *= np.where(theta[act] < lo, -weight, weight)[:, None, None]
        r_turn = weight * np.maximum(tmin - turn, 0.0)
        bad = np.flatnonzero(turn < tmin)
        g_turn = d["g_turn"][bad] * -weight
        rows = np.concatenate([act, theta.size + bad])
        return np.concatenate([r_ang, r_turn]), self.envelope_jac.select(rows, np.concatenate([g_ang, g_turn]))

    def _lengths(self, x: np.ndarray, d: dict[str, Any]) -> tuple[np.ndarray, sp.csr_matrix]:
        """Length residuals (relative to the free common length, or minus the target) and their Jacobian."""
        length, g_len = env.strut_terms(d["s"], self.struts)
        if self.target is None:
            mu = float(x[-1])
            r_len = self.scale * (length / mu - 1.0)
            g_len = g_len * (self.scale / mu)
        else:
            mu = self.target
            r_len = length - mu
        g_uv = env.chain_to_uv(g_len, self.struts, d["su"], d["sv"])
        return r_len, self.length_jac(g_uv, None if self.target is not None else -self.scale * length / mu**2)

    def penalty(self, x: np.ndarray, weight: float, margin: float) -> tuple[np.ndarray, sp.csr_matrix]:
        """Lengths plus an exterior hinge penalty on the envelope (the warm start: may end slightly outside)."""
        d = self._measure(x, "fold")
        r_len, j_len = self._lengths(x, d)
        r_env, j_env = self._hinges(d, weight * self.scale, margin)
        return np.concatenate([r_len, r_env]), sp.vstack([j_len, j_env], format="csr")

    def constrained(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray, sp.csr_matrix]:
        """Length residuals and the envelope as constraints for :func:`hexframe.interior.interior_point`: r, J,
        c = [node angles (k,), corner turns (6c,)] and dc/dx (see :meth:`constraint_bounds`)."""
        d = self._measure(x)
        r_len, j_len = self._lengths(x, d)
        return (r_len, j_len, *self._envelope(d))

    def constrained_values(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """r and c of :meth:`constrained` without their Jacobians, the same values bit for bit (the interior
        point's line-search trials: a free boundary's steps were cut back ~5 times per iteration)."""
        uv = self.uv(x)
        s = self.surface.evaluate(uv[:, 0], uv[:, 1], clamp=True)
        length = metrics.lengths(s, self.struts)
        r_len = self.scale * (length / float(x[-1]) - 1.0) if self.target is None else length - self.target
        theta, _ = env.angle_terms(s, self.tri_angle, gradients=False)
        turn, _ = env.turn_terms(uv, self.tri_turn, gradients=False)
        return r_len, np.concatenate([theta, turn])

    def _envelope(self, d: dict[str, Any]) -> tuple[np.ndarray, sp.csr_matrix]:
        """c = [node angles (k,), corner turns (6c,)] and dc/dx from a :meth:`_measure` dict."""
        g_ang = env.chain_to_uv(d["g_ang"], self.tri_angle, d["su"], d["sv"])
        return np.concatenate([d["theta"], d["turn"]]), self.envelope_jac(np.concatenate([g_ang, d["g_turn"]]))

    def curvature(self, x: np.ndarray) -> sp.csr_matrix:
        """G (2m, n_var) with G^T G = sum_s |r_s| d2 r_s: a positive semidefinite model of the length residuals'
        curvature, which Gauss-Newton leaves out (through the surface's first derivatives only), for the warm
        starts' LM and the interior point (not the envelope's curvature: docs/relax.md, session 10).

        A honeycomb has 1.5 struts per node against 2 parameters, so its lengths leave about n / 2 directions
        (its mechanisms) flat to first order: J^T J is singular there, and the steps along them grew until the
        lengths' second order made the merit rise and the line search cut them. With the model in the interior
        point alone the thesis case took 46 / 99 / 50 interior iterations (fixed / slide / free) instead of
        88 / 105 / 31 and hex 70 x 70 86 / 113 / 75 instead of 165 / 206 / 146, each run ending on the Newton
        decrement instead of a stall; in the warm starts too, the whole runs took 87 / 94 / 62 iterations
        instead of 128 / 159 / 104. |r| rather than the closer max(r, 0) (also semidefinite): 70 x 70 took
        86 / 130 / 81 interior iterations with it."""
        _, s, su, sv = self._surface_at(x)
        length = metrics.lengths(s, self.struts)
        if self.target is None:  # r = scale (L / mu - 1): d r / d L = scale / mu
            slope = self.scale / float(x[-1])
            weight = np.abs(slope * length - self.scale) * slope
        else:
            weight = np.abs(length - self.target)
        rows = env.length_curvature(s, self.struts, weight).reshape(-1, 2, 3)
        return self.curvature_jac(env.chain_to_uv(rows, np.repeat(self.struts, 2, axis=0), su, sv))

    def lifted(self, z: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix, np.ndarray, sp.csr_matrix]:
        """The feasibility problem as an interior point's phase one: z = (the node parameters, t), the envelope
        widened by t on both sides (c + t >= lower bounds, c - t <= upper bounds; radians for angles, a sine for
        corner turns) and one residual ``scale (t + margin)``, so that t falls towards -margin: every angle
        margin inside. Any start is strictly inside once t exceeds its worst violation. Returns r, J, c, A as
        :meth:`constrained` (bounds: :meth:`lifted_bounds`)."""
        nodes, t = z[:-1], float(z[-1])
        x = nodes if self.target is not None else np.append(nodes, self.scale)  # the common length: unused
        c, a = self._envelope(self._measure(x))
        a = a[:, : nodes.size]
        ones = sp.csr_matrix(np.ones((c.size, 1)))
        jac_c = sp.vstack([sp.hstack([a, ones]), sp.hstack([a, -ones])], format="csr")
        jac_r = sp.csr_matrix(([self.scale], ([0], [z.size - 1])), shape=(1, z.size))
        return np.array([self.scale * (t + self.margin)]), jac_r, np.concatenate([c + t, c - t]), jac_c

    def lifted_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of :meth:`lifted`'s c (its first half bounded below, its second above)."""
        c_lo, c_hi = self.constraint_bounds()
        return (np.concatenate([c_lo, np.full(c_lo.size, -np.inf)]),
                np.concatenate([np.full(c_hi.size, np.inf), c_hi]))

    def constraint_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of :meth:`constrained`'s c: angles in [lo, hi], corner turns above 0."""
        k, t = self.tri_angle.shape[0], self.tri_turn.shape[0]
        return (np.concatenate([np.full(k, self.lo), np.zeros(t)]),
                np.concatenate([np.full(k, self.hi), np.full(t, np.inf)]))

    def worst(self, x: np.ndarray) -> dict[str, float]:
        """Largest length residual (mm) and the smallest slacks to the envelope (degrees; corner-turn sine)."""
        d = self._measure(x)
        mu = float(x[-1]) if self.target is None else self.target
        return {
            "length": float(np.max(np.abs(env.strut_terms(d["s"], self.struts)[0] - mu), initial=0.0)),
            "angle_slack_low_deg": float(np.degrees(np.min(d["theta"] - self.lo, initial=np.pi))),
            "angle_slack_high_deg": float(np.degrees(np.min(self.hi - d["theta"], initial=np.pi))),
            "corner_turn_min": float(np.min(d["turn"], initial=1.0)),
        }

    def strictly_inside(self, x: np.ndarray) -> bool:
        """Every node angle strictly inside (lo, hi), every cell corner convex and every cell wound once round
        (the interior point keeps that: a winding can only change through a corner turn of 0 or 180 degrees,
        where the turn's sine, a constraint, is 0). Values only: the bisection of
        :func:`_furthest_inside` calls this 30 times, and at 1e5 nodes a call took 0.27 s with the gradients,
        0.15 s without (the same values, so the same results)."""
        theta, turn = self.envelope_values(x)
        uv = self.uv(x)
        simple = np.abs(env.turn_windings(uv, self.tri_turn) - 1.0) < 0.5  # convex corners, yet folded: wound twice
        return bool(np.all(theta > self.lo) and np.all(theta < self.hi) and np.all(turn > 0.0) and np.all(simple))

    def envelope_values(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Node angles (k,) and corner-turn sines (6c,) at ``x``, without gradients (the same values as
        :meth:`_measure`'s)."""
        uv = self.uv(x)
        s = self.surface.evaluate(uv[:, 0], uv[:, 1], clamp=True)
        return (env.angle_terms(s, self.tri_angle, gradients=False)[0],
                env.turn_terms(uv, self.tri_turn, gradients=False)[0])


def _problem(frame: Frame, surface, held: np.ndarray, angles, target: float | None, margin: float) -> _Problem:
    free = ~held
    column = np.full(held.shape, -1, dtype=np.int64)
    column[free] = np.arange(int(free.sum()))
    n_var = int(free.sum()) + (1 if target is None else 0)
    lengths = metrics.strut_lengths(frame)
    scale = float(lengths.mean()) if lengths.size else 1.0
    tri = env.angle_triplets(frame.n_nodes, frame.struts)
    su, sv = surface.first_derivatives(frame.uv[:, 0], frame.uv[:, 1], clamp=True)[1:]
    normal = np.cross(su, sv)
    orient = env.sector_orientation(np.asarray(frame.nodes), normal, tri)
    struts, corners = np.asarray(frame.struts), env.corner_triplets(frame.cells)
    return _Problem(
        surface=surface, uv0=np.array(frame.uv, dtype=np.float64), free=free, column=column,
        struts=struts, tri_angle=tri, orient=orient,
        tri_turn=corners,
        n_var=n_var, target=target, scale=scale, lo=math.radians(angles[0]), hi=math.radians(angles[1]),
        margin=math.radians(margin),
        length_jac=env.JacobianPattern(struts, column, n_var, None if target is not None else n_var - 1),
        envelope_jac=env.JacobianPattern(np.concatenate([tri, corners]), column, n_var),
        curvature_jac=env.JacobianPattern(np.repeat(struts, 2, axis=0), column, n_var),
    )


def _furthest_inside(prob: _Problem, inside: np.ndarray, target: np.ndarray, steps: int = 30) -> np.ndarray:
    """The point ``inside + a (target - inside)``, ``a`` = 0.9 times the largest ``a`` in [0, 1] (bisection) that
    is strictly inside the envelope (``target`` itself, a = 1, if it is inside); ``inside`` must be. Always a
    point strictly inside: the envelope need not be convex along the segment, so where 0.9 of the way falls
    outside, 0.81, 0.729, ... of it (five tries) and then the bisection's own point are taken (the thesis grid
    at num = 70, slide: 0.9 of the way left one node angle at 59.91 degrees, and the interior point refused
    to start).

    The 0.9 keeps the interior point off the envelope's edge: started on it (slack ~1e-9) every step of the
    earlier barrier phase was rejected on the fixed thesis case with a 6-degree warm start (std stuck at
    10.4 mm; 3.69 mm with the back-off).
    """
    if prob.strictly_inside(target):
        return target
    lo, hi = 0.0, 1.0
    for _ in range(steps):
        a = 0.5 * (lo + hi)
        if prob.strictly_inside(inside + a * (target - inside)):
            lo = a
        else:
            hi = a
    for a in lo * _BACK_OFF ** np.arange(1, 6):
        point = inside + a * (target - inside)
        if prob.strictly_inside(point):
            return point
    return inside + lo * (target - inside)  # strictly inside: the bisection's own point (``inside`` when lo = 0)


def _relax_equalize(frame: Frame, surface, held: np.ndarray, angles, target, max_iter: int, margin: float,
                    warm_starts: tuple[float, ...], ftol: float, solver: str | None, callback) -> dict[str, Any]:
    prob = _problem(frame, surface, held, angles, target, margin)
    # the interior point's steps need exact solves; its matrix holds every constraint, and CHOLMOD factorised it
    # in 7.2 ms against 10.3 ms for LDL^T at 1e3 nodes
    direct = "cholesky" if solver in (None, "cg") else solver
    if solver is None:
        solver = "cg" if prob.n_var > _DIRECT_LIMIT else "ldl"
    (u0, u1), (v0, v1) = surface.domain
    lower = np.broadcast_to(np.array([u0, v0]), prob.uv0.shape)[prob.free]
    upper = np.broadcast_to(np.array([u1, v1]), prob.uv0.shape)[prob.free]
    x = prob.uv0[prob.free].copy()
    if target is None:
        x = np.append(x, prob.scale)
        lower, upper = np.append(lower, 1e-9 * prob.scale), np.append(upper, np.inf)
    base = {"moved_nodes": int(prob.free.any(axis=1).sum()), "variables": prob.n_var,
            "mu": float(x[-1]) if target is None else target,
            "linear_solvers": {  # what factorises (or iterates) at this size, for the report
                "warm_starts": resolve_solver(solver, prob.n_var),
                "interior_point": resolve_solver(direct, prob.n_var, steady=True)}}
    if prob.n_var == 0:
        uv = prob.uv0
        return {**base, "uv": uv, "nodes": surface.evaluate(uv[:, 0], uv[:, 1]), "iterations": 0,
                "converged": True, "reason": "no free parameter", "phases": [], "history": [], "worst": {}}
    total, limit, history, phases = 0, max_iter, [], []
    x_start = x.copy()

    def record(res, label: str, weight: float | None) -> None:
        nonlocal x, total
        x = res.x
        total += res.iterations
        history.extend(res.history)
        phases.append({"phase": label, "weight": weight, "iterations": res.iterations, "cost": res.cost,
                       "reason": res.reason, "converged": res.converged})
        log.debug("equalize %s: %s after %d iterations, cost %.3e", label, res.reason, res.iterations, res.cost)

    def progress(offset: int):
        return None if callback is None else (lambda i, cost: callback(offset + i, cost))

    def run(fun, cost_target: float, label: str, weight: float | None, cap: int | None = None,
            phase_ftol: float = ftol, curvature=None) -> None:
        budget = limit - total if cap is None else min(limit - total, cap)
        record(levenberg_marquardt(fun, x, lower=lower, upper=upper, callback=progress(total),
                                   settings=LMSettings(max_iter=max(budget, 1), ftol=phase_ftol,
                                                       cost_target=cost_target,
                                                       solver=solver, cg_rtol=_CG_RTOL),
                                   curvature=curvature), label, weight)

    def ip_settings(damping: str = "step") -> IPSettings:  # the rest of the budget; mu in the squared mean length
        return IPSettings(max_iter=max(limit - total, 1), mu0=_MU0 * prob.scale**2, mu_min=_MU_MIN * prob.scale**2,
                          tol=_IP_TOL, damping=damping, solver=direct)

    def run_interior() -> LMResult:
        # mu0 is capped by the cost per slack inside interior_point: an already even frame (a regular grid on a
        # plane) is left where it is
        res = interior_point(prob.constrained, x, *prob.constraint_bounds(), lower=lower, upper=upper,
                             settings=ip_settings("ratio"), callback=progress(total),
                             curvature=lambda z, y: prob.curvature(z), values=prob.constrained_values)
        record(res, "equalize", None)
        return res

    def run_lifted() -> None:
        # from the start, t its worst violation plus the margin (every slack then at least the margin)
        nodes = x_start if target is not None else x_start[:-1]
        c = np.concatenate(prob.envelope_values(x_start))
        c_lo, c_hi = prob.constraint_bounds()
        t0 = max(float(np.max(c_lo - c)), float(np.max(c - c_hi)), 0.0) + prob.margin
        res = interior_point(prob.lifted, np.append(nodes, t0), *prob.lifted_bounds(),
                             lower=np.append(lower[: nodes.size], -np.inf),
                             upper=np.append(upper[: nodes.size], np.inf), settings=ip_settings(),
                             callback=progress(total))
        record(replace(res, x=np.concatenate([res.x[:-1], x_start[nodes.size:]])), "feasibility, lifted", None)
        phases[-1]["violation"] = float(res.x[-1])  # t at its end: radians of angle (a sine of corner turn)

    # 1. feasibility: pull every angle and corner inside the envelope (nothing else), unless already there
    feasible = prob.strictly_inside(x)
    if not feasible:
        # done once every hinge is within half the margin: each angle then lies margin / 2 inside the envelope
        # and each corner turn above sin(margin) - margin / 2 > 0 (polishing the hinges to round-off took the
        # last 5-8 of the thesis case's 17-20 feasibility iterations)
        run(prob.feasibility, 0.5 * (0.5 * prob.scale * prob.margin) ** 2, "feasibility", None,
            _FEASIBILITY_ITER, phase_ftol=min(ftol, _FEASIBILITY_FTOL))
        feasible = prob.strictly_inside(x)
    if not feasible and total < limit:
        # the hinges see only the angles outside, so a Gauss-Newton step pushes others out and the LM stalls
        # where many angles sit near the envelope's edge (a relaxed frame, nudged: 233 of 508 angles still
        # outside); the lifted problem holds every constraint in a barrier from the start
        run_lifted()
        feasible = prob.strictly_inside(x)
    if not feasible:
        reason, converged = "could not reach the quality envelope (the feasibility phases stalled)", False
    else:
        # 2. warm starts: from the start, equal lengths under an exterior envelope penalty (it may end slightly
        # outside); then 0.9 of the way to the furthest point towards it on the segment from the
        # feasible point that is still strictly inside. The interior point alone, from the feasible point, took
        # 60-200 iterations for results no better on the whole (docs/relax.md). Each margin in warm_starts is
        # one attempt with its own iteration budget; the feasible result with the most equal lengths is kept.
        x_feasible = x.copy()
        best = None
        for pen_margin in warm_starts:
            limit = total + max_iter
            x = x_start.copy()
            aim = math.radians(pen_margin)
            label = f"warm start {pen_margin:g} deg"
            for weight in _PENALTY_WEIGHTS:
                if total >= limit:
                    break
                run(lambda z, w=weight, mg=aim: prob.penalty(z, w, mg), 0.0, label, weight, _PENALTY_ITER,
                    curvature=prob.curvature)
            x = _furthest_inside(prob, x_feasible, x)
            # 3. equal lengths inside the envelope: a primal-dual interior point holds every constraint
            reason, converged = "iteration limit (spent before the interior-point phase)", False
            if total < limit:
                res = run_interior()
                reason, converged = res.reason, res.converged
            r_len, _ = prob._lengths(x, prob._measure(x))
            spread = float(r_len @ r_len)
            if best is None or spread < best[0]:
                best = (spread, x.copy(), reason, converged, pen_margin)
        _, x, reason, converged, chosen = best
        phases.append({"phase": "chosen warm start", "margin_deg": chosen})
    uv = prob.uv(x)
    return {**base, "uv": uv, "nodes": surface.evaluate(uv[:, 0], uv[:, 1]), "iterations": total,
            "converged": converged, "reason": reason, "phases": phases, "history": history,
            "worst": prob.worst(x), "mu": float(x[-1]) if target is None else target}


# ----------------------------------------------------------------------------------------------- report
def _summary(frame: Frame, tol: float) -> dict[str, Any]:
    out = metrics.length_stats(metrics.strut_lengths(frame), tol)
    ang = metrics.node_angles(frame.nodes, frame.struts)
    finite = np.isfinite(ang)
    out["angle_min"] = float(np.nanmin(ang)) if finite.any() else float("nan")
    out["angle_max"] = float(np.nanmax(ang)) if finite.any() else float("nan")
    out["cell_area"] = metrics.cell_area(frame)  # how much surface it covers
    return out


def relax(
    frame: Frame,
    surface,
    method: str = "equalize",
    boundary: str = "fixed",
    *,
    angles: tuple[float, float] = DEFAULT_ANGLES,
    target_length: float | None = None,
    tol: float = 0.1,
    max_iter: int | None = None,
    margin: float = 0.5,
    warm_starts: tuple[float, ...] = (8.0,),
    linear_solver: str | None = None,
    ftol: float = 1e-3,
    xtol: float = 1e-10,
    callback: Callable[[int, float], None] | None = None,
) -> RelaxResult:
    """Relax a frame on its surface.

    Parameters
    ----------
    frame : Frame
        Nodes on ``surface`` (their ``uv`` are the starting parameters).
    surface : NurbsSurface
    method : {"equalize", "thesis"}
        ``equalize``: least-squares equal strut lengths under the quality envelope; ``thesis``: the seed's
        length-weighted averaging (Appendix IV).
    boundary : {"fixed", "slide", "free"}
        See :func:`held_parameters`. ``thesis`` supports ``fixed`` only (the seed fixes its boundary).
    angles : (float, float)
        Node-angle range of the quality envelope, degrees.
    target_length : float, optional
        ``equalize``: fit every strut to this length (surface units); by default the common length is free.
    tol : float
        Tolerance for counting length variations in the report (surface units).
    max_iter : int, optional
        Iteration cap: optimiser iterations of each warm-started attempt (``equalize``, default 300; one attempt
        per ``warm_starts`` margin) or sweeps (``thesis``, default 10000).
    margin : float
        ``equalize``: when the start lies outside the envelope, the feasibility phase aims this many degrees
        inside ``angles`` (and at a corner turn of at least this many degrees).
    warm_starts : sequence of float
        ``equalize``: the margins (degrees) of the warm starts, one attempt each (see docs/relax.md); the
        feasible result with the most equal lengths is kept. One start at 8 degrees by default; (6, 8, 10)
        tries three, at three times the cost.
    linear_solver : {"ldl", "cholmod", "pardiso", "lu", "cg"}, optional
        ``equalize``: how each step's damped normal equations are solved: sparse LDL^T (exact), supernodal
        sparse Cholesky (CHOLMOD or MKL's PARDISO, exact), sparse LU (exact, slower) or Jacobi-preconditioned conjugate
        gradients (inexact, for large frames); by default LDL^T up to 5,000 unknowns, CG beyond (at 10^4 nodes
        CG's inexact iterations took 0.17 s, CHOLMOD's exact ones 0.30 s).
    ftol : float
        ``equalize``: a warm-start phase stops when an iteration lowers its cost by less than this fraction (the
        feasibility phase at its cost target, or at min(ftol, 1e-6)). 1e-3: thesis fixed / slide / free 81 /
        212 / 109 iterations for std 3.235 / 0.4015 / 1e-8 mm; 1e-4 (before): 93 / 212 / 112 for 3.233 /
        0.4022 / 2e-8 mm; 3e-3: slide 0.419 mm, and on hex 15 x 30 free a cell wound twice round (see
        docs/relax.md).
    xtol : float
        ``thesis``: stop when no (u, v) moves by more than this.
    callback : callable, optional
        ``callback(iteration, value)`` after every iteration: the cost (``equalize``) or the largest uv move
        (``thesis``).

    Returns
    -------
    RelaxResult
        ``.frame`` the relaxed frame, ``.report`` a JSON-ready dict, ``.movement`` (n,) 3D node movement.

    Raises
    ------
    SettingsError
        Unknown method or boundary mode, bad angles, tolerances or iteration cap.
    """
    t0 = time.perf_counter()
    if method not in METHODS:
        raise SettingsError(f"method: unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if boundary not in BOUNDARY_MODES:
        raise SettingsError(f"boundary: unknown mode {boundary!r}; choose one of {', '.join(BOUNDARY_MODES)}")
    lo, hi = _check_angles(angles)
    if linear_solver not in (None, "ldl", "cholmod", "pardiso", "lu", "cg"):
        raise SettingsError("linear_solver: expected 'ldl', 'cholmod', 'pardiso', 'lu', 'cg' or None, got "
                            f"{linear_solver!r}")
    if linear_solver == "pardiso" and not pardiso.available():
        raise SettingsError("linear_solver: 'pardiso' needs MKL, which is not installed here (pip install mkl)")
    tol = positive_number(tol, "tol")
    target = positive_number(target_length, "target_length", allow_none=True)
    margin = float(margin)
    if not (np.isfinite(margin) and 0.0 <= margin < 0.25 * (hi - lo)):
        raise SettingsError(f"margin: expected 0 <= margin < a quarter of the angle range, got {margin!r}")
    if method == "thesis":
        if boundary != "fixed":
            raise SettingsError(f"boundary: method 'thesis' fixes the boundary as the seed does; got {boundary!r}")
        if target is not None:
            raise SettingsError("target_length: method 'thesis' has no target length (it averages neighbours)")
        out = _relax_thesis(frame, surface, positive_int(10000 if max_iter is None else max_iter, "max_iter"),
                            positive_number(xtol, "xtol"), callback)
    else:
        held = held_parameters(frame, surface, boundary)
        out = _relax_equalize(frame, surface, held, (lo, hi), target,
                              positive_int(300 if max_iter is None else max_iter, "max_iter"), margin,
                              _check_warm_starts(warm_starts, hi - lo),
                              positive_number(ftol, "ftol"), linear_solver, callback)
    new = frame.with_nodes(out["nodes"], out["uv"])
    movement = np.linalg.norm(new.nodes - frame.nodes, axis=1)
    disp = metrics.displacement(new.nodes, frame.nodes)
    quality = metrics.quality(new, surface, (lo, hi))
    report: dict[str, Any] = {
        "method": method,
        "boundary": boundary,
        "tol": tol,
        "angles": [lo, hi],
        "nodes": frame.n_nodes,
        "struts": frame.n_struts,
        "movable_nodes": out["moved_nodes"],
        "moved_nodes": int(np.count_nonzero(movement > 0.0)),
        "before": _summary(frame, tol),
        "after": _summary(new, tol),
        "movement": {"mean": disp["mean"], "max": disp["max"], "mean_abs_xyz": disp["mean_abs_xyz"]},
        "quality": quality,
        "envelope_ok": bool(quality["ok"]),
        "iterations": int(out["iterations"]),
        "converged": bool(out["converged"]),
        "reason": out["reason"],
        "phases": out["phases"],
    }
    if method == "thesis":
        report["rule"] = out["rule"]
        report["last_uv_move"] = out["last_uv_move"]
    else:
        report["common_length"] = out["mu"]
        report["target_length"] = target
        report["worst_residuals"] = out["worst"]
        report["linear_solvers"] = out["linear_solvers"]
        if not quality["ok"]:
            report["reason"] = f"{report['reason']}; quality envelope NOT met"
    report["seconds"] = time.perf_counter() - t0
    log.info("relax %s/%s: variations %d -> %d, envelope %s, %.2fs", method, boundary,
             report["before"]["variations"], report["after"]["variations"], quality["ok"], report["seconds"])
    return RelaxResult(new, report, movement, list(out.get("history", [])))
