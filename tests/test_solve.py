import dataclasses
import json

import numpy as np
import pytest

import hexframe as hf
from hexframe import solve_terms as st
from hexframe.optim import check_jacobian
from hexframe.release import release
from hexframe.solve import slide_roles
from hexframe.solve_lifted import WIDE_SCALE_SHARE, corner_limit, corner_turn_values, target_mean
from hexframe.surface import examples

# --- Jacobians -----------------------------------------------------------------------------------------------

def test_jacobians_match_finite_differences(thesis):
    f = hf.tessellate(thesis, cells=(3, 3))
    n, m = f.n_nodes, f.n_struts
    rng = np.random.default_rng(1)
    uv = 0.5 + 0.9 * (f.uv - 0.5) + rng.normal(0, 1e-3, (n, 2))
    uvh = np.column_stack([uv, rng.normal(0, 5, n)])
    tg = np.array([100.0, 200.0])
    assign = rng.integers(0, 2, m)
    # angle window chosen so that some angles are active on both sides
    terms = st.Terms(n, f.struts, st.angle_triples(n, f.struts), 2, 1.3, 2.0, 50.0, 1.4, 1.9)

    def fun(z):
        u, t = z[: 3 * n].reshape(n, 3), z[3 * n:]
        x, dx = st.positions(thesis, u)
        return st.assemble([st.closeness(terms, u), st.length(terms, x, dx, t, assign), st.angle(terms, x, dx)],
                           3 * n + 2)

    z = np.concatenate([uvh.ravel(), tg])
    r, jac = fun(z)
    active = np.count_nonzero(r[n + m:])
    assert 0 < active < r.size - n - m
    scale = np.abs(jac.toarray()).max()
    assert check_jacobian(fun, z, h=1e-7) <= 1e-8 * scale


@pytest.mark.parametrize("on_surface", [True, False])
def test_the_stage_function_makes_the_eager_residuals_and_jacobian(thesis, on_surface):
    """The LM stages' function returns the residuals at once and the Jacobian as a function (made only for
    accepted steps): the same bits as assembling every block at once, with node angles and corner turns
    active, on the surface (points alone, then the derivatives) and off it."""
    from hexframe import solve as hs
    f = hf.tessellate(thesis, cells=(3, 3))
    n, m = f.n_nodes, f.n_struts
    rng = np.random.default_rng(2)
    uv = 0.5 + 0.9 * (f.uv - 0.5) + rng.normal(0, 1e-3, (n, 2))
    h = np.zeros(n) if on_surface else rng.normal(0, 5, n)
    z = np.concatenate([np.column_stack([uv, h]).ravel(), [100.0, 200.0]])
    assign = rng.integers(0, 2, m)
    corners = hf.envelope.corner_triplets(f.cells)
    axes = np.repeat(thesis.normal(uv[f.cells].mean(axis=1)[:, 0], uv[f.cells].mean(axis=1)[:, 1]), 6, axis=0)
    terms = st.Terms(n, f.struts, st.angle_triples(n, f.struts), 2, 1.3, 2.0, 50.0, 1.4, 1.9, corners=corners,
                     axes=axes / np.linalg.norm(axes, axis=1, keepdims=True), turn_min=0.85)
    prob = hs._Problem(f, thesis, 2, "free", np.zeros(2, dtype=bool), on_surface)
    r, jacobian = hs._stage_fun(prob, terms, z, assign)(z[prob.free_idx])
    x, dx = st.positions(thesis, z[: 3 * n].reshape(n, 3))
    blocks = [st.closeness(terms, z[: 3 * n].reshape(n, 3)), st.length(terms, x, dx, z[3 * n:], assign),
              st.angle(terms, x, dx), st.turn(terms, x, dx)]
    r_eager, j_eager = st.assemble(blocks, prob.free_idx.size, prob.colmap)
    assert 0 < np.count_nonzero(r[n + m:]) < r.size - n - m  # some hinges active, some not
    assert np.array_equal(r, r_eager)
    jac = jacobian()
    assert np.array_equal(jac.indptr, j_eager.indptr) and np.array_equal(jac.indices, j_eager.indices)
    assert np.array_equal(jac.data, j_eager.data)


def _node_block(surface, n: int, block):
    """``fun(z) -> (r, J)`` of one residual block ``block(x, dx)`` over the (u, v, h) of n nodes (no targets),
    for :func:`check_jacobian`."""
    def fun(z):
        x, dx = st.positions(surface, z.reshape(n, 3))
        return st.assemble([block(x, dx)], 3 * n)
    return fun


def test_turn_jacobian_matches_finite_differences(thesis):
    """The corner-turn hinges (convex cells), some of them active, off the surface."""
    f = hf.tessellate(thesis, cells=(3, 3))
    n = f.n_nodes
    rng = np.random.default_rng(3)
    uv = 0.5 + 0.9 * (f.uv - 0.5) + rng.normal(0, 1e-3, (n, 2))
    corners = hf.envelope.corner_triplets(f.cells)
    axes = np.repeat(thesis.normal(uv[f.cells].mean(axis=1)[:, 0], uv[f.cells].mean(axis=1)[:, 1]), 6, axis=0)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    terms = st.Terms(n, f.struts, st.angle_triples(n, f.struts), 1, w_angle=50.0, corners=corners, axes=axes,
                     turn_min=0.85)

    fun = _node_block(thesis, n, lambda x, dx: st.turn(terms, x, dx))
    z = np.column_stack([uv, rng.normal(0, 5, n)]).ravel()
    r, jac = fun(z)
    assert 0 < np.count_nonzero(r) < r.size
    assert check_jacobian(fun, z, h=1e-7) <= 1e-8 * np.abs(jac.toarray()).max()


def test_turn_values_tell_a_reflex_corner():
    """A regular hexagon turns sin 60 degrees at every corner; one corner pushed in past its neighbours' chord
    turns the other way (negative), its neighbours further, while its node angle stays inside the envelope."""
    ang = np.radians(60.0 * np.arange(6))
    x = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(6)]) * 50.0
    cells = np.arange(6)[None, :]
    terms = st.Terms(6, np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3), dtype=np.int64), 1,
                     corners=hf.envelope.corner_triplets(cells), axes=np.tile([0.0, 0.0, 1.0], (6, 1)))
    np.testing.assert_allclose(st.turn_values(terms, x)[0], np.sin(np.radians(60.0)), atol=1e-12)
    dented = x.copy()
    dented[0] = [15.0, 0.0, 0.0]  # inside the chord between corners 5 and 1 (at x = 25)
    tau = st.turn_values(terms, dented)[0]
    assert tau[0] < -0.25 and np.all(tau[1:] > 0)
    a, b = dented[1] - dented[0], dented[5] - dented[0]
    assert 60.0 < np.degrees(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))) < 165.0


