"""Tessellation: the seed's grid against a loop transcription of Appendix II, and the honeycomb layout's
topology (faces found independently by walking the planar graph in (u, v)), boundary, density and errors."""

import numpy as np
import pytest

import hexframe as hf
from hexframe import metrics
from hexframe.errors import SettingsError
from hexframe.surface import examples
from hexframe.tessellate import cell_flattening


# ---------------------------------------------------------------------- oracles
def seed_grid(num):
    """Appendix II's display() loops, literally: springs created per (p, q) in the order spring1, spring2,
    spring3, each kept when its draw condition holds; nodes are the grid nodes that a drawn spring uses, with
    randSurface()'s node (u, v)."""
    springs = []
    for p in range(0, num - 1):
        for q in range((p % 2) * 2 + 1, num - 1, 4):
            if p > 0 and q > 0:
                s1 = ((p, q), (p - 1, q - 1))
                s2 = ((p, q), (p, q + 1))
                s3 = ((p, q), (p + 1, q - 1))
                if p > 1:
                    springs.append(s1)
                if p > 1 and q < num - 3 and p < num - 2:
                    springs.append(s2)
                if p < num - 2:
                    springs.append(s3)
    used = sorted({n for s in springs for n in s})
    index = {n: k for k, n in enumerate(used)}
    struts = [tuple(sorted((index[a], index[b]))) for a, b in springs]
    uv = [(0.25 + (0.75 - 0.25) * ((p + 0.5) / float(num - 1)), 0.25 + (0.75 - 0.25) * (q / float(num - 1)))
          for p, q in used]
    return np.array(used), np.array(struts), np.array(uv)


def planar_faces(uv, struts):
    """Bounded faces of the straight-line graph drawn in the (u, v) plane, each as its node cycle in
    counter-clockwise order (walking half-edges: at each node turn to the next neighbour clockwise)."""
    n = uv.shape[0]
    nbrs = [[] for _ in range(n)]
    for a, b in struts:
        nbrs[a].append(b)
        nbrs[b].append(a)
    for a in range(n):
        nbrs[a].sort(key=lambda b: np.arctan2(uv[b, 1] - uv[a, 1], uv[b, 0] - uv[a, 0]))
    seen, faces = set(), []
    for a, b in [(a, b) for a, b in struts] + [(b, a) for a, b in struts]:
        if (a, b) in seen:
            continue
        face = []
        x, y = a, b
        while (x, y) not in seen:
            seen.add((x, y))
            face.append(x)
            around = nbrs[y]
            k = around.index(x)
            x, y = y, around[(k - 1) % len(around)]
        pts = uv[face]
        area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
        if area > 0:
            faces.append(face)
    return faces


def _cycle_key(cycle):
    """A canonical form of a directed cycle (rotation-invariant, direction-sensitive)."""
    cycle = list(cycle)
    k = cycle.index(min(cycle))
    return tuple(cycle[k:] + cycle[:k])


def _signed_area_about_normal(frame, srf):
    cuv = frame.uv[frame.cells].mean(axis=1)
    normal = srf.normal(cuv[:, 0], cuv[:, 1])
    p = frame.nodes[frame.cells]
    p = p - p.mean(axis=1, keepdims=True)
    cross = np.cross(p, np.roll(p, -1, axis=1)).sum(axis=1)
    return 0.5 * np.einsum("ij,ij->i", cross, normal)


def check_topology(frame, srf):
    """Invariants every layout keeps: unique struts a < b, cells complete, CCW about the normal, and the listed
    cells are exactly the hexagonal bounded faces of the planar graph in (u, v)."""
    s = frame.struts
    assert np.all(s[:, 0] < s[:, 1])
    assert np.unique(s, axis=0).shape[0] == s.shape[0]
    have = {tuple(e) for e in s.tolist()}
    for cell in frame.cells.tolist():
        assert len(set(cell)) == 6
        for a, b in zip(cell, cell[1:] + cell[:1], strict=True):
            assert (min(a, b), max(a, b)) in have
    assert np.all(_signed_area_about_normal(frame, srf) > 0)
    faces = planar_faces(frame.uv, s.tolist())
    hexagons = {_cycle_key(f) for f in faces if len(f) == 6}
    assert {_cycle_key(c) for c in frame.cells.tolist()} == hexagons
    np.testing.assert_array_equal(frame.nodes, srf.evaluate(frame.uv[:, 0], frame.uv[:, 1]))
    return faces


