"""Frame: immutability, validation (FrameError naming the field and index), lossless JSON round trips."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexframe as hf
from hexframe.errors import FrameError
from hexframe.frame import FRAME_FORMAT, Frame
from hexframe.surface import examples


def _one_hexagon():
    """A regular hexagon of side 1 (6 nodes, 6 struts, 1 cell, counter-clockwise about +z)."""
    t = np.radians(60.0 * np.arange(6))
    nodes = np.column_stack([np.cos(t), np.sin(t), np.zeros(6)])
    uv = nodes[:, :2] * 0.1 + 0.5
    struts = np.sort(np.column_stack([np.arange(6), (np.arange(6) + 1) % 6]), axis=1)
    return dict(nodes=nodes, uv=uv, struts=struts, cells=np.arange(6)[None], boundary=np.ones(6, bool))


def test_arrays_are_read_only_copies():
    args = _one_hexagon()
    frame = Frame(**args, layout="hex", params={"cells": [1, 1]})
    for name in ("nodes", "uv", "struts", "cells", "boundary"):
        arr = getattr(frame, name)
        assert not arr.flags.writeable
        assert not np.shares_memory(arr, args[name])
        with pytest.raises(ValueError):
            arr[0] = 0
    args["nodes"][0, 0] = 99.0
    args["struts"][0, 0] = 3
    assert frame.nodes[0, 0] == 1.0 and frame.struts[0, 0] == 0
    with pytest.raises(AttributeError):
        frame.nodes = np.zeros((6, 3))
    params = {"cells": [1, 1]}
    f2 = Frame(**_one_hexagon(), params=params)
    params["cells"] = [5, 5]
    assert f2.params == {"cells": [1, 1]} or f2.params["cells"] is not params["cells"]
    assert (frame.n_nodes, frame.n_struts, frame.n_cells) == (6, 6, 1)
    np.testing.assert_array_equal(frame.degree(), np.full(6, 2))
    assert frame.nodes.dtype == np.float64 and frame.struts.dtype == np.int64 and frame.boundary.dtype == bool


def test_with_nodes_keeps_topology_and_original():
    frame = hf.tessellate(examples.thesis(), layout="thesis", num=12)
    moved = frame.nodes + 1.0
    new = frame.with_nodes(moved, frame.uv)
    assert new is not frame
    np.testing.assert_array_equal(new.nodes, moved)
    for name in ("struts", "cells", "boundary", "grid"):
        np.testing.assert_array_equal(getattr(new, name), getattr(frame, name))
    assert new.layout == frame.layout and new.params == frame.params
    assert not np.array_equal(frame.nodes, new.nodes)
    with pytest.raises(FrameError, match="nodes: expected shape"):
        frame.with_nodes(moved[:, :2], frame.uv)


def _tricky_floats(n, rng):
    x = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-300, 300, (n, 3))
    x[0] = [0.1 + 0.2, 1 / 3, -0.0]
    x[1] = [np.nextafter(1.0, 2.0), 5e-324, 1.7976931348623157e308]
    return x


@pytest.mark.parametrize("grid", [False, True])
def test_json_round_trip_is_bit_exact(tmp_path, grid):
    rng = np.random.default_rng(0)
    base = hf.tessellate(examples.thesis(), layout="thesis", num=10)
    n = base.n_nodes
    frame = Frame(_tricky_floats(n, rng), rng.uniform(0.25, 0.75, (n, 2)), base.struts, base.cells, base.boundary,
                  layout="thesis" if grid else "hex", params={"num": 10, "note": "é ∑", "nested": {"a": [1.5, None]}},
                  grid=base.grid if grid else None)
    path = hf.save_frame(frame, tmp_path / "f.json", extra={"report": {"converged": True}})
    assert not (tmp_path / "f.json.tmp").exists()
    back, doc = hf.load_frame(path)
    for name in ("nodes", "uv", "struts", "cells", "boundary"):
        a, b = getattr(frame, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()  # bit for bit (including -0.0)
    assert (back.grid is None) == (not grid)
    if grid:
        np.testing.assert_array_equal(back.grid, frame.grid)
    assert back.layout == frame.layout and back.params == frame.params
    assert doc["format"] == FRAME_FORMAT and doc["report"] == {"converged": True}
    # to_dict / from_dict directly, and through a JSON string
    again = Frame.from_dict(json.loads(json.dumps(frame.to_dict())))
    assert again.nodes.tobytes() == frame.nodes.tobytes()


def test_empty_frame_round_trip(tmp_path):
    frame = Frame(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 2), int), np.zeros((0, 6), int), np.zeros(0, bool))
    back, _ = hf.load_frame(hf.save_frame(frame, tmp_path / "e.json"))
    assert back.n_nodes == 0 and back.struts.shape == (0, 2) and back.cells.shape == (0, 6)


def _bad(**changes):
    args = _one_hexagon()
    args.update(changes)
    return args


@pytest.mark.parametrize(
    "args,match",
    [
        (_bad(nodes=np.zeros((6, 2))), r"nodes: expected shape \(n, 3\), got \(6, 2\)"),
        (_bad(nodes=np.zeros(18)), r"nodes: expected shape \(n, 3\)"),
        (_bad(uv=np.zeros((5, 2))), r"uv: expected shape \(6, 2\), got \(5, 2\)"),
        (_bad(boundary=np.ones(7, bool)), r"boundary: expected shape \(6,\)"),
        (_bad(grid=np.zeros((6, 3), int)), r"grid: expected shape \(k, 2\), got \(6, 3\)"),
        (_bad(grid=np.zeros((5, 2), int)), r"grid: expected shape \(6, 2\), got \(5, 2\)"),
        (_bad(nodes=np.where(np.arange(6)[:, None] == 4, np.nan, _one_hexagon()["nodes"])),
         r"nodes\[4\]: contains NaN or infinity"),
        (_bad(uv=np.full((6, 2), np.inf)), r"uv\[0\]: contains NaN or infinity"),
        (_bad(struts=np.array([[0, 1], [1, 6]])), r"struts\[1\]: node index out of range 0\.\.5"),
        (_bad(struts=np.array([[0, 1], [-1, 2]])), r"struts\[1\]: node index out of range"),
        (_bad(struts=np.array([[0, 1], [2, 2]])), r"struts\[1\]: expected node a < node b, got \[2, 2\]"),
        (_bad(struts=np.array([[0, 1], [3, 2]])), r"struts\[1\]: expected node a < node b, got \[3, 2\]"),
        (_bad(cells=np.array([[0, 1, 2, 3, 4, 9]])), r"cells\[0\]: node index out of range"),
        (_bad(cells=np.arange(5)), r"cells: expected shape \(k, 6\), got \(5,\)"),
        (_bad(struts=np.arange(3)), r"struts: expected shape \(k, 2\), got \(3,\)"),
        (_bad(struts=np.arange(6).reshape(2, 3)), r"struts: expected shape \(k, 2\), got \(2, 3\)"),
        (_bad(struts=[[0.5, 1.0]]), r"struts\[0\]: node indices must be whole numbers, got \[0.5, 1.0\]"),
        (_bad(struts=[["0", "1"]]), "struts: expected integer node indices, got values such as '0'"),
        (_bad(struts=[[False, True]]), "struts: expected integer node indices"),
        (_bad(boundary=[2, 0, 0, 0, 0, 0]), "boundary: expected booleans or 0/1, got values such as 2"),
        (_bad(nodes=[["a", "b", "c"]] * 6), "nodes: expected numbers, got values such as 'a'"),
        (_bad(uv=[[True, False]] * 6), "uv: expected numbers"),
        (_bad(params=[("a",)]), "params"),
        (_bad(params=5), "params"),
    ],
)
def test_validation_errors(args, match):
    with pytest.raises(FrameError, match=match):
        Frame(**args)


@pytest.mark.parametrize(
    "doc,match",
    [
        ([1, 2], "f: expected a JSON object"),
        ({"format": "other/1"}, "f: 'format' must be 'hexframe.frame/1', got 'other/1'"),
        ({"format": FRAME_FORMAT, "nodes": []}, "f: missing field\\(s\\) uv, struts, cells, boundary"),
        ({**Frame(**_one_hexagon()).to_dict(), "nodes": [[0, 0, 0]] * 5 + [[1, 2]]}, "f: nodes: malformed array"),
        ({**Frame(**_one_hexagon()).to_dict(), "nodes": 7}, "f: nodes: expected shape \\(n, 3\\), got \\(\\)"),
        ({**Frame(**_one_hexagon()).to_dict(), "layout": 3}, "f: 'layout' must be a string"),
        ({**Frame(**_one_hexagon()).to_dict(), "struts": [[0, 9]]}, "f: struts\\[0\\]: node index out of range"),
        ({**Frame(**_one_hexagon()).to_dict(), "cells": [[0, 1, 2]]}, "f: cells: expected shape \\(k, 6\\)"),
        ({**Frame(**_one_hexagon()).to_dict(), "params": [1, 2]}, "f: .*params"),
    ],
)
def test_from_dict_errors(doc, match):
    with pytest.raises(FrameError, match=match):
        Frame.from_dict(doc, where="f")


def test_load_frame_file_errors(tmp_path):
    with pytest.raises(FrameError, match="absent.json: no such file"):
        hf.load_frame(tmp_path / "absent.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{nodes")
    with pytest.raises(FrameError, match="bad.json: not valid JSON"):
        hf.load_frame(bad)
    bad.write_text("")
    with pytest.raises(FrameError, match="not valid JSON"):
        hf.load_frame(bad)
    (tmp_path / "d.json").mkdir()
    with pytest.raises(FrameError, match="cannot read"):
        hf.load_frame(tmp_path / "d.json")


def test_save_frame_refuses_clashing_or_unserialisable_extra(tmp_path):
    frame = Frame(**_one_hexagon())
    with pytest.raises(FrameError, match="extra: field\\(s\\) 'nodes' would overwrite the frame"):
        hf.save_frame(frame, tmp_path / "x.json", extra={"nodes": [], "ok": 1})
    with pytest.raises(FrameError, match="not JSON-serialisable"):
        hf.save_frame(frame, tmp_path / "x.json", extra={"obj": object()})
    assert not list(tmp_path.iterdir())  # nothing half-written


_json = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
                     lambda inner: st.lists(inner, max_size=4)
                     | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                     max_leaves=20)
_fields = {k: _json for k in ("nodes", "uv", "struts", "cells", "boundary", "grid", "params", "layout")}


@settings(max_examples=150, deadline=None)
@given(st.fixed_dictionaries({"format": st.just(FRAME_FORMAT)}, optional=_fields) | _json)
def test_garbage_frame_documents_only_raise_frame_errors(doc):
    try:
        Frame.from_dict(doc)
    except FrameError as exc:
        assert str(exc)
