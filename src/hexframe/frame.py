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
        try:
            nodes = np.asarray(self.nodes, dtype=np.float64)
            uv = np.asarray(self.uv, dtype=np.float64)
            struts = np.asarray(self.struts, dtype=np.int64).reshape(-1, 2)
            cells = np.asarray(self.cells, dtype=np.int64).reshape(-1, 6)
            boundary = np.asarray(self.boundary, dtype=bool)
            grid = None if self.grid is None else np.asarray(self.grid, dtype=np.int64)
        except (TypeError, ValueError) as exc:
            raise FrameError(f"frame arrays: {exc}") from None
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
        try:
            n = len(d["nodes"])
            return cls(
                nodes=np.asarray(d["nodes"], dtype=np.float64).reshape(n, 3),
                uv=np.asarray(d["uv"], dtype=np.float64).reshape(-1, 2),
                struts=np.asarray(d["struts"], dtype=np.int64).reshape(-1, 2),
                cells=np.asarray(d["cells"], dtype=np.int64).reshape(-1, 6),
                boundary=np.asarray(d["boundary"], dtype=bool),
                layout=d.get("layout", "hex"),
                params=d.get("params", {}),
                grid=None if d.get("grid") is None else np.asarray(d["grid"], dtype=np.int64).reshape(-1, 2),
            )
        except FrameError as exc:
            raise FrameError(f"{where}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise FrameError(f"{where}: malformed arrays ({exc})") from None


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
