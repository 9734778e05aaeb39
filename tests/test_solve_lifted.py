"""The rationalisation's interior-point pass (hexframe.solve_lifted)."""

import importlib

import numpy as np
import pytest

import hexframe as hf
from hexframe import metrics
from hexframe import solve_terms as st
from hexframe.optim import check_jacobian
from hexframe.solve_lifted import (
    MOVEMENT_RETRY,
    MOVEMENT_RETRY_WITHIN,
    MOVING_BAND_SHARE,
    MOVING_TAU_DONE,
    SCALE_SHARE,
    TAU_DONE,
    lifted_pass,
    lifted_problem,
)

solve = importlib.import_module("hexframe.solve")
solve_lifted = importlib.import_module("hexframe.solve_lifted")
ANGLES = (60.0, 165.0)


def _setup(frame, surface, k, boundary="free", held=None):
    """The pass's inputs for ``frame`` clustered into ``k`` targets (as rationalize's _lifted builds them)."""
    clus = solve._initial_clustering(metrics.strut_lengths(frame), k, 0.1, "kmeans", None)
    held = np.zeros(clus.k, dtype=bool) if held is None else held
    z = np.concatenate([solve._foot_offsets(frame, surface).ravel(), clus.targets])
    prob = solve._Problem(frame, surface, clus.k, boundary, held, False)
    cells = solve._convex_cells(frame, surface, 0.0)
    terms = st.Terms(frame.n_nodes, frame.struts, st.angle_triples(frame.n_nodes, frame.struts), clus.k,
                     corners=cells["corners"], axes=cells["axes"])
    return clus, prob, terms, z


def test_lifted_jacobians_match_finite_differences(thesis):
    """Every row of the pass's constraints and residuals, at a point off the surface (h, targets and tau
    perturbed), against central differences of its values."""
    f = hf.tessellate(thesis, cells=(6, 6))  # inside the envelope (4 x 4 is not)
    clus, prob, terms, z = _setup(f, thesis, 2)
    lp = lifted_problem(prob, terms, z, clus.assignment, tol=0.1, angles=ANGLES, hold_scale=True)
    rng = np.random.default_rng(3)
    zr = lp.zr0.copy()
    n_node = 3 * f.n_nodes
    cols = prob.free_idx
    h_cols = np.flatnonzero((cols < n_node) & (cols % 3 == 2))
    zr[h_cols] += rng.normal(scale=2.0, size=h_cols.size)  # nodes off the surface by a few mm
    uv_cols = np.flatnonzero(cols < n_node)
    uv_cols = uv_cols[cols[uv_cols] % 3 != 2]
    # (u, v) off the grid's lines, which lie on the surface's knots (degree 2: second derivatives jump there)
    # and on the domain's edges (positions clamp there)
    zr[uv_cols] = np.clip(zr[uv_cols] + rng.uniform(-2e-3, 2e-3, uv_cols.size), lp.lower[uv_cols] + 2e-3,
                          lp.upper[uv_cols] - 2e-3)
    zr[-1] += 0.3
    for which in (2, 0):  # constraints c and A, then residuals r and J
        def part(x, which=which):
            out = lp.fun(x)
            return out[which], out[which + 1]
        scale = max(1.0, float(np.abs(lp.fun(zr)[which + 1]).max()))
        assert check_jacobian(part, zr, h=1e-6) < 1e-6 * scale
    # values() gives the same numbers as fun() without Jacobians
    r, _, c, _ = lp.fun(zr)
    rv, cv = lp.values(zr)
    assert np.allclose(r, rv, rtol=0, atol=1e-12) and np.allclose(c, cv, rtol=0, atol=1e-12)
    # with the nodes' movement in the objective: its rows too, and again the same values
    moving = lifted_problem(prob, terms, z, clus.assignment, tol=0.1, angles=ANGLES, hold_scale=True,
                            movement_weight=0.7)
    r_m, jac_m = moving.fun(zr)[:2]
    assert r_m.size == r.size + 3 * f.n_nodes and np.array_equal(r_m[:r.size], r)
    assert np.abs(r_m[r.size:]).max() > 0.1  # the perturbed nodes have moved from the start

    def residuals(x):
        return moving.fun(x)[:2]
    assert check_jacobian(residuals, zr, h=1e-6) < 1e-6 * max(1.0, float(np.abs(jac_m).max()))
    assert np.allclose(r_m, moving.values(zr)[0], rtol=0, atol=1e-12)


