"""The rationalisation's interior-point pass: every strut brought into a band round its target as constraints.

Where the Levenberg-Marquardt passes of :mod:`hexframe.solve` miss from a start inside the quality envelope (a
relaxed frame, typically at 10^4 nodes and up), this pass solves the rationalisation as one constrained problem
by the primal-dual interior point of :mod:`hexframe.interior`, lifted so that its start is strictly feasible:

    min  1/2 sum h^2 + 1/2 (w tau)^2      over the nodes' (u, v, h), the free targets and tau
         [+ 1/2 w_m^2 sum |x - x_start|^2, the nodes' movement, in a round on the surface from a relaxation]
    s.t. -band - tau <= L_s - t_{c(s)} <= band + tau        every strut
         lo <= theta <= hi                                   every node angle
         turn_c >= min(0, turn_c(start) - 0.02)              every cell corner (3D turn sine about its normal)
         |mean target - its start| <= scale * its start      (free targets: the frame keeps its size)

``tau`` starts where every strut is inside its band and falls towards 0; ``w`` (dimensionless) grows round by
round (``TAU_WEIGHTS``, each round from the last one's end) until tau is well below ``tol - band``: a light
weight lets the first round move far in few iterations, a heavy one then drives tau to 0. The pass succeeds
when ``band + tau < tol``. From a start on the surface a first round runs with every h held at 0, over (u, v)
alone, and ends the pass where it succeeds (:func:`lifted_pass`). The corner turns are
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
    movement,
    positions,
    turn,
    turn_values,
)

__all__ = ["LiftedProblem", "lifted_problem", "lifted_pass", "corner_turns", "corner_turn_values", "corner_limit",
           "target_mean", "scale_is_bounded", "scale_bounds",
           "BAND_SHARE", "TAU_WEIGHTS", "SCALE_SHARE", "WIDE_SCALE_SHARE", "MOVING_BAND_SHARE", "MOVING_TAU_DONE",
           "MOVEMENT_RETRY", "MOVEMENT_RETRY_WITHIN"]

BAND_SHARE = 0.5  # the pass's band, a share of tol: the rest is room for tau and for the tightening after it
# w, the band excess's weight against the nodes' offsets (both surface units), round by round: each round starts
# from the last one's end while tau is above TAU_DONE. One round at 1e3: hex 50 x 97 (held scale) 169 iterations,
# tau to 3.3e-3, nodes up to 3.55 mm off; 1e2 then 1e3: 65 + 53 iterations (39 s against 57), tau 2e-6, 0.99 mm
# off (1e2 alone stopped at tau 0.051, outside the tolerance). Thesis slide relaxation: 60 iterations at 1e2
# against 151 at 1e3 (heavier weights cost more: 1e4 271)
TAU_WEIGHTS = (1e2, 1e3, 1e4)
TAU_DONE = 0.25  # a round is enough once tau is at most this share of tol (band + tau <= 0.75 tol)
# a round weighing the nodes' movement leaves the lengths spread over their band (and tau), so a class could span
# up to 1.5 tol: two variations at tol for one target. Its band and its end keep band + tau <= 0.475 tol, a class
# within 0.95 tol. The movement's weight (solve._MOVEMENT) sets where tau ends: at 10 it missed 0.125 tol on hex
# 10 x 10 K = 3 (0.17 tol) and the vault 20 x 80 (0.21 tol at band 0.4); at 3 it ends at 0.007-0.077 tol
# (docs/rationalize.md, session 21)
MOVING_BAND_SHARE = 0.35
MOVING_TAU_DONE = 0.125
# a round weighing the movement that misses its end runs once more from where it ended, w_m^2 times this (the
# movement still from the pass's start): from a vault 25 x 75 slide relaxation, K = 2 / 3 / 4, 94 / 69 / 66
# iterations against 99 / 74 / 80 for the round without the term from the start, the nodes moved 21.8 / 6.1 /
# 4.3 mm against 56.7 / 40.8 / 53.7 (docs/rationalize.md, session 21)
MOVEMENT_RETRY = 0.1
# ... where the missed round's tau is at most this share of tol: further off the bands do not fit on the surface
# (hypar hex 30 x 60 K = 3: tau 8.4 tol, the retry 5.4 tol in 135 iterations, the round without the term 4.7)
MOVEMENT_RETRY_WITHIN = 1.0
SCALE_SHARE = 0.01  # free targets: how far their strut-weighted mean may move, a share of its start
# the share of a second pass where the first leaves nodes far off the surface (hexframe.solve): within 1 % the
# pass left thesis hex 20 x 40 K = 2, 30 x 60 K = 3, 40 x 80 K = 3 / 2 at 4.35 / 3.86 / 4.05 / 4.56 mm, within
# 5 % at 1.8e-9 / 5.4e-9 / 1.2e-10 / 1.85 mm (docs/rationalize.md, session 16). Not the first share: on hex
# 50 x 97 K = 3 1 % met the surface (4.6e-9 mm) and 5 % left 1.38 mm; the path, not the end, feels the bound
WIDE_SCALE_SHARE = 0.05
# the last barrier weight of a round off the surface, (this * band)^2: it drives tau to round-off for the
# tightening after the pass
_LIFTED_MU_SHARE = 1e-4
# the same for a round on the surface: there the pass ends once tau <= TAU_DONE tol, and a round weighing the
# movement has a cost of its own (~1 mm^2), settled to 0.2 % at this gap. Hex 70 x 70 K = 3 with the movement 38
# iterations against 50 at 1e-4 (the movement's cost 1.285 against 1.282 mm^2), thesis K = 3 / 4 49 / 47
# against 54 / 52, the same movement and errors to 3 digits (docs/rationalize.md, session 20)
_SURFACE_MU_SHARE = 1e-2
_TURN_ROOM = 0.02  # a corner's turn sine may fall this far below its start where that is below 0
_TURN_OFF = 2.0  # solve_terms.turn with turn_min above every sine is 2 - sine with its Jacobian everywhere


def corner_turns(terms: Terms, x: np.ndarray, dx: np.ndarray) -> tuple[np.ndarray, ...]:
    """The cell corners as constraints: ``2 - turn sine`` (6c,) of every corner about its axis in ``terms``
    (:func:`hexframe.solve_terms.turn_values`) and its Jacobian, bounded above by :func:`corner_limit`."""
    return turn(replace(terms, w_angle=1.0, turn_min=_TURN_OFF), x, dx)


def corner_turn_values(terms: Terms, x: np.ndarray) -> np.ndarray:
    """:func:`corner_turns`' values alone, (6c,)."""
    return _TURN_OFF - turn_values(terms, x)[0]


