"""plan.dxf: a top view (x, y) in mm. Struts as lines on one layer per length class (true colour and the nearest
AutoCAD colour index), class labels at strut midpoints on 'LABELS', node ids on 'NODE_IDS', a legend (class,
length, count) on 'LEGEND'."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError
from ..pipeline import RunResult
from .data import Tables
from .style import class_colours, class_layer_name

__all__ = ["write_dxf", "LABEL_LAYER", "NODE_ID_LAYER", "LEGEND_LAYER"]

LABEL_LAYER = "LABELS"
NODE_ID_LAYER = "NODE_IDS"
LEGEND_LAYER = "LEGEND"


def _ezdxf():
    try:
        import ezdxf
    except ImportError:
        raise MissingDependencyError("writing DXF files needs ezdxf: pip install 'hexframe[io]'") from None
    return ezdxf


def write_dxf(result: RunResult, t: Tables, path: Path) -> Path:
    """Write the plan drawing to ``path``."""
    ezdxf = _ezdxf()
    doc = ezdxf.new("R2010", setup=True)
    doc.units = ezdxf.units.MM
    msp = doc.modelspace()
    f = result.final
    xy = f.nodes[:, :2]
    rgbs = class_colours(len(t.labels))
    names = [class_layer_name(lab, tg) for lab, tg in zip(t.labels, result.targets, strict=True)]
    for name, rgb in zip(names, rgbs, strict=True):
        layer = doc.layers.add(name)
        layer.color = _nearest_aci(rgb)
        layer.rgb = rgb
    for name in (LABEL_LAYER, NODE_ID_LAYER, LEGEND_LAYER):
        doc.layers.add(name, color=7)
    mean = float(np.mean(t.lengths)) if t.lengths.size else 1.0
    h = 0.12 * mean
    for (a, b), k in zip(f.struts, result.assignment, strict=True):
        p, q = xy[int(a)], xy[int(b)]
        msp.add_line(tuple(p), tuple(q), dxfattribs={"layer": names[int(k)]})
        mid = 0.5 * (p + q)
        msp.add_text(t.labels[int(k)], height=h, dxfattribs={"layer": LABEL_LAYER}).set_placement(
            tuple(mid), align=ezdxf.enums.TextEntityAlignment.MIDDLE_CENTER)
    for i, p in enumerate(xy):
        msp.add_text(str(i), height=0.6 * h, dxfattribs={"layer": NODE_ID_LAYER}).set_placement(
            (float(p[0]) + 0.1 * h, float(p[1]) + 0.1 * h))
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    x0, y = float(hi[0]) + 0.08 * float(hi[0] - lo[0] + mean), float(hi[1])
    msp.add_text("Strut classes (target length, count)", height=1.5 * h,
                 dxfattribs={"layer": LEGEND_LAYER}).set_placement((x0, y))
    for name, c in zip(names, t.cut, strict=True):
        y -= 2.5 * h
        msp.add_line((x0, y + 0.5 * h), (x0 + 3 * h, y + 0.5 * h), dxfattribs={"layer": name})
        msp.add_text(f"{name}  x {c['count']}", height=1.2 * h, dxfattribs={"layer": LEGEND_LAYER}).set_placement(
            (x0 + 4 * h, y))
    tmp = path.with_name(path.name + ".tmp")
    doc.saveas(os.fspath(tmp))
    os.replace(tmp, path)
    return path


def _nearest_aci(rgb: tuple[int, int, int]) -> int:
    """The AutoCAD colour index (1..255) closest to ``rgb``, for viewers that ignore true colour."""
    from ezdxf.colors import DXF_DEFAULT_COLORS, int2rgb

    table = np.array([int2rgb(c) for c in DXF_DEFAULT_COLORS[1:256]], dtype=float)
    return int(np.argmin(((table - np.asarray(rgb, float)) ** 2).sum(axis=1))) + 1