def test_a_folded_cell_restarts_the_passes_with_convex_cells(thesis):
    """Hex 24 x 24 cells of the thesis surface, K = 1, free boundary: the first pass ends with every strut at
    the length and the nodes on the surface, but one cell folded over (self-intersecting; its node angles all
    inside the envelope). Measured before: seven passes, all failing so. The second pass, from the input with
    every cell corner held convex, meets the tolerance and the envelope on the surface (5.3e-10 mm). (Hex 20 x 20,
    this test's frame until session 26, now meets them in its first pass.)"""
    f = hf.tessellate(thesis, cells=(24, 24))
    # from the grid itself (by default K = 1 free starts from the relaxation: see the test below)
    first = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="free", restarts=0, relaxed_start=False).report
    assert first["convex_cells_from_pass"] is None and not first["converged"]
    assert first["quality"]["self_intersecting_cells"] >= 1 and first["quality"]["angle_violations"] == 0
    rat = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="free", relaxed_start=False)
    rep = rat.report
    assert rep["convex_cells_from_pass"] == 2 and rep["best_pass"] == 2
    assert rat.converged, rep["reason"]
    assert rep["quality"]["ok"] and rep["quality"]["self_intersecting_cells"] == 0
    assert rep["max_length_error"] <= 0.1 and rep["deviation_max"] < 1e-3
    assert rat.targets.size == 1


def _nudged(frame, surface, share: float, seed: int):
    """``frame`` with its interior nodes moved on the surface by Gaussian noise of ``share`` of the domain."""
    (u0, u1), (v0, v1) = surface.domain
    uv, inner = np.array(frame.uv), ~np.asarray(frame.boundary)
    noise = np.random.default_rng(seed).normal(size=(int(inner.sum()), 2)) * share * np.array([u1 - u0, v1 - v0])
    uv[inner] = np.clip(uv[inner] + noise, [u0, v0], [u1, v1])
    return dataclasses.replace(frame, uv=uv, nodes=surface.evaluate(uv[:, 0], uv[:, 1]))


def test_a_sliding_frame_outside_the_envelope_starts_from_its_relaxation(thesis, seed_frame):
    """The seed grid nudged by 0.1 % of the domain (seed 1), sliding boundary: the input is outside the envelope
    (as the seed grid is). K = 3 starts its first pass from the input relaxed on the surface and meets the
    tolerance and the envelope on the surface in that pass (before session 18 the first pass started from the
    input, missed, and the second started from the relaxation; before that, seven passes all missed). One
    length keeps the grid as its first start; its first pass misses, and the second starts from the
    relaxation (the branch for a missed pass from outside the envelope)."""
    g = _nudged(seed_frame, thesis, 0.001, 1)
    assert not hf.metrics.quality(g, thesis)["ok"]
    rat = hf.rationalize(g, thesis, lengths=3, tol=0.1, boundary="slide")
    rep = rat.report
    assert rep["relaxed_start"]["from_pass"] == 1 and rep["relaxed_start"]["envelope_ok"]
    assert rep["passes"] == 1 and rat.converged, rep["reason"]
    assert rep["max_length_error"] <= 0.1 and rep["deviation_max"] < 1e-3 and rep["quality"]["ok"]
    one = hf.rationalize(g, thesis, lengths=1, tol=0.1, boundary="slide", restarts=1).report
    assert one["passes"] == 2 and one["relaxed_start"]["from_pass"] == 2 and one["relaxed_start"]["envelope_ok"]
    # from an input inside the envelope a missed pass is followed by the interior-point pass from the input
    # (hexframe.solve_lifted), not by a relaxation: K = 1 with a sliding boundary, the first pass capped at 10
    # iterations (measured before that pass existed: two passes, both missing)
    relaxed = hf.relax(seed_frame, thesis, "equalize", "slide").frame
    seen = []
    short = hf.rationalize(relaxed, thesis, lengths=1, tol=0.1, boundary="slide", max_iter=10, restarts=1,
                           callback=seen.append).report
    assert any(s["stage"] == "interior point" for s in seen)  # the pass reports its progress
    assert short["passes"] == 2 and short["relaxed_start"] is None and short["interior_point_pass"] == 2
    assert short["converged"] and short["best_pass"] == 2, short["reason"]
    assert short["max_length_error"] <= 0.1 and short["quality"]["ok"] and len(short["targets"]) == 1
    # its tightening (corner turns held, as in the pass) runs after it, and is kept only where it brings the
    # farthest node closer: it lowers the offsets' sum of squares, not their max (measured: from the pass's
    # 7.65 mm the max rose to 7.69, so the pass's result stands; before the pass's "search" damping the pass
    # ended at 7.81 mm and the tightening took it to 7.50)
    tight = short["tighten"]
    assert tight["ran"] and tight["after_pass"] == 2
    before, after = tight["deviation_max_before"], tight["deviation_max_after"]
    assert not tight["adopted"] or after < before
    assert short["deviation_max"] == pytest.approx(after if tight["adopted"] else before)


def test_a_free_boundary_starts_from_the_relaxation(thesis):
    """Free boundary, hex 20 x 20 cells: a free relaxation makes every length equal on the surface, so the first
    pass starts from the input relaxed and meets the tolerance there with one length, for K = 1 as for K = 3 or
    ``cover`` (measured before: K = 1 folded a cell from the grid and took 481 iterations, 12.2 s against 1.7 s;
    K = 3 ended with three targets, 1.9 s). A frame already at one length is not relaxed again and gets one
    target whatever K; a held target is the relaxation's target length."""
    f = hf.tessellate(thesis, cells=(20, 20))
    rat = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="free")
    rep = rat.report
    assert rep["relaxed_start"]["from_pass"] == 1 and rep["passes"] == 1 and rat.converged, rep["reason"]
    assert rep["max_length_error"] <= 1e-3 and rep["deviation_max"] < 1e-3 and rep["convex_cells_from_pass"] is None
    for kw in (dict(lengths=3), dict(cluster="cover")):
        many = hf.rationalize(f, thesis, tol=0.1, boundary="free", **kw)
        assert many.report["relaxed_start"]["from_pass"] == 1 and many.converged, (kw, many.report["reason"])
        assert many.targets.size == 1 and many.report["deviation_max"] < 1e-3, kw
    for boundary in ("free", "slide"):
        again = hf.rationalize(rat.frame, thesis, lengths=3, tol=0.1, boundary=boundary)
        assert again.report["relaxed_start"] is None and again.converged and again.targets.size == 1, boundary
    held = hf.rationalize(f, thesis, targets=[rat.targets[0] + 1.0], fix_targets=True, tol=0.1, boundary="free")
    assert held.report["relaxed_start"]["from_pass"] == 1 and held.converged, held.report["reason"]
    np.testing.assert_allclose(held.targets, [rat.targets[0] + 1.0])


