"""connectors/T<k>.stl: one illustrative connector solid per node type (the type's first node's strut
directions, in world orientation), sized from the shortest target length: hub radius 6 %, arm radius 4 %, arm
length 25 % of it. Optional (``--connectors``): about 0.07 s per type."""

from __future__ import annotations

from pathlib import Path

from ..fabricate import connector_mesh
from ..pipeline import RunResult
from .data import Tables

__all__ = ["write_connectors", "CONNECTOR_FOLDER"]

CONNECTOR_FOLDER = "connectors"


def write_connectors(result: RunResult, t: Tables, folder: Path) -> Path:
    """Write one STL per node type into ``folder`` (created); returns the folder."""
    folder.mkdir()
    base = float(result.targets.min()) if result.targets.size else 1.0
    dirs = t.schedule["directions"]
    for ty in t.types["types"]:
        mesh = connector_mesh(dirs[ty["leader"]], 0.06 * base, 0.04 * base, 0.25 * base)
        mesh.export(folder / f"T{ty['type']}.stl")
    return folder
