import csv
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import hexframe as hf
from hexframe import export
from hexframe.fabricate import class_labels
from hexframe.pipeline import RunResult, Settings, run


@pytest.fixture(scope="module")
def result():
    return run("thesis", Settings(num=12, lengths=3))


@pytest.fixture(scope="module")
def out(result, tmp_path_factory):
    return export.write_all(result, tmp_path_factory.mktemp("exp") / "out")


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_file_written_and_nothing_else(out):
    assert sorted(p.name for p in out.iterdir()) == sorted(export.FILES)
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_struts_csv(result, out):
    rows = _csv(out / "struts.csv")
    f = result.final
    assert len(rows) == f.n_struts
    assert [int(r["id"]) for r in rows] == list(range(f.n_struts))
    np.testing.assert_array_equal([[int(r["node_a"]), int(r["node_b"])] for r in rows], f.struts)
    lengths = hf.metrics.strut_lengths(f)
    np.testing.assert_allclose([float(r["length_mm"]) for r in rows], lengths, atol=5e-5)
    labels = class_labels(result.targets.size)
    assert [r["class"] for r in rows] == [labels[k] for k in result.assignment]
    np.testing.assert_allclose([float(r["target_mm"]) for r in rows], result.targets[result.assignment], atol=5e-5)
    np.testing.assert_allclose([float(r["error_mm"]) for r in rows], lengths - result.targets[result.assignment],
                               atol=1e-4)


def test_nodes_csv(result, out):
    rows = _csv(out / "nodes.csv")
    f = result.final
    assert len(rows) == f.n_nodes
    np.testing.assert_allclose([[float(r[k]) for k in ("x_mm", "y_mm", "z_mm")] for r in rows], f.nodes, atol=5e-5)
    np.testing.assert_allclose([[float(r["u"]), float(r["v"])] for r in rows], f.uv, atol=1e-10)
    np.testing.assert_allclose([float(r["deviation_mm"]) for r in rows], result.deviation, atol=5e-5)
    inc = hf.metrics.node_struts(f.n_nodes, f.struts)
    got = np.array([[int(r[f"strut_{k}"]) if r[f"strut_{k}"] else -1 for k in (1, 2, 3)] for r in rows])
    np.testing.assert_array_equal(got, inc)
    ang = hf.metrics.node_angles(f.nodes, f.struts)
    three = f.degree() == 3
    got = np.array([[float(r[c]) if r[c] else np.nan for c in ("angle_12_deg", "angle_23_deg", "angle_13_deg")]
                    for r in rows])
    np.testing.assert_allclose(got[three], ang[three], atol=5e-4)
    assert np.isnan(got[~three]).all()
    assert all(r["type"].startswith("T") for r in rows)


def test_cutlist_csv_is_what_to_order(result, out):
    rows = _csv(out / "cutlist.csv")
    assert [r["class"] for r in rows] == class_labels(result.targets.size)
    targets = np.array([float(r["target_mm"]) for r in rows])
    assert np.all(np.diff(targets) > 0)  # class A is the shortest
    counts = np.array([int(r["count"]) for r in rows])
    assert counts.sum() == result.final.n_struts
    np.testing.assert_array_equal(counts, np.bincount(result.assignment, minlength=result.targets.size))
    np.testing.assert_allclose([float(r["total_length_mm"]) for r in rows], counts * targets, atol=0.1)


def test_node_types_csv_matches_summary(result, out):
    rows = _csv(out / "node_types.csv")
    assert len(rows) == result.summary["node_types"]
    assert sum(int(r["count"]) for r in rows) == result.final.n_nodes
    sched = _csv(out / "node_schedule.csv")
    assert len(sched) == result.final.n_nodes
    d = np.array([[float(sched[i][f"d{a}_1"]) for a in "xyz"] for i in range(5)])
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)