def test_a_free_relaxation_that_does_not_fit_leaves_the_passes_to_the_input(thesis):
    """Cut to 5 iterations the free relaxation meets the envelope but its lengths need 222 targets, so the pass
    starts from the input, exactly as without a relaxed start (measured on hex 50 x 97, K = 3: passes from
    such a relaxation ended 1.94 mm off the targets, from the input 0.84 mm). ``relaxed_start=True`` uses it."""
    f = hf.tessellate(thesis, cells=(20, 20))
    kw = dict(lengths=1, tol=0.1, boundary="free", max_iter=5, restarts=0)
    rat = hf.rationalize(f, thesis, **kw)
    rec = rat.report["relaxed_start"]
    assert rec["from_pass"] is None and rec["envelope_ok"] and rec["lengths_needed"] > 1 and rec["iterations"] == 5
    direct = hf.rationalize(f, thesis, relaxed_start=False, **kw)
    np.testing.assert_array_equal(rat.frame.nodes, direct.frame.nodes)
    assert rat.report["iterations"] == direct.report["iterations"] + 5
    forced = hf.rationalize(f, thesis, relaxed_start=True, **kw).report["relaxed_start"]
    assert forced["from_pass"] == 1 and forced["lengths_needed"] == rec["lengths_needed"]


def test_relaxed_start_true_relaxes_first_for_any_k(thesis):
    """``relaxed_start=True``: the first pass starts from the input relaxed whatever K and the boundary (the seed
    grid at num = 30, K = 3 slide: measured 1.95 s against 2.84 s from the grid). The default does the same for
    this sliding input outside the envelope (session 18), and for one length starts from the input itself
    (which may miss, and the second pass start from the relaxation); False never relaxes."""
    f = hf.tessellate(thesis, layout="thesis", num=30)
    rat = hf.rationalize(f, thesis, lengths=3, tol=0.1, boundary="slide", relaxed_start=True)
    rep = rat.report
    assert rep["relaxed_start"]["from_pass"] == 1 and rat.converged, rep["reason"]
    assert rep["iterations"] > rep["relaxed_start"]["iterations"] > 0
    default = hf.rationalize(f, thesis, lengths=3, tol=0.1, boundary="slide").report
    assert default["relaxed_start"] == {**rep["relaxed_start"], "seconds": default["relaxed_start"]["seconds"]}
    assert default["iterations"] == rep["iterations"]
    one = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="slide").report["relaxed_start"]
    assert one is None or one["from_pass"] >= 2
    never = hf.rationalize(f, thesis, lengths=3, tol=0.1, boundary="slide", relaxed_start=False, restarts=1)
    assert never.report["relaxed_start"] is None


def test_positions_offset_along_normal(thesis):
    uvh = np.array([[0.4, 0.6, 3.0], [0.5, 0.5, -2.0]])
    x, dx = st.positions(thesis, uvh)
    uv, _, dist = thesis.closest_point(x)
    np.testing.assert_allclose(uv, uvh[:, :2], atol=1e-7)
    np.testing.assert_allclose(dist, [3.0, 2.0], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(dx[:, :, 2], axis=1), 1.0, atol=1e-12)
    # the values alone are the same bits (the line searches compare them with values from the Jacobian's call)
    (u0, u1), (v0, v1) = thesis.domain
    rng = np.random.default_rng(4)
    many = np.column_stack([rng.uniform(u0, u1, 2000), rng.uniform(v0, v1, 2000), rng.normal(0, 5, 2000)])
    assert np.array_equal(st.positions(thesis, many, derivatives=False)[0], st.positions(thesis, many)[0])


def test_positions_on_the_surface(thesis):
    """With every h = 0 the positions come from the first derivatives alone: the points and their derivatives
    are the surface's, the same as the general formula's in the limit h -> 0, and the Jacobian of a length
    block there matches finite differences (which step h off the surface)."""
    f = hf.tessellate(thesis, cells=(3, 3))
    n = f.n_nodes
    # inside the domain (no clamping at its edges) and off the knots (the surface is C1 there)
    uv = 0.5 + 0.9 * (f.uv - 0.5) + np.random.default_rng(5).normal(0, 1e-3, (n, 2))
    uvh = np.column_stack([uv, np.zeros(n)])
    x, dx = st.positions(thesis, uvh)
    s, su, sv = thesis.first_derivatives(uv[:, 0], uv[:, 1])
    assert np.array_equal(x, s) and np.array_equal(dx[:, :, 0], su) and np.array_equal(dx[:, :, 1], sv)
    np.testing.assert_allclose(dx[:, :, 2], thesis.normal(uv[:, 0], uv[:, 1]), atol=1e-15)
    near = uvh.copy()
    near[0, 2] = 1e-9  # one node off: the general formula for all
    np.testing.assert_allclose(st.positions(thesis, near)[1], dx, rtol=0, atol=1e-8 * np.abs(dx).max())
    terms = st.Terms(n, f.struts, st.angle_triples(n, f.struts), 1)
    one = np.zeros(f.n_struts, dtype=np.int64)

    def fun(z):
        x_, dx_ = st.positions(thesis, z[:-1].reshape(n, 3))
        return st.assemble([st.length(terms, x_, dx_, z[-1:], one)], 3 * n + 1)

    z = np.append(uvh.ravel(), 50.0)
    assert check_jacobian(fun, z, h=1e-7) <= 1e-8 * np.abs(fun(z)[1].toarray()).max()


