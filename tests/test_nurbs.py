"""NurbsSurface: knot vectors and domains, evaluation against independent references, derivatives, normals,
parameter checks and closest points (against a brute-force oracle)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hexframe as hf
from hexframe.errors import DomainError, HexframeError, SurfaceError
from hexframe.surface import examples

RNG_SEED = 20261213


# ---------------------------------------------------------------------- slow references
def _find_span(t, p, n, x):
    """The NURBS Book A2.1 with half-open spans; the domain's top end uses the last non-empty span."""
    if x >= t[n]:
        s = n - 1
        while t[s] >= t[n]:
            s -= 1
        return s
    s = p
    while not (t[s] <= x < t[s + 1]):
        s += 1
    return s


def _basis(t, p, s, x):
    """The NURBS Book A2.2: the p + 1 non-zero basis functions N_{s-p..s, p}(x)."""
    n = [1.0] + [0.0] * p
    left, right = [0.0] * (p + 1), [0.0] * (p + 1)
    for j in range(1, p + 1):
        left[j] = x - t[s + 1 - j]
        right[j] = t[s + j] - x
        saved = 0.0
        for r in range(j):
            tmp = n[r] / (right[r + 1] + left[j - r])
            n[r] = saved + right[r + 1] * tmp
            saved = left[j - r] * tmp
        n[j] = saved
    return n


def slow_point(srf, u, v):
    """S(u, v) by a plain double loop over the non-zero basis functions (rational quotient)."""
    (p, q), (nu, nv) = srf.degree, srf.shape
    ku, kv = [float(k) for k in srf.knots[0]], [float(k) for k in srf.knots[1]]
    su, sv = _find_span(ku, p, nu, u), _find_span(kv, q, nv, v)
    bu, bv = _basis(ku, p, su, u), _basis(kv, q, sv, v)
    num, den = np.zeros(3), 0.0
    for a in range(p + 1):
        for b in range(q + 1):
            i, j = su - p + a, sv - q + b
            w = bu[a] * bv[b] * srf.weights[i, j]
            num += w * srf.control_points[i, j]
            den += w
    return num / den


def closest_oracle(srf, pts, n=161, levels=8, m=11):
    """Brute force: a dense sample grid, then repeated zooming grids around the best sample (clipped to the
    domain, so minima on edges and corners are found exactly). Returns uv (k, 2), xyz (k, 3), dist (k,)."""
    (u0, u1), (v0, v1) = srf.domain
    pts = np.asarray(pts, float)
    k = len(pts)
    uu, vv = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    s = srf.evaluate(uu.ravel(), vv.ravel())
    d2 = (pts**2).sum(1)[:, None] - 2 * pts @ s.T + (s**2).sum(1)[None, :]
    best = np.argmin(d2, axis=1)
    cu, cv = uu.ravel()[best], vv.ravel()[best]
    hu, hv = (u1 - u0) / (n - 1), (v1 - v0) / (n - 1)
    t = np.linspace(-1, 1, m)
    for _ in range(levels):
        uw = np.clip(cu[:, None, None] + 2 * hu * t[None, :, None], u0, u1) + 0 * t[None, None, :]
        vw = np.clip(cv[:, None, None] + 2 * hv * t[None, None, :], v0, v1) + 0 * t[None, :, None]
        p = srf.evaluate(uw.ravel(), vw.ravel()).reshape(k, m * m, 3)
        j = np.argmin(((p - pts[:, None, :]) ** 2).sum(2), axis=1)
        cu, cv = uw.reshape(k, -1)[np.arange(k), j], vw.reshape(k, -1)[np.arange(k), j]
        hu, hv = hu * 4 / (m - 1), hv * 4 / (m - 1)
    xyz = srf.evaluate(cu, cv)
    return np.column_stack([cu, cv]), xyz, np.linalg.norm(xyz - pts, axis=1)


# ---------------------------------------------------------------------- test surfaces
def _net(nu, nv, rng, size=1000.0, bump=250.0):
    x, y = np.meshgrid(np.linspace(0, size, nu), np.linspace(0, size, nv), indexing="ij")
    z = bump * np.sin(2.1 * x / size + 0.3) * np.cos(1.7 * y / size - 0.2) + rng.uniform(-30, 30, x.shape)
    return np.stack([x, y, z], axis=2)