# ---------------------------------------------------------------------- the seed's grid
@pytest.mark.parametrize("num", [8, 9, 10, 13, 24, 50])
def test_thesis_layout_reproduces_appendix_ii(num):
    srf = examples.thesis()
    frame = hf.tessellate(srf, layout="thesis", num=num)
    grid, struts, uv = seed_grid(num)
    assert frame.layout == "thesis" and frame.params == {"num": num}
    np.testing.assert_array_equal(frame.grid, grid)
    np.testing.assert_array_equal(frame.struts, struts)  # same struts, same order
    np.testing.assert_allclose(frame.uv, uv, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(frame.boundary, frame.degree() < 3)
    check_topology(frame, srf)


def test_thesis_num_50_counts_and_figures():
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, layout="thesis", num=50)
    # the seed reports 1150 nodes and 1587 springs; its draw conditions, read literally, give these
    assert (frame.n_nodes, frame.n_struts, frame.n_cells) == (1152, 1657, 506)
    assert frame.n_cells == frame.n_struts - frame.n_nodes + 1  # Euler: every bounded face is a listed hexagon
    lengths = metrics.strut_lengths(frame)
    assert abs(metrics.variations(lengths, 0.1) - 427) <= 3  # the seed: 437
    ang = metrics.node_angles(frame.nodes, frame.struts)
    assert np.nanmin(ang) == pytest.approx(42.85, abs=0.05)
    assert np.nanmax(ang) == pytest.approx(161.58, abs=0.05)
    assert np.all(np.isfinite(ang[frame.degree() == 3]))


def test_thesis_layout_maps_other_domains_affinely():
    t = examples.thesis()
    shifted = hf.NurbsSurface(t.degree, (t.knots[0] * 4 - 1, t.knots[1] * 2 + 3), t.control_points)
    a = hf.tessellate(t, layout="thesis", num=16)
    b = hf.tessellate(shifted, layout="thesis", num=16)
    np.testing.assert_allclose(b.uv, np.column_stack([a.uv[:, 0] * 4 - 1, a.uv[:, 1] * 2 + 3]), atol=1e-12)
    np.testing.assert_allclose(b.nodes, a.nodes, atol=1e-9)


# ---------------------------------------------------------------------- the honeycomb layout
SURFACES = {name: hf.load_surface(name) for name in ("thesis", "hypar", "vault", "dome")}
SURFACES["cylinder"] = examples.cylinder(1000.0, 150.0, 3000.0)
SURFACES["unclamped-rational"] = hf.NurbsSurface(
    (2, 3), ([-1.0, -0.2, 0.0, 0.3, 1.1, 1.5, 2.7, 3.0], [0, 0.5, 0.9, 1.0, 2.0, 2.2, 4.0, 4.5, 5.0, 6.5]),
    np.stack(list(np.meshgrid(np.linspace(0, 4000, 5), np.linspace(0, 3000, 6), indexing="ij"))
             + [np.random.default_rng(1).uniform(-300, 300, (5, 6))], axis=2),
    np.random.default_rng(2).uniform(0.5, 2.0, (5, 6)))


def _on_edge(frame, region):
    (u0, u1), (v0, v1) = region
    u, v = frame.uv[:, 0], frame.uv[:, 1]
    return (u == u0) | (u == u1) | (v == v0) | (v == v1)


@pytest.mark.parametrize("name", list(SURFACES))
@pytest.mark.parametrize("cells,orientation", [((1, 1), "v"), ((2, 3), "v"), ((5, 4), "u"), ((7, 9), "v"),
                                               ((6, 6), "u")])