def test_assemble_with_a_kept_layout_gives_the_same_matrix(thesis):
    """A layout kept between calls with the same rows and columns gives the same CSR, bit for bit, and re-uses
    its order; other rows or columns, or another column map, are assembled afresh; duplicate entries (summed)
    are never cached."""
    f = hf.tessellate(thesis, cells=(3, 3))
    n = f.n_nodes
    rng = np.random.default_rng(6)
    uvh = np.column_stack([0.5 + 0.9 * (f.uv - 0.5), rng.normal(0, 2, n)])
    x, dx = st.positions(thesis, uvh)
    terms = st.Terms(n, f.struts, st.angle_triples(n, f.struts), 2)
    assign = rng.integers(0, 2, f.n_struts)
    colmap = np.arange(3 * n + 2)
    colmap[[0, 1, 5]] = -1  # three held variables
    colmap[colmap >= 0] = np.arange(3 * n - 1)
    layout: dict = {}

    def blocks(t):
        return [st.length(terms, x, dx, t, assign), st.closeness(terms, uvh), st.angle_values(terms, x, dx)]

    def same(a, b):
        return np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices) and \
            np.array_equal(a.data, b.data)

    for t in (np.array([50.0, 60.0]), np.array([51.0, 61.0])):
        r0, plain = st.assemble(blocks(t), 3 * n - 1, colmap)
        r1, kept = st.assemble(blocks(t), 3 * n - 1, colmap, layout)
        assert "order" in layout and np.array_equal(r0, r1) and same(plain, kept)
    order = layout["order"]
    st.assemble(blocks(np.array([52.0, 62.0])), 3 * n - 1, colmap, layout)
    assert layout["order"] is order  # re-used
    other = colmap.copy()
    _, fresh = st.assemble(blocks(np.array([52.0, 62.0])), 3 * n - 1, other, layout)
    assert same(fresh, st.assemble(blocks(np.array([52.0, 62.0])), 3 * n - 1, other)[1])
    dup: dict = {}
    twice = [(np.zeros(1), np.zeros(2, dtype=np.int64), np.full(2, 2), np.ones(2))]  # entry (0, 2) twice
    assert st.assemble(twice, 3 * n + 2, None, dup)[1][0, 2] == 2.0 and dup == {}


# --- tiny frames with known answers ------------------------------------------------------------------------

def test_single_hexagon_pulled_to_one_length():
    srf = examples.plane((100.0, 60.0))
    f = hf.tessellate(srf, cells=(1, 1))
    assert f.n_cells == 1 and f.n_struts == 6
    rat = hf.rationalize(f, srf, lengths=1, tol=0.1, boundary="free")
    lens = hf.metrics.strut_lengths(rat.frame)
    assert rat.converged
    assert rat.targets.shape == (1,)
    np.testing.assert_allclose(lens, rat.targets[0], atol=1e-3)
    np.testing.assert_allclose(rat.deviation, 0.0, atol=1e-6)  # a plane: the hexagon stays in it
    assert np.ptp(hf.metrics.strut_lengths(f)) > 5.0  # it really was pulled


def test_flat_grid_stays_flat():
    srf = examples.plane((1000.0, 800.0))
    f = hf.tessellate(srf, cells=(4, 4))
    rat = hf.rationalize(f, srf, lengths=2, tol=0.1, boundary="slide")
    assert rat.converged, rat.report["reason"]
    np.testing.assert_allclose(rat.frame.nodes[:, 2], 0.0, atol=1e-6)
    assert rat.report["max_length_error"] <= 1e-3
    assert rat.targets.size <= 2


# --- invariants ----------------------------------------------------------------------------------------------

def test_invariants_fixed_boundary(thesis):
    f = hf.tessellate(thesis, cells=(5, 6))
    nodes_before = f.nodes.copy()
    rat = hf.rationalize(f, thesis, lengths=4, tol=0.1, boundary="fixed")
    np.testing.assert_array_equal(f.nodes, nodes_before)  # input untouched
    np.testing.assert_array_equal(rat.frame.nodes[f.boundary], f.nodes[f.boundary])  # fixed nodes unmoved
    assert rat.targets.size <= 4 and np.all(np.diff(rat.targets) > 0)  # ascending, as documented
    assert rat.assignment.shape == (f.n_struts,) and rat.assignment.dtype == np.int64
    assert rat.deviation.shape == (f.n_nodes,) and rat.displacement.shape == (f.n_nodes, 3)
    err = np.abs(hf.metrics.strut_lengths(rat.frame) - rat.targets[rat.assignment])
    if rat.converged:
        assert err.max() <= 0.1
        assert hf.metrics.quality(rat.frame, thesis)["ok"]
    else:  # failure must be reported, with the offending struts
        assert rat.report["struts_outside_tol"] > 0 or not rat.report["envelope_ok"]
    json.dumps(rat.report)


def test_slide_keeps_boundary_on_its_iso_lines(thesis):
    f = hf.tessellate(thesis, cells=(4, 4))
    rat = hf.rationalize(f, thesis, lengths=3, tol=0.1, boundary="slide")
    roles = slide_roles(f, thesis)
    b = f.boundary
    held_u = b & ~roles[:, 0]
    held_v = b & ~roles[:, 1]
    np.testing.assert_allclose(rat.frame.uv[held_u, 0], f.uv[held_u, 0], atol=1e-9)
    np.testing.assert_allclose(rat.frame.uv[held_v, 1], f.uv[held_v, 1], atol=1e-9)
    np.testing.assert_allclose(rat.deviation[b], 0.0, atol=1e-6)


def test_given_fixed_targets_are_kept(thesis):
    f = hf.tessellate(thesis, cells=(4, 4))
    lens = hf.metrics.strut_lengths(f)
    stock = np.round(np.quantile(lens, [0.25, 0.75]), 0)
    rat = hf.rationalize(f, thesis, targets=stock, fix_targets=True, tol=0.1, boundary="free")
    assert set(np.round(rat.targets, 9)).issubset(set(np.round(stock, 9)))
    if rat.converged:
        assert rat.report["max_length_error"] <= 0.1


# --- the quality bar on the seed's case -------------------------------------------------------------------

def test_angle_values_jacobian_matches_finite_differences(thesis):
    """The envelope as constraints for the tightening: every node angle, full rows."""
    f = hf.tessellate(thesis, cells=(3, 3))
    n = f.n_nodes
    rng = np.random.default_rng(2)
    uv = 0.5 + 0.9 * (f.uv - 0.5) + rng.normal(0, 1e-3, (n, 2))
    terms = st.Terms(n, f.struts, st.angle_triples(n, f.struts), 1)

    fun = _node_block(thesis, n, lambda x, dx: st.angle_values(terms, x, dx))
    z = np.column_stack([uv, rng.normal(0, 5, n)]).ravel()
    theta, jac = fun(z)
    assert theta.size == terms.triples.shape[0] and np.all((theta > 0) & (theta < np.pi))
    assert check_jacobian(fun, z, h=1e-7) <= 1e-8 * np.abs(jac.toarray()).max()


