"""Rationalisation: the seed's case end to end, and iterations / time / memory for 1e3, 1e4, 1e5-node frames.

1e4 and 1e5 nodes run with capped iteration budgets (40 and 10) and report whether they converged; the
interior-point pass runs whole from relaxed frames of 1e3 and 1e4 nodes (the latter relaxed first), and two whole
rationalisations of 1e4-node relaxations (free hex 50 x 97, slide hex 70 x 70) as ``hexframe run`` makes them.
At 1e5 nodes the benchmark also times the two kernels of one LM iteration (residuals + Jacobian, one
factorisation of the damped normal equations, as the solver does it) and projects a whole solve from them
(docs/rationalize.md).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

import cached_relaxation
import hexframe as hf
from common import emit, median_time, peak_rss_mb, quick, reference_note, runs_note
from hexframe import pardiso
from hexframe import solve as hs
from hexframe.optim import LDL, Cholesky
from hexframe.solve_terms import Terms, angle_triples


def _case(srf, frame, max_iter: int, label: str, budget_s: float | None) -> None:
    t0 = time.perf_counter()
    # the LM passes' speed from the grid: no relaxed start (a free boundary's default; relax's benchmarks time
    # the relaxation), no restarts, no tightening (see _tightening)
    rat = hf.rationalize(frame, srf, lengths=3, tol=0.1, boundary="free", max_iter=max_iter,
                         restarts=0, tighten=False, relaxed_start=False)
    t = time.perf_counter() - t0
    rep = rat.report
    ref = (f"{rep['iterations']} LM iterations + {rep['polish_steps']} polish, converged={rep['converged']}, "
           f"max|L-t| {rep['max_length_error']:.2g}, deviation max {rep['deviation_max']:.3g}")
    emit("rationalize", f"{label}: {frame.n_nodes:,} nodes, K=3 free, max_iter={max_iter}", t, "s",
         "" if budget_s is None else f"<= {budget_s:g} s", reference_note(ref),
         None if budget_s is None else t <= budget_s)
    emit("rationalize", f"{label}: LM iterations per second of the whole run (polish included)",
         rep["iterations"] / t, "it/s", "", "", None)


def _interior_pass(srf, frame, boundary: str, label: str) -> None:
    """The interior-point pass alone (hexframe.solve_lifted, as rationalize runs it after a missed LM pass) from a
    relaxed ``frame``, K = 3: time, iterations and time per iteration."""
    clus = hs._initial_clustering(hf.metrics.strut_lengths(frame), 3, 0.1, "kmeans", None)
    t0 = time.perf_counter()
    x, uv, tg, assign, info = hs._lifted(frame, srf, clus, boundary=boundary, held_targets=np.zeros(clus.k, bool),
                                         tol=0.1, angles=(60.0, 165.0), max_iter=hs._LIFTED_ITER)
    t = time.perf_counter() - t0
    rec = info["stages"][0]["interior_point"]
    g = frame.with_nodes(x, uv)
    err = float(np.abs(hf.metrics.strut_lengths(g) - tg[assign]).max())
    ok = hf.metrics.quality(g, srf)["ok"]
    emit("rationalize", f"interior-point pass, {label}: {frame.n_nodes:,} nodes, K=3 {boundary}", t, "s", "",
         reference_note(f"{rec['iterations']} iterations, {rec['reason'][:40]}, max|L-t| {err:.3g} mm, "
                        f"envelope {ok}, {rec['linear_solver']}"), None)
    emit("rationalize", f"interior-point pass, {label}: time per iteration", t / max(rec["iterations"], 1), "s",
         "linear in n", "", None)


def _whole(srf, frame, label: str) -> None:
    """The whole rationalisation, K = 3 free, from a held-scale relaxation as ``hexframe run`` does it (every
    pass, restart and tightening rationalize chooses): time, passes and what came out."""
    t0 = time.perf_counter()
    rat = hf.rationalize(frame, srf, lengths=3, tol=0.1, boundary="free", relaxed_start=False)
    t = time.perf_counter() - t0
    rep = rat.report
    wide = rep["wider_scale"]
    wider = "not run" if wide is None else f"pass {wide['pass']}, adopted={wide['adopted']}"
    emit("rationalize", f"{label}: {frame.n_nodes:,} nodes, K=3 free, the whole run", t, "s", "",
         reference_note(f"converged={rep['converged']}, {rep['passes']} passes (interior-point pass: "
                        f"{rep['interior_point_pass']}; wider scale: {wider}), {rep['iterations']} it, max|L-t| "
                        f"{rep['max_length_error']:.3g}, deviation max {rep['deviation_max']:.3g} mm"), None)


def _sliding(srf, frame) -> None:
    """The whole rationalisation, K = 3 slide, of a frame relaxed as ``hexframe run`` relaxes it (inside the
    envelope by START_ROOM from _LIFTED_FIRST_FROM nodes on, so that the interior-point pass comes first);
    the relaxation is not timed."""
    angles = cached_relaxation.relax_angles(frame.n_nodes, "slide")
    rel = cached_relaxation.relax_as_run(frame, srf, "slide").frame
    t0 = time.perf_counter()
    rat = hf.rationalize(rel, srf, lengths=3, tol=0.1, boundary="slide")
    t = time.perf_counter() - t0
    rep = rat.report
    emit("rationalize", f"hex 70x70 from its slide relaxation (as hexframe run): {frame.n_nodes:,} nodes, K=3 "
         "slide, the whole run", t, "s", "",
         reference_note(f"converged={rep['converged']}, {rep['passes']} passes (interior-point pass: "
                        f"{rep['interior_point_pass']}), {rep['iterations']} it, max|L-t| "
                        f"{rep['max_length_error']:.3g}, deviation max {rep['deviation_max']:.3g} mm; relaxed in "
                        f"[{angles[0]:g}, {angles[1]:g}] deg"), None)


def _kernels(srf, frame) -> None:
    """Time one LM iteration's kernels on ``frame``: residuals + Jacobian, and one factorisation of J^T J + lam D
    by qdldl's LDL^T, by CHOLMOD and by PARDISO where MKL is installed (what the solver uses at this size then,
    CHOLMOD otherwise)."""
    n = frame.n_nodes
    clus = hf.cluster(hf.metrics.strut_lengths(frame), 3)
    prob = hs._Problem(frame, srf, 3, "free", np.zeros(3, dtype=bool), False)
    terms = Terms(n, frame.struts, angle_triples(n, frame.struts), 3, 1.0, 1.0, 50.0, np.radians(61.0),
                  np.radians(164.0))
    z = np.concatenate([np.column_stack([frame.uv, np.zeros(n)]).ravel(), clus.targets])
    fun = hs._stage_fun(prob, terms, z, None)
    t0 = time.perf_counter()
    _, jacobian = fun(z[prob.free_idx])
    jac = jacobian()  # the stages make it only for accepted steps; the LM's iteration needs it
    t_fun = time.perf_counter() - t0
    a = (jac.T @ jac).tocsc()
    ns = a.shape[0] - 3
    a11 = (a[:ns, :ns] + sp.diags(1e-3 * a.diagonal()[:ns] + 1e-9)).tocsc()
    t0 = time.perf_counter()
    LDL(a11)
    t_ldl = time.perf_counter() - t0
    t0 = time.perf_counter()
    Cholesky(a11)
    t_chol = time.perf_counter() - t0
    t_par = None
    if pardiso.available():
        t0 = time.perf_counter()
        pardiso.Pardiso(a11)
        t_par = time.perf_counter() - t0
    # thesis case: 172 iterations made 267 evaluations and 262 factorisations, about 1.5 of each per iteration
    projected = 250 * 1.5 * (t_fun + (t_chol if t_par is None else t_par))
    emit("rationalize", f"{n:,} nodes: residuals + Jacobian", t_fun, "s", "", f"{jac.shape[0]:,} x {jac.shape[1]:,}")
    emit("rationalize", f"{n:,} nodes: one sparse LDL^T (qdldl, AMD)", t_ldl, "s", "",
         f"{a11.shape[0]:,} unknowns, {a11.nnz:,} entries", None)
    choice = "" if t_par is not None else "; the solver's choice here"
    emit("rationalize", f"{n:,} nodes: one sparse Cholesky (CHOLMOD, supernodal{choice})", t_chol, "s", "",
         f"{t_ldl / t_chol:.1f}x faster than LDL^T", None)
    if t_par is not None:
        emit("rationalize", f"{n:,} nodes: one sparse Cholesky (MKL PARDISO, analysis included; the solver's "
             "choice here)", t_par, "s", "", f"{t_chol / t_par:.1f}x faster than CHOLMOD", None)
    # not the path hexframe run takes at this size (it relaxes, then the interior-point pass: the free 1e5 row of
    # bench_rationalize_1e5.py times that whole run), so no bar: what the LM passes alone would cost from the grid
    emit("rationalize", f"{n:,} nodes: the LM passes from the raw grid (relaxed_start=False), projected "
         "(250 it x 1.5 x (evaluation + factorisation))", projected, "s", "",
         reference_note("projection from the two kernels, not a run"), None)


def _thesis_k3(srf, frame, label: str, include_tessellation: bool) -> None:
    """Time K=3 slide on the thesis case from ``frame`` (plus tessellating it, for the end-to-end figure): the
    median of three runs."""

    def run():
        start = hf.tessellate(srf, layout="thesis", num=50) if include_tessellation else frame
        return hf.rationalize(start, srf, lengths=3, tol=0.1, boundary="slide").report

    t, times, rep = median_time(run)
    emit("rationalize", f"thesis num=50, K=3 slide, {label}", t, "s", "<= 2 s",
         reference_note(f"converged={rep['converged']}, {rep['iterations']} it, deviation max "
                        f"{rep['deviation_max']:.3g} mm; {runs_note(times)}"), t <= 2.0)


def _tightening(srf) -> None:
    """K = 1 slide on the thesis surface at num = 30, where one exact length leaves nodes far off the surface: the
    whole run and what the tightening (the tolerance spent on the surface) does. (The num = 50 K = 2 slide case
    this row used to time now ends its pass on the surface, so the tightening did not run there.)"""
    frame = hf.tessellate(srf, layout="thesis", num=30)
    t0 = time.perf_counter()
    rep = hf.rationalize(frame, srf, lengths=1, tol=0.1, boundary="slide").report
    t = time.perf_counter() - t0
    tg = rep["tighten"]
    before = (f"{tg['deviation_max_before']:.3g} mm before it, adopted={tg['adopted']}" if tg["ran"] else
              f"the tightening did not run (every node within {hs._TIGHTEN_ABOVE:g} mm of the surface already)")
    emit("rationalize", "thesis num=30, K=1 slide with the tightening: deviation max", rep["deviation_max"], "mm",
         "", f"{before}; max|L-t| {rep['max_length_error']:.3g} mm", None)
    emit("rationalize", f"thesis num=30, K=1 slide with the tightening: time ({rep['passes']} passes, "
         f"{tg.get('iterations', 0)} tightening iterations)", t, "s", "", reference_note(), None)


def main() -> None:
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, layout="thesis", num=50)
    _thesis_k3(srf, frame, "end to end", True)
    _thesis_k3(srf, hf.relax(frame, srf, "equalize", "slide").frame,
               "from the slide relaxation (as hexframe run)", False)
    if not quick():
        _tightening(srf)
    sweeps = 200 if quick() else 2000
    t0 = time.perf_counter()
    seed = hf.rationalize(frame, srf, lengths=9, tol=0.1, method="thesis", cluster="range", max_iter=sweeps)
    t = time.perf_counter() - t0
    rep = seed.report
    emit("rationalize", f"thesis method, range K=9, {sweeps} sweeps", t, "s", "",
         f"deviation mean {rep['deviation_mean']:.3g} max {rep['deviation_max']:.3g} (seed 0.7 / 7)", None)
    sizes = [(15, 30, 250)] if quick() else [(15, 30, 250), (50, 97, 40)]
    for nu, nv, it in sizes:
        f = hf.tessellate(srf, cells=(nu, nv))
        _case(srf, f, it, f"hex {nu}x{nv}", None)
    _interior_pass(srf, hf.relax(frame, srf, "equalize", "slide").frame, "slide", "thesis slide relaxation")
    if not quick():
        f = hf.tessellate(srf, cells=(50, 97))
        held = cached_relaxation.relax_as_run(f, srf, "free").frame
        _interior_pass(srf, held, "free", "hex 50x97 held-scale free relaxation (as hexframe run)")
        _whole(srf, held, "hex 50x97 from its held-scale free relaxation (as hexframe run)")
        _sliding(srf, hf.tessellate(srf, cells=(70, 70)))
        big = hf.tessellate(srf, cells=(158, 316))
        _case(srf, big, 10, "hex 158x316 (a real run, capped)", None)
        _kernels(srf, big)
    peak = peak_rss_mb()
    emit("rationalize", "peak memory (whole run)", peak, "MB", "<= 4096 MB", "", peak <= 4096)


if __name__ == "__main__":
    main()
