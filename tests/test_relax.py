"""Relaxation on the surface: the seed's D_R() against a line-by-line transcription, equalize invariants,
analytic derivatives, settings, and the thesis case's quality bars."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import hexframe as hf
from hexframe import metrics
from hexframe.optim import check_jacobian
from hexframe.surface import examples

relax_mod = sys.modules["hexframe.relax"]


# ------------------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def thesis():
    srf = hf.load_surface("thesis")
    return srf, hf.tessellate(srf, layout="thesis", num=50)


@pytest.fixture(scope="module")
def thesis_results(thesis):
    srf, frame = thesis
    return {b: hf.relax(frame, srf, "equalize", b) for b in ("fixed", "slide", "free")}


def _regular_plane(nu: int = 4, nv: int = 4, side: float = 100.0):
    """A plane whose aspect matches the hex lattice, so the hex layout's struts all have length ``side``."""
    srf = examples.plane((nu * np.sqrt(3.0) * side, (1.5 * nv + 0.5) * side))
    return srf, hf.tessellate(srf, cells=(nu, nv))


def _on_surface(srf, frame, atol=1e-6):
    dist = srf.closest_point(frame.nodes)[2]
    assert dist.max() < atol
    np.testing.assert_allclose(frame.nodes, srf.evaluate(frame.uv[:, 0], frame.uv[:, 1]), atol=1e-9)


# ------------------------------------------------------------------------------------------------ thesis method
def _d_r_transcription(srf, frame, sweeps):
    """Appendix IV, D_R(), line by line, repeated as the seed's draw loop repeats it (display() in between).

    ``nodes[p][q]`` holds (u, v) and pos; calcLength(p, q) gives L1..L3, the distances from node (p, q) to
    (p-1, q-1), (p, q+1), (p+1, q-1) at the positions display() last computed.
    """
    num = frame.params["num"]
    uv = {tuple(g): [float(frame.uv[i, 0]), float(frame.uv[i, 1])] for i, g in enumerate(frame.grid.tolist())}
    pos = {k: srf.evaluate([v[0]], [v[1]])[0] for k, v in uv.items()}
    for _ in range(sweeps):
        for p in range(1, num - 1):
            for q in range((p % 2) * 2 + 1, num - 1, 4):
                if p > 1 and p < num - 2 and q < num - 3 and q > 0:
                    n1, n2, n3 = (p - 1, q - 1), (p, q + 1), (p + 1, q - 1)
                    L1 = float(np.linalg.norm(pos[(p, q)] - pos[n1]))
                    L2 = float(np.linalg.norm(pos[(p, q)] - pos[n2]))
                    L3 = float(np.linalg.norm(pos[(p, q)] - pos[n3]))
                    average_u = (uv[n1][0] * L1 + uv[n2][0] * L2 + uv[n3][0] * L3) / (L1 + L2 + L3)
                    average_v = (uv[n1][1] * L1 + uv[n2][1] * L2 + uv[n3][1] * L3) / (L1 + L2 + L3)
                    uv[(p, q)] = [average_u, average_v]
        keys = list(uv)  # display(): calcpos() of every node (one batched evaluation)
        xyz = srf.evaluate(np.array([uv[k][0] for k in keys]), np.array([uv[k][1] for k in keys]))
        pos = dict(zip(keys, xyz, strict=True))
    return np.array([uv[tuple(g)] for g in frame.grid.tolist()])


def test_thesis_method_matches_transcription():
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, layout="thesis", num=18)
    res = hf.relax(frame, srf, "thesis", max_iter=40, xtol=1e-300)  # exactly 40 sweeps
    assert res.report["iterations"] == 40 and not res.report["converged"]
    oracle = _d_r_transcription(srf, frame, sweeps=40)
    np.testing.assert_allclose(res.frame.uv, oracle, atol=1e-12)
    # only the loop's nodes move; the "second" node (p, q+1) of each pair and the boundary never do
    moved = np.any(res.frame.uv != frame.uv, axis=1)
    p, q = frame.grid[:, 0], frame.grid[:, 1]
    first = (q - (p % 2) * 2 - 1) % 4 == 0
    assert not np.any(moved & ~first)
    assert not np.any(moved & frame.boundary)
    assert moved.sum() == res.report["moved_nodes"] > 0