def test_tighten_spends_the_tolerance_on_the_surface(thesis):
    """The seed grid at num = 20, K = 1, sliding boundary: the passes meet the tolerance exactly but leave nodes
    20-50 mm off the surface; the tightening, run right after the first feasible pass, moves every strut within
    the tolerance instead and brings the nodes towards the surface. How far depends on the path, which rounding
    decides here: with OpenBLAS's Sandybridge, Nehalem or Prescott kernels the first pass is feasible and the
    tightening brings every node within 6e-10 mm, with its Haswell kernels (AMD EPYC) the first pass misses, the
    second (from the relaxed input) is tightened from 22.7 to 1.36 mm (measured, session 13). Before: 0.58 mm,
    tightening the last pass (4.2 mm without the length constraints' curvature model, after 300 iterations)."""
    f = hf.tessellate(thesis, layout="thesis", num=20)
    plain = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="slide", tighten=False)
    rat = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="slide")
    # without the tightening nodes stay well off the surface (24 mm before the interior-point pass, 9.5 mm with
    # it under the Sandybridge kernels, where a later pass is the interior-point one)
    assert plain.converged and plain.report["deviation_max"] > 1.0 and plain.report["tighten"] == {"ran": False}
    rep = rat.report
    assert rat.converged, rep["reason"]
    assert rep["tighten"]["ran"] and rep["tighten"]["adopted"]
    assert 1 <= rep["tighten"]["after_pass"] <= rep["passes"]
    assert rep["tighten"]["deviation_max_before"] > 1.0
    assert rep["deviation_max"] == pytest.approx(rep["tighten"]["deviation_max_after"])
    assert rep["deviation_max"] < 0.1 * rep["tighten"]["deviation_max_before"]
    assert rep["max_length_error"] <= 0.1 and rep["struts_outside_tol"] == 0
    assert rep["quality"]["ok"]
    roles = slide_roles(f, thesis)  # (u free, v free) of the boundary nodes
    on_u = np.asarray(f.boundary) & ~roles[:, 0]  # boundary nodes holding u stay on their iso-line
    np.testing.assert_allclose(rat.frame.uv[on_u, 0], f.uv[on_u, 0], atol=1e-12)


def test_tighten_damps_the_variables_no_residual_touches(thesis):
    """The seed grid at num = 30, K = 1, free boundary: the tightening's residuals are the nodes' offsets from
    the surface, so the Levenberg damping on J^T J's diagonal left the nodes' (u, v) and the target undamped,
    and the line search cut every step ~100-fold: 300 iterations for 2.57 mm. Damped by the constraints'
    diagonal there, it reaches the surface (9e-11 mm, measured) in 123, right after the first pass (from the grid
    itself: from its relaxation, the default for one length and a free boundary, no tightening is needed)."""
    f = hf.tessellate(thesis, layout="thesis", num=30)
    rep = hf.rationalize(f, thesis, lengths=1, tol=0.1, boundary="free", relaxed_start=False).report
    assert rep["tighten"]["ran"] and rep["tighten"]["adopted"] and rep["tighten"]["iterations"] < 200
    assert rep["max_length_error"] <= 0.1 and rep["deviation_max"] < 1e-3 and rep["quality"]["ok"]


def test_tighten_leaves_an_on_surface_result_alone(thesis, seed_frame):
    """The seed grid at num = 20, K = 3 slide: its first pass ends on the surface (7e-13 mm), so the tightening
    does not run. (num = 16, K = 2 did so until session 23's relaxation; from that one its pass ends 7.1 mm off
    and the tightening brings every node within 1.2e-10 mm.)"""
    rat = hf.rationalize(hf.tessellate(thesis, layout="thesis", num=20), thesis, lengths=3, tol=0.1,
                         boundary="slide")
    assert rat.converged and rat.report["deviation_max"] < 1e-3 and rat.report["tighten"] == {"ran": False}


def test_thesis_k3_slide_quality_bar(thesis, seed_frame):
    rat = hf.rationalize(seed_frame, thesis, lengths=3, tol=0.1, boundary="slide")
    rep = rat.report
    assert rat.converged, rep["reason"]
    assert rat.targets.size == 3
    assert rep["max_length_error"] <= 0.1
    assert rep["max_length_error"] <= 1e-3  # far tighter than tol: variations at tol equal K
    assert rep["variations"] == 3
    assert rep["deviation_max"] <= 1.0
    assert 60.0 <= rep["angle_min"] and rep["angle_max"] <= 165.0
    q = rep["quality"]
    assert q["inverted_cells"] == 0 and q["self_intersecting_cells"] == 0 and q["outside_domain"] == 0
    # the cells' total area, of the input and of the result; a sliding boundary keeps the extent (101 % measured)
    area = lambda fr: float(hf.metrics.cell_areas(fr.nodes, fr.cells).sum())  # noqa: E731
    assert rep["cell_area_start"] == pytest.approx(area(seed_frame), rel=1e-12)
    assert rep["cell_area"] == pytest.approx(area(rat.frame), rel=1e-12)
    assert rep["cell_area"] == pytest.approx(rep["cell_area_start"], rel=0.05)


def test_thesis_k1_free_quality_bar(thesis, seed_frame):
    """One strut length for the whole frame, as `hexframe run --boundary free --lengths 1 --free-scale` does it:
    relax with a free boundary (std 0.003 mm), then solve onto one target; measured: exact and on the surface
    (docs)."""
    relaxed = hf.relax(seed_frame, thesis, "equalize", "free").frame
    rat = hf.rationalize(relaxed, thesis, lengths=1, tol=0.1, boundary="free")
    rep = rat.report
    assert rat.converged, rep["reason"]
    assert rat.targets.size == 1 and rep["max_length_error"] <= 1e-3
    q = rep["quality"]
    assert q["ok"] and q["inverted_cells"] == 0 and q["outside_domain"] == 0
    assert 60.0 <= rep["angle_min"] and rep["angle_max"] <= 165.0
    assert rep["deviation_max"] <= 0.1  # the bar asks <= 2 mm


# --- the seed's release against a line-by-line transcription of Appendix III ------------------------------

class _Node:
    def __init__(self, pos):
        self.pos = np.array(pos, dtype=float)
        self.n_dir = np.zeros(3)

    def move(self):
        self.pos = self.pos + self.n_dir
        self.n_dir = np.zeros(3)


class _Spring:
    def __init__(self, a, b):
        self.a, self.b = a, b
        self.len = float(np.linalg.norm(a.pos - b.pos))

    def change_length(self, t):
        actual = float(np.linalg.norm(self.a.pos - self.b.pos))
        dir_1 = self.b.pos - self.a.pos
        dir_2 = self.a.pos - self.b.pos
        g = (abs(actual - t) / actual) / 2
        dir_1 = dir_1 * g
        dir_2 = dir_2 * g
        if actual < t:
            self.a.n_dir = self.a.n_dir - dir_1
            self.b.n_dir = self.b.n_dir - dir_2
        if actual > t:
            self.a.n_dir = self.a.n_dir + dir_1
            self.b.n_dir = self.b.n_dir + dir_2
        if actual == t:
            self.a.n_dir = np.zeros(3)
            self.b.n_dir = np.zeros(3)


