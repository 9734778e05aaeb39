import csv
import json
import math

import numpy as np
import pytest

import hexframe as hf
from hexframe.cli import main
from hexframe.export import FILES
from hexframe.pipeline import Settings, resolve_settings
from hexframe.surface import examples
from hexframe.surface.io import save_surface, write_3dm

SMALL = ["--layout", "hex", "--cells", "3", "4"]  # thesis surface, a small honeycomb: fast with any solver


def _run(capsys, *argv):
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _summary(folder):
    return json.loads((folder / "summary.json").read_text())


def _roof_m(path):
    """A 36 m x 18 m gently curved roof defined in metres."""
    cps = [[[0, 0, 0], [0, 9, 0.9], [0, 18, 0]], [[12, 0, 1.2], [12, 9, 2.4], [12, 18, 1.2]],
           [[24, 0, 1.2], [24, 9, 2.4], [24, 18, 1.2]], [[36, 0, 0], [36, 9, 0.9], [36, 18, 0]]]
    d = {"type": "nurbs_surface", "units": "m", "name": "roof", "degree": [2, 2],
         "knots": [[0, 0, 0, 0.5, 1, 1, 1], [0, 0, 0, 1, 1, 1]], "control_points": cps}
    path.write_text(json.dumps(d))
    return path


def test_run_writes_every_output_and_reports(tmp_path, capsys):
    out = tmp_path / "out"
    rc, stdout, stderr = _run(capsys, "run", "--num", "12", "--out", str(out))
    s = _summary(out)
    assert rc == (0 if s["ok"] else 1)
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    assert f"outputs                 {out.resolve()}" in stdout
    assert "nodes / struts / cells" in stdout and f"{s['nodes']} / {s['struts']} / {s['cells']}" in stdout
    assert "Traceback" not in stderr and "\r" not in stderr  # no progress bars when stderr is not a terminal
    assert stderr == ("" if s["ok"] else f"hexframe: warning: {'; '.join(s['flags'])}\n")
    assert s["settings"]["layout"] == "thesis" and s["settings"]["num"] == 12
    assert s["initial"]["cell_flattening"] is None and s["notes"] == []  # the seed's grid is not a hex lattice
    assert s["settings"]["relax"] == "equalize" and s["settings"]["boundary"] == "slide"
    # K = 3 asked; the num = 12 slide relaxation already gives one length (std 8e-7 mm), which needs one target
    assert len(s["rationalized"]["lengths"]) == 1 and s["rationalized"]["merged_targets"] == 0
    assert "strut lengths (K=1)" in stdout and "(3 asked: the frame needs fewer)" in stdout
    drawn, relaxed, final = (s[k]["cell_area"] for k in ("initial", "relaxed", "rationalized"))
    assert drawn > 0 and f"cell area               drawn {drawn / 1e6:.3g} m2, relaxed {relaxed / 1e6:.3g} m2 " \
        f"({100 * relaxed / drawn:.0f} %), final {final / 1e6:.3g} m2 ({100 * final / drawn:.0f} %)" in stdout


def test_json_summary_on_stdout(tmp_path, capsys):
    rc, stdout, _ = _run(capsys, "run", *SMALL, "--out", str(tmp_path / "a"), "--json", "--quiet")
    assert json.loads(stdout) == _summary(tmp_path / "a") and rc in (0, 1)


