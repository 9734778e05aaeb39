"""Figures with matplotlib (no pyplot, no display): the colour-coded plan (the seed's figures 32-35), strut length
histograms before and after (its figures 18-19) and the deviation map. Output is deterministic (no dates, fixed SVG
ids)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError
from ..pipeline import RunResult
from .data import Tables
from .style import class_colours, class_layer_name, hex_colour

__all__ = ["plan_figure", "histogram_figure", "deviation_figure", "save_svg", "save_png", "png_bytes", "svg_text"]


def _mpl():
    try:
        import matplotlib
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingDependencyError("plots need matplotlib: pip install 'hexframe[plot]'") from None
    matplotlib.rcParams["svg.hashsalt"] = "hexframe"
    return Figure, LineCollection


def _nice(x: float) -> float:
    """1, 2 or 5 times a power of ten, at most ``x``."""
    if x <= 0 or not math.isfinite(x):
        return 1.0
    e = 10.0 ** math.floor(math.log10(x))
    return max(m * e for m in (1.0, 2.0, 5.0) if m * e <= x)


def _scale_bar(ax, xy: np.ndarray) -> None:
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    w = float(hi[0] - lo[0]) or 1.0
    bar = _nice(w / 5.0)
    y = float(lo[1]) - 0.06 * max(w, float(hi[1] - lo[1]))
    ax.plot([lo[0], lo[0] + bar], [y, y], color="black", lw=3, solid_capstyle="butt")
    label = f"{bar / 1000:g} m" if bar >= 1000 else f"{bar:g} mm"
    ax.text(lo[0] + bar / 2, y, label, ha="center", va="bottom", fontsize=8)


def plan_figure(result: RunResult, t: Tables):
    """Top view, each strut coloured by its length class; legend with lengths and counts; scale bar."""
    Figure, LineCollection = _mpl()
    f = result.final
    xy = f.nodes[:, :2]
    fig = Figure(figsize=(8.0, 7.0), dpi=120)
    ax = fig.add_subplot()
    rgbs = [tuple(c / 255 for c in rgb) for rgb in class_colours(len(t.labels))]
    segs = xy[f.struts]
    cls = result.assignment
    for k, (lab, tg) in enumerate(zip(t.labels, result.targets, strict=True)):
        sel = cls == k
        ax.add_collection(LineCollection(segs[sel], colors=[rgbs[k]], linewidths=1.2,
                                         label=f"{class_layer_name(lab, tg)}  x {int(sel.sum())}"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    _scale_bar(ax, xy)
    ax.axis("off")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False, title="strut classes",
              ncol=max(1, math.ceil(len(t.labels) / 30)))
    ax.set_title(f"{result.surface.name or 'surface'}: {f.n_struts} struts in {len(t.labels)} lengths", fontsize=10)
    return fig


def histogram_figure(result: RunResult, t: Tables):
    """Strut length histograms: initial, relaxed, rationalised (targets marked)."""
    Figure, _ = _mpl()
    fig = Figure(figsize=(8.0, 6.0), dpi=100)
    data = (("initial (tessellated)", t.initial_lengths), ("relaxed", t.relaxed_lengths),
            ("rationalised", t.lengths))
    allv = np.concatenate([d for _, d in data])
    bins = np.linspace(float(allv.min()), float(allv.max()), 80) if allv.size and np.ptp(allv) > 0 else 10
    axes = fig.subplots(3, 1, sharex=True)
    for ax, (title, values) in zip(axes, data, strict=True):
        ax.hist(values, bins=bins, color="#4c72b0")
        ax.set_ylabel("struts")
        ax.set_title(title, fontsize=9, loc="left")
    for tg, rgb in zip(result.targets, class_colours(len(t.labels)), strict=True):
        axes[2].axvline(tg, color=hex_colour(rgb), lw=1, ls="--")
    axes[2].set_xlabel("strut length (mm)")
    fig.tight_layout()
    return fig


def deviation_figure(result: RunResult):
    """Top view of the nodes coloured by their deviation from the surface (mm)."""
    Figure, LineCollection = _mpl()
    f = result.final
    xy = f.nodes[:, :2]
    fig = Figure(figsize=(8.0, 6.0), dpi=100)
    ax = fig.add_subplot()
    ax.add_collection(LineCollection(xy[f.struts], colors="#c8c8c8", linewidths=0.6))
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=result.deviation, s=9, cmap="viridis", zorder=3)
    fig.colorbar(sc, ax=ax, label="deviation from the surface (mm)", shrink=0.8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    _scale_bar(ax, xy)
    ax.axis("off")
    fig.tight_layout()
    return fig


def save_svg(fig, path: Path) -> Path:
    fig.savefig(path, format="svg", metadata={"Date": None}, bbox_inches="tight")
    return path


def save_png(fig, path: Path) -> Path:
    fig.savefig(path, format="png", metadata={"Software": None}, bbox_inches="tight")
    return path


def png_bytes(fig, tight: bool = False) -> bytes:
    """PNG of ``fig``; ``tight`` crops to the drawn extent (one extra draw: only for figures with outside legends)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None}, bbox_inches="tight" if tight else None)
    return buf.getvalue()


def svg_text(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight")
    text = buf.getvalue()
    return text[text.index("<svg"):]