def _surfaces():
    """(id, surface): every kind of knot vector the issue names, degrees 1..4, rational and not."""
    rng = np.random.default_rng(RNG_SEED)
    seed = np.linspace(0.0, 1.0, 9)
    out = [("seed-unclamped-uniform", examples.thesis())]
    out.append(("clamped-nonuniform-rational", hf.NurbsSurface(
        (3, 2), ([0, 0, 0, 0, 0.2, 0.55, 1, 1, 1, 1], [0, 0, 0, 0.1, 0.4, 0.45, 1, 1, 1]),
        _net(6, 6, rng), rng.uniform(0.4, 2.5, (6, 6)))))
    out.append(("unclamped-nonuniform-rational", hf.NurbsSurface(
        (2, 3), ([-1.0, -0.2, 0.0, 0.3, 1.1, 1.5, 2.7, 3.0], [0, 0.5, 0.9, 1.0, 2.0, 2.2, 4.0, 4.5, 5.0, 6.5]),
        _net(5, 6, rng), rng.uniform(0.5, 2.0, (5, 6)))))
    out.append(("interior-multiplicity", hf.NurbsSurface(
        (2, 2), ([0, 0, 0, 0.4, 0.4, 1, 1, 1], [0, 0, 0, 0.3, 0.6, 0.6, 0.6, 1, 1, 1]),
        _net(5, 7, rng), rng.uniform(0.5, 2.0, (5, 7)))))
    out.append(("degree-1-and-4", hf.NurbsSurface(
        (1, 4), ([0, 0, 0.3, 0.5, 1, 1], np.concatenate([np.zeros(5), [0.5], np.ones(5)])),
        _net(4, 6, rng), rng.uniform(0.5, 2.0, (4, 6)))))
    out.append(("repeated-end-knot", hf.NurbsSurface(
        (2, 2), ([0, 1, 2, 3, 3.5, 4, 4, 5, 6], seed), _net(6, 6, rng), rng.uniform(0.5, 2.0, (6, 6)))))
    return out


SURFACES = _surfaces()
IDS = [s[0] for s in SURFACES]


def _params(srf, k, rng, edges=True):
    """k random parameters in the domain, plus (if edges) the four corners and points on each edge."""
    (u0, u1), (v0, v1) = srf.domain
    u, v = rng.uniform(u0, u1, k), rng.uniform(v0, v1, k)
    if edges:
        u = np.concatenate([u, [u0, u1, u0, u1], np.full(3, u0), np.full(3, u1), rng.uniform(u0, u1, 6)])
        v = np.concatenate([v, [v0, v0, v1, v1], rng.uniform(v0, v1, 6), np.full(3, v0), np.full(3, v1)])
    return u, v


# ---------------------------------------------------------------------- domain and knots
def test_seed_knot_vector_domain():
    srf = examples.thesis()
    assert srf.degree == (2, 2) and srf.shape == (6, 6)
    assert len(srf.knots[0]) == 6 + 2 + 1
    assert srf.domain == ((0.25, 0.75), (0.25, 0.75))


@pytest.mark.parametrize("p", [1, 2, 3, 4])
def test_domain_is_tp_to_tn(p):
    n = p + 3
    knots = np.arange(n + p + 1, dtype=float) ** 1.3
    srf = hf.NurbsSurface((p, 1), (knots, [0, 0, 1, 1]), np.random.default_rng(p).uniform(0, 1, (n, 2, 3)))
    assert srf.domain[0] == (knots[p], knots[n])
    assert srf.domain[1] == (0.0, 1.0)