def test_cells_far_from_regular_hexagons_get_a_note(tmp_path, capsys):
    """--cells 8 4 on the thesis surface draws cells stretched about 2x: the run still succeeds, and the summary,
    the closing table and stderr name the counts that draw near-regular cells; those draw none."""
    rc, stdout, stderr = _run(capsys, "run", "--layout", "hex", "--cells", "8", "4", "--out", str(tmp_path / "a"))
    s = _summary(tmp_path / "a")
    assert rc == 0 and s["ok"] and s["flags"] == []
    assert s["initial"]["cell_flattening"] == pytest.approx(1.95, abs=0.01)
    (note,) = s["notes"]
    assert note.startswith("the 8 x 4 cells are stretched 1.95x") and "--cells 5 5 draws near-regular" in note
    assert f"hexframe: note: {note}" in stderr and "note" in stdout and "warning" not in stderr
    assert "stretched 1.95x" in (tmp_path / "a" / "report.html").read_text()
    rc, _, stderr = _run(capsys, "run", "--layout", "hex", "--cells", "5", "5", "--out", str(tmp_path / "b"))
    s = _summary(tmp_path / "b")
    assert rc == 0 and s["notes"] == [] and "note" not in stderr
    assert 1 / 1.25 < s["initial"]["cell_flattening"] < 1.25
    rc, _, stderr = _run(capsys, "run", "--layout", "hex", "--cells", "8", "4", "--out", str(tmp_path / "c"), "--quiet")
    assert rc == 0 and stderr == "" and _summary(tmp_path / "c")["notes"] == [note]
    from hexframe.pipeline import cell_shape_note

    srf = hf.load_surface("thesis")
    drawn = hf.tessellate(srf, layout="hex", cells=(8, 4))
    assert cell_shape_note(drawn, drawn, srf, "none").startswith("the 8 x 4 cells are stretched 1.95x")
    by_hand = hf.Frame(drawn.nodes, drawn.uv, drawn.struts, drawn.cells, drawn.boundary, "hex", {})
    assert cell_shape_note(by_hand, by_hand, srf, "none") is None  # no counts to name


def test_version_help_and_unknown_command(capsys):
    assert _run(capsys, "--version")[1].strip() == f"hexframe {hf.__version__}"
    with pytest.raises(SystemExit) as exc:
        main(["run", "--version"])
    assert exc.value.code == 0
    rc, out, _ = _run(capsys)
    assert rc == 2 and "run" in out and "report" in out
    rc, _, err = _run(capsys, "frobnicate")
    assert rc == 2 and err.count("\n") == 1 and "unknown command 'frobnicate'" in err
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = capsys.readouterr().out
    for opt in ("--cells", "--strut-length", "--layout", "--num", "--relax", "--boundary", "--lengths", "--cluster",
                "--method", "--tol", "--angles", "--out", "--force", "--quiet", "--json", "--surface-name",
                "--free-scale", "--no-tighten"):
        assert opt in text


def test_defaults_are_the_thesis_showcase():
    s = resolve_settings(hf.load_surface("thesis"), Settings())
    assert (s.layout, s.num, s.relax, s.boundary, s.lengths, s.tol, s.angles) == \
        ("thesis", 50, "equalize", "slide", 3, 0.1, (60.0, 165.0))
    vault = hf.load_surface("vault")
    s = resolve_settings(vault, Settings())
    assert s.layout == "hex" and s.cells is None
    frame = hf.tessellate(vault, strut_length=s.strut_length)
    assert 300 <= frame.n_cells <= 500  # about 400 regular cells


def test_the_real_default_writes_the_thesis_showcase(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, stdout, _ = _run(capsys, "run")
    s = _summary(tmp_path / "thesis-hexframe")
    assert rc == 0 and s["ok"]
    assert len(s["rationalized"]["lengths"]) == 3 and s["rationalized"]["max_length_error"] <= 0.1
    assert (s["nodes"], s["struts"]) == (1152, 1657)
    assert s["initial"]["variations"] == hf.metrics.variations(
        hf.metrics.strut_lengths(hf.tessellate(hf.load_surface("thesis"), layout="thesis", num=50)), 0.1)
    assert s["settings"]["lengths"] == 3 and s["settings"]["tol"] == 0.1


def test_hex_plane_auto_lengths_within_tolerance(tmp_path, capsys):
    src = save_surface(examples.plane((3000.0, 2000.0)), tmp_path / "plane.json")
    out = tmp_path / "out"
    rc, stdout, _ = _run(capsys, "run", str(src), "--cells", "4", "4", "--lengths", "auto", "--out", str(out))
    s = _summary(out)
    assert rc == 0 and s["ok"]
    k = len(s["rationalized"]["lengths"])
    assert 1 <= k <= s["relaxed"]["variations"]
    assert s["rationalized"]["max_length_error"] <= 0.1
    tried = {e["lengths"]: e["ok"] for e in s["lengths_search"]}
    assert tried[k] and all(not ok for kk, ok in tried.items() if kk < k)
    assert k == 1 or tried.get(k - 1) is False  # the fewest: K - 1 was tried and failed
    assert f"K={k} ok" in stdout


def test_3dm_input_written_by_hexframe(tmp_path, capsys):
    src = write_3dm(examples.hypar(), tmp_path / "hypar.3dm")
    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "run", str(src), "--cells", "6", "8", "--out", str(out))
    s = _summary(out)
    assert rc == (0 if s["ok"] else 1)
    assert s["settings"]["layout"] == "hex" and s["settings"]["cells"] == [6, 8]
    assert s["surface"]["source"] == str(src)
    frame, _ = hf.load_frame(out / "frame.json")
    assert frame.n_struts == s["struts"]


