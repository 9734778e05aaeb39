"""Built-in surfaces: the thesis surface against a transcription of the seed's Appendix I/II code, and the exact
analytic patches (plane, cylinder, sphere, hypar, vault, dome)."""

import re

import numpy as np
import pytest

import hexframe as hf
from hexframe.errors import SurfaceError
from hexframe.surface import examples

# The seed's randSurface() and setHieght(), Appendix II, verbatim (with the seed's spelling).
APPENDIX_II = """
            ctrl_pts[i][j] = new PVector( u_spacing * i, 0, -v_spacing * j);
            setHieght( i, j, 2, 5, 3, 5, -1000 );
            setHieght( i, j, 2, 0, 3, 0, -800);
            setHieght( i, j, 2, 4, 3, 4, -300 );
            setHieght( i, j, 2, 1, 3, 1, -300);
            setHieght( i, j, 0, 3, 0, 2, 50);
            setHieght( i, j, 5, 3, 5, 2, 50);
            setHieght( i, j, 1, 3, 1, 2, -1050);
            setHieght( i, j, 4, 3, 4, 2, 800 );
            setHieght( i, j, 3, 3, 3, 2, 350);
            setHieght( i, j, 2, 3, 2, 2, -450);
"""
SEED_KNOTS = [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0]  # Appendix I's u_knots and v_knots


def processing_control_points(width=1000.0):
    """randSurface() run as written: Processing coordinates (x right, y DOWN, z toward the viewer)."""
    calls = [tuple(int(g) for g in m.groups())
             for m in re.finditer(r"setHieght\( i, j, (-?\d+), (-?\d+), (-?\d+), (-?\d+), (-?\d+)\s*\)", APPENDIX_II)]
    assert len(calls) == 10
    spacing = width / 3  # u_spacing = v_spacing = (width / 3)
    ctrl = np.zeros((6, 6, 3))
    for i in range(6):
        for j in range(6):
            ctrl[i, j] = (spacing * i, 0, -spacing * j)
            for a, b, c, d, height in calls:
                if (i == a and j == b) or (i == c and j == d):
                    ctrl[i, j] = (spacing * i, height, -spacing * j)
    return ctrl


def processing_to_ours(p):
    """Processing's frame is left-handed (x right, y down, z toward the viewer). Ours is right-handed and z-up:
    x = x, z = up = -y, and y = z cross x (pointing away from the viewer) = -z_processing."""
    return np.stack([p[..., 0], -p[..., 2], -p[..., 1]], axis=-1)


def seed_basisn(u, k, d, knots):
    """Appendix I's basisn(): the recursive Cox-de Boor formula with half-open degree-0 spans."""
    if d == 0:
        return 1.0 if knots[k] <= u < knots[k + 1] else 0.0
    b1 = seed_basisn(u, k, d - 1, knots) * (u - knots[k]) / (knots[k + d] - knots[k])
    b2 = seed_basisn(u, k + 1, d - 1, knots) * (knots[k + d + 1] - u) / (knots[k + d + 1] - knots[k + 1])
    return b1 + b2


def seed_calcpos(u, v, ctrl):
    """Node.calcpos(): sum over all control points of basis(u) basis(v) ctrl (non-rational)."""
    pos = np.zeros(3)
    for i in range(6):
        for j in range(6):
            pos += ctrl[i, j] * seed_basisn(u, i, 2, SEED_KNOTS) * seed_basisn(v, j, 2, SEED_KNOTS)
    return pos