# ---------------------------------------------------------------------- evaluation against references
@pytest.mark.parametrize("name,srf", SURFACES, ids=IDS)
def test_evaluate_matches_slow_de_boor(name, srf):
    rng = np.random.default_rng(1)
    u, v = _params(srf, 60, rng)
    got = srf.evaluate(u, v)
    want = np.array([slow_point(srf, a, b) for a, b in zip(u, v, strict=True)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(srf.control_points).max())


@pytest.mark.parametrize("name,srf", SURFACES, ids=IDS)
def test_evaluate_matches_geomdl(name, srf):
    nurbs = pytest.importorskip("geomdl.NURBS")
    g = nurbs.Surface(normalize_kv=False)
    g.degree_u, g.degree_v = srf.degree
    g.ctrlpts_size_u, g.ctrlpts_size_v = srf.shape
    w = srf.weights
    g.ctrlptsw = np.concatenate([srf.control_points * w[..., None], w[..., None]], axis=2).reshape(-1, 4).tolist()
    g.knotvector_u, g.knotvector_v = srf.knots[0].tolist(), srf.knots[1].tolist()
    rng = np.random.default_rng(2)
    u, v = _params(srf, 300, rng, edges=False)  # geomdl's span search differs from ours only at knots
    want = np.array(g.evaluate_list(np.column_stack([u, v]).tolist()))
    np.testing.assert_allclose(srf.evaluate(u, v), want, rtol=0, atol=1e-9 * np.abs(srf.control_points).max())
    # geomdl's analytic derivatives, d[k][l] = d^(k+l) S / du^k dv^l
    s, su, sv, suu, suv, svv = srf.derivatives(u[:20], v[:20])
    for i in range(20):
        d = np.array(g.derivatives(u[i], v[i], order=2), dtype=object)
        for got, (a, b) in zip((su, sv, suu, suv, svv), ((1, 0), (0, 1), (2, 0), (1, 1), (0, 2)), strict=True):
            want = np.asarray(d[a][b], dtype=float)
            np.testing.assert_allclose(got[i], want, rtol=1e-7, atol=1e-7 * np.abs(want).max())


def test_scalar_and_vector_parameters_agree():
    srf = examples.thesis()
    many = srf.evaluate(np.array([0.3, 0.6]), np.array([0.5, 0.7]))
    one = srf.evaluate(0.6, 0.7)
    assert one.shape == (1, 3)
    np.testing.assert_array_equal(one[0], many[1])


def test_weights_one_is_polynomial_and_scaling_weights_changes_nothing():
    name, srf = SURFACES[1]
    rng = np.random.default_rng(3)
    u, v = _params(srf, 50, rng)
    scaled = hf.NurbsSurface(srf.degree, srf.knots, srf.control_points, 7.5 * srf.weights)
    np.testing.assert_allclose(scaled.evaluate(u, v), srf.evaluate(u, v), rtol=0, atol=1e-9)
    poly = hf.NurbsSurface(srf.degree, srf.knots, srf.control_points)
    assert not poly.is_rational and srf.is_rational
    np.testing.assert_array_equal(poly.weights, np.ones(srf.shape))


def test_clamped_surface_interpolates_corner_control_points():
    name, srf = SURFACES[1]
    (u0, u1), (v0, v1) = srf.domain
    got = srf.evaluate([u0, u1, u0, u1], [v0, v0, v1, v1])
    cps = srf.control_points
    np.testing.assert_allclose(got, [cps[0, 0], cps[-1, 0], cps[0, -1], cps[-1, -1]], atol=1e-9)


def test_repeated_end_knot_is_continuous_at_the_domain_end():
    srf = dict(SURFACES)["repeated-end-knot"]
    (u0, u1), (v0, v1) = srf.domain
    v = np.linspace(v0, v1, 7)
    at_end = srf.evaluate(np.full(7, u1), v)
    near = srf.evaluate(np.full(7, u1 - 1e-9), v)
    assert np.all(np.isfinite(at_end))
    np.testing.assert_allclose(at_end, near, atol=1e-5)


# ---------------------------------------------------------------------- derivatives and normals
@pytest.mark.parametrize("name,srf", SURFACES, ids=IDS)
def test_derivatives_match_finite_differences(name, srf):
    rng = np.random.default_rng(4)
    (u0, u1), (v0, v1) = srf.domain
    # stay one step away from the knots so central differences never straddle a kink
    u, v = _params(srf, 40, rng, edges=False)
    hu, hv = 1e-5 * (u1 - u0), 1e-5 * (v1 - v0)
    knots_u, knots_v = np.unique(srf.knots[0]), np.unique(srf.knots[1])
    ok = (np.abs(u[:, None] - knots_u).min(1) > 3 * hu) & (np.abs(v[:, None] - knots_v).min(1) > 3 * hv)
    ok &= (u > u0 + 3 * hu) & (u < u1 - 3 * hu) & (v > v0 + 3 * hv) & (v < v1 - 3 * hv)
    u, v = u[ok], v[ok]
    s, su, sv, suu, suv, svv = srf.derivatives(u, v)
    scale = np.abs(srf.control_points).max()
    fd_su = (srf.evaluate(u + hu, v) - srf.evaluate(u - hu, v)) / (2 * hu)
    fd_sv = (srf.evaluate(u, v + hv) - srf.evaluate(u, v - hv)) / (2 * hv)
    tol1 = 1e-5 * scale / min(u1 - u0, v1 - v0)
    np.testing.assert_allclose(su, fd_su, atol=tol1)
    np.testing.assert_allclose(sv, fd_sv, atol=tol1)
    d_u = [(a - b) / (2 * hu) for a, b in zip(srf.first_derivatives(u + hu, v)[1:],
                                             srf.first_derivatives(u - hu, v)[1:], strict=True)]
    d_v = [(a - b) / (2 * hv) for a, b in zip(srf.first_derivatives(u, v + hv)[1:],
                                             srf.first_derivatives(u, v - hv)[1:], strict=True)]
    tol2 = 1e-4 * scale / min(u1 - u0, v1 - v0) ** 2
    np.testing.assert_allclose(suu, d_u[0], atol=tol2)
    np.testing.assert_allclose(suv, d_u[1], atol=tol2)
    np.testing.assert_allclose(suv, d_v[0], atol=tol2)
    np.testing.assert_allclose(svv, d_v[1], atol=tol2)
    # first_derivatives is the first half of derivatives, bit for bit
    for a, b in zip(srf.first_derivatives(u, v), (s, su, sv), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(s, srf.evaluate(u, v))


@pytest.mark.parametrize("name,srf", SURFACES, ids=IDS)
def test_normals_unit_and_perpendicular(name, srf):
    rng = np.random.default_rng(5)
    u, v = _params(srf, 100, rng)
    n = srf.normal(u, v)
    _, su, sv = srf.first_derivatives(u, v)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, su) / np.linalg.norm(su, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, sv) / np.linalg.norm(sv, axis=1), 0.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", n, np.cross(su, sv)) > 0)  # oriented as Su x Sv


# ---------------------------------------------------------------------- parameters outside the domain
def test_outside_domain_raises_unless_clamped():
    srf = examples.thesis()
    with pytest.raises(DomainError, match=r"u\[1\] = 0\.8 is outside the domain \[0\.25, 0\.75\]"):
        srf.evaluate([0.5, 0.8], [0.5, 0.5])
    with pytest.raises(DomainError, match=r"v\[0\]"):
        srf.derivatives([0.5], [0.1])
    with pytest.raises(DomainError, match="clamp=True"):
        srf.normal([0.0], [0.5])
    with pytest.raises(DomainError):
        srf.evaluate([np.nan], [0.5])
    got = srf.evaluate([0.1, 0.9, 0.5], [0.5, 0.5, 2.0], clamp=True)
    np.testing.assert_array_equal(got, srf.evaluate([0.25, 0.75, 0.5], [0.5, 0.5, 0.75]))
    for a, b in zip(srf.derivatives([-3.0], [0.6], clamp=True), srf.derivatives([0.25], [0.6]), strict=True):
        np.testing.assert_array_equal(a, b)
    # rounding-level excursions are accepted (and clamped)
    np.testing.assert_array_equal(srf.evaluate([0.75 + 1e-14], [0.5]), srf.evaluate([0.75], [0.5]))


def test_u_v_length_mismatch_and_non_numbers():
    with pytest.raises(DomainError, match="same length"):
        examples.thesis().evaluate([0.3, 0.4], [0.5])
    for bad in ("a", object(), [[0.3], [0.4, 0.5]]):
        with pytest.raises(DomainError, match="u, v: expected numbers"):
            examples.thesis().evaluate(bad, 0.5)


# ---------------------------------------------------------------------- construction errors
CPS = np.random.default_rng(0).uniform(0, 1, (4, 3, 3))
KU, KV = [0, 0, 0, 0.5, 1, 1, 1], [0, 0, 1, 2, 2]


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"knots": ([0, 0, 0, 0.5, 1, 1], KV)}, r"knots\[u\]: 6 knots given, but 4 control points of degree 2 need 7"),
        ({"knots": (KU, [0, 0, 1, 0.5, 2])}, r"knots\[v\]: decreasing at index 3"),
        ({"knots": (KU, [0, 0, np.nan, 2, 2])}, r"knots\[v\]: contains NaN"),
        ({"knots": (KU, [1, 1, 1, 1, 1])}, r"knots\[v\]: empty domain"),
        ({"knots": ([0, 0, 0, 0, 1, 1, 1], KV)}, r"knots\[u\]: a knot value repeats 4 times"),
        ({"knots": (KU,)}, "two knot vectors"),
        ({"knots": ([[0, 1]], KV)}, r"knots\[u\]: expected a flat list"),
        ({"knots": (["a"] * 7, KV)}, r"knots\[u\]: expected numbers"),
        ({"weights": np.full((4, 3), -1.0)}, r"weights\[0\]\[0\]: must be positive"),
        ({"weights": np.zeros((4, 3))}, "must be positive"),
        ({"weights": np.ones((3, 4))}, r"weights: expected shape \(4, 3\)"),
        ({"weights": np.full((4, 3), np.inf)}, r"weights\[0\]\[0\]: contains NaN or infinity"),
        ({"control_points": np.where(np.arange(3) == 1, np.nan, CPS)}, r"control_points\[0\]\[0\]: contains NaN"),
        ({"control_points": CPS.reshape(12, 3)}, r"shape \(nu, nv, 3\), got shape \(12, 3\)"),
        ({"control_points": CPS[..., :2]}, r"got shape \(4, 3, 2\)"),
        ({"control_points": [[[0, 0, 0], [1, 0, 0]], [[0, 1, 0]]]}, "control_points"),
        ({"control_points": "abc"}, "control_points"),
        ({"degree": (0, 1)}, r"degree\[u\]: must be at least 1, got 0"),
        ({"degree": (2, 3), "knots": (KU, [0, 0, 0, 0, 1, 1, 1])}, r"degree\[v\]: degree 3 needs at least 4"),
        ({"degree": (2.5, 1)}, "degree: expected two integers"),
        ({"degree": ("two", 1)}, "degree: expected two integers"),
        ({"degree": (2, 1, 1)}, "degree: expected two integers"),
        ({"degree": "21"}, "degree: expected two integers"),
        ({"degree": (True, 1)}, "degree: expected two integers"),
    ],
)
def test_constructor_errors_name_the_problem(kwargs, match):
    args = {"degree": (2, 1), "knots": (KU, KV), "control_points": CPS, "weights": None}
    args.update(kwargs)
    with pytest.raises(SurfaceError, match=match):
        hf.NurbsSurface(args["degree"], args["knots"], args["control_points"], args["weights"])


