"""Reading and writing surfaces: hexframe's JSON format, Rhino .3dm files (via rhino3dm), built-in names.

The JSON format (documented in docs/formats.md)::

    {"type": "nurbs_surface", "units": "mm", "degree": [du, dv], "knots": [ku, kv],
     "control_points": [[[x, y, z], ...], ...], "weights": [[...], ...]}

``knots`` are full textbook vectors (count = control points + degree + 1); ``weights`` are optional.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MissingDependencyError, SurfaceError, SurfaceFormatError
from .examples import EXAMPLES, example
from .nurbs import NurbsSurface

__all__ = ["load_surface", "save_surface", "surface_to_dict", "surface_from_dict", "read_3dm", "write_3dm",
           "to_rhino", "from_rhino"]

SURFACE_TYPE = "nurbs_surface"


# ---------------------------------------------------------------------- JSON
def surface_to_dict(surface: NurbsSurface) -> dict[str, Any]:
    """The JSON form of ``surface`` (weights written only for rational surfaces)."""
    d: dict[str, Any] = {
        "type": SURFACE_TYPE,
        "units": surface.units,
        "degree": list(surface.degree),
        "knots": [surface.knots[0].tolist(), surface.knots[1].tolist()],
        "control_points": surface.control_points.tolist(),
    }
    if surface.is_rational:
        d["weights"] = surface.weights.tolist()
    if surface.name:
        d["name"] = surface.name
    return d


def _numbers(value: Any, where: str, depth: int) -> np.ndarray:
    """A nested list of plain numbers with ``depth`` levels, as a float array; named errors otherwise."""

    def walk(v: Any, level: int, path: str) -> None:
        if level == 0:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise SurfaceFormatError(f"{path}: expected a number, got {json.dumps(v)[:40]}")
            try:
                finite = math.isfinite(v)
            except OverflowError:  # an integer beyond the float range
                finite = False
            if not finite:
                raise SurfaceFormatError(f"{path}: must be finite, got {str(v)[:40]}")
            return
        if not isinstance(v, list):
            raise SurfaceFormatError(f"{path}: expected a list, got {json.dumps(v)[:40]}")
        if not v:
            raise SurfaceFormatError(f"{path}: is empty")
        for i, item in enumerate(v):
            walk(item, level - 1, f"{path}[{i}]")

    walk(value, depth, where)
    try:
        arr = np.array(value, dtype=np.float64)
    except ValueError:
        raise SurfaceFormatError(f"{where}: rows have different lengths (a ragged grid)") from None
    if arr.ndim != depth:
        raise SurfaceFormatError(f"{where}: rows have different lengths (a ragged grid)")
    return arr


def surface_from_dict(d: Any, where: str = "surface") -> NurbsSurface:
    """Build a surface from its JSON form; ``where`` names the source in error messages."""
    if not isinstance(d, dict):
        raise SurfaceFormatError(f"{where}: expected a JSON object with \"type\": \"{SURFACE_TYPE}\"")
    if d.get("type") != SURFACE_TYPE:
        raise SurfaceFormatError(f"{where}: field 'type' must be \"{SURFACE_TYPE}\", got {d.get('type')!r}")
    missing = [k for k in ("degree", "knots", "control_points") if k not in d]
    if missing:
        raise SurfaceFormatError(f"{where}: missing field(s) {', '.join(repr(m) for m in missing)}")
    degree = d["degree"]
    if (not isinstance(degree, list) or len(degree) != 2
            or any(isinstance(x, bool) or not isinstance(x, int) for x in degree)):
        raise SurfaceFormatError(f"{where}: field 'degree' must be two integers [du, dv], got {degree!r}")
    knots = d["knots"]
    if not isinstance(knots, list) or len(knots) != 2:
        raise SurfaceFormatError(f"{where}: field 'knots' must be two knot vectors [ku, kv]")
    ku = _numbers(knots[0], f"{where}: knots[0]", 1)
    kv = _numbers(knots[1], f"{where}: knots[1]", 1)
    cps = _numbers(d["control_points"], f"{where}: control_points", 3)
    if cps.shape[2] != 3:
        raise SurfaceFormatError(f"{where}: control_points must hold [x, y, z] points, got {cps.shape[2]} numbers")
    weights = None if d.get("weights") is None else _numbers(d["weights"], f"{where}: weights", 2)
    units = d.get("units", "mm")
    if not isinstance(units, str) or not units:
        raise SurfaceFormatError(f"{where}: field 'units' must be a name such as \"mm\", got {units!r}")
    name = d.get("name", "")
    try:
        return NurbsSurface(tuple(degree), (ku, kv), cps, weights, units=units, name=str(name))
    except SurfaceError as exc:
        raise SurfaceFormatError(f"{where}: {exc}") from None


def save_surface(surface: NurbsSurface, path: str | os.PathLike) -> Path:
    """Write ``surface`` as hexframe JSON, atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(surface_to_dict(surface), indent=1))
    os.replace(tmp, path)
    return path