def test_thesis_method_thesis_case(thesis):
    srf, frame = thesis
    res = hf.relax(frame, srf, "thesis")
    rep = res.report
    assert rep["before"]["variations"] == 427
    assert rep["after"]["variations"] < rep["before"]["variations"]
    assert rep["converged"]
    _on_surface(srf, res.frame)
    np.testing.assert_array_equal(res.frame.nodes[frame.boundary], frame.nodes[frame.boundary])
    json.dumps(rep)


def test_thesis_method_needs_the_seed_grid():
    srf = hf.load_surface("thesis")
    with pytest.raises(hf.SettingsError, match="layout 'thesis'"):
        hf.relax(hf.tessellate(srf, cells=(6, 6)), srf, "thesis")


# ------------------------------------------------------------------------------------------------ equalize
def test_plane_regular_grid_stays_regular():
    srf, frame = _regular_plane()
    before = metrics.strut_lengths(frame)
    assert np.ptp(before) < 1e-9  # the start is already a regular honeycomb
    for boundary in ("fixed", "slide", "free"):
        res = hf.relax(frame, srf, "equalize", boundary)
        lengths = metrics.strut_lengths(res.frame)
        assert np.ptp(lengths) < 1e-6, boundary
        assert res.report["envelope_ok"]
        assert res.movement.max() < 1e-6


def test_cylinder_near_uniform():
    srf = examples.cylinder(radius=1000.0, sweep_deg=120.0, length=2000.0)
    frame = hf.tessellate(srf, cells=(6, 6))
    res = hf.relax(frame, srf, "equalize", "slide")
    before, after = res.report["before"], res.report["after"]
    assert before["std"] > 2.0
    assert after["std"] < 0.05 * before["std"]
    assert res.report["envelope_ok"]
    _on_surface(srf, res.frame)


def test_fixed_and_sliding_boundary_invariants():
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, cells=(5, 6))
    fixed = hf.relax(frame, srf, "equalize", "fixed")
    np.testing.assert_array_equal(fixed.frame.uv[frame.boundary], frame.uv[frame.boundary])
    np.testing.assert_array_equal(fixed.frame.nodes[frame.boundary], frame.nodes[frame.boundary])
    slide = hf.relax(frame, srf, "equalize", "slide")
    held = relax_mod.held_parameters(frame, srf, "slide")
    assert held[frame.boundary].any(axis=1).all() and not held[~frame.boundary].any()
    np.testing.assert_array_equal(slide.frame.uv[held], frame.uv[held])  # each stays on its iso-line
    corners = held.all(axis=1)
    assert 2 <= corners.sum() <= 4  # the brick-wall lattice has nodes at two or four domain corners
    assert np.any(slide.frame.uv[frame.boundary & ~corners] != frame.uv[frame.boundary & ~corners])
    for res in (fixed, slide):
        assert res.report["envelope_ok"] and metrics.quality(res.frame, srf)["ok"]
        _on_surface(srf, res.frame)


def test_thesis_slide_iso_lines(thesis):
    srf, frame = thesis
    held = relax_mod.held_parameters(frame, srf, "slide")
    p, q = frame.grid[:, 0], frame.grid[:, 1]
    b = frame.boundary
    np.testing.assert_array_equal(held[:, 0], b & ((p == p.min()) | (p == p.max())))
    np.testing.assert_array_equal(held[:, 1], b & ((q == q.min()) | (q == q.max())))
    assert held[b].any(axis=1).all()


def test_inputs_not_mutated():
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, cells=(4, 4))
    copies = {k: np.array(getattr(frame, k)) for k in ("nodes", "uv", "struts", "cells", "boundary")}
    ctrl = np.array(srf.control_points)
    hf.relax(frame, srf, "equalize", "free")
    thesis_frame = hf.tessellate(srf, layout="thesis", num=10)
    grid = np.array(thesis_frame.grid)
    hf.relax(thesis_frame, srf, "thesis")
    np.testing.assert_array_equal(thesis_frame.grid, grid)
    for k, v in copies.items():
        np.testing.assert_array_equal(getattr(frame, k), v)
    np.testing.assert_array_equal(srf.control_points, ctrl)


