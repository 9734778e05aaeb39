"""Rationalisation at 1e5 nodes, whole and uncapped, K = 3 on the thesis surface: hex 223 x 223 slide from the raw
grid (its node angles 61.5-157.9 degrees, so rationalize starts with the interior-point pass) and from the cached
slide relaxation (cached_relaxation.py), and hex 158 x 316 free from its cached held-scale relaxation, each as
``hexframe run`` would rationalise it: issue 4's <= 120 s and <= 4 GB.

Its own script, so that run.py's process for it measures these runs' peak memory alone. Skipped with --quick.
"""

from __future__ import annotations

import time

import cached_relaxation
import hexframe as hf
from common import emit, peak_rss_mb, quick, reference_note


def _run(srf, frame, boundary: str, label: str, extra: str, **options) -> None:
    """Time the whole K = 3 rationalisation of ``frame`` and emit its row against the 120 s bar."""
    t0 = time.perf_counter()
    rat = hf.rationalize(frame, srf, lengths=3, tol=0.1, boundary=boundary, **options)
    t = time.perf_counter() - t0
    rep = rat.report
    emit("rationalize", f"{label}: {frame.n_nodes:,} nodes, K=3 {boundary}, the whole run", t, "s",
         "<= 120 s", reference_note(f"converged={rep['converged']}, {rep['passes']} passes (interior-point pass: "
                                    f"{rep['interior_point_pass']}), {rep['iterations']} it, max|L-t| "
                                    f"{rep['max_length_error']:.3g}, deviation max {rep['deviation_max']:.3g} mm, "
                                    f"envelope {rep['envelope_ok']}{extra}"),
         t <= 120.0 and rat.converged)


def main() -> None:
    if quick():
        return
    srf = hf.load_surface("thesis")
    _run(srf, hf.tessellate(srf, cells=cached_relaxation.CELLS["slide"]), "slide", "hex 223x223 from the raw grid", "")
    frame = cached_relaxation.load(srf, "slide")
    lo, hi = cached_relaxation.relax_angles(frame.n_nodes, "slide")
    _run(srf, frame, "slide", "hex 223x223 from its cached slide relaxation (as hexframe run)",
         f"; relaxed in [{lo:g}, {hi:g}] deg")
    frame = cached_relaxation.load(srf, "free")
    lo, hi = cached_relaxation.relax_angles(frame.n_nodes, "free")
    # hexframe run holds a free frame's scale and so starts from its relaxation as it is (relaxed_start=False)
    _run(srf, frame, "free", "hex 158x316 from its cached held-scale free relaxation (as hexframe run)",
         f"; relaxed in [{lo:g}, {hi:g}] deg", relaxed_start=False)
    peak = peak_rss_mb()
    emit("rationalize", "1e5 nodes, the three runs above: peak memory (this process alone)", peak, "MB",
         "<= 4096 MB", "", peak <= 4096)


if __name__ == "__main__":
    main()
