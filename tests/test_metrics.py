"""Metrics: every vectorised kernel against a slow, obvious loop; exact variation counts against dynamic
programming and brute force over all partitions; known answers on a regular honeycomb and hand-built cells."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexframe as hf
from hexframe import metrics
from hexframe.errors import SettingsError
from hexframe.frame import Frame
from hexframe.surface import examples


# ---------------------------------------------------------------------- fixtures
def regular_honeycomb(nx=6, ny=5, side=100.0):
    """The hex layout on a plane whose aspect matches the lattice: an exact similarity, so every strut has
    length ``side`` and every interior angle is 120 degrees."""
    srf = examples.plane((nx * math.sqrt(3.0) * side, (1.5 * ny + 0.5) * side))
    return hf.tessellate(srf, cells=(nx, ny)), srf


def _frame_from(nodes, cells, normal=(0, 0, 1.0)):
    struts = set()
    for c in cells:
        for a, b in zip(c, list(c[1:]) + [c[0]], strict=True):
            struts.add((min(a, b), max(a, b)))
    n = len(nodes)
    return Frame(np.asarray(nodes, float), np.zeros((n, 2)), np.array(sorted(struts)), np.asarray(cells),
                 np.zeros(n, bool))


def _hexagon(r=1.0, z=None, center=(0.0, 0.0)):
    t = np.radians(60.0 * np.arange(6))
    zz = np.zeros(6) if z is None else np.asarray(z, float)
    return np.column_stack([center[0] + r * np.cos(t), center[1] + r * np.sin(t), zz])


# ---------------------------------------------------------------------- lengths
def test_lengths_against_loop():
    frame = hf.tessellate(examples.thesis(), layout="thesis", num=20)
    got = metrics.strut_lengths(frame)
    want = [math.dist(frame.nodes[a], frame.nodes[b]) for a, b in frame.struts]
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(metrics.lengths(frame.nodes, frame.struts), got)


# ---------------------------------------------------------------------- variations
def dp_min_groups(values, tol):
    """Minimum number of groups with max - min <= tol by dynamic programming over the sorted values (an optimal
    cover can always use groups contiguous in sorted order)."""
    s = sorted(values)
    best = [0] + [math.inf] * len(s)
    for i in range(1, len(s) + 1):
        for j in range(i):
            if s[i - 1] - s[j] <= tol:
                best[i] = min(best[i], best[j] + 1)
    return best[-1]


def _partitions(items):
    if not items:
        yield []
        return
    first, rest = items[0], items[1:]
    for part in _partitions(rest):
        for k in range(len(part)):
            yield part[:k] + [[first] + part[k]] + part[k + 1:]
        yield [[first]] + part


def brute_min_groups(values, tol):
    """Over every set partition (no sorting assumption at all)."""
    return min(len(p) for p in _partitions(list(values)) if all(max(g) - min(g) <= tol for g in p))


def test_variations_against_brute_force_on_small_sets():
    rng = np.random.default_rng(0)
    for _ in range(150):
        n = int(rng.integers(1, 8))
        values = rng.uniform(0, 1.0, n).tolist()
        tol = float(rng.uniform(0.02, 0.5))
        want = brute_min_groups(values, tol)
        assert metrics.variations(values, tol) == want == dp_min_groups(values, tol)


def test_variations_against_dp_on_larger_sets():
    rng = np.random.default_rng(1)
    for n in (10, 50, 300, 1000):
        values = rng.normal(1000.0, 5.0, n)
        for tol in (0.01, 0.1, 1.0):
            assert metrics.variations(values, tol) == dp_min_groups(values.tolist(), tol)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=0, max_size=25), st.integers(1, 8))
def test_variations_exact_ties(ints, tol_steps):
    """Values on a grid of 0.5 with a tolerance that is a multiple of 0.5: ties are exact in binary floats."""
    values = [0.5 * k for k in ints]
    tol = 0.5 * tol_steps
    assert metrics.variations(values, tol) == dp_min_groups(values, tol)


def test_variation_groups_are_valid_and_greedy():
    rng = np.random.default_rng(2)
    values = rng.uniform(0, 10, 400)
    tol = 0.3
    starts = metrics.variation_groups(values, tol)
    s = np.sort(values)
    ends = np.append(starts[1:], s.size)
    assert starts[0] == 0 and np.all(np.diff(starts) > 0)
    for a, b in zip(starts, ends, strict=True):
        assert s[b - 1] - s[a] <= tol  # each group spans at most tol
        if b < s.size:
            assert s[b] - s[a] > tol  # and the next value could not join it
    assert metrics.variations(values, tol) == starts.size
    assert metrics.variations([], 0.1) == 0
    assert metrics.variations([5.0] * 10, 0.1) == 1


def test_distinct_lengths_against_loop():
    rng = np.random.default_rng(3)
    values = rng.uniform(40, 60, 500)
    for tol in (0.1, 0.5, 2.0):
        assert metrics.distinct_lengths(values, tol) == len({round(v / tol) for v in values})
        # each rounding bin spans at most tol, so the bins are a cover: never fewer than the minimum
        assert metrics.distinct_lengths(values, tol) >= metrics.variations(values, tol)


@pytest.mark.parametrize("tol", [0.0, -0.1, float("nan"), float("inf"), "x", None])
def test_bad_tolerance(tol):
    with pytest.raises(SettingsError, match="tol: expected a positive number"):
        metrics.variations([1.0, 2.0], tol)
    with pytest.raises(SettingsError):
        metrics.distinct_lengths([1.0], tol)


def test_length_stats_and_histogram():
    rng = np.random.default_rng(4)
    v = rng.uniform(10, 20, 321)
    st_ = metrics.length_stats(v, 0.5)
    assert st_ == {"count": 321, "mean": float(v.mean()), "std": float(v.std()), "min": float(v.min()),
                   "max": float(v.max()), "range": float(v.max() - v.min()),
                   "variations": dp_min_groups(v.tolist(), 0.5), "distinct": len({round(x / 0.5) for x in v})}
    assert metrics.length_stats([])["count"] == 0 and metrics.length_stats([])["variations"] == 0
    counts, edges = metrics.histogram(v, bins=7)
    assert counts.sum() == 321 and edges.size == 8 and edges[0] == v.min() and edges[-1] == v.max()


# ---------------------------------------------------------------------- deviation and displacement
def test_deviation_and_displacement():
    srf = examples.dome()
    frame = hf.tessellate(srf, cells=(6, 6))
    np.testing.assert_allclose(metrics.deviation(frame.nodes, srf), 0.0, atol=1e-6)
    d = np.linspace(-50, 50, frame.n_nodes)
    moved = frame.nodes + d[:, None] * srf.normal(frame.uv[:, 0], frame.uv[:, 1])
    np.testing.assert_allclose(metrics.deviation(moved, srf), np.abs(d), atol=1e-6)
    disp = metrics.displacement(moved, frame.nodes)
    delta = moved - frame.nodes
    assert disp["mean_abs_xyz"] == pytest.approx(sum(abs(x) for row in delta for x in row) / delta.size)
    assert disp["mean"] == pytest.approx(np.mean([math.hypot(*row) for row in delta]))
    assert disp["max"] == pytest.approx(50.0)
    assert metrics.displacement(np.zeros((0, 3)), np.zeros((0, 3))) == {"mean_abs_xyz": 0.0, "mean": 0.0, "max": 0.0}


# ---------------------------------------------------------------------- node struts and angles
def slow_node_struts(n, struts, max_degree=3):
    out = np.full((n, max_degree), -1, dtype=np.int64)
    for node in range(n):
        ids = [k for k, (a, b) in enumerate(struts) if node in (a, b)]
        for r, k in enumerate(ids[:max_degree]):
            out[node, r] = k
    return out


def slow_node_angles(nodes, struts):
    n = len(nodes)
    inc = slow_node_struts(n, struts, 10)
    out = np.full((n, 3), np.nan)
    for node in range(n):
        ids = [k for k in inc[node] if k >= 0]
        if len(ids) != 3:
            continue
        dirs = []
        for k in ids:
            a, b = struts[k]
            other = b if a == node else a
            d = nodes[other] - nodes[node]
            dirs.append(d / np.linalg.norm(d))
        for col, (i, j) in enumerate(((0, 1), (1, 2), (0, 2))):
            out[node, col] = math.degrees(math.acos(max(-1.0, min(1.0, float(dirs[i] @ dirs[j])))))
    return out


@pytest.mark.parametrize("layout", ["thesis", "hex"])
def test_node_struts_and_angles_against_loops(layout):
    srf = examples.thesis()
    frame = (hf.tessellate(srf, layout="thesis", num=16) if layout == "thesis"
             else hf.tessellate(srf, cells=(5, 4)))
    np.testing.assert_array_equal(metrics.node_struts(frame.n_nodes, frame.struts),
                                  slow_node_struts(frame.n_nodes, frame.struts.tolist()))
    np.testing.assert_array_equal(metrics.node_struts(frame.n_nodes, frame.struts, 2),
                                  slow_node_struts(frame.n_nodes, frame.struts.tolist(), 2))
    got = metrics.node_angles(frame.nodes, frame.struts)
    want = slow_node_angles(frame.nodes, frame.struts.tolist())
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], atol=1e-9)


def test_node_struts_with_shuffled_struts_and_high_degree():
    rng = np.random.default_rng(5)
    struts = np.array(sorted({tuple(sorted(rng.choice(12, 2, replace=False))) for _ in range(40)}))
    struts = struts[rng.permutation(len(struts))]
    for k in (1, 3, 6):
        np.testing.assert_array_equal(metrics.node_struts(12, struts, k), slow_node_struts(12, struts.tolist(), k))
    nodes = rng.normal(size=(12, 3))
    got = metrics.node_angles(nodes, struts)
    want = slow_node_angles(nodes, struts.tolist())
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], atol=1e-9)


def test_regular_honeycomb_known_answers():
    frame, srf = regular_honeycomb()
    lengths = metrics.strut_lengths(frame)
    np.testing.assert_allclose(lengths, 100.0, rtol=1e-12)
    assert metrics.variations(lengths, 0.1) == 1 and metrics.distinct_lengths(lengths, 0.1) == 1
    ang = metrics.node_angles(frame.nodes, frame.struts)
    interior = frame.degree() == 3
    np.testing.assert_allclose(ang[interior], 120.0, atol=1e-9)
    assert np.all(np.isnan(ang[~interior]))
    np.testing.assert_allclose(metrics.planarity(frame.nodes, frame.cells), 0.0, atol=1e-9)
    normals = np.tile([0, 0, 1.0], (frame.n_cells, 1))
    inverted, crossing = metrics.cell_validity(frame.nodes, frame.cells, normals)
    assert not inverted.any() and not crossing.any()
    q = metrics.quality(frame, srf)
    assert q["ok"] and q["angle_min"] == pytest.approx(120.0) and q["angle_max"] == pytest.approx(120.0)
    assert q["angle_violations"] == q["inverted_cells"] == q["self_intersecting_cells"] == q["outside_domain"] == 0
    assert q["angle_range"] == list(metrics.DEFAULT_ANGLES)
    tight = metrics.quality(frame, srf, angles=(125.0, 170.0))
    assert not tight["ok"] and tight["angle_violations"] == int(interior.sum())


# ---------------------------------------------------------------------- planarity
def slow_planarity(nodes, cells):
    out = []
    for cell in cells:
        p = np.array([nodes[i] for i in cell])
        c = p.mean(axis=0)
        w, v = np.linalg.eigh((p - c).T @ (p - c))
        n = v[:, 0]  # the least-variance direction: the least-squares plane's normal
        out.append(max(abs(float((x - c) @ n)) for x in p))
    return np.array(out)


def test_planarity_known_and_against_loop():
    h = 7.5
    nodes = _hexagon(100.0, z=[h, -h, h, -h, h, -h])
    assert metrics.planarity(nodes, np.arange(6)[None])[0] == pytest.approx(h, rel=1e-12)
    # a tilted planar hexagon is planar
    rot = np.linalg.qr(np.random.default_rng(6).normal(size=(3, 3)))[0]
    np.testing.assert_allclose(metrics.planarity(_hexagon(50.0) @ rot.T + 3.0, np.arange(6)[None]), 0.0, atol=1e-12)
    frame = hf.tessellate(examples.thesis(), layout="thesis", num=20)
    np.testing.assert_allclose(metrics.planarity(frame.nodes, frame.cells), slow_planarity(frame.nodes, frame.cells),
                               atol=1e-9)
    assert metrics.planarity(frame.nodes, np.zeros((0, 6), int)).shape == (0,)


# ---------------------------------------------------------------------- cell areas
def test_cell_areas_known_and_against_loop():
    # a regular hexagon of side r has area 3 sqrt(3) / 2 r^2, in any position
    rot = np.linalg.qr(np.random.default_rng(7).normal(size=(3, 3)))[0]
    hexagon = _hexagon(50.0) @ rot.T + [10.0, -3.0, 8.0]
    assert metrics.cell_areas(hexagon, np.arange(6)[None])[0] == pytest.approx(1.5 * math.sqrt(3.0) * 2500.0,
                                                                             rel=1e-12)
    # the regular honeycomb: every cell the same, and the sum scales with the square of the lengths
    frame, _ = regular_honeycomb()
    areas = metrics.cell_areas(frame.nodes, frame.cells)
    np.testing.assert_allclose(areas, 1.5 * math.sqrt(3.0) * 100.0**2, rtol=1e-12)
    assert metrics.cell_areas(0.5 * frame.nodes, frame.cells).sum() == pytest.approx(0.25 * areas.sum(), rel=1e-12)
    # a curved frame against a loop: the vector area as the sum of a triangle fan about the cell's mean point
    frame = hf.tessellate(examples.thesis(), layout="thesis", num=20)
    slow = []
    for cell in frame.cells:
        p = frame.nodes[cell]
        c = p.mean(axis=0)
        slow.append(np.linalg.norm(sum(np.cross(p[i] - c, p[(i + 1) % 6] - c) for i in range(6))) / 2.0)
    np.testing.assert_allclose(metrics.cell_areas(frame.nodes, frame.cells), slow, rtol=1e-12)
    assert metrics.cell_area(frame) == pytest.approx(sum(slow), rel=1e-12)  # the frame's total
    assert metrics.cell_areas(frame.nodes, np.zeros((0, 6), int)).shape == (0,)


# ---------------------------------------------------------------------- cell validity
def _segments_cross_slow(p1, p2, q1, q2):
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    d1, d2, d3, d4 = orient(q1, q2, p1), orient(q1, q2, p2), orient(p1, p2, q1), orient(p1, p2, q2)
    return d1 * d2 < 0 and d3 * d4 < 0


def slow_cell_validity(nodes, cells, normals):
    inv, cross = [], []
    for cell, n in zip(cells, normals, strict=True):
        n = n / np.linalg.norm(n)
        a = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        p = [np.array([(nodes[i] - nodes[cell].mean(axis=0)) @ a, (nodes[i] - nodes[cell].mean(axis=0)) @ b])
             for i in cell]
        area = 0.5 * sum(p[i][0] * p[(i + 1) % 6][1] - p[(i + 1) % 6][0] * p[i][1] for i in range(6))
        inv.append(area <= 0)
        hit = False
        for i, j in itertools.combinations(range(6), 2):
            if j - i >= 2 and not (i == 0 and j == 5):
                hit |= _segments_cross_slow(p[i], p[(i + 1) % 6], p[j], p[(j + 1) % 6])
        cross.append(hit)
    return np.array(inv), np.array(cross)


def test_cell_validity_hand_built():
    good = _hexagon(10.0)
    bowtie = good[[0, 1, 2, 4, 3, 5]]  # two vertices swapped: sides 2-4 and 3-5 cross
    flipped = good[::-1]
    dent = good.copy()
    dent[1] = [-12.0, 2.0, 0.0]  # a vertex pulled right through the cell: its sides cross
    nodes = np.vstack([good, bowtie + [30, 0, 0], flipped + [60, 0, 0], dent + [90, 0, 0]])
    cells = np.arange(24).reshape(4, 6)
    up = np.tile([0, 0, 1.0], (4, 1))
    inverted, crossing = metrics.cell_validity(nodes, cells, up)
    np.testing.assert_array_equal(inverted[:3], [False, False, True])
    np.testing.assert_array_equal(crossing, [False, True, False, True])
    inv_down, cross_down = metrics.cell_validity(nodes, cells, -up)  # seen from below: orientation flips
    np.testing.assert_array_equal(inv_down[[0, 2]], [True, False])
    np.testing.assert_array_equal(cross_down, crossing)
    for got, want in zip((inverted, crossing), slow_cell_validity(nodes, cells, up), strict=True):
        np.testing.assert_array_equal(got, want)
    empty = metrics.cell_validity(nodes, np.zeros((0, 6), int), np.zeros((0, 3)))
    assert empty[0].shape == (0,) and empty[1].shape == (0,)


def test_cell_validity_against_loop_on_perturbed_cells():
    frame, srf = regular_honeycomb(5, 4, side=10.0)
    rng = np.random.default_rng(7)
    nodes = frame.nodes + rng.normal(0, 9.0, frame.nodes.shape) * [1, 1, 0.3]
    normals = np.tile([0, 0.2, 1.0], (frame.n_cells, 1))
    got = metrics.cell_validity(nodes, frame.cells, normals)
    want = slow_cell_validity(nodes, frame.cells, normals)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    assert got[0].any() and got[1].any()  # the perturbation really breaks some cells


def test_quality_counts_bad_cells_and_outside_nodes():
    frame, srf = regular_honeycomb(4, 3, side=10.0)
    nodes = frame.nodes.copy()
    cell = frame.cells[2]
    nodes[cell] = nodes[cell][::-1] * [1, 1, 1]  # reverse one cell's positions: inverted
    uv = frame.uv.copy()
    uv[0] = [-0.5, 0.5]
    bad = frame.with_nodes(nodes, uv)
    q = metrics.quality(bad, srf)
    assert q["inverted_cells"] >= 1 and q["outside_domain"] == 1 and not q["ok"]
    for angles in ((70.0, 60.0), (-1.0, 100.0), (10.0, 190.0)):
        with pytest.raises(SettingsError, match="angles"):
            metrics.quality(frame, srf, angles=angles)


def test_metrics_are_deterministic():
    frame = hf.tessellate(examples.thesis(), layout="thesis", num=30)
    a = metrics.node_angles(frame.nodes, frame.struts)
    b = metrics.node_angles(frame.nodes, frame.struts)
    assert a.tobytes() == b.tobytes()
    p = metrics.planarity(frame.nodes, frame.cells)
    assert p.tobytes() == metrics.planarity(frame.nodes, frame.cells).tobytes()
