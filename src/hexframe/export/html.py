"""report.html: one self-contained page (inline CSS, figures embedded as base64 PNG and inline SVG, no network)."""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from ..pipeline import RunResult
from .data import Tables
from .plots import deviation_figure, histogram_figure, png_bytes
from .style import class_colours, hex_colour

__all__ = ["write_html", "render_html"]

_CSS = """
body{font:15px/1.5 -apple-system,"Segoe UI",Helvetica,Arial,sans-serif;color:#1d2330;max-width:1040px;margin:0 auto;
padding:28px 32px;background:#fff}
h1{font-size:26px;margin:0 0 4px}
h2{font-size:19px;margin:34px 0 10px;border-bottom:1px solid #dde2ea;padding-bottom:4px}
.sub{color:#5b6577;margin:0 0 18px}
.status{padding:12px 16px;border-radius:6px;margin:16px 0;font-weight:600}
.ok{background:#e6f4ea;color:#1e5e32;border:1px solid #b7dfc3}
.miss{background:#fdecea;color:#8a1c12;border:1px solid #f4c2bc}
.note{background:#fff8e1;color:#6b4e00;border:1px solid #f2dc9b}
.status ul{margin:6px 0 0 18px;padding:0;font-weight:400}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(180px,1fr));gap:10px}
.card{border:1px solid #dde2ea;border-radius:6px;padding:10px 12px}.card b{display:block;font-size:21px}
.card span{color:#5b6577;font-size:13px}
table{border-collapse:collapse;width:100%;font-variant-numeric:tabular-nums;margin:6px 0}
th,td{text-align:right;padding:5px 10px;border-bottom:1px solid #eef1f5}th{background:#f5f7fa;font-weight:600}
td:first-child,th:first-child{text-align:left}
.sw{display:inline-block;width:12px;height:12px;border-radius:2px;margin-right:6px;vertical-align:-1px}
figure{margin:10px 0}figure img,figure svg{max-width:100%;height:auto}figcaption{color:#5b6577;font-size:13px}
.bad{color:#b3261e;font-weight:600}footer{margin-top:40px;color:#8590a2;font-size:12px}
"""


def _e(x) -> str:
    return html.escape(str(x))


def _img(fig, alt: str) -> str:
    data = base64.b64encode(png_bytes(fig)).decode("ascii")
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{data}">'


