"""``hexframe run [SURFACE] [options]``: the whole pipeline, from a surface to an output folder."""

from __future__ import annotations

from pathlib import Path

from .. import __version__
from ..pipeline import BOUNDARY_MODES, CLUSTER_METHODS, RELAX_METHODS, SOLVE_METHODS, Settings, run
from ._common import Parser, Progress, angle, lengths_arg, positive_float, positive_int, write_and_print

__all__ = ["main", "parser"]

DESCRIPTION = """\
Turn a surface into a honeycomb space frame built from a few standard strut lengths, and write everything a
fabricator needs (summary.json, frame.json, struts/nodes/cut-list CSV, frame.3dm, plan.dxf, plan.svg/png,
report.html) into --out. Lengths are in mm (a surface in m, cm, in or ft is scaled to mm on load).
Exit status: 0 within tolerance; 1 written but tolerance or envelope missed; 2 bad input."""


def parser() -> Parser:
    p = Parser(prog="hexframe run", description=DESCRIPTION)
    p.add_argument("surface", metavar="SURFACE", nargs="?", default="thesis",
                   help="a .json or .3dm file, or a built-in name (see 'hexframe examples'); default: thesis")
    p.add_argument("--surface-name", metavar="NAME", help="the object to use in a .3dm file (default: the first)")
    p.add_argument("--surface-index", metavar="I", type=int, help="the object to use in a .3dm file (0-based)")
    g = p.add_argument_group("tessellation")
    g.add_argument("--layout", choices=("hex", "thesis"),
                   help="'thesis' (the seed's grid; default for the thesis surface or with --num) or 'hex'")
    g.add_argument("--num", type=positive_int, metavar="N", help="thesis-layout grid size (default 50)")
    d = g.add_mutually_exclusive_group()
    d.add_argument("--cells", type=positive_int, nargs=2, metavar=("NU", "NV"),
                   help="hex layout: cells across u and v")
    d.add_argument("--strut-length", type=positive_float, metavar="L",
                   help="hex layout: mean strut length, mm (default: about 400 regular cells)")
    g = p.add_argument_group("relaxation and rationalisation")
    g.add_argument("--relax", choices=RELAX_METHODS, default="equalize", help="relaxation (default equalize)")
    g.add_argument("--boundary", choices=BOUNDARY_MODES, default="slide",
                   help="boundary nodes: fixed, slide along their edge, or free (default slide)")
    g.add_argument("--lengths", type=lengths_arg, default=3, metavar="K|auto",
                   help="number of strut lengths, or 'auto' for the fewest that meet the tolerance (default 3)")
    g.add_argument("--cluster", choices=CLUSTER_METHODS, default="kmeans", help="target clustering (default kmeans)")
    g.add_argument("--method", choices=SOLVE_METHODS, default="solve",
                   help="rationalisation: the optimiser 'solve' or the seed's 'thesis' release (default solve)")
    g.add_argument("--tol", type=positive_float, default=0.1, metavar="MM",
                   help="length tolerance |L - target|, mm (default 0.1)")
    g.add_argument("--angles", type=angle, nargs=2, default=(60.0, 165.0), metavar=("MIN", "MAX"),
                   help="quality envelope for node angles, degrees (default 60 165)")
    g.add_argument("--no-tighten", action="store_true",
                   help="do not spend the length tolerance on bringing nodes onto the surface where exact lengths "
                        "would hold them off it (lengths then stay as close to the targets as the solve brings "
                        "them)")
    g.add_argument("--free-scale", action="store_true",
                   help="with --boundary free, let the mean strut length go free: one length comes cheaper, but "
                        "the frame shrinks onto part of the surface (default: held at the drawn frame's)")
    g.add_argument("--node-tol", type=positive_float, default=0.5, metavar="DEG",
                   help="angular tolerance for node types, degrees (default 0.5)")
    g = p.add_argument_group("output")
    g.add_argument("--out", metavar="DIR", help="output folder (default: SURFACE-hexframe)")
    g.add_argument("--force", action="store_true", help="replace an existing output folder")
    g.add_argument("--connectors", action="store_true",
                   help="also write one illustrative connector STL per node type (connectors/, ~0.07 s per type)")
    g.add_argument("--quiet", action="store_true", help="no progress bars and no closing table")
    g.add_argument("--json", action="store_true", help="print summary.json on stdout instead of the table")
    p.add_argument("--version", action="version", version=f"hexframe {__version__}")
    return p


def main(argv: list[str]) -> int:
    a = parser().parse_args(argv)
    out = Path(a.out) if a.out is not None else Path(f"{Path(a.surface).stem}-hexframe")
    settings = Settings(layout=a.layout, num=a.num, cells=None if a.cells is None else tuple(a.cells),
                        strut_length=a.strut_length, relax=a.relax, boundary=a.boundary, lengths=a.lengths,
                        cluster=a.cluster, method=a.method, tol=a.tol, angles=tuple(a.angles), node_tol=a.node_tol,
                        tighten=not a.no_tighten, keep_scale=not a.free_scale)
    progress = Progress(enabled=not a.quiet)
    return write_and_print(
        lambda: run(a.surface, settings, surface_name=a.surface_name, surface_index=a.surface_index,
                    progress=progress),
        out, a, progress)