def test_summary_keys(result, out):
    s = json.loads((out / "summary.json").read_text())
    assert s == result.summary
    for key in ("nodes", "struts", "cells", "tolerance", "initial", "relaxed", "rationalized", "timings_s",
                "hexframe", "settings", "node_types", "ok", "flags"):
        assert key in s
    for block in ("initial", "relaxed", "rationalized"):
        for key in ("variations", "std", "min", "max"):
            assert isinstance(s[block][key], (int, float))
    r = s["rationalized"]
    for key in ("lengths", "counts", "max_length_error", "within_tolerance", "deviation_mean", "deviation_max",
                "node_angle_min", "node_angle_max", "inverted_cells", "converged"):
        assert key in r
    # K = 3 asked; the num = 12 relaxation is already one length, so the solver clusters it into one target
    assert len(r["lengths"]) == len(r["counts"]) == 1 and r["merged_targets"] == 0 and sum(r["counts"]) == s["struts"]
    assert s["hexframe"] == hf.__version__
    assert s["ok"] == (r["within_tolerance"] == 1.0 and r["envelope_ok"])
    assert bool(s["flags"]) == (not s["ok"])


def test_frame_json_loads_with_the_api_and_round_trips(result, out):
    frame, doc = hf.load_frame(out / "frame.json")
    np.testing.assert_array_equal(frame.nodes, result.final.nodes)
    np.testing.assert_array_equal(frame.struts, result.final.struts)
    back = RunResult.from_dict(doc)
    np.testing.assert_array_equal(back.targets, result.targets)
    np.testing.assert_array_equal(back.assignment, result.assignment)
    np.testing.assert_array_equal(back.initial.nodes, result.initial.nodes)
    np.testing.assert_array_equal(back.relaxed.nodes, result.relaxed.nodes)
    np.testing.assert_array_equal(back.deviation, result.deviation)
    assert back.settings == result.settings
    assert back.summary == result.summary
    np.testing.assert_array_equal(back.surface.control_points, result.surface.control_points)