def test_analytic_derivatives_match_finite_differences():
    srf = examples.cylinder(radius=1000.0, sweep_deg=90.0, length=1500.0)
    frame = hf.tessellate(srf, cells=(4, 5))
    held = relax_mod.held_parameters(frame, srf, "slide")
    prob = relax_mod._problem(frame, srf, held, (60.0, 165.0), None, 0.5)
    x = np.append(frame.uv[prob.free], prob.scale * 1.1)
    rng = np.random.default_rng(1)
    x[:-1] += rng.normal(0.0, 2e-3, x.size - 1)
    assert prob.strictly_inside(x)
    # the interior point's residuals and constraints (lengths with the common length; angles and corner turns)
    r, jac, c, a = prob.constrained(x)
    assert check_jacobian(lambda z: prob.constrained(z)[:2], x, h=1e-7) < 1e-5 * np.abs(jac).max()
    assert check_jacobian(lambda z: prob.constrained(z)[2:], x, h=1e-7) < 1e-5 * np.abs(a).max()
    lo, hi = prob.constraint_bounds()
    assert c.shape == lo.shape == hi.shape and np.all((c > lo) & (c < hi))
    # with a target length, the same lengths without the common length's column
    fixed = relax_mod._problem(frame, srf, held, (60.0, 165.0), 300.0, 0.5)
    assert check_jacobian(lambda z: fixed.constrained(z)[:2], x[:-1], h=1e-7) < 1e-5 * np.abs(jac).max()
    # hinges of the feasibility phase, with an envelope narrow enough that they are active
    tight = relax_mod._problem(frame, srf, held, (115.0, 125.0), None, 0.5)
    rf, jf = tight.feasibility(x)
    assert np.count_nonzero(rf) > 0
    assert check_jacobian(tight.feasibility, x, h=1e-8) < 1e-4 * np.abs(jf).max()
    # the lifted feasibility problem (node parameters and the shared violation t)
    z = np.append(x[:-1], 0.3)
    rl, jl, cl, al = tight.lifted(z)
    assert check_jacobian(lambda w: tight.lifted(w)[:2], z, h=1e-7) < 1e-5 * np.abs(jl).max()
    assert check_jacobian(lambda w: tight.lifted(w)[2:], z, h=1e-7) < 1e-5 * np.abs(al).max()
    lo_l, hi_l = tight.lifted_bounds()
    assert cl.shape == lo_l.shape == hi_l.shape
    assert np.all(cl > lo_l) and np.all(cl < hi_l)  # t = 0.3 rad exceeds every violation of [115, 125] here
    assert not np.all(tight.lifted(np.append(x[:-1], 0.0))[2] > lo_l)


def test_curvature_model_is_the_weighted_length_hessian_on_a_plane():
    """On a plane the positions are linear in (u, v), so G^T G (relax's model of the length residuals'
    curvature) is exactly sum_s |r_s| d2 r_s over the node parameters (finite differences of the analytic
    Jacobian); the common length's couplings are left out of the model."""
    srf = examples.plane((300.0, 200.0))
    frame = hf.tessellate(srf, cells=(3, 3))
    prob = relax_mod._problem(frame, srf, relax_mod.held_parameters(frame, srf, "fixed"), (60.0, 165.0), None, 0.5)
    rng = np.random.default_rng(2)
    x = np.append(prob.uv0[prob.free] + rng.normal(0.0, 0.01, int(prob.free.sum())), prob.scale * 0.9)
    r, jac = prob.constrained(x)[:2]
    nodes = prob.n_var - 1
    h = 1e-6
    hess = np.zeros((r.size, nodes, nodes))  # d2 r_s / dx_i dx_j
    for j in range(nodes):
        e = np.zeros(x.size)
        e[j] = h
        hess[:, :, j] = ((prob.constrained(x + e)[1] - prob.constrained(x - e)[1]).toarray()[:, :nodes]) / (2 * h)
    want = np.einsum("s,sij->ij", np.abs(r), 0.5 * (hess + hess.transpose(0, 2, 1)))
    g = prob.curvature(x).toarray()
    assert g.shape == (2 * frame.n_struts, prob.n_var) and not np.any(g[:, -1])
    np.testing.assert_allclose((g.T @ g)[:nodes, :nodes], want, atol=1e-6 * np.abs(want).max())


