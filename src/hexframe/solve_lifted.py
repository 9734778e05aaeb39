"""The rationalisation's interior-point pass: every strut brought into a band round its target as constraints.

Where the Levenberg-Marquardt passes of :mod:`hexframe.solve` miss from a start inside the quality envelope (a
relaxed frame, typically at 10^4 nodes and up), this pass solves the rationalisation as one constrained problem
by the primal-dual interior point of :mod:`hexframe.interior`, lifted so that its start is strictly feasible:

    min  1/2 sum h^2 + 1/2 (w tau)^2      over the nodes' (u, v, h), the free targets and tau
    s.t. -band - tau <= L_s - t_{c(s)} <= band + tau        every strut
         lo <= theta <= hi                                   every node angle
         turn_c >= min(0, turn_c(start) - 0.02)              every cell corner (3D turn sine about its normal)
         |mean target - its start| <= scale * its start      (free targets: the frame keeps its size)

``tau`` starts where every strut is inside its band and falls towards 0 (``w = 1e3``, dimensionless, so that it
ends orders of magnitude below ``band``); the pass succeeds when ``band + tau < tol``. The corner turns are
what keep cells from folding: with the node angles alone the cells crumpled (hex 50 x 97 K = 3, held scale:
3,716 reflex corners and 134 inverted or self-intersecting cells, every strut and angle met), as nodes rise
and fall a few degrees off their neighbours' plane and a 165-degree corner turns past 180 in projection. The
mean target is held because the nodes' offsets are cheapest to cut by shrinking the frame (free targets, free
boundary: every node on the surface at 34 % of the drawn area).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from . import metrics
from .interior import IPSettings, interior_point
from .optim import resolve_solver
from .solve_terms import (
    Terms,
    angle_values,
    assemble,
    closeness,
    length,
    length_curvature,
    positions,
    turn,
    turn_values,
)

__all__ = ["LiftedProblem", "lifted_problem", "lifted_pass", "BAND_SHARE", "TAU_WEIGHT", "SCALE_SHARE"]

BAND_SHARE = 0.5  # the pass's band, a share of tol: the rest is room for tau and for the tightening after it
TAU_WEIGHT = 1e3  # w: the band excess's weight against the nodes' offsets (both surface units)
SCALE_SHARE = 0.01  # free targets: how far their strut-weighted mean may move, a share of its start
_TURN_ROOM = 0.02  # a corner's turn sine may fall this far below its start where that is below 0
_TURN_OFF = 2.0  # solve_terms.turn with turn_min above every sine is 2 - sine with its Jacobian everywhere


@dataclass(frozen=True)
class LiftedProblem:
    """The pass's problem over ``zr = [the free variables of prob, tau]``, as :func:`hexframe.interior.interior_point`
    takes it: ``fun(zr) -> (r, J, c, A)``, ``values(zr) -> (r, c)``, ``curvature(zr, y) -> G``; the start ``zr0``,
    the constraint bounds ``c_lo``, ``c_hi`` and the box ``lower``, ``upper``; ``band`` and ``full(zr)``, the full
    vector ``[u, v, h per node, targets]`` at zr."""

    fun: Callable
    values: Callable
    curvature: Callable
    zr0: np.ndarray
    c_lo: np.ndarray
    c_hi: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    band: float
    full: Callable


def lifted_problem(prob, terms: Terms, z0: np.ndarray, assignment: np.ndarray, *, tol: float,
                   angles: tuple[float, float], hold_scale: bool) -> LiftedProblem | None:
    """The pass's problem from ``z0`` (see the module's docstring).

    Parameters
    ----------
    prob : hexframe.solve._Problem, the free variables (off the surface) and their bounds
    terms : Terms with ``corners`` and ``axes`` (the cells' corners and normals at the start); its weights and
        ``turn_min`` are not used
    z0 : (3n + K,) float, the start's ``[u, v, h per node, targets]``
    assignment : (m,) int64, each strut's class (held)
    tol : the rationalisation's tolerance (surface units); angles : (min, max) degrees
    hold_scale : bound the free targets' strut-weighted mean

    Returns
    -------
    LiftedProblem, or None when the start is not strictly inside the node-angle envelope
    """
    terms = replace(terms, w_close=1.0, w_length=1.0, w_angle=1.0, turn_min=_TURN_OFF)
    n, k, m = prob.n, prob.k, terms.struts.shape[0]
    nf = prob.free_idx.size
    tcol = 3 * n + k  # tau's index in the full vector, mapped to the last column
    colmap = np.append(prob.colmap, nf)
    band = BAND_SHARE * tol
    uvh0, tg0 = prob.split(z0)
    x0 = positions(prob.surface, uvh0, derivatives=False)[0]
    lo_a, hi_a = np.radians(angles[0]), np.radians(angles[1])
    theta0 = angle_values(terms, x0, None)[0]
    if not np.all((theta0 > lo_a) & (theta0 < hi_a)):
        return None
    turn_lo = np.minimum(0.0, turn_values(terms, x0)[0] - _TURN_ROOM)
    err0 = metrics.lengths(x0, terms.struts) - tg0[assignment]
    tau0 = max(float(np.abs(err0).max(initial=0.0)) - band, 0.0) + 0.2 * tol

    share = np.bincount(assignment, minlength=k) / m
    scaled = hold_scale and bool(np.any(prob.colmap[3 * n:] >= 0))
    mean0 = float(share @ tg0)
    one, a_idx = np.ones(m), np.arange(m)
    c_lo = np.concatenate([[mean0 * (1 - SCALE_SHARE)] if scaled else [], np.full(m, -band), np.full(m, -np.inf),
                           np.full(theta0.size, lo_a), np.full(turn_lo.size, -np.inf)])
    c_hi = np.concatenate([[mean0 * (1 + SCALE_SHARE)] if scaled else [], np.full(m, np.inf), np.full(m, band),
                           np.full(theta0.size, hi_a), _TURN_OFF - turn_lo])
    offset = 1 if scaled else 0  # where the strut constraints begin in c
    cache: dict = {}

    def state(zr):  # node variables, targets, tau and the positions with derivatives (re-used by curvature)
        if "zr" not in cache or not np.array_equal(cache["zr"], zr):
            uvh, tg = prob.split(prob.full(z0, zr[:-1]))
            cache.update(zr=zr.copy(), uvh=uvh, tg=tg, xdx=positions(prob.surface, uvh))
        return cache["uvh"], cache["tg"], zr[-1], cache["xdx"]

    def fun(zr):
        uvh, tg, tau, (x, dx) = state(zr)
        r, jac = assemble([closeness(terms, uvh), (np.array([TAU_WEIGHT * tau]), np.zeros(1, dtype=np.int64),
                                                    np.array([tcol]), np.array([TAU_WEIGHT]))], nf + 1, colmap)
        e, rows, cols, vals = length(terms, x, dx, tg, assignment)
        rows2, cols2 = np.concatenate([rows, a_idx]), np.concatenate([cols, np.full(m, tcol)])
        blocks = [(np.array([share @ tg]), np.zeros(k, dtype=np.int64), 3 * n + np.arange(k), share)] if scaled \
            else []
        blocks += [(e + tau, rows2, cols2, np.concatenate([vals, one])),
                   (e - tau, rows2, cols2, np.concatenate([vals, -one])),
                   angle_values(terms, x, dx), turn(terms, x, dx)]
        c, con = assemble(blocks, nf + 1, colmap)
        return r, jac, c, con

    def values(zr):  # the same values without Jacobians
        uvh, tg = prob.split(prob.full(z0, zr[:-1]))
        tau = zr[-1]
        x = positions(prob.surface, uvh, derivatives=False)[0]
        e = metrics.lengths(x, terms.struts) - tg[assignment]
        parts = [np.array([share @ tg])] if scaled else []
        parts += [e + tau, e - tau, angle_values(terms, x, None)[0], _TURN_OFF - turn_values(terms, x)[0]]
        return np.append(uvh[:, 2], TAU_WEIGHT * tau), np.concatenate(parts)

    def curvature(zr, y):  # each strut's |y| d2L, positive semidefinite (as the tightening's)
        _, _, _, (x, dx) = state(zr)
        weight = np.abs(y[offset:offset + m]) + np.abs(y[offset + m:offset + 2 * m])
        rows, cols, vals = length_curvature(terms, x, dx, weight)
        return assemble([(np.zeros(2 * m), rows, cols, vals)], nf + 1, colmap)[1]

    return LiftedProblem(fun, values, curvature, np.append(z0[prob.free_idx], tau0), c_lo, c_hi,
                         np.append(prob.lower, -np.inf), np.append(prob.upper, np.inf), band,
                         lambda zr: prob.full(z0, zr[:-1]))


def lifted_pass(prob, terms: Terms, z0: np.ndarray, assignment: np.ndarray, *, tol: float, angles: tuple[float, float],
                max_iter: int, hold_scale: bool, callback: Callable[[int, float], None] | None = None
                ) -> tuple[np.ndarray, dict] | None:
    """Run the pass from ``z0`` (arguments as :func:`lifted_problem`'s; ``max_iter`` interior-point iterations at
    most; ``callback(iteration, cost)`` after each): the full vector ``[u, v, h per node, targets]`` (3n + K,)
    at its end and a record (iterations, reason, the band, tau at the start and end, seconds, the linear
    solver); None when the start is not strictly inside the node-angle envelope."""
    lp = lifted_problem(prob, terms, z0, assignment, tol=tol, angles=angles, hold_scale=hold_scale)
    if lp is None:
        return None
    settings = IPSettings(max_iter=max_iter, mu0=np.inf, mu_min=(1e-4 * lp.band) ** 2, tol=1e-3, solver="cholesky")
    res = interior_point(lp.fun, lp.zr0, lp.c_lo, lp.c_hi, lower=lp.lower, upper=lp.upper, settings=settings,
                         curvature=lp.curvature, values=lp.values, callback=callback)
    info = {"iterations": res.iterations, "reason": res.reason, "band": lp.band, "tau_start": float(lp.zr0[-1]),
            "tau": float(res.x[-1]), "seconds": res.seconds,
            "linear_solver": resolve_solver(settings.solver, lp.zr0.size, steady=True)}
    return lp.full(res.x), info