def test_constructor_valid_baseline_and_immutability():
    cps = CPS.copy()
    w = np.ones((4, 3))
    srf = hf.NurbsSurface((2, 1), (KU, KV), cps, w)
    assert srf.domain == ((0.0, 1.0), (0.0, 2.0))
    cps[0, 0, 0] = 99.0
    w[0, 0] = 5.0
    assert srf.control_points[0, 0, 0] == CPS[0, 0, 0] and srf.weights[0, 0] == 1.0  # inputs not aliased
    for arr in (srf.control_points, srf.weights, srf.knots[0], srf.knots[1]):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    with pytest.raises(AttributeError):
        srf.degree = (3, 3)


# ---------------------------------------------------------------------- closest points
def _foot_cases(srf, rng, k=40, max_offset=None):
    """Points offset along the normal from known feet: interior, near the edges and near the corners."""
    (u0, u1), (v0, v1) = srf.domain
    du, dv = u1 - u0, v1 - v0
    u = np.concatenate([rng.uniform(u0 + 0.1 * du, u1 - 0.1 * du, k),     # interior
                        u0 + du * rng.uniform(1e-4, 1e-2, 8), u1 - du * rng.uniform(1e-4, 1e-2, 8),  # near edges
                        rng.uniform(u0, u1, 16),
                        u0 + du * np.array([1e-3, 1e-3, 1 - 1e-3, 1 - 1e-3])])  # near corners
    v = np.concatenate([rng.uniform(v0 + 0.1 * dv, v1 - 0.1 * dv, k),
                        rng.uniform(v0, v1, 16),
                        v0 + dv * rng.uniform(1e-4, 1e-2, 8), v1 - dv * rng.uniform(1e-4, 1e-2, 8),
                        v0 + dv * np.array([1e-3, 1 - 1e-3, 1e-3, 1 - 1e-3])])
    d = rng.uniform(-1.0, 1.0, u.size) * max_offset
    return u, v, d