def test_3dm_written_by_another_program_in_metres(tmp_path, capsys):
    rhino3dm = pytest.importorskip("rhino3dm")
    model = rhino3dm.File3dm()
    model.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Meters
    model.Objects.AddSurface(rhino3dm.PlaneSurface(rhino3dm.Plane.WorldXY(), rhino3dm.Interval(0, 4),
                                                   rhino3dm.Interval(0, 3)), rhino3dm.ObjectAttributes())
    s = rhino3dm.NurbsSurface.Create(3, False, 3, 3, 4, 5)
    for kl, n in ((s.KnotsU, 4), (s.KnotsV, 5)):
        for i, x in enumerate([0.0, 0.0] + [i / (n - 2) for i in range(1, n - 2)] + [1.0, 1.0]):
            kl[i] = x
    for i in range(4):
        for j in range(5):
            s.Points[i, j] = rhino3dm.Point4d(8.0 * i, 6.0 * j, 1.2 * math.sin(i / 3 * math.pi) * (1 + 0.1 * j), 1.0)
    attrs = rhino3dm.ObjectAttributes()
    attrs.Name = "roof"
    model.Objects.AddBrep(rhino3dm.Brep.CreateFromSurface(s), attrs)
    path = tmp_path / "other.3dm"
    assert model.Write(str(path), 7)
    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "run", str(path), "--surface-name", "roof", "--cells", "5", "5", "--out", str(out))
    summ = _summary(out)
    assert rc == (0 if summ["ok"] else 1)
    assert summ["surface"]["name"] == "roof" and summ["surface"]["source_units"] == "m"
    assert summ["surface"]["scale_to_mm"] == 1000.0
    frame, _ = hf.load_frame(out / "frame.json")
    assert 20_000 < np.ptp(frame.nodes[:, 0]) <= 24_000 + 1e-6  # 24 m wide, in mm
    out2 = tmp_path / "plane"
    rc, _, _ = _run(capsys, "run", str(path), "--surface-index", "0", "--cells", "3", "3", "--out", str(out2))
    assert rc == 0 and _summary(out2)["rationalized"]["max_length_error"] <= 0.1


def test_json_roof_in_metres_is_converted_to_mm(tmp_path, capsys):
    src = _roof_m(tmp_path / "roof.json")
    out = tmp_path / "out"
    rc, stdout, _ = _run(capsys, "run", str(src), "--strut-length", "1500", "--out", str(out))
    s = _summary(out)
    assert rc == (0 if s["ok"] else 1)
    assert s["surface"]["source_units"] == "m" and s["surface"]["scale_to_mm"] == 1000.0
    assert "scaled x1000 to mm" in stdout
    assert 1200 < s["initial"]["mean"] < 1800  # the strut length is in mm
    frame, _ = hf.load_frame(out / "frame.json")
    np.testing.assert_allclose(np.ptp(frame.nodes, axis=0)[:2], [36_000, 18_000], rtol=0.05)
    assert s["tolerance"] == 0.1  # tolerances stay in mm