def _transcription(frame, surface, targets, edges, sweeps):
    num = frame.params["num"]
    (u0, u1), (v0, v1) = surface.domain
    nodes = {}
    for p in range(num):
        for q in range(num):
            pu = 0.25 + 0.5 * (p + 0.5) / (num - 1)
            pv = 0.25 + 0.5 * q / (num - 1)
            uv = (u0 + (u1 - u0) * (pu - 0.25) / 0.5, v0 + (v1 - v0) * (pv - 0.25) / 0.5)
            nodes[p, q] = _Node(surface.evaluate(np.array([uv[0]]), np.array([uv[1]]), clamp=True)[0])
    for i, (p, q) in enumerate(frame.grid.tolist()):
        nodes[p, q] = _Node(frame.nodes[i])
    state = {"r": 0.0}

    def calc_val(s, start_range, end_range, average_length):
        if s.len >= start_range and start_range < end_range:
            state["r"] = average_length

    for _ in range(sweeps):
        spring1, spring2, spring3 = {}, {}, {}
        for p in range(num - 1):  # display(): re-create the springs
            for q in range((p % 2) * 2 + 1, num - 1, 4):
                if p > 0 and q > 0:
                    spring1[p, q] = _Spring(nodes[p, q], nodes[p - 1, q - 1])
                    spring2[p, q] = _Spring(nodes[p, q], nodes[p, q + 1])
                    spring3[p, q] = _Spring(nodes[p, q], nodes[p + 1, q - 1])
        for p in range(1, num - 1):  # release()
            for q in range((p % 2) * 2 + 1, num - 2, 4):
                if p > 1 and p < num - 2 and q < num - 2 and q > 0:
                    for c in range(len(targets)):
                        calc_val(spring1[p, q], edges[c], edges[c + 1], targets[c])
                    nodes[p, q].move()
                    spring1[p, q].change_length(state["r"])
                    for c in range(len(targets)):
                        calc_val(spring3[p, q], edges[c], edges[c + 1], targets[c])
                    nodes[p, q].move()
                    spring3[p, q].change_length(state["r"])
                    for c in range(len(targets)):
                        calc_val(spring2[p, q], edges[c], edges[c + 1], targets[c])
                    nodes[p, q].move()
                    spring2[p, q].change_length(state["r"])
                    nodes[p, q + 1].move()
    return np.array([nodes[p, q].pos for p, q in frame.grid.tolist()])


@pytest.mark.parametrize("method", ["range", "sort"])
def test_release_matches_line_by_line_transcription(thesis, method):
    f = hf.tessellate(thesis, layout="thesis", num=14)
    c = hf.cluster(hf.metrics.strut_lengths(f), 3, method)
    edges = c.edges.copy()
    edges[0] += 1e-9 if method == "sort" else 0.0  # the shortest spring matches no class: r carries over
    out = release(f, thesis, c.targets, edges, max_sweeps=4, move_tol=0.0)
    ref = _transcription(f, thesis, c.targets, edges, 4)
    assert out["sweeps"] == 4
    assert np.abs(out["nodes"] - f.nodes).max() > 1.0  # the release moved nodes
    np.testing.assert_allclose(out["nodes"], ref, atol=1e-9)


def test_thesis_method_range_9_beside_the_seed(thesis, seed_frame):
    rat = hf.rationalize(seed_frame, thesis, lengths=9, tol=0.1, method="thesis", cluster="range", max_iter=150)
    rep = rat.report
    assert rep["method"] == "thesis" and rep["k"] <= 9
    # the seed reports mean deviation 0.7 and max 7 for this case
    assert rep["deviation_mean"] <= 1.0
    assert rep["deviation_max"] <= 7.0
    fixed = np.abs(rat.displacement).max(axis=1) == 0
    assert fixed.sum() > 0  # the seed's boundary does not move
    assert rep["displacement"]["mean_abs_xyz"] > 0


def test_thesis_method_needs_seed_grid(thesis):
    f = hf.tessellate(thesis, cells=(3, 3))
    with pytest.raises(hf.SettingsError):
        hf.rationalize(f, thesis, lengths=3, method="thesis")


# --- bad settings -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [dict(lengths=0), dict(lengths=-1), dict(lengths=2.5), dict(tol=-0.1),
                                    dict(tol=0), dict(method="magic"), dict(cluster="median"),
                                    dict(boundary="loose"), dict(angles=(170, 60)), dict(targets=[10.0, -1.0]),
                                    dict(relaxed_start="yes")])
def test_bad_settings_raise(thesis, kwargs):
    f = hf.tessellate(thesis, cells=(2, 2))
    with pytest.raises(hf.SettingsError):
        hf.rationalize(f, thesis, **kwargs)


def test_callback_reports_progress_and_result_is_deterministic():
    srf = examples.plane((100.0, 60.0))
    f = hf.tessellate(srf, cells=(2, 1))
    seen = []
    a = hf.rationalize(f, srf, lengths=1, tol=0.1, boundary="free", callback=seen.append)
    b = hf.rationalize(f, srf, lengths=1, tol=0.1, boundary="free")
    assert seen and {"stage", "iteration", "cost"} <= set(seen[0])
    np.testing.assert_array_equal(a.frame.nodes, b.frame.nodes)
    np.testing.assert_array_equal(a.assignment, b.assignment)


def test_fixed_boundary_names_the_struts_it_cannot_change(thesis, seed_frame):
    """Two struts of the seed grid join two boundary nodes; with the boundary fixed their lengths (38.83 and
    39.89 mm, 1.06 mm apart) cannot change, so they alone need two targets, and a failure says so."""
    stuck = hf.solve.immovable_struts(seed_frame, thesis, "fixed")
    assert stuck.sum() == 2
    assert not hf.solve.immovable_struts(seed_frame, thesis, "free").any()
    rat = hf.rationalize(seed_frame, thesis, lengths=1, boundary="fixed", restarts=0, max_iter=20)
    assert not rat.converged
    assert rat.report["immovable_struts"] == 2 and rat.report["immovable_targets"] == 2
    assert "2 strut(s) join two nodes the 'fixed' boundary holds in place" in rat.report["reason"]