def corner_limit(terms: Terms, x: np.ndarray) -> np.ndarray:
    """(6c,) the upper bounds of :func:`corner_turns` from positions ``x`` (n, 3) on: every corner's turn sine
    stays above 0, or a little below its value at ``x`` where that corner is already reflex (some relaxed
    corners are, in 3D: 7 on hex 15 x 30)."""
    return _TURN_OFF - np.minimum(0.0, turn_values(terms, x)[0] - _TURN_ROOM)


def target_mean(n: int, assignment: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, ...]:
    """The targets' strut-weighted mean (the frame's scale) as a constraint block ``(c (1,), rows, cols, vals)``
    over the full vector of ``n`` nodes and the targets; ``assignment`` (m,) each strut's class."""
    share = np.bincount(assignment, minlength=targets.size) / assignment.size
    return np.array([share @ targets]), np.zeros(targets.size, dtype=np.int64), 3 * n + np.arange(targets.size), share


def scale_is_bounded(prob, hold_scale: bool) -> bool:
    """Whether the pass bounds the targets' strut-weighted mean: ``hold_scale`` with a free target in ``prob``."""
    return hold_scale and bool(np.any(prob.colmap[3 * prob.n:] >= 0))


def scale_bounds(assignment: np.ndarray, targets: np.ndarray, share: float = SCALE_SHARE) -> tuple[float, float]:
    """The bounds the pass holds :func:`target_mean` in: ``share`` of its value at ``targets`` either side."""
    mean = float(target_mean(0, assignment, targets)[0][0])
    return mean * (1 - share), mean * (1 + share)


@dataclass(frozen=True)
class LiftedProblem:
    """The pass's problem over ``zr = [the free variables of prob, tau]``, as :func:`hexframe.interior.interior_point`
    takes it: ``fun(zr) -> (r, J, c, A)``, ``values(zr) -> (r, c)``, ``curvature(zr, y) -> G``; the start ``zr0``,
    the constraint bounds ``c_lo``, ``c_hi`` and the box ``lower``, ``upper``; ``band`` and ``full(zr)``, the full
    vector ``[u, v, h per node, targets]`` at zr; ``mean_bounds``, :func:`scale_bounds` at the origin, or None
    where the mean is not bounded."""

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
    mean_bounds: tuple[float, float] | None


