"""Rationalisation at 1e5 nodes, whole and uncapped: K = 3 slide from the cached slide relaxation of thesis
hex 223 x 223 (cached_relaxation.py), as ``hexframe run`` would rationalise it: issue 4's <= 120 s and <= 4 GB.

Its own script, so that run.py's process for it measures this run's peak memory alone. Skipped with --quick.
"""

from __future__ import annotations

import time

import cached_relaxation
import hexframe as hf
from common import emit, peak_rss_mb, quick, reference_note


def main() -> None:
    if quick():
        return
    srf = hf.load_surface("thesis")
    frame = cached_relaxation.load(srf)
    lo, hi = cached_relaxation.relax_angles(frame.n_nodes)
    t0 = time.perf_counter()
    rat = hf.rationalize(frame, srf, lengths=3, tol=0.1, boundary="slide")
    t = time.perf_counter() - t0
    rep = rat.report
    emit("rationalize", f"hex 223x223 from its cached slide relaxation (as hexframe run): {frame.n_nodes:,} nodes, "
         "K=3 slide, the whole run", t, "s", "<= 120 s",
         reference_note(f"converged={rep['converged']}, {rep['passes']} passes (interior-point pass: "
                        f"{rep['interior_point_pass']}), {rep['iterations']} it, max|L-t| "
                        f"{rep['max_length_error']:.3g}, deviation max {rep['deviation_max']:.3g} mm, envelope "
                        f"{rep['envelope_ok']}; relaxed in [{lo:g}, {hi:g}] deg"),
         t <= 120.0 and rat.converged)
    peak = peak_rss_mb()
    emit("rationalize", "hex 223x223 from its cached slide relaxation: peak memory (this run alone)", peak, "MB",
         "<= 4096 MB", "", peak <= 4096)


if __name__ == "__main__":
    main()