def test_thesis_control_net_is_appendix_ii():
    srf = examples.thesis()
    want = processing_to_ours(processing_control_points())
    np.testing.assert_allclose(srf.control_points, want, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(srf.knots[0], SEED_KNOTS)
    np.testing.assert_array_equal(srf.knots[1], SEED_KNOTS)
    assert srf.degree == (2, 2) and srf.domain == ((0.25, 0.75), (0.25, 0.75)) and not srf.is_rational
    # spot checks by hand: setHieght(2, 5, 3, 5, -1000) lifts (2, 5) and (3, 5) 1000 mm UP (Processing y down)
    assert srf.control_points[2, 5, 2] == 1000.0 and srf.control_points[3, 5, 2] == 1000.0
    assert srf.control_points[4, 3, 2] == -800.0 and srf.control_points[0, 0, 2] == 0.0
    np.testing.assert_allclose(srf.control_points[5, 4, :2], [5000 / 3, 4000 / 3])


def test_mapping_is_the_handedness_flip_and_keeps_shape():
    p = processing_control_points().reshape(-1, 3)
    q = processing_to_ours(p)
    m = np.linalg.lstsq(p, q, rcond=None)[0]
    assert np.isclose(np.linalg.det(m), -1.0)  # a reflection: left-handed to right-handed, not a rotation
    d_p = np.linalg.norm(p[:, None] - p[None], axis=2)
    d_q = np.linalg.norm(q[:, None] - q[None], axis=2)
    np.testing.assert_allclose(d_q, d_p, atol=1e-9)  # distances (so strut lengths) are unchanged


def test_thesis_points_match_the_seed_nurbs_code():
    srf = examples.thesis()
    ctrl = processing_control_points()
    num = 50
    rng = np.random.default_rng(0)
    pq = rng.integers(0, num - 1, (60, 2))  # the seed's node (p, q); p = num - 1 lies outside the domain
    u = 0.25 + (0.75 - 0.25) * ((pq[:, 0] + 0.5) / (num - 1))
    v = 0.25 + (0.75 - 0.25) * (pq[:, 1] / (num - 1))
    seed = np.array([seed_calcpos(a, b, ctrl) for a, b in zip(u, v, strict=True)])
    np.testing.assert_allclose(srf.evaluate(u, v), processing_to_ours(seed), rtol=0, atol=1e-9)


@pytest.mark.parametrize("width", [500.0, 1000.0, 2400.0])
def test_thesis_width_parameter(width):
    srf = examples.thesis(width)
    np.testing.assert_allclose(srf.control_points, processing_to_ours(processing_control_points(width)), atol=1e-9)
    assert srf.control_points[:, :, 0].max() == pytest.approx(5 * width / 3)


@pytest.mark.parametrize("width", [0.0, -1.0, float("nan"), float("inf")])
def test_thesis_bad_width(width):
    with pytest.raises(SurfaceError, match="thesis: width must be a positive number"):
        examples.thesis(width)


# ---------------------------------------------------------------------- analytic surfaces
def _grid(srf, n=41):
    (u0, u1), (v0, v1) = srf.domain
    uu, vv = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    return uu.ravel(), vv.ravel()


@pytest.mark.parametrize("degree", [(1, 1), (2, 3), (4, 1)])
def test_plane(degree):
    srf = examples.plane((1200.0, 700.0), degree=degree)
    u, v = _grid(srf)
    p = srf.evaluate(u, v)
    np.testing.assert_allclose(p, np.column_stack([1200 * u, 700 * v, 0 * u]), atol=1e-9)
    np.testing.assert_allclose(srf.normal(u, v), np.tile([0, 0, 1.0], (u.size, 1)), atol=1e-12)


@pytest.mark.parametrize("sweep", [30.0, 90.0, 120.0, 200.0, 360.0])
def test_cylinder_is_exact(sweep):
    srf = examples.cylinder(radius=1500.0, sweep_deg=sweep, length=800.0)
    assert srf.is_rational
    u, v = _grid(srf)
    p = srf.evaluate(u, v)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 2]), 1500.0, rtol=1e-12)
    assert p[:, 1].min() == pytest.approx(0.0, abs=1e-9) and p[:, 1].max() == pytest.approx(800.0)
    angle = np.degrees(np.arctan2(p[:, 0], p[:, 2]))
    assert angle.min() == pytest.approx(-sweep / 2, abs=1e-9) and angle.max() == pytest.approx(sweep / 2, abs=1e-9)
    n = srf.normal(u, v)
    radial = np.column_stack([p[:, 0], 0 * u, p[:, 2]]) / 1500.0
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", n, radial)), 1.0, atol=1e-12)


@pytest.mark.parametrize("sweep", [(80.0, 80.0), (170.0, 60.0), (30.0, 100.0)])
def test_sphere_is_exact(sweep):
    srf = examples.sphere(radius=2000.0, sweep_deg=sweep)
    u, v = _grid(srf)
    p = srf.evaluate(u, v)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 2000.0, rtol=1e-12)
    n = srf.normal(u, v)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", n, p / 2000.0)), 1.0, atol=1e-12)
    # the patch covers the requested angles: the meridian (v at its middle) spans sweep[0]
    (u0, u1), (v0, v1) = srf.domain
    ends = srf.evaluate([u0, u1], [(v0 + v1) / 2] * 2) / 2000.0
    assert np.degrees(np.arccos(np.clip(ends[0] @ ends[1], -1, 1))) == pytest.approx(sweep[0])


def test_arc_bad_sweep():
    with pytest.raises(SurfaceError, match="arc: sweep must be in \\(0, 360\\]"):
        examples.arc(100.0, 0.0)
    with pytest.raises(SurfaceError):
        examples.cylinder(sweep_deg=400.0)


def test_hypar_vault_dome():
    hyp = examples.hypar(size=12000.0, rise=2000.0)
    u, v = _grid(hyp)
    p = hyp.evaluate(u, v)
    np.testing.assert_allclose(p[:, 2], 2000.0 * (2 * p[:, 0] / 12000) * (2 * p[:, 1] / 12000), atol=1e-9)
    assert np.abs(p[:, :2]).max() == pytest.approx(6000.0)

    vault = examples.vault(span=10000.0, rise=3000.0, length=20000.0)
    u, v = _grid(vault)
    p = vault.evaluate(u, v)
    radius = (10000.0**2 / 4 + 3000.0**2) / (2 * 3000.0)
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 2] + radius - 3000.0), radius, rtol=1e-12)
    assert p[:, 2].min() == pytest.approx(0.0, abs=1e-6) and p[:, 2].max() == pytest.approx(3000.0)
    assert np.abs(p[:, 0]).max() == pytest.approx(5000.0)
    assert p[:, 1].min() == pytest.approx(-10000.0) and p[:, 1].max() == pytest.approx(10000.0)

    dome = examples.dome(radius=10000.0, sweep_deg=90.0)
    u, v = _grid(dome)
    p = dome.evaluate(u, v)
    (u0, u1), (v0, v1) = dome.domain
    corners = dome.evaluate([u0, u1, u0, u1], [v0, v0, v1, v1])
    np.testing.assert_allclose(corners[:, 2], 0.0, atol=1e-9)
    shift = np.array([0, 0, p[:, 2].max() - 10000.0])  # the sphere's centre below the apex
    np.testing.assert_allclose(np.linalg.norm(p - shift, axis=1), 10000.0, rtol=1e-12)


def test_examples_table_and_determinism():
    for name, (builder, text) in hf.EXAMPLES.items():
        a, b = builder(), examples.example(name)
        np.testing.assert_array_equal(a.control_points, b.control_points)
        np.testing.assert_array_equal(a.weights, b.weights)
        assert isinstance(text, str) and text