@pytest.mark.parametrize("name,offset", [("thesis", 40.0), ("dome", 300.0), ("vault", 300.0), ("hypar", 200.0)])
def test_closest_point_recovers_normal_offsets(name, offset):
    srf = hf.load_surface(name)
    rng = np.random.default_rng(6)
    u, v, d = _foot_cases(srf, rng, max_offset=offset)
    pts = srf.evaluate(u, v) + d[:, None] * srf.normal(u, v)
    uv, xyz, dist = srf.closest_point(pts)
    scale = np.abs(srf.control_points).max()
    np.testing.assert_allclose(dist, np.abs(d), atol=1e-7 * scale)
    np.testing.assert_allclose(xyz, srf.evaluate(u, v), atol=1e-6 * scale)
    np.testing.assert_allclose(uv, np.column_stack([u, v]), atol=1e-7)
    np.testing.assert_array_equal(xyz, srf.evaluate(uv[:, 0], uv[:, 1]))


def test_closest_point_on_sphere_is_radial():
    srf = examples.sphere(radius=1000.0, sweep_deg=(80.0, 80.0))
    rng = np.random.default_rng(7)
    u, v, d = _foot_cases(srf, rng, max_offset=600.0)
    pts = srf.evaluate(u, v) + d[:, None] * srf.normal(u, v)
    _, xyz, dist = srf.closest_point(pts)
    np.testing.assert_allclose(xyz, 1000.0 * pts / np.linalg.norm(pts, axis=1, keepdims=True), atol=1e-6)
    np.testing.assert_allclose(dist, np.abs(np.linalg.norm(pts, axis=1) - 1000.0), atol=1e-6)