def test_immovable_reason_says_what_the_held_struts_take():
    """The sentence a failure's reason (and the CLI's flags) gives: none without immovable struts; how many
    targets they need when K is too few; which targets they hold, and what that leaves, when they were pinned."""
    base = {"k": 3, "boundary": "fixed", "counts": [2, 1000, 655], "immovable_targets": 2}
    assert hf.solve.immovable_reason({**base, "immovable_struts": 0, "pinned_targets": []}) is None
    need = hf.solve.immovable_reason({**base, "k": 1, "counts": [1657], "immovable_struts": 2, "pinned_targets": []})
    assert need.endswith("cannot change, and they alone need 2 targets (1 asked for)")
    held = hf.solve.immovable_reason({**base, "immovable_struts": 2, "pinned_targets": [38.8335, 39.8919]})
    assert held.startswith("2 strut(s) join two nodes the 'fixed' boundary holds in place")
    assert held.endswith("2 of the 3 targets are held at their lengths (38.834, 39.892 mm), leaving 1 for the "
                         "other 1,655 struts")


def test_immovable_struts_get_pinned_targets(thesis):
    """With more targets than the immovable struts need, they get their own targets, held during the solve."""
    f = hf.tessellate(thesis, cells=(4, 4))
    stuck = hf.solve.immovable_struts(f, thesis, "fixed")
    lens = hf.metrics.strut_lengths(f)
    need = hf.cluster(lens[stuck], None, "cover", 0.1).k
    rat = hf.rationalize(f, thesis, lengths=need + 2, boundary="fixed", restarts=0)
    pins = rat.report["pinned_targets"]
    assert len(pins) == need and stuck.any()
    for L in lens[stuck]:  # every immovable strut is within tol of a pinned target, which the solve kept
        assert np.min(np.abs(np.array(pins) - L)) <= 0.1
        assert np.min(np.abs(rat.targets - L)) <= 0.1
    np.testing.assert_allclose(hf.metrics.strut_lengths(rat.frame)[stuck], lens[stuck], atol=1e-9)
    assert hf.rationalize(f, thesis, lengths=need, boundary="fixed", restarts=0).report["pinned_targets"] == []


def test_polish_restores_angles_outside_the_envelope_and_keeps_the_lengths():
    """A node pushed towards the midpoint of two neighbours (one angle 173 deg), every strut held at its bent length:
    the length equations alone are already met, so only the envelope repair moves anything; it brings the angle
    back inside while every strut keeps its length (the system is underdetermined)."""
    import sys

    hs = sys.modules["hexframe.solve"]
    srf = examples.plane((4 * np.sqrt(3.0) * 100.0, 6.5 * 100.0))
    f = hf.tessellate(srf, cells=(4, 4))
    inner = np.flatnonzero(~f.boundary)
    node = inner[len(inner) // 2]
    uv = f.uv.copy()
    nb = f.struts[(f.struts == node).any(axis=1)].ravel()
    nb = nb[nb != node]
    uv[node] += 0.9 * (0.5 * (uv[nb[0]] + uv[nb[1]]) - uv[node])
    bent = f.with_nodes(srf.evaluate(uv[:, 0], uv[:, 1]), uv)
    assert np.nanmax(hf.metrics.node_angles(bent.nodes, bent.struts)) > 170.0
    lens = hf.metrics.strut_lengths(bent)
    m, k = f.n_struts, f.n_struts  # one target per strut: its bent length
    prob = hs._Problem(bent, srf, k, "fixed", np.ones(k, dtype=bool), False)
    z = np.concatenate([np.column_stack([bent.uv, np.zeros(f.n_nodes)]).ravel(), lens])
    triples = st.angle_triples(f.n_nodes, f.struts)
    repair = st.Terms(f.n_nodes, f.struts, triples, k, 1.0, 1.0, 100.0, np.radians(61.0), np.radians(164.0))
    z, _ = hs._polish(prob, z, f.struts, np.arange(m), 1e-4, repair, np.radians(1.0))
    uvh, tg = prob.split(z)
    x = st.positions(srf, uvh)[0]
    np.testing.assert_allclose(hf.metrics.lengths(x, f.struts), lens, atol=1e-5)
    ang = hf.metrics.node_angles(x, f.struts)
    assert np.nanmin(ang) >= 60.0 and np.nanmax(ang) <= 165.0


def test_schedule_stage_ftol_is_honoured():
    """A stage's optional fifth entry is its ftol: a loose one stops the stage early, on that rule."""
    srf = hf.load_surface("dome")
    f = hf.tessellate(srf, cells=(4, 4))  # one length with a fixed boundary: the stage's cost stays large
    loose = hf.rationalize(f, srf, lengths=1, tol=0.1, boundary="fixed", restarts=0,
                           schedule=[(1.0, 50.0, False, 1.0, 0.5)]).report["stages"][0]
    tight = hf.rationalize(f, srf, lengths=1, tol=0.1, boundary="fixed", restarts=0,
                           schedule=[(1.0, 50.0, False, 1.0)]).report["stages"][0]
    assert loose["reason"] == "relative decrease below ftol"
    assert loose["iterations"] < tight["iterations"]


def test_report_names_the_lm_factorisation(monkeypatch):
    """LDL^T at this size; PARDISO (where MKL is installed, CHOLMOD otherwise) once the size rule says so, to
    the same lengths."""
    from hexframe import optim, pardiso

    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, cells=(6, 6))
    small = hf.rationalize(frame, srf, lengths=2, tol=0.1, boundary="slide")
    assert small.report["linear_solver"] == "ldl"
    monkeypatch.setattr(optim, "CHOLMOD_FROM", 10)
    monkeypatch.setattr(optim, "PARDISO_FRESH_FROM", 10)
    big = hf.rationalize(frame, srf, lengths=2, tol=0.1, boundary="slide")
    assert big.report["linear_solver"] == ("pardiso" if pardiso.available() else "cholmod")
    assert big.report["converged"] == small.report["converged"]
    np.testing.assert_allclose(big.targets, small.targets, atol=1e-3)


def test_a_large_free_frame_starts_with_the_interior_point_pass(thesis, monkeypatch):
    """From _LIFTED_FIRST_FROM nodes on (lowered here to fit hex 10 x 10, 231 nodes, inside the envelope), a
    free frame starts with the interior-point pass, which meets the band and the envelope; below it, with
    another boundary, or from a start that already fits its targets, the LM pass comes first."""
    f = hf.tessellate(thesis, cells=(10, 10))
    small = hf.rationalize(f, thesis, lengths=2, boundary="free", relaxed_start=False).report
    assert small["interior_point_pass"] is None and small["converged"]
    monkeypatch.setattr(hf.solve, "_LIFTED_FIRST_FROM", f.n_nodes)
    rat = hf.rationalize(f, thesis, lengths=2, boundary="free", relaxed_start=False)
    rep = rat.report
    assert rep["interior_point_pass"] == 1 and rep["best_pass"] == 1 and rat.converged, rep["reason"]
    assert rep["max_length_error"] <= 0.1 and rep["quality"]["ok"] and len(rat.targets) == 2
    assert rat.targets[0] < rat.targets[1]  # ascending after the tightening too
    assert rep["stages"][0]["interior_point"]["reason"].startswith("solved")
    slide = hf.rationalize(f, thesis, lengths=2, boundary="slide", max_iter=10, restarts=0).report
    assert slide["interior_point_pass"] is None and slide["passes"] == 1
    # a start that already fits its targets (the free relaxation's one length) is left to the LM pass's polish
    even = hf.relax(f, thesis, "equalize", "free").frame
    assert np.ptp(hf.metrics.strut_lengths(even)) < 0.1
    fits = hf.rationalize(even, thesis, lengths=2, boundary="free", relaxed_start=False).report
    assert fits["interior_point_pass"] is None and fits["converged"] and len(fits["targets"]) == 1