def test_3dm_layers_names_counts_coordinates(result, out):
    rhino3dm = pytest.importorskip("rhino3dm")
    model = rhino3dm.File3dm.Read(str(out / "frame.3dm"))
    assert model.Settings.ModelUnitSystem == rhino3dm.UnitSystem.Millimeters
    layers = {model.Layers[i].Name: i for i in range(len(model.Layers))}
    names = [f"{lab} {t:.2f} mm" for lab, t in zip(class_labels(result.targets.size), result.targets, strict=True)]
    assert set(names) | {"nodes", "surface"} == set(layers)
    colours = {model.Layers[layers[n]].Color for n in names}
    assert len(colours) == len(names)
    lines, points, surfaces = {}, {}, 0
    for obj in model.Objects:
        g, a = obj.Geometry, obj.Attributes
        if isinstance(g, rhino3dm.LineCurve):
            lines[a.Name] = (a.LayerIndex, g.PointAtStart, g.PointAtEnd)
        elif isinstance(g, rhino3dm.Point):
            assert a.LayerIndex == layers["nodes"]
            points[a.Name] = g.Location
        elif isinstance(g, (rhino3dm.Surface, rhino3dm.Brep)):
            assert a.LayerIndex == layers["surface"]
            surfaces += 1
    f = result.final
    assert surfaces == 1 and len(lines) == f.n_struts and len(points) == f.n_nodes
    for k in (0, f.n_struts // 2, f.n_struts - 1):
        layer, p, q = lines[f"S{k}"]
        assert layer == layers[names[result.assignment[k]]]
        a, b = f.struts[k]
        np.testing.assert_allclose([p.X, p.Y, p.Z], f.nodes[a], atol=1e-9)
        np.testing.assert_allclose([q.X, q.Y, q.Z], f.nodes[b], atol=1e-9)
    p = points[f"N{f.n_nodes - 1}"]
    np.testing.assert_allclose([p.X, p.Y, p.Z], f.nodes[-1], atol=1e-9)
    srf = hf.load_surface(out / "frame.3dm", name=result.surface.name)
    np.testing.assert_allclose(srf.control_points, result.surface.control_points, atol=1e-9)


def test_dxf_plan(result, out):
    ezdxf = pytest.importorskip("ezdxf")
    doc = ezdxf.readfile(out / "plan.dxf")
    assert doc.units == ezdxf.units.MM
    msp = doc.modelspace()
    names = [f"{lab} {t:.2f} mm" for lab, t in zip(class_labels(result.targets.size), result.targets, strict=True)]
    for n in names:
        assert doc.layers.has_entry(n)
    assert len({doc.layers.get(n).rgb for n in names}) == len(names)
    f = result.final
    strut_lines = [e for e in msp.query("LINE") if e.dxf.layer in names]
    assert len(strut_lines) == f.n_struts + len(names)  # struts + one legend swatch per class
    first = strut_lines[0]
    a, b = f.struts[0]
    np.testing.assert_allclose([first.dxf.start.x, first.dxf.start.y], f.nodes[a, :2], atol=1e-9)
    np.testing.assert_allclose([first.dxf.end.x, first.dxf.end.y], f.nodes[b, :2], atol=1e-9)
    texts = list(msp.query("TEXT"))
    ids = {t.dxf.text for t in texts if t.dxf.layer == "NODE_IDS"}
    assert ids == {str(i) for i in range(f.n_nodes)}
    labels = [t.dxf.text for t in texts if t.dxf.layer == "LABELS"]
    assert sorted(labels) == sorted(class_labels(result.targets.size)[k] for k in result.assignment)
    legend = " ".join(t.dxf.text for t in texts if t.dxf.layer == "LEGEND")
    for n, c in zip(names, np.bincount(result.assignment, minlength=len(names)), strict=True):
        assert f"{n}  x {c}" in legend


def test_plots_and_html_are_self_contained(out, result):
    png = (out / "plan.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    root = ET.parse(out / "plan.svg").getroot()
    assert root.tag.endswith("svg")
    html = (out / "report.html").read_text()
    assert "<svg" in html and html.count("data:image/png;base64,") == 2
    for ref in ('src="http', 'href="http', "<link", "<script", "@import", "url(http", "url(//"):
        assert ref not in html
    assert "mm" in html and f"{result.summary['struts']:,}" in html
    if not result.ok:
        assert "Not within tolerance" in html
        for flag in result.summary["flags"]:
            assert flag.split(" (")[0] in html


def test_rewrite_from_frame_json_reproduces_the_files(result, out, tmp_path):
    _, doc = hf.load_frame(out / "frame.json")
    again = export.write_all(RunResult.from_dict(doc), tmp_path / "again")
    for name in ("summary.json", "frame.json", "struts.csv", "nodes.csv", "cutlist.csv", "node_types.csv",
                 "node_schedule.csv", "plan.svg"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_write_all_is_atomic(result, tmp_path, monkeypatch):
    target = tmp_path / "o"
    export.write_all(result, target)
    stamp = (target / "summary.json").stat().st_mtime_ns
    with pytest.raises(hf.SettingsError, match="already exists"):
        export.write_all(result, target)
    assert (target / "summary.json").stat().st_mtime_ns == stamp

    def broken(*args):
        raise OSError("disk full")

    monkeypatch.setattr(export, "write_dxf", broken)
    with pytest.raises(OSError, match="disk full"):
        export.write_all(result, target, force=True)
    assert (target / "summary.json").stat().st_mtime_ns == stamp  # the old folder is untouched
    with pytest.raises(OSError):
        export.write_all(result, tmp_path / "new")
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no temporary folders left
    monkeypatch.undo()
    export.write_all(result, target, force=True)
    assert sorted(p.name for p in target.iterdir()) == sorted(export.FILES)
    (tmp_path / "file").write_text("x")
    with pytest.raises(hf.SettingsError, match="not a folder"):
        export.write_all(result, tmp_path / "file", force=True)


def test_html_lists_the_misses(result, out):
    html = (out / "report.html").read_text()
    r = result.summary["rationalized"]
    if r["out_of_tolerance"]:
        assert f"Struts outside &plusmn;{result.settings.tol:g} mm ({r['out_of_tolerance']:,})" in html
    else:
        assert "Struts outside" not in html
    if r["angle_violations"]:
        assert f"envelope ({r['angle_violations']:,})" in html
    else:
        assert "Nodes outside the" not in html