def test_lifted_pass_meets_the_band_with_the_envelope_and_the_scale(thesis):
    """Hex 10 x 10 cells of the thesis surface, raw grid (strut lengths 62 mm apart), K = 2, free boundary: the
    pass brings every strut within its band, keeps every node angle in the envelope and every cell unfolded,
    and moves the targets' strut-weighted mean by at most SCALE_SHARE."""
    f = hf.tessellate(thesis, cells=(10, 10))
    clus = solve._initial_clustering(metrics.strut_lengths(f), 2, 0.1, "kmeans", None)
    out = solve._lifted(f, thesis, clus, boundary="free", held_targets=np.zeros(clus.k, dtype=bool), tol=0.1,
                        angles=ANGLES, max_iter=400)
    x, uv, tg, assign, info = out
    rec = info["stages"][0]["interior_point"]
    assert rec["reason"].startswith("solved") and rec["tau_start"] > 10.0
    assert not any(r["on_surface"] for r in rec["rounds"])  # the scale is bounded: no round on the surface
    assert rec["band"] == pytest.approx(0.05) and rec["band"] + rec["tau"] < 0.1
    g = f.with_nodes(x, uv)
    err = np.abs(metrics.strut_lengths(g) - tg[assign])
    assert err.max() <= rec["band"] + max(rec["tau"], 0.0) + 1e-9
    q = metrics.quality(g, thesis, ANGLES)
    assert q["ok"] and q["inverted_cells"] == 0 and q["self_intersecting_cells"] == 0
    share = np.bincount(assign, minlength=tg.size) / assign.size
    assert abs(share @ tg / (share @ clus.targets) - 1.0) <= SCALE_SHARE + 1e-9
    assert rec["scale_share"] == SCALE_SHARE
    assert np.any(np.abs(tg - clus.targets) > 0.1)  # the targets moved with the nodes


def test_lifted_pass_needs_a_start_inside_the_envelope(thesis, seed_frame):
    """The seed grid has node angles down to about 43 degrees: no strictly feasible start, no pass."""
    clus = solve._initial_clustering(metrics.strut_lengths(seed_frame), 3, 0.1, "kmeans", None)
    assert solve._lifted(seed_frame, thesis, clus, boundary="slide", held_targets=np.zeros(clus.k, dtype=bool),
                         tol=0.1, angles=ANGLES, max_iter=10) is None


def _lifted(frame, surface, k, boundary):
    clus = solve._initial_clustering(metrics.strut_lengths(frame), k, 0.1, "kmeans", None)
    x, uv, tg, assign, info = solve._lifted(frame, surface, clus, boundary=boundary,
                                            held_targets=np.zeros(clus.k, dtype=bool), tol=0.1, angles=ANGLES,
                                            max_iter=400)
    g = frame.with_nodes(x, uv)
    return g, np.abs(metrics.strut_lengths(g) - tg[assign]), info["stages"][0]["interior_point"]


def test_lifted_pass_from_the_surface_stays_on_it_where_the_bands_allow(thesis):
    """Hex 10 x 10 cells, raw grid, K = 2 slide: the bands can be met on the surface, so the pass ends in its
    first round, over (u, v) alone: every node exactly on the surface, every strut within its band."""
    f = hf.tessellate(thesis, cells=(10, 10))
    g, err, rec = _lifted(f, thesis, 2, "slide")
    assert rec["on_surface"] and len(rec["rounds"]) == 1 and rec["tau"] <= TAU_DONE * 0.1
    assert rec["rounds"][0]["movement_weight"] == 0.0  # a raw grid's lengths are far from their targets
    assert err.max() <= rec["band"] + max(rec["tau"], 0.0) + 1e-9
    assert thesis.closest_point(g.nodes)[2].max() < 1e-9
    assert metrics.quality(g, thesis, ANGLES)["ok"]


@pytest.fixture(scope="module")
def relaxed_10x10(thesis):
    """Hex 10 x 10 relaxed (slide, a degree inside the envelope): its lengths nearly fit three targets."""
    return hf.relax(hf.tessellate(thesis, cells=(10, 10)), thesis, "equalize", "slide", angles=(61.0, 164.0)).frame