def test_hex_topology_boundary_and_degrees(name, cells, orientation):
    srf = SURFACES[name]
    frame = hf.tessellate(srf, cells=cells, orientation=orientation)
    assert frame.layout == "hex" and frame.grid is None
    assert frame.params["cells"] == list(cells) and frame.params["orientation"] == orientation
    check_topology(frame, srf)
    deg = frame.degree()
    np.testing.assert_array_equal(frame.boundary, deg < 3)
    assert np.all(deg[~frame.boundary] == 3)
    assert np.all(deg >= 1) and np.all(deg <= 3)
    # boundary nodes have 2 struts, except that with an even number of cell rows across the straight direction
    # the two far corners are outward nodes with a single (zig-zag) strut, in no cell
    rows = cells[1] if orientation == "v" else cells[0]
    spikes = np.flatnonzero(deg == 1)
    assert spikes.size == (2 if rows % 2 == 0 else 0)
    (u0, u1), (v0, v1) = srf.domain
    for k in spikes:
        assert frame.uv[k, 0] in (u0, u1) and frame.uv[k, 1] in (v0, v1)
        assert k not in frame.cells
    # boundary nodes lie exactly on the domain's edges, and every edge carries nodes
    assert np.all(_on_edge(frame, srf.domain)[frame.boundary])
    (u0, u1), (v0, v1) = srf.domain
    for axis, value in ((0, u0), (0, u1), (1, v0), (1, v1)):
        assert np.count_nonzero(frame.uv[:, axis] == value) >= 1
    # straight struts run along the chosen direction: constant u for "v", constant v for "u"
    d = np.abs(np.diff(frame.uv[frame.struts], axis=1))[:, 0]
    straight = d[:, 0 if orientation == "v" else 1] == 0
    assert straight.sum() > 0 and np.all(d[~straight] > 0)


