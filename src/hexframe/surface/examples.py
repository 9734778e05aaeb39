"""Built-in example surfaces, in mm.

``thesis`` is the seed's surface rebuilt exactly from its Appendix II; ``hypar``, ``vault`` and ``dome`` are exact
analytic shapes (a hyperbolic paraboloid, a rational barrel vault of circular arcs, a spherical dome patch). The
builders ``plane``, ``cylinder`` and ``sphere`` make exact analytic patches for tests and notebooks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import SurfaceError
from .nurbs import NurbsSurface

__all__ = ["EXAMPLES", "example", "thesis", "hypar", "vault", "dome", "plane", "cylinder", "sphere", "arc"]

# The seed's randSurface(): setHieght(i, j, i1, j1, i2, j2, Height) sets control points (i1, j1) and (i2, j2)
# to Processing's y = Height. Processing's y axis points down, so our z (up) is -Height.
_THESIS_HEIGHTS = (
    ((2, 5), (3, 5), -1000),
    ((2, 0), (3, 0), -800),
    ((2, 4), (3, 4), -300),
    ((2, 1), (3, 1), -300),
    ((0, 3), (0, 2), 50),
    ((5, 3), (5, 2), 50),
    ((1, 3), (1, 2), -1050),
    ((4, 3), (4, 2), 800),
    ((3, 3), (3, 2), 350),
    ((2, 3), (2, 2), -450),
)


def thesis(width: float = 1000.0) -> NurbsSurface:
    """The seed's surface (Appendix II): 6 x 6 control points, degree 2, 9 uniform knots, domain [0.25, 0.75]^2.

    The control net is a regular grid of spacing ``width / 3`` (the seed's sketch ``width``, 1000 by default)
    in the horizontal plane, with the heights of the seed's ``setHieght`` calls (absolute, not scaled with
    ``width``). Processing's (x, y, z) = (s i, Height, -s j) becomes our right-handed, z-up (s i, s j, -Height).
    """
    width = float(width)
    if not np.isfinite(width) or width <= 0:
        raise SurfaceError(f"thesis: width must be a positive number, got {width!r}")
    s = width / 3.0
    i, j = np.meshgrid(np.arange(6), np.arange(6), indexing="ij")
    cps = np.stack([s * i, s * j, np.zeros_like(i, dtype=float)], axis=2).astype(float)
    for (i1, j1), (i2, j2), height in _THESIS_HEIGHTS:
        cps[i1, j1, 2] = -height
        cps[i2, j2, 2] = -height
    knots = np.linspace(0.0, 1.0, 9)
    return NurbsSurface((2, 2), (knots, knots), cps, units="mm", name="thesis")


def _clamped(n_ctrl: int, degree: int) -> np.ndarray:
    inner = np.linspace(0.0, 1.0, n_ctrl - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def plane(size: tuple[float, float] = (1000.0, 1000.0), degree: tuple[int, int] = (1, 1)) -> NurbsSurface:
    """The rectangle [0, a] x [0, b] of the plane z = 0, with the given degrees (uniformly spaced net)."""
    (a, b), (p, q) = size, degree
    x, y = np.meshgrid(np.linspace(0, a, p + 1), np.linspace(0, b, q + 1), indexing="ij")
    cps = np.stack([x, y, np.zeros_like(x)], axis=2)
    return NurbsSurface((p, q), (_clamped(p + 1, p), _clamped(q + 1, q)), cps, name="plane")


def arc(radius: float, sweep_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An exact circular arc of ``sweep_deg`` degrees centred on 0, as a rational quadratic curve in the xz-plane.

    Split into as few segments of at most 90 degrees as needed. Returns control points (k, 2) as (x, z),
    weights (k,) and the clamped knot vector.
    """
    sweep = np.radians(float(sweep_deg))
    if not 0 < sweep <= 2 * np.pi:
        raise SurfaceError(f"arc: sweep must be in (0, 360] degrees, got {sweep_deg!r}")
    nseg = int(np.ceil(sweep / (np.pi / 2) - 1e-12))
    half = sweep / nseg / 2.0
    angles = -sweep / 2 + np.arange(2 * nseg + 1) * half  # ends and mid-points of the segments
    pts, w = [], []
    for k, t in enumerate(angles):
        if k % 2 == 0:
            pts.append((radius * np.sin(t), radius * np.cos(t)))
            w.append(1.0)
        else:
            r = radius / np.cos(half)
            pts.append((r * np.sin(t), r * np.cos(t)))
            w.append(np.cos(half))
    knots = np.concatenate([[0, 0, 0], np.repeat(np.arange(1, nseg) / nseg, 2), [1, 1, 1]])
    return np.asarray(pts), np.asarray(w), knots


