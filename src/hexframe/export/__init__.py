"""Exports of a run: every file of the output folder, written atomically.

``write_all(result, folder)`` writes all files into a temporary folder beside ``folder`` and renames it into
place only when complete; with ``force=True`` an existing folder is replaced at that moment.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..errors import SettingsError
from ..pipeline import RunResult
from .csvjson import (
    write_cutlist_csv,
    write_frame_json,
    write_node_schedule_csv,
    write_node_types_csv,
    write_nodes_csv,
    write_struts_csv,
    write_summary,
)
from .data import Tables, tables
from .dxf import write_dxf
from .html import render_html, write_html
from .plots import plan_figure, save_png, save_svg, svg_text
from .rhino import write_3dm
from .solids import CONNECTOR_FOLDER, write_connectors

__all__ = ["write_all", "write_files", "check_target", "FILES", "CONNECTOR_FOLDER", "Tables", "tables",
           "render_html"]

FILES = ("summary.json", "frame.json", "struts.csv", "nodes.csv", "cutlist.csv", "node_types.csv",
         "node_schedule.csv", "frame.3dm", "plan.dxf", "plan.svg", "plan.png", "report.html")


def check_target(folder: str | os.PathLike, force: bool = False) -> Path:
    """Validate an output folder before a run: it must not exist (unless ``force``) and must not be a file.

    Raises
    ------
    SettingsError
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise SettingsError(f"{folder}: exists and is not a folder")
    if folder.exists() and not force:
        raise SettingsError(f"{folder}: already exists; use --force to replace it")
    return folder


def write_files(result: RunResult, folder: Path, progress: Callable[[str], None] | None = None,
                connectors: bool = False) -> list[Path]:
    """Write every file of :data:`FILES` (and with ``connectors`` the :data:`CONNECTOR_FOLDER` of STL solids)
    into an existing ``folder`` (no atomicity; see :func:`write_all`)."""
    t = tables(result)
    say = progress if progress is not None else (lambda name: None)
    out = []

    def step(name, fn, *args):
        say(name)
        out.append(fn(*args, folder / name))

    step("summary.json", write_summary, result)
    step("frame.json", write_frame_json, result)
    step("struts.csv", write_struts_csv, result, t)
    step("nodes.csv", write_nodes_csv, result, t)
    step("cutlist.csv", write_cutlist_csv, t)
    step("node_types.csv", write_node_types_csv, t)
    step("node_schedule.csv", write_node_schedule_csv, t)
    step("frame.3dm", write_3dm, result, t)
    step("plan.dxf", write_dxf, result, t)
    fig = plan_figure(result, t)
    step("plan.svg", save_svg, fig)
    step("plan.png", save_png, fig)
    step("report.html", write_html, result, t, svg_text(fig))
    if connectors:
        step(CONNECTOR_FOLDER, write_connectors, result, t)
    return out


def write_all(result: RunResult, folder: str | os.PathLike, *, force: bool = False,
              progress: Callable[[str], None] | None = None, connectors: bool = False) -> Path:
    """Write the output folder atomically; returns its path.

    Parameters
    ----------
    result : RunResult
    folder : path
        Created (with missing parents) when complete.
    force : bool
        Replace an existing folder (only once the new one is complete).
    progress : callable(file name), optional
        Called before each file is written.
    connectors : bool
        Also write one connector STL per node type into ``folder/connectors`` (needs trimesh + manifold3d).

    Raises
    ------
    SettingsError
        ``folder`` exists (without ``force``) or is a file.
    """
    folder = check_target(folder, force)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; the result is an ordinary folder
        write_files(result, tmp, progress, connectors)
        if folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
            os.replace(folder, old / folder.name)
            os.replace(tmp, folder)
            shutil.rmtree(old)
        else:
            os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder
