"""``hexframe info SURFACE``: degree, control net, domain, units, bounding box and curvature range."""

from __future__ import annotations

import json

from ..errors import HexframeError
from ..pipeline import surface_info
from ..surface import load_surface
from ._common import Parser, fail

__all__ = ["main"]


def main(argv: list[str]) -> int:
    p = Parser(prog="hexframe info", description="Describe a surface: degree, control net, domain, units, "
               "bounding box and principal curvature range (sampled on a 41 x 41 grid).")
    p.add_argument("surface", metavar="SURFACE", help="a .json or .3dm file, or a built-in name (hexframe examples)")
    p.add_argument("--surface-name", metavar="NAME", help="the object to use in a .3dm file")
    p.add_argument("--surface-index", metavar="I", type=int, help="the object to use in a .3dm file (0-based)")
    p.add_argument("--json", action="store_true", help="print the description as JSON")
    a = p.parse_args(argv)
    try:
        info = surface_info(load_surface(a.surface, name=a.surface_name, index=a.surface_index))
    except HexframeError as exc:
        return fail(str(exc))
    if a.json:
        print(json.dumps(info, indent=2))
        return 0
    u = info["units"]
    (u0, u1), (v0, v1) = info["domain"]
    sx, sy, sz = info["bbox_size"]

    def rng(key):
        lo, hi = info[key]
        return f"{lo:.4g} .. {hi:.4g} 1/{u}"

    rows = [
        ("surface", info["name"] or "(unnamed)"),
        ("degree (u, v)", f"{info['degree'][0]}, {info['degree'][1]}" + (" (rational)" if info["rational"] else "")),
        ("control net", f"{info['control_net'][0]} x {info['control_net'][1]}"),
        ("domain", f"u [{u0:g}, {u1:g}]  v [{v0:g}, {v1:g}]"),
        ("units", u),
        ("bounding box", f"{sx:.4g} x {sy:.4g} x {sz:.4g} {u}"),
        ("area", f"{info['area']:.4g} {u}^2"),
        ("curvature k1", rng("k1_range")),
        ("curvature k2", rng("k2_range")),
        ("Gaussian curvature", f"{info['gaussian_range'][0]:.4g} .. {info['gaussian_range'][1]:.4g} 1/{u}^2"),
        ("smallest radius", f"{info['min_radius']:.4g} {u}"),
    ]
    w = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{w}}  {v}")
    return 0