def test_start_angles_narrow_a_large_sliding_or_free_frames_relaxation():
    """The envelope to relax in before rationalize: START_ROOM inside the asked one for a sliding or free frame
    large enough to start with the interior-point pass; the asked one otherwise."""
    room, big = hf.solve.START_ROOM, hf.solve._LIFTED_FIRST_FROM
    assert hf.solve.start_angles(big, "slide", (60, 165)) == (60 + room, 165 - room)
    assert hf.solve.start_angles(big, "free", (60, 165)) == (60 + room, 165 - room)
    assert hf.solve.start_angles(big - 1, "slide", (60, 165)) == (60.0, 165.0)
    assert hf.solve.start_angles(big - 1, "free", (60, 165)) == (60.0, 165.0)
    assert hf.solve.start_angles(big, "fixed", (60, 165)) == (60.0, 165.0)
    assert hf.solve.start_angles(big, "slide", (60, 63)) == (60.0, 63.0)  # too narrow to narrow


def test_a_large_sliding_frame_relaxed_inside_the_envelope_starts_with_the_interior_point_pass(thesis,
                                                                                              monkeypatch):
    """Hex 16 x 16 (561 nodes; _LIFTED_FIRST_FROM lowered to it), slide, K = 3. Relaxed START_ROOM inside the
    envelope (start_angles), it starts with the interior-point pass, which meets every band on the surface in one
    pass; relaxed at the envelope's own bounds, it starts with the LM pass as before."""
    f = hf.tessellate(thesis, cells=(16, 16))
    monkeypatch.setattr(hf.solve, "_LIFTED_FIRST_FROM", f.n_nodes)
    inner = hf.relax(f, thesis, "equalize", "slide", angles=hf.solve.start_angles(f.n_nodes, "slide", (60, 165)))
    assert inner.report["after"]["angle_min"] > 60.5 and inner.report["after"]["angle_max"] < 164.5
    rat = hf.rationalize(inner.frame, thesis, lengths=3, boundary="slide")
    rep = rat.report
    assert rep["interior_point_pass"] == 1 and rep["best_pass"] == 1 and rep["passes"] == 1 and rat.converged
    assert rep["max_length_error"] <= 0.1 and rep["quality"]["ok"] and rep["deviation_max"] < 1e-6
    assert len(rat.targets) == 3 and np.all(np.diff(rat.targets) > 0)
    at_bounds = hf.relax(f, thesis, "equalize", "slide").frame
    assert hf.rationalize(at_bounds, thesis, lengths=3, boundary="slide").report["interior_point_pass"] is None


def test_an_interior_point_pass_off_the_surface_runs_again_with_the_wider_scale(thesis, monkeypatch):
    """Hex 15 x 30 relaxed free at its drawn mean length, K = 3, the interior-point pass first (_LIFTED_FIRST_FROM
    lowered to its 961 nodes): held within SCALE_SHARE its tightened result is about 4 mm off the surface, more
    than _WIDEN_ABOVE tolerances, so it runs once more from the same start with the mean held within
    WIDE_SCALE_SHARE, which lands on the surface and is returned."""
    f = hf.tessellate(thesis, cells=(15, 30))
    start = hf.relax(f, thesis, "equalize", "free", target_length=float(hf.metrics.strut_lengths(f).mean())).frame
    monkeypatch.setattr(hf.solve, "_LIFTED_FIRST_FROM", f.n_nodes)
    rat = hf.rationalize(start, thesis, lengths=3, boundary="free", relaxed_start=False)
    rep, wide = rat.report, rat.report["wider_scale"]
    assert rat.converged and rep["max_length_error"] <= 0.1 and rep["quality"]["ok"], rep["reason"]
    assert rep["interior_point_pass"] == 1 and rep["passes"] == 2 and rep["best_pass"] == 2
    assert wide["pass"] == 2 and wide["scale_share"] == WIDE_SCALE_SHARE and wide["converged"] and wide["adopted"]
    assert wide["deviation_max_before"] > hf.solve._WIDEN_ABOVE * 0.1
    assert rep["deviation_max"] == pytest.approx(wide["deviation_max"]) and rep["deviation_max"] < 1e-3
    ip = rep["stages"][0]["interior_point"]
    assert ip["scale_share"] == WIDE_SCALE_SHARE
    assert ip["mean_bounds"][1] / ip["mean_bounds"][0] == pytest.approx((1 + WIDE_SCALE_SHARE) / (1 - WIDE_SCALE_SHARE))
    mean = target_mean(0, rat.assignment, rat.targets)[0][0]
    assert ip["mean_bounds"][0] - 1e-6 <= mean <= ip["mean_bounds"][1] + 1e-6
    assert np.all(np.diff(rat.targets) > 0)
    # every cell corner within the pass's turn bound measured from its start, the tightening included
    cells = hf.solve._convex_cells(start, thesis, 0.0)
    terms = st.Terms(start.n_nodes, start.struts, st.angle_triples(start.n_nodes, start.struts), 3,
                     corners=cells["corners"], axes=cells["axes"])
    assert np.all(corner_turn_values(terms, rat.frame.nodes) <= corner_limit(terms, start.nodes) + 1e-9)


def test_rationalization_repr_is_a_summary(thesis):
    """In a notebook the result shows its targets and figures at a glance, not the arrays and the report."""
    f = hf.tessellate(thesis, layout="thesis", num=12)
    rat = hf.rationalize(f, thesis, lengths=2, tol=0.1, boundary="slide")
    text = repr(rat)
    assert text.startswith(f"Rationalization(frame={rat.frame!r}, method='solve', boundary='slide', targets=[")
    assert ", ".join(f"{t:.3f}" for t in rat.targets) in text
    assert f"deviation max {rat.report['deviation_max']:.3g}" in text and f"converged={rat.converged})" in text
    assert len(text) < 400 and "array" not in text and "report" not in text