def test_report_reproduces_the_files(tmp_path, capsys):
    out = tmp_path / "out"
    rc1, _, _ = _run(capsys, "run", *SMALL, "--out", str(out))
    again = tmp_path / "again"
    rc2, stdout, _ = _run(capsys, "report", str(out / "frame.json"), "--out", str(again))
    assert rc1 == rc2 and "outputs" in stdout
    assert sorted(p.name for p in again.iterdir()) == sorted(FILES)
    for name in ("summary.json", "frame.json", "struts.csv", "nodes.csv", "cutlist.csv", "node_types.csv",
                 "node_schedule.csv", "plan.svg"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name
    with open(again / "cutlist.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 3


def test_force_replaces_an_existing_folder(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    rc, _, err = _run(capsys, "run", *SMALL, "--out", str(out))
    assert rc == 2 and "already exists" in err and (out / "old.txt").exists()
    rc, stdout, _ = _run(capsys, "run", *SMALL, "--out", str(out), "--force", "--quiet")
    assert rc in (0, 1) and not (out / "old.txt").exists() and (out / "summary.json").exists()
    assert stdout == ""  # --quiet: no closing table
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_info_curvature_of_a_sphere_patch(tmp_path, capsys):
    src = save_surface(examples.sphere(1000.0, (60.0, 60.0)), tmp_path / "sphere.json")
    rc, out, _ = _run(capsys, "info", str(src), "--json")
    info = json.loads(out)
    assert rc == 0
    np.testing.assert_allclose(np.abs(info["k1_range"] + info["k2_range"]), 1e-3, rtol=1e-6)
    np.testing.assert_allclose(info["min_radius"], 1000.0, rtol=1e-6)
    np.testing.assert_allclose(info["gaussian_range"], [1e-6, 1e-6], rtol=1e-6)
    assert info["degree"] == [2, 2] and info["units"] == "mm" and info["rational"]
    src = save_surface(examples.plane((3000.0, 2000.0)), tmp_path / "plane.json")
    rc, out, _ = _run(capsys, "info", str(src), "--json")
    np.testing.assert_allclose(json.loads(out)["area"], 6e6, rtol=1e-12)
    np.testing.assert_allclose(json.loads(out)["bbox_size"], [3000.0, 2000.0, 0.0], atol=1e-9)
    rc, out, _ = _run(capsys, "info", "thesis")
    assert rc == 0 and "control net         6 x 6" in out and "curvature k1" in out
    rc, out, _ = _run(capsys, "examples")
    assert rc == 0 and [line.split()[0] for line in out.splitlines()] == list(hf.EXAMPLES)


def _bad_files(tmp_path):
    (tmp_path / "broken.json").write_text('{"type": "nurbs_surface", "degree": [2, 2')
    (tmp_path / "empty.json").write_text("")
    (tmp_path / "wrong.json").write_text('{"type": "nurbs_surface", "degree": [2, 2], "knots": [[0, 1], [0, 1]]}')
    (tmp_path / "garbage.3dm").write_bytes(b"\x00\x01not rhino" * 50)
    (tmp_path / "folder.json").mkdir()
    d = hf.surface.io.surface_to_dict(examples.plane())
    d["units"] = "furlong"
    (tmp_path / "furlong.json").write_text(json.dumps(d))
    save_surface(examples.sphere(1000.0, (180.0, 180.0)), tmp_path / "hemisphere.json")
    save_surface(examples.cylinder(1000.0, 360.0), tmp_path / "tube.json")
    write_3dm(examples.hypar(), tmp_path / "one.3dm")
    (tmp_path / "notframe.json").write_text('{"format": "nope"}')
    _near_pole_dome(tmp_path / "nearpole.3dm")


def _near_pole_dome(path):
    """A quarter dome revolved (by rhino3dm) from an arc ending 0.1 mm off the axis: a near-pole edge."""
    r = pytest.importorskip("rhino3dm")
    arc = r.Arc(r.Point3d(5000, 0, 0), r.Point3d(3535.5, 0, 3535.5), r.Point3d(0.1, 0, 5000))
    rev = r.RevSurface.Create(arc.ToNurbsCurve(), r.Line(r.Point3d(0, 0, 0), r.Point3d(0, 0, 1)), 0.0, math.pi / 2)
    model = r.File3dm()
    model.Objects.AddSurface(rev, r.ObjectAttributes())
    assert model.Write(str(path), 7)


BAD = [
    (["run", "nosuch.json"], "nosuch.json: no such file"),
    (["run", "nosuchname"], "unknown surface 'nosuchname'"),
    (["run", "{d}/broken.json"], "not valid JSON"),
    (["run", "{d}/empty.json"], "empty"),
    (["run", "{d}/wrong.json"], "wrong.json"),
    (["run", "{d}/garbage.3dm"], "not a readable Rhino .3dm file"),
    (["run", "{d}/folder.json"], "is a folder"),
    (["run", "{d}/furlong.json"], "unknown units 'furlong'"),
    (["run", "{d}/hemisphere.json"], "collapses to a point (a pole)"),
    (["run", "{d}/tube.json"], "the surface is closed in"),
    (["run", "{d}/nearpole.3dm"], "nearly collapses to a point"),
    (["run", "{d}/one.3dm", "--surface-name", "nope"], "no surface named 'nope'"),
    (["run", "{d}/one.3dm", "--surface-index", "4"], "surface index 4 out of range"),
    (["run", "--lengths", "0"], "--lengths: expected a positive whole number or 'auto', got '0'"),
    (["run", "--lengths", "three"], "--lengths: expected a positive whole number or 'auto', got 'three'"),
    (["run", "--tol", "-0.1"], "--tol: expected a positive number, got '-0.1'"),
    (["run", "--tol", "0"], "--tol: expected a positive number, got '0'"),
    (["run", "--tol", "nan"], "--tol: expected a positive number"),
    (["run", "--cells", "0", "4"], "--cells: expected a positive whole number, got '0'"),
    (["run", "--cells", "-2", "4"], "--cells: expected a positive whole number, got '-2'"),
    (["run", "--cells", "4"], "--cells: expected 2 arguments"),
    (["run", "--strut-length", "0"], "--strut-length: expected a positive number, got '0'"),
    (["run", "--strut-length", "-5"], "--strut-length: expected a positive number"),
    (["run", "--num", "0"], "--num: expected a positive whole number"),
    (["run", "hypar", "--strut-length", "0.5"], "density"),
    (["run", "--num", "100000"], "density"),
    (["run", "--cells", "100000", "100000"], "density"),
    (["run", "--layout", "thesis", "--cells", "4", "4"], "layout thesis"),
    (["run", "--cells", "4", "4", "--strut-length", "30"], "not allowed with argument"),
    (["run", "--angles", "170", "60"], "angles: expected 0 <= min < max <= 180"),
    (["run", "--relax", "magic"], "--relax: invalid choice: 'magic'"),
    (["run", "--cells", "4", "4", "--method", "thesis"], "method thesis: the seed's release works on the seed's grid"),
    (["run", "--cells", "4", "4", "--relax", "thesis"], "relax thesis: the seed's D_R() rule works on the seed's"),
    (["run", "--bogus"], "unrecognized arguments: --bogus"),
    (["report", "{d}/notframe.json", "--out", "{out}"], "'format' must be"),
    (["report", "{d}/nosuch.json", "--out", "{out}"], "no such file"),
    (["info", "{d}/garbage.3dm"], "not a readable Rhino .3dm file"),
]


@pytest.mark.parametrize("argv,message", BAD, ids=[" ".join(a).replace("{d}/", "") for a, _ in BAD])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    _bad_files(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    out = tmp_path / "out"
    argv = [a.format(d=tmp_path, out=out) for a in argv]
    if argv[0] == "run":
        argv += ["--out", str(out)]
    rc, stdout, stderr = _run(capsys, *argv)
    assert rc == 2
    assert stderr.count("\n") == 1 and stderr.startswith("hexframe: error: "), stderr
    assert message in stderr
    assert "Traceback" not in stderr and stdout == ""
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no temporary folder either


def test_targets_sorted_and_equal_targets_one_class():
    from hexframe.pipeline import _sorted_targets

    t, a = _sorted_targets(np.array([50.0, 20.0, 50.0 + 1e-9, 30.0]), np.array([0, 1, 2, 3, 2]))
    np.testing.assert_allclose(t, [20.0, 30.0, 50.0 + 5e-10], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a, [2, 0, 2, 1, 2])


def test_connectors_one_stl_per_node_type(tmp_path, capsys):
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("manifold3d")
    src = save_surface(examples.plane((600.0, 400.0)), tmp_path / "plane.json")
    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "run", str(src), "--cells", "2", "2", "--connectors", "--out", str(out))
    s = _summary(out)
    stls = sorted((out / "connectors").iterdir())
    assert rc in (0, 1) and len(stls) == s["node_types"]
    assert all(trimesh.load(p).is_watertight for p in stls)


def test_auto_lengths_with_a_fixed_boundary_starts_where_the_immovable_struts_allow(tmp_path, capsys):
    """Fewer targets than the struts between fixed boundary nodes need cannot succeed, so the search skips them."""
    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "run", *SMALL, "--boundary", "fixed", "--lengths", "auto", "--out", str(out))
    s = _summary(out)
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, layout="hex", cells=(3, 4))
    stuck = hf.solve.immovable_struts(frame, srf, "fixed")
    need = hf.cluster(hf.metrics.strut_lengths(frame)[stuck], None, "cover", 0.1).k
    tried = [e["lengths"] for e in s["lengths_search"]]
    assert need > 1 and tried[0] == need and min(tried) == need
    assert rc == 0 and s["ok"]  # measured: K = 6, 7, 8 miss, 9 succeeds


def test_a_miss_from_the_struts_a_fixed_boundary_holds_says_so(tmp_path, capsys):
    """One length asked of a frame whose struts between fixed boundary nodes need several: exit 1, and the
    warning (and the summary's flags) give the cause beside the misses."""
    out = tmp_path / "out"
    rc, _, stderr = _run(capsys, "run", *SMALL, "--boundary", "fixed", "--lengths", "1", "--relax", "none",
                         "--out", str(out))
    s = _summary(out)
    assert rc == 1 and not s["ok"]
    cause = [f for f in s["flags"] if "boundary holds in place" in f]
    assert len(cause) == 1 and cause[0].endswith("(1 asked for)") and cause[0] in stderr


def test_a_large_sliding_frame_relaxes_inside_the_envelope(tmp_path, capsys, monkeypatch):
    """From solve._LIFTED_FIRST_FROM nodes on (lowered here to the small hex frame's), a sliding run relaxes
    START_ROOM inside the envelope, so that rationalize can start with its interior-point pass; below it,
    at the envelope's own bounds."""
    srf = hf.load_surface("thesis")
    n = hf.tessellate(srf, layout="hex", cells=(16, 16)).n_nodes
    room = hf.solve.START_ROOM
    below = tmp_path / "below"
    rc, _, _ = _run(capsys, "run", "--layout", "hex", "--cells", "16", "16", "--out", str(below), "--quiet")
    assert rc == 0 and _summary(below)["relaxed"]["node_angle_min"] < 60 + room / 2
    monkeypatch.setattr(hf.solve, "_LIFTED_FIRST_FROM", n)
    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "run", "--layout", "hex", "--cells", "16", "16", "--out", str(out), "--quiet")
    s = _summary(out)
    assert rc == 0 and s["ok"]
    assert s["relaxed"]["node_angle_min"] > 60 + room - 1e-6 and s["relaxed"]["node_angle_max"] < 165 - room + 1e-6
    assert json.loads((out / "frame.json").read_text())["run"]["rationalize_report"]["interior_point_pass"] == 1


