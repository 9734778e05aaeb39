"""CSV and JSON files: summary.json, frame.json, struts.csv, nodes.csv, cutlist.csv, node_types.csv,
node_schedule.csv. Lengths in mm with 4 decimals, parameters with 10, angles in degrees with 3."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..pipeline import RunResult
from .data import Tables

__all__ = ["write_summary", "write_frame_json", "write_struts_csv", "write_nodes_csv", "write_cutlist_csv",
           "write_node_types_csv", "write_node_schedule_csv"]


def _f(x: float, digits: int) -> str:
    return "" if not np.isfinite(x) else f"{x:.{digits}f}"


def _rows(path: Path, header: list[str], rows) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    return path


def write_summary(result: RunResult, path: Path) -> Path:
    path.write_text(json.dumps(result.summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def write_frame_json(result: RunResult, path: Path) -> Path:
    path.write_text(json.dumps(result.to_dict(), allow_nan=False), encoding="utf-8")
    return path


def write_struts_csv(result: RunResult, t: Tables, path: Path) -> Path:
    s = result.final.struts
    rows = ([i, int(a), int(b), c, _f(tg, 4), _f(ln, 4), _f(e, 4)]
            for i, ((a, b), c, tg, ln, e) in enumerate(zip(s, t.strut_class, t.target, t.lengths, t.error,
                                                           strict=True)))
    return _rows(path, ["id", "node_a", "node_b", "class", "target_mm", "length_mm", "error_mm"], rows)


def write_nodes_csv(result: RunResult, t: Tables, path: Path) -> Path:
    f = result.final
    inc, ang = t.schedule["struts"], t.schedule["angles"]
    typ = t.types["labels"] + 1
    rows = (
        [i, _f(x, 4), _f(y, 4), _f(z, 4), _f(u, 10), _f(v, 10), _f(dv, 4), _f(dp, 4),
         *["" if k < 0 else int(k) for k in inc[i]], *[_f(a, 3) for a in ang[i]], f"T{typ[i]}"]
        for i, ((x, y, z), (u, v), dv, dp) in enumerate(zip(f.nodes, f.uv, result.deviation, t.displacement,
                                                            strict=True))
    )
    header = ["id", "x_mm", "y_mm", "z_mm", "u", "v", "deviation_mm", "displacement_mm", "strut_1", "strut_2",
              "strut_3", "angle_12_deg", "angle_23_deg", "angle_13_deg", "type"]
    return _rows(path, header, rows)


def write_cutlist_csv(t: Tables, path: Path) -> Path:
    rows = ([c["label"], _f(c["target"], 4), c["count"], _f(c["total_length"], 1), _f(c["min_actual"], 4),
             _f(c["max_actual"], 4)] for c in t.cut)
    return _rows(path, ["class", "target_mm", "count", "total_length_mm", "min_actual_mm", "max_actual_mm"], rows)


def write_node_types_csv(t: Tables, path: Path) -> Path:
    rows = ([f"T{ty['type']}", ty["degree"], ty["count"], *[_f(a, 3) for a in ty["angles"]],
             *[""] * (3 - len(ty["angles"])), ty["chirality"], ty["leader"]] for ty in t.types["types"])
    return _rows(path, ["type", "degree", "count", "angle_1_deg", "angle_2_deg", "angle_3_deg", "chirality",
                        "example_node"], rows)


def write_node_schedule_csv(t: Tables, path: Path) -> Path:
    sch = t.schedule
    typ = t.types["labels"] + 1
    rows = []
    for i in range(sch["degree"].size):
        row = [i, f"T{typ[i]}", int(sch["degree"][i])]
        for k in range(3):
            sid = int(sch["struts"][i, k])
            row += ["" if sid < 0 else sid, *[_f(c, 6) for c in sch["directions"][i, k]]]
        row += [_f(a, 3) for a in sch["angles"][i]]
        rows.append(row)
    header = ["id", "type", "degree"]
    for k in (1, 2, 3):
        header += [f"strut_{k}", f"dx_{k}", f"dy_{k}", f"dz_{k}"]
    header += ["angle_12_deg", "angle_23_deg", "angle_13_deg"]
    return _rows(path, header, rows)