def test_the_surface_round_keeps_a_relaxed_frame_near_its_start(thesis, relaxed_10x10, monkeypatch):
    """Hex 10 x 10 relaxed (slide, a degree inside the envelope), K = 3 slide: its lengths nearly fit their
    targets, so the round on the surface also weighs the nodes' movement. It meets the bands there with the
    nodes moved less than a fifth as far as without the term (measured: 2.3 mm against 37.9 mm on ~120 mm
    struts), every strut within its band, which is narrower than the plain rounds' so that each class spans at
    most 0.95 tol: as many variations at tol as targets, though the lengths use their band."""
    f = relaxed_10x10
    clus = solve._initial_clustering(metrics.strut_lengths(f), 3, 0.1, "kmeans", None)
    assert solve._fits_nearly(metrics.strut_lengths(f), clus)
    g, err, rec = _lifted(f, thesis, 3, "slide")
    assert rec["on_surface"] and len(rec["rounds"]) == 1
    assert rec["rounds"][0]["movement_weight"] == pytest.approx(np.sqrt(solve._MOVEMENT / f.n_nodes))
    assert err.max() <= rec["band"] + max(rec["tau"], 0.0) + 1e-9 and rec["band"] + rec["tau"] <= 0.1
    assert rec["band"] == pytest.approx(MOVING_BAND_SHARE * 0.1) and rec["tau"] <= MOVING_TAU_DONE * 0.1
    lengths = metrics.strut_lengths(g)
    spans = [np.ptp(lengths[clus.assignment == j]) for j in range(clus.k)]
    assert max(spans) <= 0.95 * 0.1 and metrics.variations(lengths, 0.1) <= clus.k
    assert thesis.closest_point(g.nodes)[2].max() < 1e-9 and metrics.quality(g, thesis, ANGLES)["ok"]
    monkeypatch.setattr(solve, "_MOVEMENT", 0.0)
    g_far, _, rec_far = _lifted(f, thesis, 3, "slide")
    assert rec_far["on_surface"] and rec_far["rounds"][0]["movement_weight"] == 0.0
    moved = np.linalg.norm(g.nodes - f.nodes, axis=1).mean()
    assert moved < 0.2 * np.linalg.norm(g_far.nodes - f.nodes, axis=1).mean()


def _surface_pass_inputs(f, thesis):
    """The pass's inputs for ``f`` with K = 3 slide, and the surface's problem."""
    clus, prob, terms, z = _setup(f, thesis, 3, "slide")
    on = solve._Problem(f, thesis, clus.k, "slide", np.zeros(clus.k, dtype=bool), True)
    kw = {"tol": 0.1, "angles": ANGLES, "max_iter": 400, "hold_scale": False, "surface_prob": on}
    return clus, prob, terms, z, kw


def test_a_surface_round_that_misses_with_the_movement_term_is_run_again_from_its_end_more_lightly(
        thesis, relaxed_10x10):
    """Hex 10 x 10 relaxed, K = 3 slide, the movement weighed 0.3 (against 0.11 as _lifted would weigh it):
    that round ends with tau above its goal (measured 0.023 mm in 29 iterations), so it runs again from its end
    with the weight squared times MOVEMENT_RETRY, which meets the goal on the surface (0.0025 mm in 13) with the
    nodes still near the start (2.3 mm on average against 37.9 mm without the term). (Measured on the
    relaxation of session 23; the relaxation of session 21 needed 0.21 for the same path.)"""
    f = relaxed_10x10
    clus, prob, terms, z, kw = _surface_pass_inputs(f, thesis)
    z_end, rec = lifted_pass(prob, terms, z, clus.assignment, surface_movement=0.3, **kw)
    first, retry = rec["rounds"]
    assert first["on_surface"] and first["movement_weight"] == 0.3 and first["tau"] > MOVING_TAU_DONE * 0.1
    assert retry["on_surface"] and retry["movement_weight"] == pytest.approx(0.3 * np.sqrt(MOVEMENT_RETRY))
    assert rec["on_surface"] and retry["tau"] <= MOVING_TAU_DONE * 0.1
    uvh, tg = prob.split(z_end)
    g = f.with_nodes(thesis.evaluate(uvh[:, 0], uvh[:, 1]), uvh[:, :2])
    lengths = metrics.strut_lengths(g)
    assert np.abs(lengths - tg[clus.assignment]).max() <= (MOVING_BAND_SHARE + MOVING_TAU_DONE) * 0.1
    assert metrics.variations(lengths, 0.1) <= clus.k and metrics.quality(g, thesis, ANGLES)["ok"]
    uvh_p = prob.split(lifted_pass(prob, terms, z, clus.assignment, **kw)[0])[0]  # without the term
    moved = np.linalg.norm(g.nodes - f.nodes, axis=1).mean()
    far = np.linalg.norm(thesis.evaluate(uvh_p[:, 0], uvh_p[:, 1]) - f.nodes, axis=1).mean()
    assert moved < 0.2 * far


