"""A primal-dual interior-point method for inequality-constrained nonlinear least squares.

``min_x 1/2 |r(x)|^2`` subject to ``c_lo <= c(x) <= c_hi`` (either side may be infinite) and box bounds
``lower <= x <= upper``, started strictly inside the constraints. Each iteration solves one sparse system

    (J^T J + A^T Sigma A + lam D) dx = -(J^T r - A^T w),     Sigma = Z / S,  w = mu / s_lo - mu / s_hi

(Gauss-Newton for the residuals, the primal-dual barrier Hessian for the constraints, A = dc/dx; D the
diagonal of J^T J, lam a small Levenberg damping) and takes a backtracking Armijo step on the barrier
merit ``1/2 |r|^2 - mu sum log s`` that keeps every slack ``s`` positive. The duals ``z`` follow the Newton
step with their own fraction-to-boundary step length. The barrier parameter ``mu`` drops by ``kappa`` (at most
once per iteration, re-using the factorisation) when the Newton decrement says the barrier problem is solved,
or when a step the line search had to cut back barely lowered the merit (a crawl along an active curved
constraint, which the model does not see; at ``mu_min`` the run then stops).
Every constraint is in the matrix at every iteration, so its sparsity pattern never changes and the
factorisation's analysis is done once (with ``solver="cholesky"``, PARDISO's from 10,000 unknowns on where MKL is
installed; a CHOLMOD factor of that size is offered a nested-dissection ordering beside CHOLMOD's own:
:class:`hexframe.optim.ReusedFactorization`, ``steady``). Second derivatives
are left out, of the residuals (sum r_i d2r_i) and of the constraints (sum z_i d2c_i), unless the caller passes
a positive semidefinite model of them (``curvature``, as G^T G); so convergence is linear where the residuals
stay large or an active constraint is curved.

Box bounds are kept as in :func:`hexframe.optim.levenberg_marquardt`: a variable on its bound with the merit
gradient pointing outward is held, and trial points are projected onto the box.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .optim import GramMatrix, LMResult, ReusedFactorization

__all__ = ["IPSettings", "interior_point"]

log = logging.getLogger("hexframe")

ConstrainedFn = Callable[[np.ndarray], tuple[np.ndarray, sp.spmatrix, np.ndarray, sp.spmatrix]]


@dataclass(frozen=True)
class IPSettings:
    """Barrier schedule and stopping rules of :func:`interior_point` (``mu`` in the cost's units).

    max_iter : iterations at most
    mu0, mu_min : first barrier parameter (at most: the cost per slack at the start when that is lower, but
        not below mu_min) and last
    kappa : ``mu <- kappa mu`` once the barrier problem is solved (Newton decrement below ``inner_tol``)
    inner_tol : a barrier problem counts as solved when the full Newton step's model decrease (twice it: the
        Newton decrement squared) is below ``inner_tol`` times (cost + mu * number of slacks)
    tol : the last one (at ``mu_min``) when it is below ``tol`` times that
    ftol : at ``mu_min``, also stop when an iteration lowers the merit by less than this fraction
    stall_tol : a step cut back by the line search that lowers the merit by less than this fraction of
        (cost + mu * number of slacks) counts as solving the barrier problem (mu drops; at ``mu_min`` the run
        stops): along an active curved constraint, which the Gauss-Newton model does not see, the steps are
        cut to ~1e-2 and the merit crawls (measured: 220 such iterations, each lowering it by 2e-5 of the
        cost, on the fixed thesis relaxation from a 9-degree warm start)
    tau : fraction-to-boundary factor for slacks and duals
    lam0 : first Levenberg damping, times the diagonal of J^T J, moved after each step by ``damping`` (at
        most 1, at least 1e-12). The constraints' part of the diagonal is left out,
        and the cap kept: both made the damping stall the steps along an active curved constraint (the
        Gauss-Newton model does not see its curvature, so such steps are cut back). A variable that no
        residual touches is damped by the constraints' diagonal A^T Sigma A instead: undamped, the
        rationalisation's tightening (residuals on the nodes' offsets only) had its steps cut ~100-fold by
        the line search for 300 iterations (thesis K = 1 free, tightening the last pass: 0.70 mm off the
        surface; damped, 70 iterations to 1.5e-9 mm)
    damping : how the damping moves after a step: "step" (x4 when the step is shorter than 1, /3 when it is
        full), "search" (x4 when the line search refused its first trial point, /3 otherwise: a step shortened
        by the fraction to the boundary alone lowers it) or "ratio" (by the merit's actual decrease against the
        model's for the step taken: /3 above 0.75, x4 below 0.25, as a trust region). "step" also raises it
        where only the fraction to the boundary cut the step, nearly every step on a large frame, so the
        damping sits at its cap and the steps crawl: the relaxation's hex 70 x 70 free (10,011 nodes) stopped
        on its 300-iteration cap at std 0.354 mm with "step", and reached one length (1e-7 mm) in 178 with
        "ratio". The lifted phase one and the tightening, whose merits are dominated by the barrier, keep
        "step" (with "ratio" the first stalled outside on the seed's D_R start and the second ran to its
        iteration cap; with "search" the tightening took 3-10 % more iterations for the same results); the
        rationalisation's interior-point pass takes "search" (:mod:`hexframe.solve_lifted`)
    solver : direct solver of :func:`hexframe.optim.factorize` ("auto", "cholesky", "ldl", "cholmod", "pardiso")
    """

    max_iter: int = 200
    mu0: float = 1.0
    mu_min: float = 1e-8
    kappa: float = 0.2
    inner_tol: float = 1e-3
    tol: float = 1e-10
    ftol: float = 1e-12
    stall_tol: float = 1e-4
    tau: float = 0.995
    lam0: float = 1e-6
    damping: str = "step"
    solver: str = "auto"


def _slacks(c: np.ndarray, lo_idx: np.ndarray, hi_idx: np.ndarray, c_lo: np.ndarray, c_hi: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Distances to the finite lower bounds (c - c_lo at lo_idx) and upper bounds (c_hi - c at hi_idx)."""
    return c[lo_idx] - c_lo[lo_idx], c_hi[hi_idx] - c[hi_idx]


def _held_out(gram: GramMatrix, normal: np.ndarray, shift: np.ndarray, held: np.ndarray, upper: bool
              ) -> sp.csc_matrix:
    """The Newton matrix: ``normal`` (Gram entries) plus diag(shift) and a tiny regularisation, with the rows
    and columns of the held variables replaced by the identity's (so their step is 0 and the pattern, hence
    the factorisation's analysis, stays the same); its upper triangle, or the full matrix if not ``upper``."""
    data = normal.copy()
    diag = gram.diagonal_positions
    free = ~held
    data[diag] += shift + 1e-15 * (1.0 + normal[diag][free].max(initial=0.0))
    if held.any():
        data[held[gram.rows] | held[gram.cols]] = 0.0
        data[diag[held]] = 1.0
    mat = gram.matrix(data)
    return mat if upper else (mat + sp.triu(mat, 1).T).tocsc()


def interior_point(
    fun: ConstrainedFn,
    x0: np.ndarray,
    c_lo: np.ndarray,
    c_hi: np.ndarray,
    *,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    settings: IPSettings | None = None,
    callback: Callable[[int, float], None] | None = None,
    curvature: Callable[[np.ndarray, np.ndarray], sp.spmatrix] | None = None,
    values: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> LMResult:
    """Minimise 1/2 |r(x)|^2 subject to c_lo <= c(x) <= c_hi and lower <= x <= upper.

    Parameters
    ----------
    fun : callable
        ``fun(x) -> (r, J, c, A)``: residuals r (k,), their Jacobian J (k, n), constraint values c (m,) and their
        Jacobian A (m, n), both sparse with a pattern that does not depend on x.
    x0 : (n,) float, strictly inside the constraints (ValueError otherwise), projected onto the box
    c_lo, c_hi : (m,) float, constraint bounds (-inf / inf for none)
    lower, upper : (n,) float, optional box bounds
    settings : IPSettings
    callback : callable, optional, ``callback(iteration, cost)`` after every accepted step
    curvature : callable, optional
        ``curvature(x, y) -> G`` (q, n) sparse, with a pattern that does not depend on x or y: G^T G (positive
        semidefinite, so the matrix stays definite) is added to the matrix as a model of the curvature that
        Gauss-Newton leaves out (the residuals' second derivatives, the constraints' for the multipliers
        ``y = z_lo - z_hi`` (m,))
    values : callable, optional
        ``values(x) -> (r, c)``, the same values as ``fun`` without Jacobians: the line search's trial points
        after the first use it (worth it where steps are often cut back), and ``fun`` runs at the accepted
        point if it was one of them

    Returns
    -------
    LMResult
        ``cost`` and ``history`` are 1/2 |r|^2 (the barrier terms excluded).
    """
    cfg = IPSettings() if settings is None else settings
    if cfg.damping not in ("step", "ratio", "search"):
        raise ValueError(f"interior_point: unknown damping rule {cfg.damping!r}")
    t0 = time.perf_counter()
    n = x0.size
    lo = np.full(n, -np.inf) if lower is None else np.asarray(lower, dtype=np.float64)
    hi = np.full(n, np.inf) if upper is None else np.asarray(upper, dtype=np.float64)
    c_lo, c_hi = np.asarray(c_lo, dtype=np.float64), np.asarray(c_hi, dtype=np.float64)
    lo_idx, hi_idx = np.flatnonzero(np.isfinite(c_lo)), np.flatnonzero(np.isfinite(c_hi))
    n_slack = lo_idx.size + hi_idx.size
    x = np.clip(np.asarray(x0, dtype=np.float64), lo, hi)
    r, jac, c, a = fun(x)
    s_lo, s_hi = _slacks(c, lo_idx, hi_idx, c_lo, c_hi)
    if np.any(s_lo <= 0.0) or np.any(s_hi <= 0.0):
        raise ValueError("interior_point: the start is not strictly inside the constraints")
    cost = 0.5 * float(r @ r)
    # the first barrier weight: mu0, or the cost per slack if lower (an already solved problem, zero cost, is
    # then left where it is instead of being pushed off by the barrier)
    mu = max(cfg.mu_min, min(cfg.mu0, cost / max(n_slack, 1)))
    z_lo, z_hi = mu / s_lo, mu / s_hi

    def merit(r, s_lo, s_hi, mu):
        return 0.5 * float(r @ r) - mu * (float(np.sum(np.log(s_lo))) + float(np.sum(np.log(s_hi))))

    phi = merit(r, s_lo, s_hi, mu)
    history = [cost]
    lam = cfg.lam0
    factor = ReusedFactorization(cfg.solver, steady=True)  # the pattern never changes
    gram = None
    reason, converged, it = "iteration limit", False, 0
    m = c.size
    stalled = False  # the last step was cut back and barely lowered the merit (see IPSettings.stall_tol)
    for it in range(1, cfg.max_iter + 1):
        sigma = np.zeros(m)
        sigma[lo_idx] += z_lo / s_lo
        sigma[hi_idx] += z_hi / s_hi
        g_res = jac.T @ r
        blocks, weights = [jac, a], [None, sigma]
        if curvature is not None:
            y = np.zeros(m)
            y[lo_idx] += z_lo
            y[hi_idx] -= z_hi
            blocks.append(curvature(x, y))
            weights.append(None)
        blocks = GramMatrix.canonical(blocks)
        if gram is None or not gram.matches(blocks):
            gram = GramMatrix(blocks)
        normal = gram.values(blocks, weights)
        # damping: J^T J's diagonal (Sigma's would stall the tangential steps), and the barrier's for the
        # variables no residual touches (without any, their steps have no scale)
        d_res, d_bar = gram.diagonals(blocks[:2], weights[:2])  # J's and A's (not the curvature's)
        floor = 1e-12 * max(d_res.max(initial=0.0), 1.0)
        d_res = np.maximum(np.where(d_res > floor, d_res, d_bar), floor)
        solved = None
        for attempt in range(2):  # the Newton step; a solved barrier problem lowers mu once and re-solves
            w = np.zeros(m)
            w[lo_idx] += mu / s_lo
            w[hi_idx] -= mu / s_hi
            grad = g_res - a.T @ w
            held = ((x <= lo) & (grad > 0)) | ((x >= hi) & (grad < 0))
            if solved is None or not np.array_equal(held, solved[0]):  # same matrix unless the held set moved
                solved = (held, factor(_held_out(gram, normal, lam * d_res, held, factor.upper)))
            rhs = np.where(held, 0.0, -grad)
            dx = solved[1].solve(rhs)
            predicted = -float(grad @ dx)  # twice the model decrease (the Newton decrement squared)
            solved_barrier = stalled or predicted <= cfg.inner_tol * (cost + mu * n_slack)
            if attempt or not solved_barrier or mu <= cfg.mu_min:
                break
            mu = max(cfg.mu_min, cfg.kappa * mu)
        phi = merit(r, s_lo, s_hi, mu)
        if mu <= cfg.mu_min and predicted <= cfg.tol * (cost + mu * n_slack):
            reason, converged, it = "solved: Newton decrement below tol at mu_min", True, it - 1
            break
        adx = a @ dx
        d_lo, d_hi = adx[lo_idx], -adx[hi_idx]
        # linearised fraction to the boundary of the slacks, then backtracking on the true ones
        alpha = 1.0
        for s, ds in ((s_lo, d_lo), (s_hi, d_hi)):
            neg = ds < 0
            if neg.any():
                alpha = min(alpha, float(np.min(-cfg.tau * s[neg] / ds[neg])))
        accepted = False
        for trial in range(40):
            x_new = np.clip(x + alpha * dx, lo, hi)
            step = x_new - x
            full = values is None or trial == 0  # the first trial is usually taken: with its Jacobians
            if full:
                r_new, jac_new, c_new, a_new = fun(x_new)
            else:
                r_new, c_new = values(x_new)
            sl_new, sh_new = _slacks(c_new, lo_idx, hi_idx, c_lo, c_hi)
            if np.all(sl_new > 0.0) and np.all(sh_new > 0.0):
                phi_new = merit(r_new, sl_new, sh_new, mu)
                if phi_new <= phi + 1e-4 * float(grad @ step):
                    accepted = True
                    break
            alpha *= 0.5
        if not accepted:
            reason, converged = "no decrease possible along the Newton step (working precision)", True
            break
        if not full:
            r_new, jac_new, c_new, a_new = fun(x_new)
        if cfg.damping == "ratio":  # the model's decrease for alpha dx: (H + lam D) dx = -grad gives dx^T H dx
            gdx = -float(grad @ dx)
            modelled = alpha * gdx - 0.5 * alpha * alpha * (gdx - lam * float(dx @ (d_res * dx)))
            ratio = (phi - phi_new) / modelled if modelled > 0.0 else 0.0
            lam = max(lam / 3.0, 1e-12) if ratio > 0.75 else (min(lam * 4.0, 1.0) if ratio < 0.25 else lam)
        elif cfg.damping == "search":
            lam = max(lam / 3.0, 1e-12) if trial == 0 else min(lam * 4.0, 1.0)
        else:
            lam = max(lam / 3.0, 1e-12) if alpha == 1.0 else min(lam * 4.0, 1.0)
        # duals: the Newton step with its own fraction to the boundary, kept near mu / s
        dz_lo = mu / s_lo - z_lo - z_lo / s_lo * d_lo
        dz_hi = mu / s_hi - z_hi - z_hi / s_hi * d_hi
        alpha_z = 1.0
        for z, dz in ((z_lo, dz_lo), (z_hi, dz_hi)):
            neg = dz < 0
            if neg.any():
                alpha_z = min(alpha_z, float(np.min(-cfg.tau * z[neg] / dz[neg])))
        decrease = phi - phi_new
        stalled = alpha < 1.0 and decrease <= cfg.stall_tol * (cost + mu * n_slack)
        x, r, jac, c, a = x_new, r_new, jac_new, c_new, a_new
        s_lo, s_hi, phi = sl_new, sh_new, phi_new
        z_lo = np.clip(z_lo + alpha_z * dz_lo, 1e-10 * mu / s_lo, 1e10 * mu / s_lo)
        z_hi = np.clip(z_hi + alpha_z * dz_hi, 1e-10 * mu / s_hi, 1e10 * mu / s_hi)
        cost = 0.5 * float(r @ r)
        history.append(cost)
        log.debug("IP %d: cost %.6g, mu %.2e, step %.3g, dual step %.3g, damping %.1e, %d held", it, cost, mu,
                  alpha, alpha_z, lam, int(held.sum()))
        if callback is not None:
            callback(it, cost)
        if mu <= cfg.mu_min and stalled:
            reason, converged = "stalled at mu_min: cut-back steps barely lower the merit", True
            break
        if mu <= cfg.mu_min and decrease <= cfg.ftol * max(abs(phi + decrease), 1e-300):
            reason, converged = "relative decrease below ftol at mu_min", True
            break
    else:
        it = cfg.max_iter
    seconds = time.perf_counter() - t0
    log.debug("IP: %s after %d iterations, cost %.3e, mu %.1e, %.2fs", reason, it, cost, mu, seconds)
    return LMResult(x, cost, r, it, converged, reason, history, seconds)