def test_a_large_free_frame_relaxes_inside_the_envelope(tmp_path, capsys, monkeypatch):
    """From solve._LIFTED_FIRST_FROM nodes on (lowered here to the small hex frame's), a free run relaxes
    START_ROOM inside the envelope too, since session 23: from a held-scale relaxation at the envelope's bounds
    the interior-point pass crawled (hex 50 x 97 K = 3: 195 iterations, against 44 from 1 degree inside)."""
    srf = hf.load_surface("thesis")
    monkeypatch.setattr(hf.solve, "_LIFTED_FIRST_FROM", hf.tessellate(srf, layout="hex", cells=(16, 16)).n_nodes)
    room = hf.solve.START_ROOM
    out = tmp_path / "out"
    rc, _, _ = _run(capsys, "run", "--layout", "hex", "--cells", "16", "16", "--boundary", "free", "--out", str(out),
                    "--quiet")
    s = _summary(out)
    assert rc == 0 and s["ok"]
    assert s["relaxed"]["node_angle_min"] > 60 + room - 1e-6 and s["relaxed"]["node_angle_max"] < 165 - room + 1e-6


def test_free_boundary_keeps_the_frames_scale_unless_asked(tmp_path, capsys):
    """The thesis surface's default hex frame with a free boundary: by default the relaxation holds the mean
    strut length at the drawn one's, so the frame keeps its extent (measured: one length of 56.04 mm, 97 % of
    the drawn cell area); --free-scale lets it shrink to one length (25.82 mm, 24 %)."""
    argv = ["run", "--layout", "hex", "--boundary", "free", "--quiet"]
    rc_keep, _, _ = _run(capsys, *argv, "--out", str(tmp_path / "keep"))
    rc_free, _, _ = _run(capsys, *argv, "--free-scale", "--out", str(tmp_path / "free"))
    keep, free = _summary(tmp_path / "keep"), _summary(tmp_path / "free")
    assert rc_keep == rc_free == 0
    assert keep["settings"]["keep_scale"] is True and free["settings"]["keep_scale"] is False
    for s in (keep, free):
        assert s["ok"] and s["initial"]["cell_area"] > 0
    share = {name: s["relaxed"]["cell_area"] / s["initial"]["cell_area"] for name, s in (("keep", keep),
                                                                                          ("free", free))}
    assert share["keep"] > 0.9 and share["free"] < 0.5
    assert keep["relaxed"]["mean"] == pytest.approx(keep["initial"]["mean"], rel=1e-3)
    assert keep["rationalized"]["cell_area"] > 0.9 * keep["initial"]["cell_area"]
    with pytest.raises(hf.SettingsError, match="keep scale"):
        resolve_settings(hf.load_surface("thesis"), Settings(keep_scale="yes"))