def lifted_problem(prob, terms: Terms, z0: np.ndarray, assignment: np.ndarray, *, tol: float,
                   angles: tuple[float, float], hold_scale: bool, weight: float = TAU_WEIGHTS[0],
                   origin: np.ndarray | None = None, scale_share: float = SCALE_SHARE,
                   movement_weight: float = 0.0, band_share: float = BAND_SHARE) -> LiftedProblem | None:
    """The pass's problem from ``z0`` (see the module's docstring).

    Parameters
    ----------
    prob : hexframe.solve._Problem, the free variables (off the surface) and their bounds
    terms : Terms with ``corners`` and ``axes`` (the cells' corners and normals at the start); its weights and
        ``turn_min`` are not used
    z0 : (3n + K,) float, the start's ``[u, v, h per node, targets]``
    assignment : (m,) int64, each strut's class (held)
    tol : the rationalisation's tolerance (surface units); angles : (min, max) degrees
    hold_scale : bound the free targets' strut-weighted mean, within ``scale_share`` of its value at the origin
    weight : w, tau's weight
    origin : (3n + K,) the vector the corner-turn and scale bounds are measured from (default z0: the pass's
        first round; later rounds start elsewhere but keep its bounds)
    movement_weight : w_m >= 0 (dimensionless); above 0 the objective also has ``1/2 w_m^2 sum |x - x_o|^2``,
        every node's movement from its position ``x_o`` at ``origin``
    band_share : the band, a share of ``tol``

    Returns
    -------
    LiftedProblem, or None when the start is not strictly inside the node-angle envelope
    """
    terms = replace(terms, w_close=1.0, w_length=1.0)
    n, k, m = prob.n, prob.k, terms.struts.shape[0]
    nf = prob.free_idx.size
    tcol = 3 * n + k  # tau's index in the full vector, mapped to the last column
    colmap = np.append(prob.colmap, nf)
    band = band_share * tol
    uvh0, tg0 = prob.split(z0)
    x0 = positions(prob.surface, uvh0, derivatives=False)[0]
    lo_a, hi_a = np.radians(angles[0]), np.radians(angles[1])
    theta0 = angle_values(terms, x0, None)[0]
    if not np.all((theta0 > lo_a) & (theta0 < hi_a)):
        return None
    uvh_o, tg_o = prob.split(z0 if origin is None else origin)
    x_o = positions(prob.surface, uvh_o, derivatives=False)[0]
    turn_hi = corner_limit(terms, x_o)
    err0 = metrics.lengths(x0, terms.struts) - tg0[assignment]
    tau0 = max(float(np.abs(err0).max(initial=0.0)) - band, 0.0) + 0.2 * tol

    scaled = scale_is_bounded(prob, hold_scale)
    mean_bounds = scale_bounds(assignment, tg_o, scale_share) if scaled else None
    one, a_idx = np.ones(m), np.arange(m)
    c_lo = np.concatenate([[mean_bounds[0]] if scaled else [], np.full(m, -band), np.full(m, -np.inf),
                           np.full(theta0.size, lo_a), np.full(turn_hi.size, -np.inf)])
    c_hi = np.concatenate([[mean_bounds[1]] if scaled else [], np.full(m, np.inf), np.full(m, band),
                           np.full(theta0.size, hi_a), turn_hi])
    offset = 1 if scaled else 0  # where the strut constraints begin in c
    cache: dict = {}
    layouts: tuple[dict, dict, dict] = ({}, {}, {})  # the CSR orders of J, A and G (their patterns are fixed)

    def state(zr):  # node variables, targets, tau and the positions with derivatives (re-used by curvature)
        if "zr" not in cache or not np.array_equal(cache["zr"], zr):
            uvh, tg = prob.split(prob.full(z0, zr[:-1]))
            cache.update(zr=zr.copy(), uvh=uvh, tg=tg, xdx=positions(prob.surface, uvh))
        return cache["uvh"], cache["tg"], zr[-1], cache["xdx"]

    def fun(zr):
        uvh, tg, tau, (x, dx) = state(zr)
        objective = [closeness(terms, uvh), (np.array([weight * tau]), np.zeros(1, dtype=np.int64),
                                             np.array([tcol]), np.array([weight]))]
        if movement_weight > 0.0:
            objective.append(movement(x, dx, x_o, movement_weight))
        r, jac = assemble(objective, nf + 1, colmap, layouts[0])
        e, rows, cols, vals = length(terms, x, dx, tg, assignment)
        rows2, cols2 = np.concatenate([rows, a_idx]), np.concatenate([cols, np.full(m, tcol)])
        blocks = [target_mean(n, assignment, tg)] if scaled else []
        blocks += [(e + tau, rows2, cols2, np.concatenate([vals, one])),
                   (e - tau, rows2, cols2, np.concatenate([vals, -one])),
                   angle_values(terms, x, dx), corner_turns(terms, x, dx)]
        c, con = assemble(blocks, nf + 1, colmap, layouts[1])
        return r, jac, c, con

    def values(zr):  # the same values without Jacobians
        uvh, tg = prob.split(prob.full(z0, zr[:-1]))
        tau = zr[-1]
        x = positions(prob.surface, uvh, derivatives=False)[0]
        e = metrics.lengths(x, terms.struts) - tg[assignment]
        parts = [target_mean(n, assignment, tg)[0]] if scaled else []
        parts += [e + tau, e - tau, angle_values(terms, x, None)[0], corner_turn_values(terms, x)]
        r = np.append(uvh[:, 2], weight * tau)
        if movement_weight > 0.0:
            r = np.concatenate([r, movement_weight * (x - x_o).ravel()])
        return r, np.concatenate(parts)

    def curvature(zr, y):  # each strut's |y| d2L, positive semidefinite (as the tightening's)
        _, _, _, (x, dx) = state(zr)
        w_len = np.abs(y[offset:offset + m]) + np.abs(y[offset + m:offset + 2 * m])
        rows, cols, vals = length_curvature(terms, x, dx, w_len)
        return assemble([(np.zeros(2 * m), rows, cols, vals)], nf + 1, colmap, layouts[2])[1]

    return LiftedProblem(fun, values, curvature, np.append(z0[prob.free_idx], tau0), c_lo, c_hi,
                         np.append(prob.lower, -np.inf), np.append(prob.upper, np.inf), band,
                         lambda zr: prob.full(z0, zr[:-1]), mean_bounds)


