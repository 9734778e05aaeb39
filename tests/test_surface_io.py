"""Surface files: hexframe JSON (round trip, every malformed input), Rhino .3dm through rhino3dm (round trips,
files built with rhino3dm itself, Brep faces, choosing by name or index), built-in names."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hexframe as hf
from hexframe.errors import HexframeError, SurfaceFormatError
from hexframe.surface import examples, io


def _rational():
    rng = np.random.default_rng(3)
    x, y = np.meshgrid(np.linspace(0, 900, 5), np.linspace(0, 600, 4), indexing="ij")
    cps = np.stack([x, y, rng.uniform(-100, 100, x.shape)], axis=2)
    return hf.NurbsSurface((3, 2), ([0, 0, 0, 0, 0.37, 1, 1, 1, 1], [-1, -1, -1, 0.3, 2, 2, 2]), cps,
                           rng.uniform(0.3, 3.0, (5, 4)), units="cm", name="rational test")


def _same(a, b, atol=0.0, inner_knots=False):
    """Same definition; with ``inner_knots`` the first and last knot of each vector may differ (OpenNURBS does not
    store them; they never affect the surface on its domain)."""
    assert a.degree == b.degree and a.units == b.units
    for ka, kb in zip(a.knots, b.knots, strict=True):
        np.testing.assert_array_equal(ka[1:-1] if inner_knots else ka, kb[1:-1] if inner_knots else kb)
    np.testing.assert_allclose(a.control_points, b.control_points, rtol=0, atol=atol)
    np.testing.assert_allclose(a.weights, b.weights, rtol=0, atol=atol)


# ---------------------------------------------------------------------- JSON
@pytest.mark.parametrize("srf", [_rational(), examples.thesis(), examples.dome()], ids=["rational", "thesis", "dome"])
def test_json_round_trip_is_bit_exact(tmp_path, srf):
    path = io.save_surface(srf, tmp_path / "s.json")
    back = hf.load_surface(path)
    _same(srf, back)
    assert back.name == srf.name
    d = json.loads(path.read_text())
    assert d["type"] == "nurbs_surface" and d["degree"] == list(srf.degree)
    assert ("weights" in d) == srf.is_rational
    assert not (tmp_path / "s.json.tmp").exists()


def test_json_minimal_document_and_defaults(tmp_path):
    doc = {"type": "nurbs_surface", "degree": [1, 1], "knots": [[0, 0, 1, 1], [0, 0, 2, 2]],
           "control_points": [[[0, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 1]]]}
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc))
    srf = hf.load_surface(str(path))
    assert srf.units == "mm" and srf.domain == ((0.0, 1.0), (0.0, 2.0)) and not srf.is_rational
    np.testing.assert_allclose(srf.evaluate([1.0], [2.0]), [[1, 1, 1]])
    copy = json.loads(json.dumps(doc))
    io.surface_from_dict(doc)
    assert doc == copy  # input not modified
    doc["weights"] = None
    assert not io.surface_from_dict(doc).is_rational


def _good():
    return io.surface_to_dict(_rational())


def _with(**changes):
    d = _good()
    for key, value in changes.items():
        if value is KeyError:
            del d[key]
        else:
            d[key] = value
    return d


def _bad_cp(fn):
    d = _good()
    fn(d["control_points"])
    return d


BAD_DOCS = [
    ([1, 2, 3], "expected a JSON object"),
    (_with(type="nurbs_curve"), "field 'type' must be \"nurbs_surface\", got 'nurbs_curve'"),
    (_with(type=KeyError), "field 'type'"),
    (_with(degree=KeyError), "missing field\\(s\\) 'degree'"),
    (_with(knots=KeyError, control_points=KeyError), "missing field\\(s\\) 'knots', 'control_points'"),
    (_with(degree=[3]), "field 'degree' must be two integers"),
    (_with(degree=["3", 2]), "field 'degree' must be two integers"),
    (_with(degree=[3.0, 2]), "field 'degree' must be two integers"),
    (_with(degree=[True, 2]), "field 'degree' must be two integers"),
    (_with(degree=[0, 2]), "degree\\[u\\]: must be at least 1"),
    (_with(degree=[5, 2]), "degree\\[u\\]: degree 5 needs at least 6 control points, the net has 5"),
    (_with(knots=[[0, 1]]), "field 'knots' must be two knot vectors"),
    (_with(knots="0 0 1 1"), "field 'knots' must be two knot vectors"),
    (_with(knots=[[0, 0, 0, 0, 0.37, 1, 1, 1], [-1, -1, -1, 0.3, 2, 2, 2]]),
     "knots\\[u\\]: 8 knots given, but 5 control points of degree 3 need 9"),
    (_with(knots=[[0, 0, 0, 0, 0.37, 1, 1, 1, 1], [-1, -1, -1, 2, 0.3, 2, 2]]), "knots\\[v\\]: decreasing at index 4"),
    (_with(knots=[[0, 0, 0, 0, "0.37", 1, 1, 1, 1], [-1, -1, -1, 0.3, 2, 2, 2]]),
     "knots\\[0\\]\\[4\\]: expected a number, got \"0.37\""),
    (_with(knots=[[0, 0, 0, 0, None, 1, 1, 1, 1], [-1, -1, -1, 0.3, 2, 2, 2]]),
     "knots\\[0\\]\\[4\\]: expected a number"),
    (_with(knots=[[], [-1, -1, -1, 0.3, 2, 2, 2]]), "knots\\[0\\]: is empty"),
    (_with(control_points=[]), "control_points: is empty"),
    (_with(control_points=[[0, 0, 0], [1, 1, 1]]), "control_points\\[0\\]\\[0\\]: expected a list, got 0"),
    (_with(control_points="grid"), "control_points: expected a list"),
    (_bad_cp(lambda c: c[1].pop()), "control_points: rows have different lengths"),
    (_bad_cp(lambda c: c[2][1].append(5.0)), "control_points: rows have different lengths"),
    (_bad_cp(lambda c: [row.__setitem__(slice(None), [p[:2] for p in row]) for row in c]),
     "control_points must hold \\[x, y, z\\] points, got 2 numbers"),
    (_bad_cp(lambda c: c[3][2].__setitem__(1, "1.5")), "control_points\\[3\\]\\[2\\]\\[1\\]: expected a number"),
    (_bad_cp(lambda c: c[0][0].__setitem__(0, [1.0])), "control_points\\[0\\]\\[0\\]\\[0\\]: expected a number"),
    (_with(weights=[[1.0] * 4] * 4), "weights: expected shape \\(5, 4\\)"),
    (_with(weights=[[1.0] * 4] * 4 + [[1.0, 1.0, -2.0, 1.0]]), "weights\\[4\\]\\[2\\]: must be positive, got -2"),
    (_with(weights=[[1.0] * 4] * 4 + [[1.0, 0.0, 1.0, 1.0]]), "weights\\[4\\]\\[1\\]: must be positive"),
    (_with(weights=[1.0] * 20), "weights\\[0\\]: expected a list"),
    (_with(weights=[[1.0] * 4] * 4 + [[1.0, 1.0, 1.0]]), "weights: rows have different lengths"),
    (_with(units=5), "field 'units' must be a name"),
    (_with(units=""), "field 'units' must be a name"),
]


@pytest.mark.parametrize("doc,match", BAD_DOCS, ids=[m[:40] for _, m in BAD_DOCS])
def test_bad_documents_raise_named_errors(tmp_path, doc, match):
    with pytest.raises(SurfaceFormatError, match=match):
        io.surface_from_dict(doc, where="doc")
    # the same through a file: the message names the file
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(SurfaceFormatError, match=match) as info:
        hf.load_surface(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("text", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_non_finite_numbers_in_json(tmp_path, text):
    d = _good()
    body = json.dumps(d).replace("0.37", text, 1)
    path = tmp_path / "nf.json"
    path.write_text(body)
    with pytest.raises(SurfaceFormatError, match=r"knots\[0\]\[4\]: must be finite"):
        hf.load_surface(path)


def test_huge_integer_in_json(tmp_path):
    d = _good()
    d["knots"][0][4] = 10**400
    path = tmp_path / "big.json"
    path.write_text(json.dumps(d))
    with pytest.raises(SurfaceFormatError, match=r"knots\[0\]\[4\]"):
        hf.load_surface(path)


@pytest.mark.parametrize(
    "content,match",
    [("", "the file is empty"), ("  \n\t", "the file is empty"), ("{\"type\": ", "not valid JSON"),
     ("hello", "not valid JSON \\(Expecting value at line 1, column 1\\)"), (b"\xff\xfe\x00garbage", "not valid JSON")],
)
def test_empty_and_non_json_files(tmp_path, content, match):
    path = tmp_path / "f.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(SurfaceFormatError, match=match):
        hf.load_surface(path)


def test_missing_files_folders_suffixes_and_names(tmp_path):
    with pytest.raises(SurfaceFormatError, match="no such file"):
        hf.load_surface(tmp_path / "absent.json")
    with pytest.raises(SurfaceFormatError, match="no such file"):
        hf.load_surface(tmp_path / "absent.3dm")
    (tmp_path / "dir.json").mkdir()
    with pytest.raises(SurfaceFormatError, match="is a folder"):
        hf.load_surface(tmp_path / "dir.json")
    (tmp_path / "s.txt").write_text("x")
    with pytest.raises(SurfaceFormatError, match="unsupported surface file type '.txt'"):
        hf.load_surface(tmp_path / "s.txt")
    with pytest.raises(SurfaceFormatError, match="unknown surface 'sadle': not a built-in \\(thesis, hypar"):
        hf.load_surface("sadle")
    path = io.save_surface(examples.hypar(), tmp_path / "h.json")
    with pytest.raises(SurfaceFormatError, match="name/index apply to .3dm"):
        hf.load_surface(path, index=0)


def test_built_in_names():
    assert set(hf.EXAMPLES) == {"thesis", "hypar", "vault", "dome"}
    for name in hf.EXAMPLES:
        srf = hf.load_surface(name)
        assert isinstance(srf, hf.NurbsSurface) and srf.name == name and srf.units == "mm"
    srf = examples.thesis()
    assert hf.load_surface(srf) is srf
    with pytest.raises(hf.SurfaceError, match="unknown example surface 'nope'; built-ins are: thesis"):
        examples.example("nope")


# JSON-like garbage: any structure at all, and near-valid documents with fields replaced by garbage
_scalars = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(
    max_size=5)
_json = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4)
                     | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=25)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_json)
def test_garbage_json_only_raises_hexframe_errors(doc):
    try:
        io.surface_from_dict(doc)
    except HexframeError:
        pass


_field_values = {
    "type": st.just("nurbs_surface") | _json,
    "units": st.just("mm") | _json,
    "degree": st.lists(st.integers(-2, 6), min_size=0, max_size=3) | _json,
    "knots": st.lists(st.lists(st.floats(-5, 5) | st.integers(-5, 5), max_size=12), max_size=3) | _json,
    "control_points": st.lists(st.lists(st.lists(st.floats(-1e3, 1e3) | st.integers(), min_size=2, max_size=4),
                                        min_size=1, max_size=5), min_size=1, max_size=5) | _json,
    "weights": st.none() | st.lists(st.lists(st.floats(-2, 5), min_size=1, max_size=5), max_size=5) | _json,
}


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries({}, optional=_field_values))
def test_near_valid_garbage_only_raises_hexframe_errors(doc):
    try:
        srf = io.surface_from_dict(doc)
    except HexframeError as exc:
        assert str(exc)
    else:  # it was valid after all: it must then evaluate
        (u0, u1), (v0, v1) = srf.domain
        assert np.all(np.isfinite(srf.evaluate([u0, u1], [v0, v1])))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_garbage_files_only_raise_hexframe_errors(tmp_path, data):
    for suffix in (".json", ".3dm"):
        path = tmp_path / f"g{suffix}"
        path.write_bytes(data)
        with pytest.raises(HexframeError):
            hf.load_surface(path)


# ---------------------------------------------------------------------- Rhino .3dm
rhino3dm = pytest.importorskip("rhino3dm")


def _rhino_surface(rational=True):
    """A NURBS surface made with rhino3dm alone: order 4 x 3, non-uniform clamped knots (OpenNURBS form:
    no superfluous end knots), homogeneous control points."""
    rng = np.random.default_rng(12)
    nu, nv = 6, 4
    srf = rhino3dm.NurbsSurface.Create(3, rational, 4, 3, nu, nv)
    ku = [0, 0, 0, 0.2, 0.6, 1.5, 1.5, 1.5]  # nu + order - 2 knots
    kv = [10, 10, 12, 15, 15]
    for i, k in enumerate(ku):
        srf.KnotsU[i] = k
    for i, k in enumerate(kv):
        srf.KnotsV[i] = k
    pts = np.zeros((nu, nv, 4))
    for i in range(nu):
        for j in range(nv):
            w = float(rng.uniform(0.5, 2.0)) if rational else 1.0
            x, y, z = 100.0 * i, 80.0 * j, float(rng.uniform(-50, 50))
            srf.Points[i, j] = rhino3dm.Point4d(x * w, y * w, z * w, w)
            pts[i, j] = (x, y, z, w)
    return srf, pts


def _compare_point_at(rs, srf, k=300):
    rng = np.random.default_rng(13)
    (u0, u1), (v0, v1) = srf.domain
    assert (rs.Domain(0).T0, rs.Domain(0).T1, rs.Domain(1).T0, rs.Domain(1).T1) == (u0, u1, v0, v1)
    u = np.concatenate([rng.uniform(u0, u1, k), [u0, u1, u0, u1]])
    v = np.concatenate([rng.uniform(v0, v1, k), [v0, v0, v1, v1]])
    want = np.array([[p.X, p.Y, p.Z] for p in (rs.PointAt(a, b) for a, b in zip(u, v, strict=True))])
    scale = np.abs(srf.control_points).max()
    np.testing.assert_allclose(srf.evaluate(u, v), want, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("srf", [_rational(), examples.thesis(), examples.sphere()],
                         ids=["rational", "thesis", "sphere"])
def test_rhino_point_at_matches(srf):
    _compare_point_at(io.to_rhino(srf), srf)


@pytest.mark.parametrize("srf", [_rational(), examples.thesis(), examples.vault()], ids=["rational", "thesis", "vault"])
def test_3dm_round_trip(tmp_path, srf):
    path = io.write_3dm(srf, tmp_path / "s.3dm")
    assert not (tmp_path / "s.3dm.tmp").exists()
    back = hf.load_surface(path)
    _same(srf, back, atol=1e-12 * np.abs(srf.control_points).max(), inner_knots=True)
    for k in back.knots:  # the restored superfluous end knots repeat their neighbours
        assert k[0] == k[1] and k[-1] == k[-2]
    rng = np.random.default_rng(14)
    (u0, u1), (v0, v1) = srf.domain
    u, v = rng.uniform(u0, u1, 200), rng.uniform(v0, v1, 200)
    np.testing.assert_allclose(back.evaluate(u, v), srf.evaluate(u, v), rtol=0, atol=1e-9)
    assert back.is_rational == srf.is_rational
    assert back.name == (srf.name or "surface")
    assert len(back.knots[0]) == srf.shape[0] + srf.degree[0] + 1  # superfluous end knots restored


def test_3dm_written_by_rhino3dm_itself(tmp_path):
    rs, pts = _rhino_surface(rational=True)
    assert rs.IsValid
    model = rhino3dm.File3dm()
    attrs = rhino3dm.ObjectAttributes()
    attrs.Name = "roof"
    model.Objects.AddPoint(rhino3dm.Point3d(1, 2, 3))  # not a surface: skipped
    model.Objects.AddSurface(rs, attrs)
    path = tmp_path / "rhino.3dm"
    assert model.Write(str(path), 7)
    srf = hf.load_surface(path)
    assert srf.name == "roof" and srf.degree == (3, 2) and srf.shape == (6, 4) and srf.is_rational
    np.testing.assert_array_equal(srf.knots[0], [0, 0, 0, 0, 0.2, 0.6, 1.5, 1.5, 1.5, 1.5])
    np.testing.assert_array_equal(srf.knots[1], [10, 10, 10, 12, 15, 15, 15])
    np.testing.assert_allclose(srf.control_points, pts[..., :3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(srf.weights, pts[..., 3], rtol=0, atol=1e-15)
    _compare_point_at(rs, srf)


def test_3dm_brep_faces_names_and_indices(tmp_path):
    model = rhino3dm.File3dm()
    first, _ = _rhino_surface(rational=False)
    brep = rhino3dm.Brep.CreateFromSurface(first)
    a = rhino3dm.ObjectAttributes()
    a.Name = "face"
    model.Objects.AddBrep(brep, a)
    b = rhino3dm.ObjectAttributes()
    b.Name = "thesis"
    model.Objects.AddSurface(io.to_rhino(examples.thesis()), b)
    sphere = rhino3dm.Brep.CreateFromSphere(rhino3dm.Sphere(rhino3dm.Point3d(1, 2, 3), 500.0))
    c = rhino3dm.ObjectAttributes()
    c.Name = "ball"
    model.Objects.AddBrep(sphere, c)
    model.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Meters
    path = tmp_path / "many.3dm"
    assert model.Write(str(path), 7)

    srf = hf.load_surface(path)  # the first surface: the Brep's face's underlying surface
    assert srf.name == "face" and srf.units == "m"
    _compare_point_at(first, srf)
    by_name = hf.load_surface(path, name="thesis")
    t = examples.thesis()
    _same(by_name, hf.NurbsSurface(t.degree, t.knots, t.control_points, units="m"), atol=1e-12, inner_knots=True)
    assert hf.load_surface(path, index=1).name == "thesis"
    ball = hf.load_surface(path, index=2)
    # Rhino's own NURBS form of a sphere: every point at the radius from the centre
    (u0, u1), (v0, v1) = ball.domain
    uu, vv = np.meshgrid(np.linspace(u0, u1, 40), np.linspace(v0, v1, 40), indexing="ij")
    p = ball.evaluate(uu.ravel(), vv.ravel())
    np.testing.assert_allclose(np.linalg.norm(p - [1, 2, 3], axis=1), 500.0, rtol=1e-9)
    with pytest.raises(SurfaceFormatError, match="no surface named 'nope' \\(names: 'face', 'thesis', 'ball'\\)"):
        hf.load_surface(path, name="nope")
    with pytest.raises(SurfaceFormatError, match="surface index 3 out of range \\(the file has 3\\)"):
        hf.load_surface(path, index=3)
    with pytest.raises(SurfaceFormatError, match="out of range"):
        hf.load_surface(path, index=-1)


def test_3dm_without_surface_and_unreadable(tmp_path):
    model = rhino3dm.File3dm()
    model.Objects.AddPoint(rhino3dm.Point3d(0, 0, 0))
    model.Objects.AddLine(rhino3dm.Point3d(0, 0, 0), rhino3dm.Point3d(1, 0, 0))
    path = tmp_path / "nosurface.3dm"
    assert model.Write(str(path), 7)
    with pytest.raises(SurfaceFormatError, match="nosurface.3dm: contains no surface"):
        hf.load_surface(path)
    junk = tmp_path / "junk.3dm"
    junk.write_text("not a rhino file")
    with pytest.raises(SurfaceFormatError, match="junk.3dm: not a readable Rhino .3dm file"):
        hf.load_surface(junk)
    empty = tmp_path / "empty.3dm"
    empty.write_bytes(b"")
    with pytest.raises(SurfaceFormatError):
        hf.load_surface(empty)


@pytest.mark.parametrize("units", ["mm", "m", "in", "km"])
def test_3dm_units_round_trip(tmp_path, units):
    srf = hf.NurbsSurface((1, 1), ([0, 0, 1, 1], [0, 0, 1, 1]), [[[0, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 1]]],
                          units=units)
    assert hf.load_surface(io.write_3dm(srf, tmp_path / "u.3dm")).units == units


def test_3dm_unknown_units_refused(tmp_path):
    srf = hf.NurbsSurface((1, 1), ([0, 0, 1, 1], [0, 0, 1, 1]), [[[0, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 1]]],
                          units="cubits")
    with pytest.raises(SurfaceFormatError, match="units: 'cubits' has no Rhino unit system"):
        io.write_3dm(srf, tmp_path / "c.3dm")
    assert not list(tmp_path.iterdir())


def test_examples_in_formats_doc_load():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    blocks = [json.loads(b) for b in re.findall(r"```json\n(.*?)```", text, flags=re.S)]
    assert len(blocks) == 2
    srf = io.surface_from_dict(blocks[0])
    _same(srf, examples.hypar())
    frame = hf.Frame.from_dict(blocks[1])
    want = hf.tessellate(examples.plane((173.20508075688772, 200.0)), cells=(1, 1))
    np.testing.assert_array_equal(frame.nodes, want.nodes)
    np.testing.assert_array_equal(frame.cells, want.cells)
    assert frame.params == want.params
