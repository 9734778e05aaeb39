"""The honeycomb frame: an immutable set of arrays, and its lossless JSON form.

Row numbers are the ids that schedules print: a frame is never renumbered silently. ``uv`` holds each node's
surface parameters: the node's own parameters while it lies on the surface, the parameters of its closest
surface point (its foot point) once a stage has moved it off the surface.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FrameError

__all__ = ["Frame", "load_frame", "save_frame", "FRAME_FORMAT"]

FRAME_FORMAT = "hexframe.frame/1"


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _first(a: np.ndarray):
    """The first element as a plain Python value, for messages."""
    return a.ravel()[:1].tolist()[0]


def _array(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise FrameError(f"{name}: malformed array ({exc})") from None


def _numbers(value, name: str, width: int) -> np.ndarray:
    """A float64 array of real numbers (no strings, no booleans); an empty input becomes (0, width)."""
    a = _array(value, name)
    if a.size == 0:
        return np.zeros((0, width))
    if a.dtype.kind not in "iuf":
        raise FrameError(f"{name}: expected numbers, got values such as {_first(a)!r}")
    return a.astype(np.float64)


def _indices(value, name: str, width: int) -> np.ndarray:
    """An (k, width) int64 array of node indices: integers, or floats holding whole numbers."""
    a = _array(value, name)
    if a.size == 0:
        return np.zeros((0, width), dtype=np.int64)
    if a.ndim != 2 or a.shape[1] != width:
        raise FrameError(f"{name}: expected shape (k, {width}), got {a.shape}")
    if a.dtype.kind == "f":
        whole = np.isfinite(a) & (a == np.round(a))
        if not whole.all():
            i = int(np.argwhere(~whole)[0, 0])
            raise FrameError(f"{name}[{i}]: node indices must be whole numbers, got {a[i].tolist()}")
    elif a.dtype.kind not in "iu":
        raise FrameError(f"{name}: expected integer node indices, got values such as {_first(a)!r}")
    return a.astype(np.int64)


def _flags(value, name: str) -> np.ndarray:
    """A bool array from booleans or 0/1 integers."""
    a = _array(value, name)
    if a.size == 0:
        return np.zeros(a.shape, dtype=bool)
    if a.dtype.kind == "b":
        return a
    if a.dtype.kind in "iuf" and np.all((a == 0) | (a == 1)):
        return a.astype(bool)
    raise FrameError(f"{name}: expected booleans or 0/1, got values such as {_first(a)!r}")


@dataclass(frozen=True, eq=False)
class Frame:
    """A single-layer honeycomb frame.

    Parameters
    ----------
    nodes : (n, 3) float, surface units (mm by default)
    uv : (n, 2) float, surface parameters (foot points once nodes leave the surface)
    struts : (m, 2) int64, node indices with a < b
    cells : (c, 6) int64, node indices of each hexagon in cyclic order, counter-clockwise about Su x Sv
    boundary : (n,) bool, nodes on the frame's outline
    layout : str, the layout that built the frame ("hex", "thesis", ...)
    params : mapping, JSON-serialisable layout parameters
    grid : (n, 2) int64 or None, the seed's grid indices (p, q) of each node for ``layout="thesis"``

    Raises
    ------
    FrameError
        When shapes, index ranges or values are inconsistent.
    """

    nodes: np.ndarray
    uv: np.ndarray
    struts: np.ndarray
    cells: np.ndarray
    boundary: np.ndarray
    layout: str = "hex"
    params: Mapping[str, Any] = field(default_factory=dict)
    grid: np.ndarray | None = None

    def __post_init__(self) -> None:
        nodes = _numbers(self.nodes, "nodes", 3)
        uv = _numbers(self.uv, "uv", 2)
        struts = _indices(self.struts, "struts", 2)
        cells = _indices(self.cells, "cells", 6)
        boundary = _flags(self.boundary, "boundary")
        grid = None if self.grid is None else _indices(self.grid, "grid", 2)
        n = nodes.shape[0] if nodes.ndim == 2 else -1
        if nodes.ndim != 2 or nodes.shape[1] != 3:
            raise FrameError(f"nodes: expected shape (n, 3), got {nodes.shape}")
        if uv.shape != (n, 2):
            raise FrameError(f"uv: expected shape ({n}, 2), got {uv.shape}")
        if boundary.shape != (n,):
            raise FrameError(f"boundary: expected shape ({n},), got {boundary.shape}")
        if grid is not None and grid.shape != (n, 2):
            raise FrameError(f"grid: expected shape ({n}, 2), got {grid.shape}")
        for name, arr in (("nodes", nodes), ("uv", uv)):
            if not np.all(np.isfinite(arr)):
                i = int(np.argwhere(~np.isfinite(arr))[0, 0])
                raise FrameError(f"{name}[{i}]: contains NaN or infinity")
        for name, arr in (("struts", struts), ("cells", cells)):
            if arr.size and (arr.min() < 0 or arr.max() >= n):
                i = int(np.argwhere((arr < 0) | (arr >= n))[0, 0])
                raise FrameError(f"{name}[{i}]: node index out of range 0..{n - 1}")
        if struts.size and np.any(struts[:, 0] >= struts[:, 1]):
            i = int(np.argmax(struts[:, 0] >= struts[:, 1]))
            raise FrameError(f"struts[{i}]: expected node a < node b, got {struts[i].tolist()}")
        for name, arr in (("nodes", nodes), ("uv", uv), ("struts", struts), ("cells", cells), ("boundary", boundary)):
            object.__setattr__(self, name, _frozen(arr))
        object.__setattr__(self, "grid", None if grid is None else _frozen(grid))
        if not isinstance(self.params, Mapping):
            raise FrameError(f"params: expected a mapping of layout parameters, got {type(self.params).__name__}")
        object.__setattr__(self, "layout", str(self.layout))
        object.__setattr__(self, "params", dict(self.params))

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_struts(self) -> int:
        return int(self.struts.shape[0])

    @property
    def n_cells(self) -> int:
        return int(self.cells.shape[0])

    def degree(self) -> np.ndarray:
        """(n,) int: struts meeting at each node."""
        return np.bincount(self.struts.ravel(), minlength=self.n_nodes)

    def with_nodes(self, nodes: np.ndarray, uv: np.ndarray) -> Frame:
        """A new frame with the same topology and new node positions; (n, 3) and (n, 2)."""
        return Frame(nodes, uv, self.struts, self.cells, self.boundary, self.layout, self.params, self.grid)

    def __repr__(self) -> str:
        return f"Frame(layout={self.layout!r}, nodes={self.n_nodes}, struts={self.n_struts}, cells={self.n_cells})"

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; floats are written with full precision (lossless round trip)."""
        d: dict[str, Any] = {
            "format": FRAME_FORMAT,
            "layout": self.layout,
            "params": dict(self.params),
            "nodes": self.nodes.tolist(),
            "uv": self.uv.tolist(),
            "struts": self.struts.tolist(),
            "cells": self.cells.tolist(),
            "boundary": self.boundary.astype(int).tolist(),
        }
        if self.grid is not None:
            d["grid"] = self.grid.tolist()
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "frame") -> Frame:
        """Inverse of :meth:`to_dict`; ``where`` names the source in error messages."""
        if not isinstance(d, Mapping):
            raise FrameError(f"{where}: expected a JSON object")
        if d.get("format") != FRAME_FORMAT:
            raise FrameError(f"{where}: 'format' must be {FRAME_FORMAT!r}, got {d.get('format')!r}")
        missing = [k for k in ("nodes", "uv", "struts", "cells", "boundary") if k not in d]
        if missing:
            raise FrameError(f"{where}: missing field(s) {', '.join(missing)}")
        layout = d.get("layout", "hex")
        if not isinstance(layout, str):
            raise FrameError(f"{where}: 'layout' must be a string, got {layout!r}")
        try:
            return cls(
                nodes=d["nodes"],
                uv=d["uv"],
                struts=d["struts"],
                cells=d["cells"],
                boundary=d["boundary"],
                layout=layout,
                params=d.get("params", {}),
                grid=d.get("grid"),
            )
        except FrameError as exc:
            raise FrameError(f"{where}: {exc}") from None


def save_frame(frame: Frame, path: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``frame`` (and optional extra JSON fields) to ``path`` atomically (temporary file, then rename)."""
    path = Path(path)
    d = frame.to_dict()
    if extra is not None:
        clash = sorted(set(extra) & set(d))
        if clash:
            raise FrameError(f"extra: field(s) {', '.join(repr(k) for k in clash)} would overwrite the frame's own")
        d.update(extra)
    try:
        text = json.dumps(d)
    except (TypeError, ValueError) as exc:
        raise FrameError(f"{path}: frame params or extra fields are not JSON-serialisable ({exc})") from None
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def load_frame(path: str | os.PathLike) -> tuple[Frame, dict[str, Any]]:
    """Read a frame file; returns the frame and the whole JSON document (for extra fields)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise FrameError(f"{path}: no such file") from None
    except OSError as exc:
        raise FrameError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FrameError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return Frame.from_dict(d, where=str(path)), d
