"""Rationalisation: the seed's case end to end, and iterations / time / memory for 1e3, 1e4, 1e5-node frames.

Sizes above 1e3 nodes run with a capped iteration budget (the full solve does not fit a benchmark run there yet;
see docs/rationalize.md), and report whether they converged.
"""

from __future__ import annotations

import time

import hexframe as hf
from common import emit, peak_rss_mb, quick


def _case(srf, frame, max_iter: int, label: str, budget_s: float | None) -> None:
    t0 = time.perf_counter()
    rat = hf.rationalize(frame, srf, lengths=3, tol=0.1, boundary="free", max_iter=max_iter)
    t = time.perf_counter() - t0
    rep = rat.report
    ref = (f"{rep['iterations']} LM iterations + {rep['polish_steps']} polish, converged={rep['converged']}, "
           f"max|L-t| {rep['max_length_error']:.2g}, deviation max {rep['deviation_max']:.3g}")
    emit("rationalize", f"{label}: {frame.n_nodes:,} nodes, K=3 free, max_iter={max_iter}", t, "s",
         "" if budget_s is None else f"<= {budget_s:g} s", ref, None if budget_s is None else t <= budget_s)
    emit("rationalize", f"{label}: iterations per second", rep["iterations"] / t, "it/s", "", "", None)


def main() -> None:
    srf = hf.load_surface("thesis")
    t0 = time.perf_counter()
    frame = hf.tessellate(srf, layout="thesis", num=50)
    rat = hf.rationalize(frame, srf, lengths=3, tol=0.1, boundary="slide")
    t = time.perf_counter() - t0
    rep = rat.report
    emit("rationalize", "thesis num=50, K=3 slide, end to end", t, "s", "<= 2 s",
         f"converged={rep['converged']}, {rep['iterations']} it, deviation max {rep['deviation_max']:.3g} mm",
         t <= 2.0)
    t0 = time.perf_counter()
    seed = hf.rationalize(frame, srf, lengths=9, tol=0.1, method="thesis", cluster="range", max_iter=2000)
    t = time.perf_counter() - t0
    rep = seed.report
    emit("rationalize", "thesis method, range K=9, 2000 sweeps", t, "s", "",
         f"deviation mean {rep['deviation_mean']:.3g} max {rep['deviation_max']:.3g} (seed 0.7 / 7)", None)
    sizes = [(15, 30, 250, None)] if quick() else [(15, 30, 250, None), (50, 97, 40, None), (158, 316, 8, 120.0)]
    for nu, nv, it, budget in sizes:
        f = hf.tessellate(srf, cells=(nu, nv))
        _case(srf, f, it, f"hex {nu}x{nv}", budget)
    peak = peak_rss_mb()
    emit("rationalize", "peak memory (whole run)", peak, "MB", "<= 4096 MB", "", peak <= 4096)


if __name__ == "__main__":
    main()