def test_target_length():
    srf, frame = _regular_plane()
    res = hf.relax(frame, srf, "equalize", "free", target_length=95.0)
    lengths = metrics.strut_lengths(res.frame)
    assert abs(lengths.mean() - 95.0) < 1.0
    assert res.report["common_length"] == 95.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "dynamic"},
        {"boundary": "loose"},
        {"angles": (170, 60)},
        {"angles": (-5, 165)},
        {"angles": (60,)},
        {"angles": "wide"},
        {"tol": 0},
        {"target_length": -1.0},
        {"max_iter": 0},
        {"method": "thesis", "boundary": "slide"},
        {"linear_solver": "qr"},
        {"warm_starts": ()},
        {"warm_starts": (8.0, -1.0)},
        {"warm_starts": "8"},
        {"warm_starts": 8.0},
    ],
)
def test_bad_settings(kwargs):
    srf, frame = _regular_plane(2, 2)
    with pytest.raises(hf.SettingsError):
        hf.relax(frame, srf, **kwargs)


def test_callback_and_report_serialisable():
    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, cells=(4, 4))
    seen = []
    res = hf.relax(frame, srf, callback=lambda i, c: seen.append((i, c)))
    assert len(seen) == res.report["iterations"] > 0
    json.dumps(res.report)
    assert res.movement.shape == (frame.n_nodes,) and not res.movement.flags.writeable


def test_report_names_the_linear_solvers_and_pardiso_needs_mkl(monkeypatch):
    """The report says what factorised: LDL^T for the warm starts and CHOLMOD for the interior point at this
    size; PARDISO for the interior point from optim.PARDISO_FROM unknowns where MKL is installed."""
    from hexframe import optim, pardiso

    srf = hf.load_surface("thesis")
    frame = hf.tessellate(srf, cells=(4, 4))
    res = hf.relax(frame, srf)
    assert res.report["linear_solvers"] == {"warm_starts": "ldl", "interior_point": "cholmod"}
    monkeypatch.setattr(optim, "PARDISO_FROM", 10)
    moved = hf.relax(frame, srf)
    expected = "pardiso" if pardiso.available() else "cholmod"
    assert moved.report["linear_solvers"] == {"warm_starts": "ldl", "interior_point": expected}
    np.testing.assert_allclose(moved.frame.uv, res.frame.uv, atol=1e-6)  # the same relaxation either way
    monkeypatch.setattr(pardiso, "available", lambda: False)
    with pytest.raises(hf.SettingsError, match="MKL"):
        hf.relax(frame, srf, linear_solver="pardiso")


# ------------------------------------------------------------------------------------------------ thesis case bars
@pytest.mark.parametrize("boundary", ["fixed", "slide", "free"])
def test_thesis_case_envelope_and_invariants(thesis, thesis_results, boundary):
    srf, frame = thesis
    res = thesis_results[boundary]
    q = metrics.quality(res.frame, srf)
    assert q["ok"] and res.report["envelope_ok"]
    assert 60.0 <= q["angle_min"] and q["angle_max"] <= 165.0
    _on_surface(srf, res.frame)
    if boundary == "fixed":
        np.testing.assert_array_equal(res.frame.nodes[frame.boundary], frame.nodes[frame.boundary])
    assert res.report["after"]["std"] < res.report["before"]["std"]
    assert res.report["after"]["variations"] < res.report["before"]["variations"]


@pytest.mark.parametrize("boundary,std_bar,var_bar", [("slide", 1.0, 80), ("free", 0.1, 15)])
def test_thesis_case_quality_bar(thesis_results, boundary, std_bar, var_bar):
    """Issue 3's bar for slide (std <= 1 mm, <= 80 variations) and, with a free boundary, close to one length
    (measured 0.4013 mm / 37 and 8e-9 mm / 1; docs/relax.md). The free bound leaves room for round-off: the
    path is sensitive to it (the barrier phases before the interior point gave 0.003 mm / 1, and a different
    LDL^T ordering there 0.038 mm / 7)."""
    after = thesis_results[boundary].report["after"]
    assert after["std"] <= std_bar and after["variations"] <= var_bar


