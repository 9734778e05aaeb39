"""The primal-dual interior-point engine on problems with known answers."""

import logging
import re

import numpy as np
import pytest
import scipy.sparse as sp

from hexframe.interior import IPSettings, interior_point


def _disk(point: np.ndarray):
    """min 1/2 |x - point|^2 subject to |x|^2 <= 1 and x_0 >= -0.5: residuals x - point, one quadratic and one
    linear constraint."""

    def fun(x):
        c = np.array([x @ x, x[0]])
        a = sp.csr_matrix(np.vstack([2.0 * x, np.eye(x.size)[0]]))
        return x - point, sp.identity(x.size, format="csr"), c, a

    return fun, np.array([-np.inf, -0.5]), np.array([1.0, np.inf])


@pytest.mark.parametrize("solver", ["ldl", "cholmod"])
def test_projection_onto_a_disk(solver):
    point = np.array([3.0, 4.0, 0.0])
    fun, lo, hi = _disk(point)
    res = interior_point(fun, np.zeros(3), lo, hi, settings=IPSettings(solver=solver, mu_min=1e-12))
    assert res.converged
    np.testing.assert_allclose(res.x, point / 5.0, atol=1e-5)
    assert res.x @ res.x < 1.0  # strictly inside all along


def test_inactive_constraints_leave_the_unconstrained_answer():
    point = np.array([0.2, -0.1, 0.3])
    fun, lo, hi = _disk(point)
    res = interior_point(fun, np.zeros(3), lo, hi, settings=IPSettings(mu_min=1e-12))
    np.testing.assert_allclose(res.x, point, atol=1e-6)


def test_the_linear_lower_bound_is_held():
    point = np.array([-3.0, 0.1, 0.0])  # nearest disk point has x_0 < -0.5: the lower bound binds
    fun, lo, hi = _disk(point)
    res = interior_point(fun, np.zeros(3), lo, hi, settings=IPSettings(mu_min=1e-12))
    assert res.x[0] == pytest.approx(-0.5, abs=1e-5)
    assert res.x[1] == pytest.approx(0.1, abs=1e-5)


def test_box_bounds_hold_variables_on_them():
    point = np.array([3.0, 4.0, 0.0])
    fun, lo, hi = _disk(point)
    res = interior_point(fun, np.zeros(3), lo, hi, lower=np.full(3, -1.0), upper=np.array([0.1, 1.0, 1.0]),
                         settings=IPSettings(mu_min=1e-12))
    assert res.x[0] == pytest.approx(0.1, abs=1e-9)
    assert res.x[1] == pytest.approx(np.sqrt(1.0 - 0.01), abs=1e-4)


def test_history_and_callback_follow_the_cost():
    fun, lo, hi = _disk(np.array([3.0, 4.0, 0.0]))
    seen = []
    res = interior_point(fun, np.zeros(3), lo, hi, callback=lambda i, cost: seen.append((i, cost)))
    assert [c for _, c in seen] == res.history[1:]
    assert res.cost == pytest.approx(0.5 * float(res.residuals @ res.residuals))


def test_an_infeasible_start_is_refused():
    fun, lo, hi = _disk(np.ones(3))
    with pytest.raises(ValueError, match="strictly inside"):
        interior_point(fun, np.full(3, 2.0), lo, hi)


def test_a_curvature_model_speeds_up_a_curved_active_constraint():
    """The disk's constraint |x|^2 <= 1 has Hessian 2 I: with the multiplier's curvature in the matrix (as
    G^T G, G = sqrt(2 |y|) I) the projection converges in fewer iterations, to the same point."""
    point = np.array([3.0, 4.0, 0.0])
    fun, lo, hi = _disk(point)
    cfg = IPSettings(mu_min=1e-12)
    plain = interior_point(fun, np.zeros(3), lo, hi, settings=cfg)
    curved = interior_point(fun, np.zeros(3), lo, hi, settings=cfg,
                            curvature=lambda x, y: sp.identity(3, format="csr") * np.sqrt(2.0 * abs(y[0])))
    np.testing.assert_allclose(curved.x, point / 5.0, atol=1e-6)
    assert curved.iterations < plain.iterations


def test_trial_values_without_jacobians_give_the_same_run():
    point = np.array([3.0, 4.0, 0.0])
    fun, lo, hi = _disk(point)
    calls = []

    def values(x):
        calls.append(x)
        r, _, c, _ = fun(x)
        return r, c

    plain = interior_point(fun, np.zeros(3), lo, hi)
    lean = interior_point(fun, np.zeros(3), lo, hi, values=values)
    assert calls  # the line search used it
    np.testing.assert_array_equal(lean.x, plain.x)
    assert lean.iterations == plain.iterations and lean.history == plain.history


def _damping_trace(caplog, damping: str) -> tuple[list[float], list[float]]:
    """The damping and step length of every iteration of a projection onto a half-space from just inside it,
    with linear residuals and constraint (the Gauss-Newton model is exact): only the fraction to the boundary
    cuts the steps."""
    point = np.array([-3.0, 0.1, 0.0])

    def fun(x):
        return x - point, sp.identity(3, format="csr"), x[:1].copy(), sp.csr_matrix(np.eye(3)[:1])

    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="hexframe"):
        res = interior_point(fun, np.array([-0.45, 0.0, 0.0]), np.array([-0.5]), np.array([np.inf]),
                             settings=IPSettings(mu0=1e-4, mu_min=1e-12, damping=damping))
    assert res.converged
    np.testing.assert_allclose(res.x, [-0.5, 0.1, 0.0], atol=1e-6)
    lines = [m for m in caplog.messages if m.startswith("IP ") and "damping" in m]
    return ([float(re.search(r"damping ([\d.e+-]+)", m).group(1)) for m in lines],
            [float(re.search(r"step ([\d.e+-]+),", m).group(1)) for m in lines])


def test_search_damping_ignores_steps_cut_by_the_boundary_alone(caplog):
    """"step" raises the damping whenever a step is shorter than 1, "search" only when the line search refused
    a trial point: here none is refused, so its damping only falls."""
    lam0 = IPSettings().lam0
    lam_step, steps = _damping_trace(caplog, "step")
    lam_search, _ = _damping_trace(caplog, "search")
    assert min(steps) < 0.1  # the fraction to the boundary did cut
    assert max(lam_step) > lam0
    assert max(lam_search) < lam0


def test_unknown_damping_rule_is_refused():
    fun, lo, hi = _disk(np.array([3.0, 4.0, 0.0]))
    with pytest.raises(ValueError, match="damping"):
        interior_point(fun, np.zeros(3), lo, hi, settings=IPSettings(damping="trust"))