def lifted_pass(prob, terms: Terms, z0: np.ndarray, assignment: np.ndarray, *, tol: float, angles: tuple[float, float],
                max_iter: int, hold_scale: bool, scale_share: float = SCALE_SHARE, surface_prob=None,
                surface_movement: float = 0.0, callback: Callable[[int, float], None] | None = None
                ) -> tuple[np.ndarray, dict] | None:
    """Run the pass from ``z0`` (arguments as :func:`lifted_problem`'s): a round per weight of ``TAU_WEIGHTS``,
    each from the last one's end, until tau is at most ``TAU_DONE * tol``; ``max_iter`` interior-point
    iterations at most per round, ``callback(iteration, cost)`` after each (counted over the rounds).

    ``surface_prob``: the same free variables with every offset h held, for a start on the surface. The pass
    then first runs one round at ``TAU_WEIGHTS[0]`` on the surface (h = 0, over (u, v) alone: two unknowns a
    node against three, so a cheaper factorisation); where that round leaves tau at most ``TAU_DONE * tol`` the
    pass ends there, every node on the surface, and otherwise the rounds above run from ``z0`` as without it.
    (From the surface round's end they jammed: thesis hex 40 x 80 K = 2 free, tau 0.59 on the surface, then
    0.49 off it, against 0.006 from ``z0``.) docs/rationalize.md, session 19.

    ``surface_movement``: that round's ``movement_weight`` (:func:`lifted_problem`), so that it keeps the nodes
    near the start's positions; where it misses by at most ``MOVEMENT_RETRY_WITHIN * tol``, it runs once more
    from its end with ``MOVEMENT_RETRY`` times the weight squared (the movement still from the start), and
    where it misses otherwise or that misses too a round on the surface without the term follows, from ``z0``
    (the term costs tau where the nodes must move far: K = 2 on small relaxed frames, the vault's slide
    relaxations). Those rounds' band is ``MOVING_BAND_SHARE * tol`` and each is enough once tau is at most
    ``MOVING_TAU_DONE * tol``, so that each class spans at most 0.95 tol (its lengths use the band: one
    variation at tol per target). The rounds on the
    surface stop their barrier at ``(_SURFACE_MU_SHARE * band)^2``, the lifted rounds at
    ``(_LIFTED_MU_SHARE * band)^2``. docs/rationalize.md, sessions 20 and 21.

    Returns the full vector ``[u, v, h per node, targets]`` (3n + K,) at its end and a record: iterations and
    seconds over every round, and the last round's reason, band, tau, the scale's share and bounds and linear
    solver; ``tau_start``, the first round's; ``rounds``, each round's weight, whether it ran on the surface, its
    movement weight, iterations and tau at its end; ``on_surface``, whether the result is a surface round's.
    None when the start is not strictly inside the node-angle envelope."""
    record = {"iterations": 0, "seconds": 0.0, "rounds": [], "on_surface": False}
    end = zs = None  # the last round's end; the start on the surface
    step = None if callback is None else (lambda it, cost: callback(record["iterations"] + it, cost))
    plain = (BAND_SHARE, TAU_DONE)
    legs = [(prob, z0, TAU_WEIGHTS, 0.0, plain)]
    if surface_prob is not None:
        zs = z0.copy()
        zs[2:3 * prob.n:3] = 0.0
        narrow = (MOVING_BAND_SHARE, MOVING_TAU_DONE)
        # the retry starts where the first round ended (None), the round without the term from the start again
        moving = [(zs, surface_movement, narrow), (None, surface_movement * np.sqrt(MOVEMENT_RETRY), narrow)
                  ] if surface_movement > 0.0 else []
        legs[:0] = [(surface_prob, z, TAU_WEIGHTS[:1], w_m, shares) for z, w_m, shares in moving + [(zs, 0.0, plain)]]
    for stage, z, weights, moving, (band_share, tau_done) in legs:
        start = zs if stage is surface_prob else z  # what the movement, corner turns and scale are measured from
        retry, z = z is None, end if z is None else z
        if retry and record["tau"] > MOVEMENT_RETRY_WITHIN * tol:
            continue
        for weight in weights:
            lp = lifted_problem(stage, terms, z, assignment, tol=tol, angles=angles, hold_scale=hold_scale,
                                weight=weight, origin=start, scale_share=scale_share, movement_weight=moving,
                                band_share=band_share)
            if lp is None:  # the start is outside the envelope (a retry's, the last round's end: on to the next)
                if retry:
                    break
                return None
            mu_share = _SURFACE_MU_SHARE if stage is surface_prob else _LIFTED_MU_SHARE
            # damping "search": with "step" the fraction to the boundary cut nearly every step on large frames,
            # the damping sat at its cap and a round ended "solved" on a Newton decrement the damping had shrunk
            # (hex 50 x 97 held scale: 65 + 28 iterations to tau 0.018 mm; with "search" one round of 68 to 3e-9)
            settings = IPSettings(max_iter=max_iter, mu0=np.inf, mu_min=(mu_share * lp.band) ** 2, tol=1e-3,
                                  damping="search", solver="cholesky")
            res = interior_point(lp.fun, lp.zr0, lp.c_lo, lp.c_hi, lower=lp.lower, upper=lp.upper,
                                 settings=settings, curvature=lp.curvature, values=lp.values, callback=step)
            record.setdefault("tau_start", float(lp.zr0[-1]))
            record.update(iterations=record["iterations"] + res.iterations, reason=res.reason, band=lp.band,
                          tau=float(res.x[-1]), mean_bounds=None if lp.mean_bounds is None else list(lp.mean_bounds),
                          scale_share=None if lp.mean_bounds is None else scale_share,
                          seconds=record["seconds"] + res.seconds,
                          linear_solver=resolve_solver(settings.solver, lp.zr0.size, steady=True))
            record["rounds"].append({"weight": weight, "on_surface": stage is surface_prob,
                                     "movement_weight": float(moving), "iterations": res.iterations,
                                     "tau": float(res.x[-1])})
            z = end = lp.full(res.x)
            if res.x[-1] <= tau_done * tol:
                record["on_surface"] = stage is surface_prob
                return z, record
    return z, record