def test_a_surface_round_whose_retry_misses_too_is_run_again_without_it(thesis, relaxed_10x10, monkeypatch):
    """Hex 10 x 10 relaxed, K = 3 slide, the movement weighed 0.3 and its retry as heavily (MOVEMENT_RETRY 1):
    the retry ends where the first round did, above the goal (measured 0.0233 mm both), and a round on the
    surface without the term follows from the start, with the same bits as the pass without the term."""
    f = relaxed_10x10
    clus, prob, terms, z, kw = _surface_pass_inputs(f, thesis)
    z_plain, rec_plain = lifted_pass(prob, terms, z, clus.assignment, **kw)
    monkeypatch.setattr(solve_lifted, "MOVEMENT_RETRY", 1.0)
    z_end, rec = lifted_pass(prob, terms, z, clus.assignment, surface_movement=0.3, **kw)
    first, retry, *after = rec["rounds"]
    assert first["movement_weight"] == retry["movement_weight"] == 0.3
    assert min(first["tau"], retry["tau"]) > MOVING_TAU_DONE * 0.1
    assert after == rec_plain["rounds"] and len(after) == 1 and rec["on_surface"]
    assert np.array_equal(z_end, z_plain)


def test_a_surface_round_that_misses_far_with_the_movement_term_is_run_again_without_it(thesis, relaxed_10x10):
    """Hex 10 x 10 relaxed, K = 3 slide, the movement weighed far too heavily (6 against 0.11 as _lifted would
    weigh it): that round ends with tau above tol (measured 0.98 mm), so no retry runs; a round on the surface
    without the term follows from the start, with the same bits as the pass without the term."""
    f = relaxed_10x10
    clus, prob, terms, z, kw = _surface_pass_inputs(f, thesis)
    z_plain, rec_plain = lifted_pass(prob, terms, z, clus.assignment, **kw)
    z_end, rec = lifted_pass(prob, terms, z, clus.assignment, surface_movement=6.0, **kw)
    first, *after = rec["rounds"]
    assert first["movement_weight"] == 6.0 and first["on_surface"] and first["tau"] > MOVEMENT_RETRY_WITHIN * 0.1
    assert after == rec_plain["rounds"] and len(after) == 1 and rec["on_surface"]
    assert np.array_equal(z_end, z_plain)


def test_lifted_pass_leaves_the_surface_where_the_bands_need_it(thesis):
    """Hex 6 x 6 cells, K = 1 slide: one length does not fit the doubly curved surface with the boundary on its
    edges, so the round on the surface leaves tau far above its goal, and the rounds off the surface then run
    from the start exactly as without the surface round, bringing every strut within the tolerance with nodes
    off the surface."""
    f = hf.tessellate(thesis, cells=(6, 6))
    clus, prob, terms, z = _setup(f, thesis, 1, "slide")
    on = solve._Problem(f, thesis, clus.k, "slide", np.zeros(clus.k, dtype=bool), True)
    kw = {"tol": 0.1, "angles": ANGLES, "max_iter": 400, "hold_scale": False}
    z_plain, rec_plain = lifted_pass(prob, terms, z, clus.assignment, **kw)
    z_end, rec = lifted_pass(prob, terms, z, clus.assignment, surface_prob=on, **kw)
    first, *after = rec["rounds"]
    assert first["on_surface"] and first["tau"] > 10 * 0.1 and not rec["on_surface"]
    assert after == rec_plain["rounds"] and np.array_equal(z_end, z_plain)
    assert rec["iterations"] == first["iterations"] + rec_plain["iterations"]
    uvh, tg = prob.split(z_end)
    g = f.with_nodes(st.positions(thesis, uvh, derivatives=False)[0], uvh[:, :2])
    assert rec["band"] + rec["tau"] < 0.1
    assert np.abs(metrics.strut_lengths(g) - tg[clus.assignment]).max() <= rec["band"] + max(rec["tau"], 0.0) + 1e-9
    assert thesis.closest_point(g.nodes)[2].max() > 1.0
    assert metrics.quality(g, thesis, ANGLES)["ok"]
