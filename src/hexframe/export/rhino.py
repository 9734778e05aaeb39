"""frame.3dm: one layer per length class (its colour, named like 'A 51.20 mm'), each strut a line named 'S<id>',
nodes as points named 'N<id>' on the 'nodes' layer, the design surface on the 'surface' layer; millimetres."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import MissingDependencyError
from ..pipeline import RunResult
from ..surface.io import to_rhino
from .data import Tables
from .style import class_colours, class_layer_name

__all__ = ["write_3dm", "SURFACE_LAYER", "NODES_LAYER"]

SURFACE_LAYER = "surface"
NODES_LAYER = "nodes"


def _rhino3dm():
    try:
        import rhino3dm
    except ImportError:
        raise MissingDependencyError("writing .3dm files needs rhino3dm: pip install 'hexframe[io]'") from None
    return rhino3dm


def _layer(r, model, name: str, rgb: tuple[int, int, int]) -> int:
    layer = r.Layer()
    layer.Name = name
    layer.Color = (*rgb, 255)
    return model.Layers.Add(layer)


def write_3dm(result: RunResult, t: Tables, path: Path) -> Path:
    """Write the rationalised frame, its nodes and the surface to ``path`` (Rhino 7 file format)."""
    r = _rhino3dm()
    model = r.File3dm()
    model.Settings.ModelUnitSystem = r.UnitSystem.Millimeters
    f = result.final
    srf_layer = _layer(r, model, SURFACE_LAYER, (160, 160, 160))
    node_layer = _layer(r, model, NODES_LAYER, (40, 40, 40))
    class_layers = [_layer(r, model, class_layer_name(lab, tg), rgb) for lab, tg, rgb in
                    zip(t.labels, result.targets, class_colours(len(t.labels)), strict=True)]
    attrs = r.ObjectAttributes()
    attrs.LayerIndex = srf_layer
    attrs.Name = result.surface.name or "surface"
    model.Objects.AddSurface(to_rhino(result.surface), attrs)
    pts = [r.Point3d(*map(float, p)) for p in f.nodes]
    for i, p in enumerate(pts):
        a = r.ObjectAttributes()
        a.LayerIndex = node_layer
        a.Name = f"N{i}"
        model.Objects.AddPoint(p, a)
    for i, ((na, nb), k) in enumerate(zip(f.struts, result.assignment, strict=True)):
        a = r.ObjectAttributes()
        a.LayerIndex = class_layers[int(k)]
        a.Name = f"S{i}"
        model.Objects.AddLine(pts[int(na)], pts[int(nb)], a)
    tmp = path.with_name(path.name + ".tmp")
    if not model.Write(os.fspath(tmp), 7):
        raise OSError(f"{path}: rhino3dm could not write the file")
    os.replace(tmp, path)
    return path