def test_report_gives_the_cells_area_and_a_free_boundary_shrinks_it(thesis, thesis_results):
    """before / after carry the cells' total area; the fixed boundary keeps the drawn frame's extent (within a
    few per cent), the free one reaches one length by shrinking (measured: 46.02 mm struts against a drawn mean
    of 51.12 mm, 86 % of the drawn area)."""
    srf, frame = thesis
    drawn = float(metrics.cell_areas(frame.nodes, frame.cells).sum())
    for boundary, res in thesis_results.items():
        rep = res.report
        assert rep["before"]["cell_area"] == pytest.approx(drawn, rel=1e-12)
        assert rep["after"]["cell_area"] == pytest.approx(
            float(metrics.cell_areas(res.frame.nodes, res.frame.cells).sum()), rel=1e-12)
        if boundary == "fixed":
            assert rep["after"]["cell_area"] == pytest.approx(drawn, rel=0.05)
    assert thesis_results["free"].report["after"]["cell_area"] < 0.95 * drawn


def test_thesis_case_fixed_reaches_measured_figures(thesis_results):
    """Fixed boundary: 3.235 mm / 155 variations measured (docs/relax.md); the variations bar (<= 200) is met.
    Other margins, schedules and a different LDL^T ordering gave up to 3.73 mm, hence the 3.8 mm bound."""
    after = thesis_results["fixed"].report["after"]
    assert after["std"] <= 3.8 and after["variations"] <= 200


@pytest.mark.xfail(strict=True, reason="bar not reached: fixed boundary std 3.164 mm (<= 3.0 asked); docs/relax.md")
def test_thesis_case_fixed_std_bar(thesis_results):
    assert thesis_results["fixed"].report["after"]["std"] <= 3.0


def test_a_failed_warm_start_is_recovered_by_the_interior_point(thesis):
    """Hex cells 15 x 30 on the thesis surface, free boundary: the folded-angle warm start turns cells over at
    the edge and its segment to the feasible point keeps little of the way; the interior point (its ratio-test
    damping) still reaches one length from there. Before that damping it ended at std 1.48 mm (95
    variations), and a retry with signed angles was what reached one length (removed in session 9: on 18
    relaxations it changed nothing at 0.1 mm, at twice the time)."""
    srf, _ = thesis
    frame = hf.tessellate(srf, cells=(15, 30))
    res = hf.relax(frame, srf, "equalize", "free")
    assert res.report["phases"][-1] == {"phase": "chosen warm start", "margin_deg": 8.0}
    assert res.report["envelope_ok"] and res.report["after"]["std"] < 1e-3 and res.report["after"]["variations"] == 1


def test_a_start_the_hinges_cannot_pull_inside_reaches_the_envelope_by_the_lifted_phase(thesis):
    """From the seed's D_R result the feasibility hinges stall on the fixed boundary (each Gauss-Newton step pushes
    angles they do not see out of the envelope: 45 iterations, std 11.99 mm, envelope not met); the lifted
    problem, every constraint in a barrier, reaches the envelope (22 iterations) and the run converges inside it
    (std 3.33 mm). Without the lifted phase the run must end outside, so the test sees the mechanism."""
    srf, frame = thesis
    start = hf.relax(frame, srf, "thesis").frame
    res = hf.relax(start, srf, "equalize", "fixed")
    assert [p["phase"] for p in res.report["phases"][:2]] == ["feasibility", "feasibility, lifted"]
    assert res.report["phases"][1]["violation"] < 0.0  # every constraint inside, with room to spare
    assert res.report["converged"] and res.report["envelope_ok"]
    assert res.report["after"]["std"] < 3.5
    np.testing.assert_array_equal(res.frame.uv[start.boundary], start.uv[start.boundary])
    _on_surface(srf, res.frame)
    hinges_only = hf.relax(start, srf, "equalize", "fixed", max_iter=40)  # all spent on the hinges
    assert [p["phase"] for p in hinges_only.report["phases"]] == ["feasibility"]
    assert not hinges_only.report["envelope_ok"] and not hinges_only.report["converged"]


