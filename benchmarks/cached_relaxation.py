"""The relaxed 1e5-node frames that bench_rationalize_1e5.py starts from, cached in data/.

Thesis surface, relaxed as ``hexframe run`` relaxes a frame of that size before rationalising it, inside the
envelope narrowed by :func:`hexframe.solve.start_angles` ([61, 164] degrees):

* ``"slide"``: hex 223 x 223 (100,128 nodes), a sliding boundary;
* ``"free"``: hex 158 x 316 (100,489 nodes), a free boundary with the mean strut length held at the drawn
  grid's (``hexframe run``'s ``keep_scale``).

Each relaxation takes 7-17 minutes on the 2-core benchmark machine (issue 3's bar, not issue 4's), so the relaxed
nodes' (u, v) are stored (float64, 1.5 MB each) and the nodes are evaluated from them. Rebuild the files with
``python benchmarks/cached_relaxation.py [slide|free]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import hexframe as hf

DATA = Path(__file__).resolve().parent / "data"
CELLS = {"slide": (223, 223), "free": (158, 316)}
PATHS = {"slide": DATA / "thesis_hex223x223_slide.npz", "free": DATA / "thesis_hex158x316_free.npz"}
ANGLES = (60.0, 165.0)


def relax_angles(n_nodes: int, boundary: str = "slide") -> tuple[float, float]:
    """The envelope the cached frame was relaxed in (degrees), as ``hexframe run`` chooses it."""
    return hf.solve.start_angles(n_nodes, boundary, ANGLES)


def relax_as_run(frame: hf.Frame, surface: hf.NurbsSurface, boundary: str) -> hf.RelaxResult:
    """The relaxation ``hexframe run`` makes of ``frame`` before rationalising it with ``boundary`` ("slide" or
    "free"): inside :func:`relax_angles`, a free frame's mean strut length held at the drawn one's."""
    target = float(hf.metrics.strut_lengths(frame).mean()) if boundary == "free" else None
    return hf.relax(frame, surface, "equalize", boundary, angles=relax_angles(frame.n_nodes, boundary),
                    target_length=target)


def load(surface: hf.NurbsSurface, boundary: str = "slide") -> hf.Frame:
    """The cached relaxed frame on ``surface`` (the thesis surface): every node on it, every node angle within
    :func:`relax_angles`. Raises ValueError when the file does not fit."""
    frame = hf.tessellate(surface, cells=CELLS[boundary])
    path = PATHS[boundary]
    uv = np.load(path)["uv"]
    if uv.shape != frame.uv.shape:
        raise ValueError(f"{path.name}: (u, v) of shape {uv.shape}, the frame has {frame.uv.shape}")
    relaxed = frame.with_nodes(surface.evaluate(uv[:, 0], uv[:, 1]), uv)
    lo, hi = relax_angles(frame.n_nodes, boundary)
    q = hf.metrics.quality(relaxed, surface, (lo - 1e-6, hi + 1e-6))
    if not q["ok"]:
        raise ValueError(f"{path.name}: the frame is outside its envelope [{lo:g}, {hi:g}] deg ({q})")
    return relaxed


def main(argv: list[str]) -> int:
    which = argv or list(PATHS)
    unknown = [b for b in which if b not in PATHS]
    if unknown:
        print(f"cached_relaxation.py: unknown frame(s) {unknown}; expected some of {list(PATHS)}", file=sys.stderr)
        return 2
    surface = hf.load_surface("thesis")
    for boundary in which:
        t0 = time.perf_counter()
        result = relax_as_run(hf.tessellate(surface, cells=CELLS[boundary]), surface, boundary)
        print(f"{boundary}: {result!r} in {time.perf_counter() - t0:.0f} s")
        DATA.mkdir(exist_ok=True)
        np.savez_compressed(PATHS[boundary], uv=result.frame.uv)
        load(surface, boundary)  # the file just written reads back within its envelope
        print(f"wrote {PATHS[boundary]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