def _read_json(path: Path) -> NurbsSurface:
    text = path.read_text(encoding="utf-8", errors="replace")
    if not text.strip():
        raise SurfaceFormatError(f"{path}: the file is empty")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SurfaceFormatError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") \
            from None
    return surface_from_dict(d, where=str(path))


# ---------------------------------------------------------------------- Rhino .3dm
def _rhino3dm():
    try:
        import rhino3dm
    except ImportError:
        raise MissingDependencyError(
            "reading and writing .3dm files needs rhino3dm: pip install 'hexframe[io]'"
        ) from None
    return rhino3dm


def from_rhino(srf, name: str = "", units: str = "mm") -> NurbsSurface:
    """Convert a ``rhino3dm.NurbsSurface``. OpenNURBS stores no superfluous end knots: they are restored by
    repeating the end knots (they never affect the surface on its domain). ``Points[i, j]`` is homogeneous
    (w x, w y, w z, w)."""
    pts = srf.Points
    nu, nv = pts.CountU, pts.CountV
    hom = np.array(
        [[(c.X, c.Y, c.Z, c.W) for c in (pts[i, j] for j in range(nv))] for i in range(nu)], dtype=np.float64
    ).reshape(nu, nv, 4)
    if srf.IsRational:
        w = hom[..., 3]
        cps = hom[..., :3] / w[..., None]
    else:
        w = None
        cps = hom[..., :3]
    ku = np.array(srf.KnotsU.ToList(), dtype=np.float64)
    kv = np.array(srf.KnotsV.ToList(), dtype=np.float64)
    ku = np.concatenate([[ku[0]], ku, [ku[-1]]])
    kv = np.concatenate([[kv[0]], kv, [kv[-1]]])
    return NurbsSurface((srf.OrderU - 1, srf.OrderV - 1), (ku, kv), cps, w, units=units, name=name)


def to_rhino(surface: NurbsSurface):
    """A ``rhino3dm.NurbsSurface`` equal to ``surface`` (superfluous end knots dropped)."""
    r = _rhino3dm()
    (p, q), (nu, nv) = surface.degree, surface.shape
    srf = r.NurbsSurface.Create(3, bool(surface.is_rational), p + 1, q + 1, nu, nv)
    for knots, target in ((surface.knots[0], srf.KnotsU), (surface.knots[1], srf.KnotsV)):
        for i, k in enumerate(knots[1:-1]):
            target[i] = float(k)
    w = surface.weights
    cps = surface.control_points
    for i in range(nu):
        for j in range(nv):
            wij = float(w[i, j])
            x, y, z = (float(c) * wij for c in cps[i, j])
            srf.Points[i, j] = r.Point4d(x, y, z, wij)
    return srf


_UNIT_NAMES = {"Millimeters": "mm", "Centimeters": "cm", "Decimeters": "dm", "Meters": "m", "Kilometers": "km",
               "Microns": "um", "Inches": "in", "Feet": "ft", "Yards": "yd", "Miles": "mi"}


def _model_units(model) -> str:
    """The model's unit as a short name; "mm" for a unitless model; Rhino's own (lower-case) name for units
    without a short name here, rather than a wrong one."""
    try:
        name = str(model.Settings.ModelUnitSystem).split(".")[-1]
    except AttributeError:
        return "mm"
    if name in ("None", "Unset"):
        return "mm"
    return _UNIT_NAMES.get(name, name.lower())


def _set_model_units(model, units: str) -> None:
    r = _rhino3dm()
    rhino_name = {v: k for k, v in _UNIT_NAMES.items()}.get(units)
    if rhino_name is None:
        rhino_name = next((n for n in dir(r.UnitSystem) if n.lower() == units.lower()), None)
    if rhino_name is None:
        raise SurfaceFormatError(
            f"units: {units!r} has no Rhino unit system; use one of {', '.join(_UNIT_NAMES.values())}"
        )
    model.Settings.ModelUnitSystem = getattr(r.UnitSystem, rhino_name)