def test_a_crawling_interior_point_lowers_mu_instead_of_running_to_its_cap(thesis):
    """From a 9-degree warm start the fixed thesis case's interior point crawled along active curved
    constraints (steps cut to ~1e-2, the merit lowered by 2e-5 of the cost per iteration) until the iteration
    cap: 312 iterations in all. A cut-back step that barely lowers the merit now counts as a solved barrier
    problem (IPSettings.stall_tol): 96 iterations, std 3.239 mm against 3.231 from the crawl."""
    srf, frame = thesis
    res = hf.relax(frame, srf, "equalize", "fixed", warm_starts=(9.0,))
    assert res.report["iterations"] <= 200
    assert res.report["envelope_ok"] and res.report["after"]["std"] <= 3.3


@pytest.mark.parametrize("boundary,target", [("fixed", None), ("free", None), ("slide", 47.0)])
def test_constrained_values_are_the_constrained_values_bit_for_bit(thesis, boundary, target):
    """The interior point's line search mixes the two: any difference would change its path."""
    import importlib

    relax_mod = importlib.import_module("hexframe.relax")
    srf, frame = thesis
    prob = relax_mod._problem(frame, srf, relax_mod.held_parameters(frame, srf, boundary), (60.0, 165.0), target,
                              0.5)
    x = prob.uv0[prob.free] + np.random.default_rng(1).uniform(-1e-3, 1e-3, int(prob.free.sum()))
    if target is None:
        x = np.append(x, 1.01 * prob.scale)
    r, _, c, _ = prob.constrained(x)
    r2, c2 = prob.constrained_values(x)
    assert np.array_equal(r, r2) and np.array_equal(c, c2)


def test_relax_result_repr_is_a_summary():
    """In a notebook the result shows its figures at a glance, not the whole report."""
    srf = hf.load_surface("thesis")
    f = hf.tessellate(srf, layout="thesis", num=12)
    r = hf.relax(f, srf, "equalize", "slide")
    text = repr(r)
    b, a = r.report["before"], r.report["after"]
    assert text.startswith(f"RelaxResult(frame={r.frame!r}, method='equalize', boundary='slide', ")
    assert f"std {b['std']:.4g} -> {a['std']:.4g}" in text and f"{b['variations']} -> {a['variations']}" in text
    assert f"converged={r.report['converged']}, {r.report['iterations']} iterations)" in text
    assert len(text) < 400 and "history" not in text and "movement" not in text


def test_furthest_inside_stays_inside_where_the_envelope_is_not_convex_along_the_segment():
    """The bisection finds the edge near a = 0.51 of a segment whose inside part is [0, 0.1) and (0.46, 0.51):
    0.9 of that (0.459) is outside, so the point returned is one of the smaller back-offs, strictly inside; a
    target inside is returned as is, and with nothing inside beyond the start, the start."""
    relax_module = sys.modules["hexframe.relax"]

    class Pocket:  # strictly_inside along the segment [0, 1] of the first coordinate
        def __init__(self, spans):
            self.spans = spans

        def strictly_inside(self, x):
            return any(a < x[0] < b for a, b in self.spans) or x[0] == 0.0

    start, target = np.zeros(2), np.array([1.0, 2.0])
    prob = Pocket([(0.0, 0.1), (0.46, 0.51)])
    point = relax_module._furthest_inside(prob, start, target)
    assert prob.strictly_inside(point) and 0.46 < point[0] < 0.51
    assert point[1] == pytest.approx(2.0 * point[0])  # on the segment
    assert relax_module._furthest_inside(Pocket([(0.0, 1.5)]), start, target) is target
    assert np.array_equal(relax_module._furthest_inside(Pocket([]), start, target), start)


def test_the_seed_grid_at_num_70_relaxes_with_a_sliding_boundary():
    """The warm start's end, pulled 0.9 of the way back towards the feasible point, left one node angle at
    59.91 degrees here, and the interior point refused to start (ValueError through relax and hexframe run)."""
    s = hf.load_surface("thesis")
    r = hf.relax(hf.tessellate(s, layout="thesis", num=70), s, "equalize", "slide")
    assert r.report["converged"] and r.report["envelope_ok"]
    assert r.report["after"]["std"] < 0.3 and r.report["after"]["variations"] < 40