def cylinder(radius: float = 1000.0, sweep_deg: float = 120.0, length: float = 2000.0) -> NurbsSurface:
    """A cylinder patch about the y axis: an exact circular arc in u (rational quadratic), straight in v."""
    pts, w, ku = arc(radius, sweep_deg)
    cps = np.zeros((pts.shape[0], 2, 3))
    cps[:, :, 0] = pts[:, :1]
    cps[:, :, 2] = pts[:, 1:]
    cps[:, 0, 1], cps[:, 1, 1] = 0.0, length
    weights = np.repeat(w[:, None], 2, axis=1)
    return NurbsSurface((2, 1), (ku, np.array([0.0, 0.0, 1.0, 1.0])), cps, weights, name="cylinder")


def sphere(radius: float = 1000.0, sweep_deg: tuple[float, float] = (80.0, 80.0)) -> NurbsSurface:
    """A sphere patch about the z axis: meridian arc (u) of ``sweep_deg[0]`` degrees centred on the pole, turned
    by ``sweep_deg[1]`` degrees about the x axis (v). Exact rational biquadratic."""
    pu, wu, ku = arc(radius, sweep_deg[0])  # (x, z) of the meridian in the xz-plane
    pv, wv, kv = arc(1.0, sweep_deg[1])  # rotation about the x axis: (sin, cos) of the turn with weights
    cps = np.zeros((pu.shape[0], pv.shape[0], 3))
    # rotate the meridian point (x, 0, z) about the x axis by the arc's angle: y = z sin, z = z cos
    cps[:, :, 0] = pu[:, :1]
    cps[:, :, 1] = pu[:, 1:] * pv[None, :, 0]
    cps[:, :, 2] = pu[:, 1:] * pv[None, :, 1]
    weights = wu[:, None] * wv[None, :]
    return NurbsSurface((2, 2), (ku, kv), cps, weights, name="sphere")


def hypar(size: float = 12000.0, rise: float = 2000.0) -> NurbsSurface:
    """A hyperbolic paraboloid z = rise (2x/size)(2y/size) on a square of side ``size`` centred on 0 (bilinear)."""
    h = size / 2.0
    cps = np.array([[[-h, -h, rise], [-h, h, -rise]], [[h, -h, -rise], [h, h, rise]]], dtype=float)
    k = np.array([0.0, 0.0, 1.0, 1.0])
    return NurbsSurface((1, 1), (k, k), cps, name="hypar")


def vault(span: float = 10000.0, rise: float = 3000.0, length: float = 20000.0) -> NurbsSurface:
    """A barrel vault: a circular arc through the springings (+-span/2, 0) and the crown (0, rise), extruded
    along y over ``length``. Exact circular arcs (rational quadratic)."""
    radius = (span**2 / 4.0 + rise**2) / (2.0 * rise)
    half = np.degrees(np.arcsin(min(1.0, span / (2.0 * radius))))
    if rise > radius:  # more than a half circle
        half = 180.0 - half
    srf = cylinder(radius=radius, sweep_deg=2 * half, length=length)
    cps = np.array(srf.control_points)
    cps[:, :, 2] -= radius - rise  # springings at z = 0
    cps[:, :, 1] -= length / 2.0
    return NurbsSurface(srf.degree, srf.knots, cps, srf.weights, name="vault")


def dome(radius: float = 10000.0, sweep_deg: float = 90.0) -> NurbsSurface:
    """A spherical dome patch: the sphere patch of ``sweep_deg`` x ``sweep_deg`` about the pole, resting on z = 0
    at its corners' lowest level."""
    srf = sphere(radius=radius, sweep_deg=(sweep_deg, sweep_deg))
    cps = np.array(srf.control_points)
    (u0, u1), (v0, v1) = srf.domain
    corner_z = srf.evaluate(np.array([u0]), np.array([v0]))[0, 2]
    cps[:, :, 2] -= corner_z
    return NurbsSurface(srf.degree, srf.knots, cps, srf.weights, name="dome")


EXAMPLES: dict[str, tuple[Callable[[], NurbsSurface], str]] = {
    "thesis": (thesis, "the seed thesis's surface (Appendix II), 6x6 control points, degree 2, 1000 mm sketch"),
    "hypar": (hypar, "hyperbolic paraboloid, 12 m square, 2 m rise at the corners"),
    "vault": (vault, "barrel vault, 10 m span, 3 m rise, 20 m long, exact circular arcs"),
    "dome": (dome, "spherical dome patch, radius 10 m, 90 x 90 degrees"),
}


def example(name: str) -> NurbsSurface:
    """A built-in surface by name; see :data:`EXAMPLES`."""
    try:
        builder = EXAMPLES[name][0]
    except KeyError:
        raise SurfaceError(f"unknown example surface {name!r}; built-ins are: {', '.join(EXAMPLES)}") from None
    return builder()