def _beyond_edges(srf, rng, k=12, reach=0.3):
    """Points beyond each edge and each corner: S at the edge, moved outward along the surface tangent
    (perpendicular to the edge) and along the normal."""
    (u0, u1), (v0, v1) = srf.domain
    pts, kinds = [], []
    span = np.linalg.norm(np.ptp(srf.control_points.reshape(-1, 3), axis=0))
    for fixed, value, sign in (("u", u0, -1), ("u", u1, 1), ("v", v0, -1), ("v", v1, 1)):
        t = rng.uniform(*(srf.domain[1] if fixed == "u" else srf.domain[0]), k)
        u, v = (np.full(k, value), t) if fixed == "u" else (t, np.full(k, value))
        s, su, sv = srf.first_derivatives(u, v)
        n = srf.normal(u, v)
        out = su if fixed == "u" else sv
        out = sign * out / np.linalg.norm(out, axis=1, keepdims=True)
        pts.append(s + span * (rng.uniform(0.01, reach, (k, 1)) * out + rng.uniform(-0.1, 0.1, (k, 1)) * n))
        kinds += [f"edge {fixed}={value:g}"] * k
    for cu, cv, su_sign, sv_sign in ((u0, v0, -1, -1), (u1, v0, 1, -1), (u0, v1, -1, 1), (u1, v1, 1, 1)):
        s, su, sv = srf.first_derivatives([cu], [cv])
        n = srf.normal([cu], [cv])
        a = rng.uniform(0.02, reach, (k, 1))
        b = rng.uniform(0.02, reach, (k, 1))
        eu, ev = su / np.linalg.norm(su), sv / np.linalg.norm(sv)
        pts.append(s + span * (a * su_sign * eu + b * sv_sign * ev + rng.uniform(-0.05, 0.05, (k, 1)) * n))
        kinds += [f"corner ({cu:g}, {cv:g})"] * k
    return np.vstack(pts), kinds


CREASED = [
    ("degree-1-polyhedral", hf.NurbsSurface(
        (1, 1), ([0, 0, 0.3, 0.6, 1, 1], [0, 0, 0.45, 1, 1]), _net(4, 3, np.random.default_rng(8), bump=300.0))),
    ("c0-crease-rational", dict(SURFACES)["interior-multiplicity"]),
]


