"""Tessellating a million-node honeycomb: time and peak memory (this process alone)."""

from __future__ import annotations

import hexframe as hf
from common import best_time, emit, peak_rss_mb, quick


def main() -> None:
    srf = hf.load_surface("thesis")
    base = peak_rss_mb()
    n_side = 200 if quick() else 707  # (2n + 1)(n + 1) nodes: about 10^6 for n = 707
    t, frame = best_time(lambda: hf.tessellate(srf, cells=(n_side, n_side)), repeat=1)
    peak = peak_rss_mb()
    emit("tessellate", f"hex layout, {frame.n_nodes:,} nodes, {frame.n_struts:,} struts", t, "s", "<= 5 s", "",
         t <= 5.0)
    emit("tessellate", f"peak memory, {frame.n_nodes:,} nodes", peak, "MB", "<= 1024 MB",
         f"interpreter + imports {base:.0f} MB", peak <= 1024)


if __name__ == "__main__":
    main()