@pytest.mark.parametrize("nu,nv", [(1, 1), (3, 2), (4, 5), (10, 7)])
def test_hex_cell_counts(nu, nv):
    frame = hf.tessellate(SURFACES["hypar"], cells=(nu, nv))
    # rows of cells across v alternate nu and nu - 1 cells (the brick-wall offset)
    assert frame.n_cells == nu * ((nv + 1) // 2) + (nu - 1) * (nv // 2)
    faces = planar_faces(frame.uv, frame.struts.tolist())
    assert all(len(f) == 6 for f in faces)  # every bounded face is a cell


@pytest.mark.parametrize("stretch", [1.0, 0.5, 2.0])
@pytest.mark.parametrize("orientation", ["v", "u"])
def test_cell_flattening_on_a_plane(stretch, orientation):
    """A plane sized to the lattice's extents gives regular hexagons (1); stretching the plane along the straight
    struts by a factor stretches the cells by it."""
    nu, nv = 4, 6
    across, along = np.sqrt(3.0) * nu, 1.5 * nv + 0.5  # lattice extents in strut lengths (module docstring)
    size = (across * 100.0, along * 100.0 * stretch)
    cells = (nu, nv)
    if orientation == "u":
        size, cells = size[::-1], cells[::-1]
    frame = hf.tessellate(examples.plane(size), cells=cells, orientation=orientation)
    assert cell_flattening(frame) == pytest.approx(stretch, rel=1e-9)
    moved = frame.with_nodes(frame.nodes, frame.uv + np.array([1e-9, 1e-9]) * np.arange(frame.n_nodes)[:, None])
    assert np.isnan(cell_flattening(moved))  # no strut keeps its u any more: not a frame as drawn


def test_cell_flattening_of_other_layouts_is_nan():
    assert np.isnan(cell_flattening(hf.tessellate(SURFACES["hypar"], layout="thesis", num=8)))


@pytest.mark.parametrize("name", list(SURFACES))
@pytest.mark.parametrize("fraction", [0.04, 0.1])
def test_strut_length_density(name, fraction):
    srf = SURFACES[name]
    size = np.linalg.norm(np.ptp(srf.evaluate(*np.meshgrid(*[np.linspace(*d, 9) for d in srf.domain]))
                                 .reshape(-1, 3), axis=0))
    target = fraction * size
    frame = hf.tessellate(srf, strut_length=target)
    mean = metrics.strut_lengths(frame).mean()
    assert abs(mean / target - 1) < 0.10, (mean, target)
    assert frame.params["strut_length"] == target
    check_topology(frame, srf)


def test_region_sub_rectangle():
    srf = SURFACES["thesis"]
    region = ((0.3, 0.6), (0.4, 0.75))
    frame = hf.tessellate(srf, cells=(6, 5), region=region)
    assert frame.params["region"] == [[0.3, 0.6], [0.4, 0.75]]
    (u0, u1), (v0, v1) = region
    assert frame.uv[:, 0].min() == u0 and frame.uv[:, 0].max() == u1
    assert frame.uv[:, 1].min() == v0 and frame.uv[:, 1].max() == v1
    assert np.all(_on_edge(frame, region)[frame.boundary])
    check_topology(frame, srf)
    by_length = hf.tessellate(srf, strut_length=40.0, region=region)
    assert by_length.uv[:, 0].min() == u0 and by_length.uv[:, 1].max() == v1


def test_determinism():
    srf = SURFACES["unclamped-rational"]
    for kwargs in ({"cells": (8, 5)}, {"strut_length": 300.0, "orientation": "u"}):
        a, b = hf.tessellate(srf, **kwargs), hf.tessellate(srf, **kwargs)
        for name in ("nodes", "uv", "struts", "cells", "boundary"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    a = hf.tessellate(examples.thesis(), layout="thesis", num=30)
    b = hf.tessellate(examples.thesis(), layout="thesis", num=30)
    assert a.nodes.tobytes() == b.nodes.tobytes() and a.struts.tobytes() == b.struts.tobytes()


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"layout": "voronoi", "cells": (2, 2)}, "layout: unknown layout 'voronoi'"),
        ({}, "density: give exactly one of cells"),
        ({"cells": (2, 2), "strut_length": 10.0}, "density: give exactly one of cells"),
        ({"cells": (0, 2)}, "cells\\[u\\]: expected a positive whole number, got 0"),
        ({"cells": (2, 2.5)}, "cells\\[v\\]: expected a positive whole number, got 2.5"),
        ({"cells": (2, "x")}, "cells\\[v\\]"),
        ({"cells": 5}, "cells: expected two counts"),
        ({"cells": (1, 2, 3)}, "cells: expected two counts"),
        ({"strut_length": -1.0}, "strut_length: expected a positive number"),
        ({"strut_length": float("nan")}, "strut_length: expected a positive number"),
        ({"strut_length": "long"}, "strut_length: expected a positive number"),
        ({"cells": (2, 2), "orientation": "w"}, "orientation: expected 'u' or 'v'"),
        ({"cells": (2, 2), "num": 10}, "num: only the 'thesis' layout"),
        ({"cells": (2, 2), "region": ((0.2, 0.5), (0.3, 0.6))}, "region: .* must be a non-empty rectangle inside"),
        ({"cells": (2, 2), "region": ((0.5, 0.4), (0.3, 0.6))}, "region: .* must be a non-empty rectangle"),
        ({"cells": (2, 2), "region": "all"}, "region: expected \\(\\(u0, u1\\), \\(v0, v1\\)\\)"),
        ({"cells": (100_000, 100_000)}, "density: .* nodes requested, more than"),
        ({"strut_length": 1e-4}, "strut_length: .* needs about .* nodes, more than"),
        ({"layout": "thesis", "num": 5}, "num: the thesis layout needs num >= 8"),
        ({"layout": "thesis", "num": 10**5}, "num: 100000 gives"),
        ({"layout": "thesis", "num": 7.5}, "num: expected a positive whole number"),
        ({"layout": "thesis", "cells": (3, 3)}, "layout 'thesis': density is set by num alone"),
    ],
)
def test_settings_errors(kwargs, match):
    with pytest.raises(SettingsError, match=match):
        hf.tessellate(SURFACES["thesis"], **kwargs)


def test_not_a_surface():
    with pytest.raises(SettingsError, match="surface: expected a NurbsSurface .* got str"):
        hf.tessellate("thesis", cells=(2, 2))