@pytest.mark.parametrize(
    "name,srf",
    [("thesis", examples.thesis()), ("vault", examples.vault()), ("dome", examples.dome())] + SURFACES[1:3]
    + CREASED,
    ids=["thesis", "vault", "dome"] + IDS[1:3] + [c[0] for c in CREASED],
)
def test_closest_point_beyond_edges_and_corners_matches_brute_force(name, srf):
    rng = np.random.default_rng(9)
    pts, kinds = _beyond_edges(srf, rng)
    # and points near the surface, anywhere
    (u0, u1), (v0, v1) = srf.domain
    u, v = rng.uniform(u0, u1, 40), rng.uniform(v0, v1, 40)
    span = np.linalg.norm(np.ptp(srf.control_points.reshape(-1, 3), axis=0))
    pts = np.vstack([pts, srf.evaluate(u, v) + rng.uniform(-0.05, 0.05, (40, 1)) * span * srf.normal(u, v)])
    kinds += ["near"] * 40
    uv, xyz, dist = srf.closest_point(pts)
    ouv, oxyz, odist = closest_oracle(srf, pts)
    # never worse than brute force (which samples the surface, so it can only be a little worse itself)
    worse = dist - odist
    assert worse.max() <= 1e-7 * span, [(kinds[i], worse[i]) for i in np.argsort(worse)[-3:]]
    assert np.all(odist - dist <= 1e-5 * span)
    (u0, u1), (v0, v1) = srf.domain
    assert np.all((uv[:, 0] >= u0) & (uv[:, 0] <= u1) & (uv[:, 1] >= v0) & (uv[:, 1] <= v1))
    np.testing.assert_allclose(np.linalg.norm(xyz - pts, axis=1), dist, rtol=0, atol=1e-9 * span)


def test_points_beyond_a_corner_project_to_the_corner():
    srf = examples.plane((1000.0, 600.0), degree=(2, 3))
    pts = np.array([[-100.0, -50.0, 30.0], [1200.0, -1.0, -5.0], [-0.5, 700.0, 0.0], [1001.0, 601.0, 80.0]])
    uv, xyz, dist = srf.closest_point(pts)
    corners = np.array([[0, 0, 0], [1000, 0, 0], [0, 600, 0], [1000, 600, 0]], dtype=float)
    np.testing.assert_allclose(xyz, corners, atol=1e-9)
    np.testing.assert_array_equal(uv, [[0, 0], [1, 0], [0, 1], [1, 1]])
    np.testing.assert_allclose(dist, np.linalg.norm(pts - corners, axis=1), atol=1e-9)
    # beyond an edge of the plane: the perpendicular foot on the edge line
    uv, xyz, _ = srf.closest_point([[500.0, -80.0, 10.0], [1300.0, 150.0, -20.0]])
    np.testing.assert_allclose(xyz, [[500.0, 0, 0], [1000.0, 150.0, 0]], atol=1e-9)
    # the thesis surface: far beyond each corner along both outward tangents
    srf = examples.thesis()
    (u0, u1), (v0, v1) = srf.domain
    for cu, cv, a, b in ((u0, v0, -1, -1), (u1, v0, 1, -1), (u0, v1, -1, 1), (u1, v1, 1, 1)):
        s, su, sv = srf.first_derivatives([cu], [cv])
        p = s + 300.0 * (a * su / np.linalg.norm(su) + b * sv / np.linalg.norm(sv))
        uv, xyz, _ = srf.closest_point(p)
        np.testing.assert_array_equal(uv[0], [cu, cv])


def test_closest_point_of_surface_points_and_input_forms():
    srf = examples.thesis()
    frame = hf.tessellate(srf, layout="thesis", num=30)
    uv, xyz, dist = srf.closest_point(frame.nodes)
    np.testing.assert_allclose(dist, 0.0, atol=1e-6)
    np.testing.assert_allclose(uv, frame.uv, atol=1e-8)
    uv1, xyz1, d1 = srf.closest_point(frame.nodes[5])  # a single (3,) point
    assert uv1.shape == (1, 2) and xyz1.shape == (1, 3) and d1.shape == (1,)
    for bad, match in (([[1.0, 2.0]], r"points: expected shape \(k, 3\)"), ([[np.nan, 0, 0]], "NaN"),
                       ([["a", 0, 0]], "points: expected numbers")):
        with pytest.raises(SurfaceError, match=match):
            srf.closest_point(bad)


