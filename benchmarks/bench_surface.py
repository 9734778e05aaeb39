"""Surface evaluation against scipy's NdBSpline, and closest-point projection."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import NdBSpline

from common import best_time, emit, quick
from hexframe.surface.nurbs import NurbsSurface


def rational_test_surface(n: int = 10, degree: int = 3) -> NurbsSurface:
    """A rational degree-3 surface with n x n control points: a wavy 10 m square, weights in [0.5, 2]."""
    rng = np.random.default_rng(1)
    inner = np.linspace(0.0, 1.0, n - degree + 1)
    knots = np.concatenate([np.zeros(degree), inner, np.ones(degree)])
    x, y = np.meshgrid(np.linspace(0, 10000, n), np.linspace(0, 10000, n), indexing="ij")
    z = 800.0 * np.sin(x / 2500.0) * np.cos(y / 3000.0)
    return NurbsSurface((degree, degree), (knots, knots), np.stack([x, y, z], axis=2), rng.uniform(0.5, 2.0, (n, n)))


def main() -> None:
    srf = rational_test_surface()
    rng = np.random.default_rng(0)
    k = 100_000 if quick() else 1_000_000
    u, v = rng.random(k), rng.random(k)
    hom = np.concatenate([srf.control_points * srf.weights[..., None], srf.weights[..., None]], axis=2)
    ref = NdBSpline(srf.knots, hom, srf.degree)
    uv = np.column_stack([u, v])
    t_ref, _ = best_time(lambda: ref(uv))
    t_ours, _ = best_time(lambda: srf.evaluate(u, v))
    ratio = t_ours / t_ref
    emit("surface", f"evaluate {k:,} points, rational deg 3, 10x10", t_ours, "s", "<= 2x NdBSpline",
         f"NdBSpline {t_ref:.3f} s (ratio {ratio:.2f})", ratio <= 2.0)
    t_d, _ = best_time(lambda: srf.derivatives(u, v), repeat=1)
    emit("surface", f"S, Su, Sv, Suu, Suv, Svv at {k:,} points", t_d, "s", "", "")
    kc = 10_000 if quick() else 100_000
    pts = np.column_stack([rng.uniform(-500, 10500, kc), rng.uniform(-500, 10500, kc), rng.uniform(-1500, 1500, kc)])
    t_cp, (_, _, dist) = best_time(lambda: srf.closest_point(pts), repeat=1)
    emit("surface", f"closest point, {kc:,} points (incl. beyond edges)", t_cp, "s", "<= 2 s", "", t_cp <= 2.0)


if __name__ == "__main__":
    main()
