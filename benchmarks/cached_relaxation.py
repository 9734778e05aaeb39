"""The 1e5-node sliding frame that bench_rationalize_1e5.py starts from, cached in data/.

Thesis surface, hex 223 x 223 (100,128 nodes), relaxed with a sliding boundary inside the envelope narrowed as
``hexframe run`` narrows it for a frame of that size (:func:`hexframe.solve.start_angles`: [61, 164] degrees).
That relaxation takes about 17 minutes on the 2-core benchmark machine (issue 3's bar, not issue 4's), so the
relaxed nodes' (u, v) are stored (float64, 1.5 MB) and the nodes are evaluated from them. Rebuild the file with
``python benchmarks/cached_relaxation.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import hexframe as hf

PATH = Path(__file__).resolve().parent / "data" / "thesis_hex223x223_slide.npz"
CELLS = (223, 223)
ANGLES = (60.0, 165.0)


def relax_angles(n_nodes: int) -> tuple[float, float]:
    """The envelope the cached frame was relaxed in (degrees), as ``hexframe run`` chooses it."""
    return hf.solve.start_angles(n_nodes, "slide", ANGLES)


def load(surface: hf.NurbsSurface) -> hf.Frame:
    """The cached relaxed frame on ``surface`` (the thesis surface): every node on it, every node angle within
    :func:`relax_angles`, the boundary nodes on their edges. Raises ValueError when the file does not fit."""
    frame = hf.tessellate(surface, cells=CELLS)
    uv = np.load(PATH)["uv"]
    if uv.shape != frame.uv.shape:
        raise ValueError(f"{PATH.name}: (u, v) of shape {uv.shape}, the frame has {frame.uv.shape}")
    relaxed = frame.with_nodes(surface.evaluate(uv[:, 0], uv[:, 1]), uv)
    lo, hi = relax_angles(frame.n_nodes)
    q = hf.metrics.quality(relaxed, surface, (lo - 1e-6, hi + 1e-6))
    if not q["ok"]:
        raise ValueError(f"{PATH.name}: the frame is outside its envelope [{lo:g}, {hi:g}] deg ({q})")
    return relaxed


def main() -> int:
    surface = hf.load_surface("thesis")
    frame = hf.tessellate(surface, cells=CELLS)
    angles = relax_angles(frame.n_nodes)
    t0 = time.perf_counter()
    result = hf.relax(frame, surface, "equalize", "slide", angles=angles)
    print(f"{result!r} in {time.perf_counter() - t0:.0f} s")
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, uv=result.frame.uv)
    load(surface)  # the file just written reads back within its envelope
    print(f"wrote {PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