def _table(header: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _num(x, digits: int = 2, unit: str = "") -> str:
    if x is None:
        return "n/a"
    return f"{x:,.{digits}f}{(' ' + unit) if unit else ''}"


def _misses(result: RunResult, t: Tables, show: int = 20) -> str:
    """Tables of the worst struts outside tolerance and the nodes outside the angle envelope (empty when none)."""
    s = result.settings
    out = []
    bad = np.flatnonzero(np.abs(t.error) > s.tol * (1.0 + 1e-9))
    if bad.size:
        worst = bad[np.argsort(-np.abs(t.error[bad]), kind="stable")][:show]
        rows = [[int(k), _e(t.strut_class[k]), _num(t.target[k], 3), _num(t.lengths[k], 3),
                 f'<span class="bad">{t.error[k]:+.3f}</span>'] for k in worst]
        out.append(f"<h2>Struts outside &plusmn;{s.tol:g} mm ({bad.size:,})</h2>"
                   + _table(["strut", "class", "target (mm)", "length (mm)", "error (mm)"], rows)
                   + ("<p>All of them are in struts.csv (error_mm).</p>" if bad.size > show else ""))
    ang = t.schedule["angles"]
    lo, hi = s.angles
    off = np.where(np.isfinite(ang), np.maximum(lo - ang, ang - hi), -np.inf).max(axis=1)
    nodes = np.flatnonzero(off > 0)
    if nodes.size:
        worst = nodes[np.argsort(-off[nodes], kind="stable")][:show]
        rows = [[int(i), ", ".join(f"{a:.1f}" for a in ang[i]), f'<span class="bad">{off[i]:.1f}</span>']
                for i in worst]
        out.append(f"<h2>Nodes outside the {lo:g}&ndash;{hi:g}&deg; envelope ({nodes.size:,})</h2>"
                   + _table(["node", "angles (deg)", "beyond the envelope (deg)"], rows)
                   + ("<p>All node angles are in nodes.csv.</p>" if nodes.size > show else ""))
    return "".join(out)


def _settings_rows(result: RunResult) -> list[list[str]]:
    s, src = result.settings, result.source
    if s.layout == "thesis":
        density = f"num {s.num}"
    elif s.cells is not None:
        density = f"{s.cells[0]} x {s.cells[1]} cells"
    else:
        density = f"mean strut length {s.strut_length:g} mm"
    units = src.get("source_units", "mm")
    scale = src.get("scale_to_mm", 1.0)
    rows = [
        ("surface", f"{src.get('source', '')} ({units}" + (f", scaled x{scale:g} to mm)" if scale != 1.0 else ")")),
        ("layout", f"{s.layout}, {density}"),
        ("relaxation", f"{s.relax}, boundary {s.boundary}"),
        ("strut lengths", f"{s.lengths} ({s.cluster} clustering, {s.method} rationalisation)"),
        ("length tolerance", f"&plusmn;{s.tol:g} mm"),
        ("node angle envelope", f"{s.angles[0]:g}&ndash;{s.angles[1]:g}&deg;"),
        ("node type tolerance", f"&plusmn;{s.node_tol:g}&deg;"),
    ]
    return [[_e(k), v if "&" in v else _e(v)] for k, v in rows]


def render_html(result: RunResult, t: Tables, plan_svg: str) -> str:
    """The report page as a string; ``plan_svg`` is the plan figure's SVG markup."""
    s, sm = result.settings, result.summary
    rat, ini, rel = sm["rationalized"], sm["initial"], sm["relaxed"]
    name = result.surface.name or "surface"
    if sm["ok"]:
        status = (f'<div class="status ok">Within tolerance: every strut within &plusmn;{s.tol:g} mm of its '
                  f"target and the quality envelope held.</div>")
    else:
        items = "".join(f"<li>{_e(f)}</li>" for f in sm["flags"])
        status = f'<div class="status miss">Not within tolerance &mdash; do not fabricate as is.<ul>{items}</ul></div>'
    if sm.get("notes"):
        status += f'<div class="status note">Note:<ul>{"".join(f"<li>{_e(n)}</li>" for n in sm["notes"])}</ul></div>'
    cards = [
        (f"{len(result.targets)}", "strut lengths (was " + f"{ini['variations']:,} variations)"),
        (f"{sm['struts']:,}", f"struts, {sm['nodes']:,} nodes, {sm['cells']:,} cells"),
        (_num(rat["max_length_error"], 3, "mm"), "worst length error"),
        (f"{100 * rat['within_tolerance']:.1f} %", f"struts within &plusmn;{s.tol:g} mm"),
        (_num(rat["deviation_max"], 2, "mm"), f"max deviation from surface (mean {_num(rat['deviation_mean'], 2)} mm)"),
        (f"{_num(rat['node_angle_min'], 1)}&ndash;{_num(rat['node_angle_max'], 1)}&deg;",
         f"node angles (envelope {s.angles[0]:g}&ndash;{s.angles[1]:g}&deg;)"),
        (f"{sm['node_types']:,}", f"node types (&plusmn;{s.node_tol:g}&deg;)"),
        (f"{rat['inverted_cells']}", "inverted cells"),
    ]
    cards_html = "".join(f'<div class="card"><b>{v}</b><span>{k}</span></div>' for v, k in cards)
    stage_rows = [[label, f"{b['variations']:,}", _num(b["mean"], 2), _num(b["std"], 2), _num(b["min"], 2),
                   _num(b["max"], 2), f"{_num(b['node_angle_min'], 1)}&ndash;{_num(b['node_angle_max'], 1)}"]
                  for label, b in (("initial", ini), ("relaxed", rel), ("rationalised", rat))]
    stages = _table(["stage", f"variations at {s.tol:g} mm", "mean (mm)", "std (mm)", "min (mm)", "max (mm)",
                     "node angles (deg)"], stage_rows)
    colours = class_colours(len(t.labels))
    cut_rows = [[f'<span class="sw" style="background:{hex_colour(rgb)}"></span>{_e(c["label"])}',
                 _num(c["target"], 2), f"{c['count']:,}", _num(c["total_length"] / 1000.0, 3),
                 _num(c["min_actual"], 3), _num(c["max_actual"], 3)] for c, rgb in zip(t.cut, colours, strict=True)]
    total = sum(c["total_length"] for c in t.cut)
    cut_rows.append(["<b>total</b>", "", f"<b>{sum(c['count'] for c in t.cut):,}</b>",
                     f"<b>{_num(total / 1000.0, 3)}</b>", "", ""])
    cut = _table(["class", "target (mm)", "count", "total length (m)", "shortest actual (mm)",
                  "longest actual (mm)"], cut_rows)
    type_rows = [[f"T{ty['type']}", ty["degree"], f"{ty['count']:,}",
                  ", ".join(f"{a:.2f}" for a in ty["angles"]) or "&ndash;", ty["chirality"], ty["leader"]]
                 for ty in t.types["types"][:15]]
    more = len(t.types["types"]) - len(type_rows)
    types = _table(["type", "struts", "nodes", "angles (deg)", "chirality", "example node"], type_rows)
    if more > 0:
        types += f"<p>&hellip; and {more:,} more types: see node_types.csv.</p>"
    settings_rows = _settings_rows(result)
    timing_rows = [[_e(k), _num(v, 3, "s")] for k, v in sm["timings_s"].items()]
    search = ""
    if len(result.lengths_search) > 1:
        search_rows = [[e["lengths"], "yes" if e["ok"] else '<span class="bad">no</span>',
                        _num(e["max_length_error"], 3), f"{100 * e['within_tolerance']:.1f} %"]
                       for e in result.lengths_search]
        search = "<h2>Search for the fewest lengths</h2>" + _table(
            ["K", "success", "worst error (mm)", "within tolerance"], search_rows)
    misses = _misses(result, t)
    hist = _img(histogram_figure(result, t), "strut length histograms")
    dev = _img(deviation_figure(result), "deviation map")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width,initial-scale=1">
<title>hexframe report: {_e(name)}</title><style>{_CSS}</style></head><body>
<h1>Honeycomb space frame: {_e(name)}</h1>
<p class="sub">{sm['struts']:,} struts in {len(result.targets)} standard lengths &middot; tolerance &plusmn;{s.tol:g} mm
&middot; all dimensions in millimetres &middot; hexframe {_e(sm['hexframe'])}</p>
{status}
<div class="cards">{cards_html}</div>
{misses}
<h2>Strut lengths by stage</h2>{stages}
<figure>{hist}<figcaption>Strut lengths after tessellation, after relaxation and after rationalisation; dashed lines
mark the target lengths.</figcaption></figure>
<h2>Plan</h2><figure>{plan_svg}<figcaption>Top view; each strut coloured by its length class.</figcaption></figure>
<h2>Cut list</h2>{cut}
<h2>Deviation from the design surface</h2>
<figure>{dev}<figcaption>Distance of each node to the design surface: mean {_num(rat['deviation_mean'], 3)} mm,
max {_num(rat['deviation_max'], 3)} mm.</figcaption></figure>
<h2>Node types</h2><p>{sm['node_types']:,} node types: nodes whose strut directions match up to a rotation within
&plusmn;{s.node_tol:g}&deg;.</p>{types}
{search}
<h2>Settings</h2>{_table(["setting", "value"], settings_rows)}
<h2>Timings</h2>{_table(["stage", "time"], timing_rows)}
<footer>Generated by hexframe {_e(sm['hexframe'])}. Files: summary.json, frame.json, struts.csv, nodes.csv,
cutlist.csv, node_types.csv, node_schedule.csv, frame.3dm, plan.dxf, plan.svg, plan.png.</footer>
</body></html>
"""


def write_html(result: RunResult, t: Tables, plan_svg: str, path: Path) -> Path:
    path.write_text(render_html(result, t, plan_svg), encoding="utf-8")
    return path
