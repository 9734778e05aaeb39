"""Relaxation on the surface: the thesis case (seed method and equalize), and time per iteration vs size."""

from __future__ import annotations

import importlib
import time

import numpy as np

import hexframe as hf
from common import emit, median_time, peak_rss_mb, quick, reference_note, runs_note
from hexframe import optim
from hexframe.interior import IPSettings, interior_point

relax_mod = importlib.import_module("hexframe.relax")  # the module (hexframe.relax is the function)


def _interior_iteration(srf, frame) -> tuple[float, int, str] | None:
    """Seconds per interior-point iteration on ``frame`` (boundary fixed), from its own start when that is
    inside the envelope, with the lengths' curvature model as relax passes it: 6 iterations less 1 (the first
    also does the symbolic analysis), the unknowns and the factorisation ("cholesky", as relax runs it)."""
    prob = relax_mod._problem(frame, srf, relax_mod.held_parameters(frame, srf, "fixed"), (60.0, 165.0), None, 0.5)
    x = np.append(prob.uv0[prob.free], prob.scale)
    if not prob.strictly_inside(x):
        return None
    (u0, u1), (v0, v1) = srf.domain
    lower = np.append(np.broadcast_to(np.array([u0, v0]), prob.uv0.shape)[prob.free], 1e-9 * prob.scale)
    upper = np.append(np.broadcast_to(np.array([u1, v1]), prob.uv0.shape)[prob.free], np.inf)
    times = []
    for n_it in (1, 6):
        settings = IPSettings(max_iter=n_it, mu0=relax_mod._MU0 * prob.scale**2, solver="cholesky")
        t0 = time.perf_counter()
        interior_point(prob.constrained, x, *prob.constraint_bounds(), lower=lower, upper=upper, settings=settings,
                       curvature=lambda z, y: prob.curvature(z))
        times.append(time.perf_counter() - t0)
    return (times[1] - times[0]) / 5.0, prob.n_var, optim.resolve_solver("cholesky", prob.n_var, steady=True).upper()


def _thesis_case(srf) -> None:
    frame = hf.tessellate(srf, layout="thesis", num=50)
    t0 = time.perf_counter()
    seed = hf.relax(frame, srf, method="thesis")
    t = time.perf_counter() - t0
    rep = seed.report
    emit("relax", "thesis method, thesis case: variations at 0.1 mm", rep["after"]["variations"], "count",
         f"< {rep['before']['variations']} (start)", "seed 437 -> 316", rep["after"]["variations"] <
         rep["before"]["variations"])
    emit("relax", "thesis method, thesis case: time", t, "s", "", reference_note(), None)
    for boundary, std_bar, var_bar in (("fixed", 3.0, 200), ("slide", 1.0, 80), ("free", None, None)):
        t, times, res = median_time(lambda b=boundary: hf.relax(frame, srf, method="equalize", boundary=b))
        after = res.report["after"]
        ok = res.report["envelope_ok"]
        emit("relax", f"equalize/{boundary}, thesis case: time ({res.report['iterations']} iterations)", t, "s",
             "<= 1 s", reference_note(runs_note(times)), t <= 1.0)
        emit("relax", f"equalize/{boundary}, thesis case: strut-length std", after["std"], "mm",
             "" if std_bar is None else f"<= {std_bar} mm", f"start {res.report['before']['std']:.2f} mm",
             None if std_bar is None else (after["std"] <= std_bar and ok))
        emit("relax", f"equalize/{boundary}, thesis case: variations at 0.1 mm", after["variations"], "count",
             "" if var_bar is None else f"<= {var_bar}", "seed 316 after its relaxation",
             None if var_bar is None else (after["variations"] <= var_bar and ok))


def _scaling(srf) -> None:
    sizes = ((22, 22), (70, 70)) if quick() else ((22, 22), (70, 70), (223, 223))  # ~1e3, 1e4, 1e5 nodes
    for cells in sizes:
        frame = hf.tessellate(srf, cells=cells)
        iters = 10
        t0 = time.perf_counter()
        res = hf.relax(frame, srf, method="equalize", boundary="fixed", max_iter=iters)
        t = time.perf_counter() - t0
        n_it = max(res.report["iterations"], 1)
        emit("relax", f"equalize/fixed, hex {frame.n_nodes:,} nodes: time per iteration ({n_it} it, "
             f"{res.report['reason'][:40]})", t / n_it, "s", "linear in n", "", None)
        timed = _interior_iteration(srf, frame)
        if timed is not None:
            emit("relax", f"equalize/fixed, hex {frame.n_nodes:,} nodes: time per interior-point iteration "
                 f"({timed[1]:,} unknowns, {timed[2]})", timed[0], "s", "linear in n", reference_note(), None)
    if not quick():
        frame = hf.tessellate(srf, cells=sizes[-1])
        iters = 20
        t0 = time.perf_counter()
        res = hf.relax(frame, srf, method="equalize", boundary="fixed", max_iter=iters)
        t = time.perf_counter() - t0
        rep = res.report
        emit("relax", f"equalize/fixed, hex {frame.n_nodes:,} nodes, capped at {iters} iterations per attempt "
             f"({rep['iterations']} in all; converged: {rep['converged']}; envelope {rep['envelope_ok']}; std "
             f"{rep['before']['std']:.3f} -> "
             f"{rep['after']['std']:.3f} mm)", t, "s", "<= 60 s for a whole run", reference_note(),
             bool(rep["converged"]) and t <= 60.0)
        peak = peak_rss_mb()
        emit("relax", f"equalize, peak memory, {frame.n_nodes:,} nodes", peak, "MB", "<= 2048 MB", "", peak <= 2048)


def main() -> None:
    srf = hf.load_surface("thesis")
    _thesis_case(srf)
    _scaling(srf)


if __name__ == "__main__":
    main()