def _surfaces_in(model) -> list[tuple[str, Any]]:
    """(name, rhino3dm.NurbsSurface) for every surface-like object: NURBS surfaces, other surfaces
    converted to NURBS, and each face of a Brep (its underlying surface, untrimmed)."""
    r = _rhino3dm()
    found = []
    for obj in model.Objects:
        geo, name = obj.Geometry, obj.Attributes.Name or ""
        if isinstance(geo, r.Brep):
            for k in range(len(geo.Faces)):
                face = geo.Faces[k]
                srf = face.UnderlyingSurface()
                nurbs = srf.ToNurbsSurface() if srf is not None else None
                if nurbs is not None:
                    found.append((name if len(geo.Faces) == 1 else f"{name}[{k}]", nurbs))
        elif isinstance(geo, r.Extrusion):
            brep = geo.ToBrep(False)
            if brep is not None and len(brep.Faces):
                found.append((name, brep.Faces[0].UnderlyingSurface().ToNurbsSurface()))
        elif isinstance(geo, r.Surface):
            nurbs = geo if isinstance(geo, r.NurbsSurface) else geo.ToNurbsSurface()
            if nurbs is not None:
                found.append((name, nurbs))
    return found


def read_3dm(path: str | os.PathLike, *, name: str | None = None, index: int | None = None) -> NurbsSurface:
    """The first surface of a .3dm file, or the one called ``name``, or the ``index``-th (0-based)."""
    r = _rhino3dm()
    path = Path(path)
    model = r.File3dm.Read(str(path))
    if model is None:
        raise SurfaceFormatError(f"{path}: not a readable Rhino .3dm file")
    found = _surfaces_in(model)
    if not found:
        raise SurfaceFormatError(f"{path}: contains no surface (no NURBS surface, Brep face or extrusion)")
    if name is not None:
        matches = [f for f in found if f[0] == name]
        if not matches:
            names = ", ".join(repr(f[0]) for f in found if f[0]) or "none are named"
            raise SurfaceFormatError(f"{path}: no surface named {name!r} (names: {names})")
        chosen = matches[0]
    elif index is not None:
        if not 0 <= index < len(found):
            raise SurfaceFormatError(f"{path}: surface index {index} out of range (the file has {len(found)})")
        chosen = found[index]
    else:
        chosen = found[0]
    try:
        return from_rhino(chosen[1], name=chosen[0] or path.stem, units=_model_units(model))
    except SurfaceError as exc:
        raise SurfaceFormatError(f"{path}: surface {chosen[0]!r}: {exc}") from None


def write_3dm(surface: NurbsSurface, path: str | os.PathLike, name: str | None = None) -> Path:
    """Write ``surface`` alone to a .3dm file, atomically."""
    r = _rhino3dm()
    path = Path(path)
    model = r.File3dm()
    _set_model_units(model, surface.units)
    attrs = r.ObjectAttributes()
    attrs.Name = name if name is not None else (surface.name or "surface")
    model.Objects.AddSurface(to_rhino(surface), attrs)
    tmp = path.with_name(path.name + ".tmp")
    if not model.Write(str(tmp), 7):
        raise SurfaceFormatError(f"{path}: rhino3dm could not write the file")
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------------- entry point
def load_surface(source: str | os.PathLike | NurbsSurface, *, name: str | None = None,
                 index: int | None = None) -> NurbsSurface:
    """A surface from a built-in name, a ``.json`` path or a ``.3dm`` path.

    Parameters
    ----------
    source : str or path
        ``"thesis"``, ``"hypar"``, ``"vault"``, ``"dome"``, or a file path.
    name, index : optional
        For .3dm files: pick the surface object by name or by 0-based index (default: the first).

    Raises
    ------
    SurfaceFormatError
        Missing, unreadable or malformed files; unknown names.
    """
    if isinstance(source, NurbsSurface):
        return source
    text = os.fspath(source)
    if text in EXAMPLES:
        return example(text)
    path = Path(text)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".3dm"):
        if not path.exists():
            raise SurfaceFormatError(
                f"unknown surface {text!r}: not a built-in ({', '.join(EXAMPLES)}) and no such file"
            )
        raise SurfaceFormatError(f"{path}: unsupported surface file type {suffix or '(none)'!r}; use .json or .3dm")
    if not path.exists():
        raise SurfaceFormatError(f"{path}: no such file")
    if path.is_dir():
        raise SurfaceFormatError(f"{path}: is a folder, not a surface file")
    if suffix == ".json":
        if name is not None or index is not None:
            raise SurfaceFormatError(f"{path}: a JSON file holds one surface; name/index apply to .3dm files")
        try:
            return _read_json(path)
        except OSError as exc:
            raise SurfaceFormatError(f"{path}: cannot read ({exc.strerror})") from None
    return read_3dm(path, name=name, index=index)