def test_no_tighten_keeps_nodes_off_the_surface_and_the_default_spends_the_tolerance(tmp_path, capsys):
    """The seed grid at num = 20, unrelaxed, one length with a sliding boundary: without the tightening nodes
    stay millimetres off the surface (9.5-24 mm, by the path the machine's rounding takes); by default the
    tolerance brings them much closer (to 4e-10 mm or, on OpenBLAS's Haswell kernels, which take another path,
    1.36 mm: tests/test_solve.py)."""
    argv = ["run", "--num", "20", "--relax", "none", "--lengths", "1", "--quiet"]
    rc_plain, _, _ = _run(capsys, *argv, "--no-tighten", "--out", str(tmp_path / "plain"))
    rc_default, _, _ = _run(capsys, *argv, "--out", str(tmp_path / "default"))
    plain, default = _summary(tmp_path / "plain"), _summary(tmp_path / "default")
    assert rc_plain == rc_default == 0
    assert plain["settings"]["tighten"] is False and default["settings"]["tighten"] is True
    for s in (plain, default):
        assert s["rationalized"]["max_length_error"] <= 0.1 and s["rationalized"]["within_tolerance"] == 1.0
    assert plain["rationalized"]["deviation_max"] > 1.0  # 24 mm, or 9.5 mm where a later pass is the interior-point one
    assert default["rationalized"]["deviation_max"] < 0.1 * plain["rationalized"]["deviation_max"]