def test_closest_point_is_deterministic_and_leaves_input_alone():
    srf = dict(CREASED)["degree-1-polyhedral"]
    pts = np.random.default_rng(10).uniform(-200, 1200, (300, 3))
    keep = pts.copy()
    a = srf.closest_point(pts)
    b = srf.closest_point(pts)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(pts, keep)


def test_breaks_are_domain_ends_and_creases():
    srf = dict(SURFACES)["interior-multiplicity"]
    bu, bv = srf.breaks()
    np.testing.assert_array_equal(bu, [0, 0.4, 1])
    np.testing.assert_array_equal(bv, [0, 0.6, 1])  # 0.3 is simple (C1): no crease
    bu, bv = examples.thesis().breaks()
    np.testing.assert_array_equal(bu, [0.25, 0.75])


def test_every_error_is_a_hexframe_error():
    assert issubclass(SurfaceError, HexframeError) and issubclass(DomainError, HexframeError)


@pytest.mark.parametrize("name,srf", CREASED, ids=[c[0] for c in CREASED])
def test_closest_point_near_creases_matches_brute_force(name, srf):
    """Points near a C0 crease (degree 1 with interior knots, or a knot of multiplicity = degree) may have a
    foot on either side; Newton must not stall on the crease."""
    rng = np.random.default_rng(11)
    bu, bv = srf.breaks()
    assert bu.size > 2 and bv.size > 2
    (u0, u1), (v0, v1) = srf.domain
    k = 100
    u = np.concatenate([rng.choice(bu[1:-1], k) + rng.uniform(-0.03, 0.03, k) * (u1 - u0), rng.uniform(u0, u1, k)])
    v = np.concatenate([rng.uniform(v0, v1, k), rng.choice(bv[1:-1], k) + rng.uniform(-0.03, 0.03, k) * (v1 - v0)])
    u, v = np.clip(u, u0, u1), np.clip(v, v0, v1)
    pts = srf.evaluate(u, v) + rng.uniform(-100, 100, (2 * k, 1)) * srf.normal(u, v)
    _, _, dist = srf.closest_point(pts)
    _, _, odist = closest_oracle(srf, pts)
    assert (dist - odist).max() <= 1e-6


@st.composite
def _random_knots(draw, n, p):
    """Non-decreasing knots with random repeats (at most p + 1 equal values), clamped or not."""
    steps = draw(st.lists(st.sampled_from([0.0, 0.0, 0.25, 0.5, 1.0, 1.7]), min_size=n + p, max_size=n + p))
    knots = np.concatenate([[0.0], np.cumsum(steps)])
    return knots


@st.composite
def _random_surface(draw):
    p, q = draw(st.integers(1, 3)), draw(st.integers(1, 3))
    nu, nv = draw(st.integers(p + 1, p + 4)), draw(st.integers(q + 1, q + 4))
    ku, kv = draw(_random_knots(nu, p)), draw(_random_knots(nv, q))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    return p, q, ku, kv, rng.uniform(-100, 100, (nu, nv, 3)), rng.uniform(0.2, 5.0, (nu, nv))


@settings(max_examples=150, deadline=None)
@given(_random_surface())
def test_any_valid_knot_vector_evaluates_like_de_boor(args):
    p, q, ku, kv, cps, w = args
    try:
        srf = hf.NurbsSurface((p, q), (ku, kv), cps, w)
    except SurfaceError as exc:  # empty domain or too many repeats: refused with a reason
        assert "knots" in str(exc)
        return
    rng = np.random.default_rng(0)
    u, v = _params(srf, 8, rng)
    got = srf.evaluate(u, v)
    want = np.array([slow_point(srf, a, b) for a, b in zip(u, v, strict=True)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * 100)
    s, su, sv, suu, suv, svv = srf.derivatives(u, v)
    assert all(np.all(np.isfinite(d)) for d in (s, su, sv, suu, suv, svv))
