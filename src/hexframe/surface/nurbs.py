"""Rational B-spline (NURBS) surfaces: validation, vectorised evaluation, derivatives, closest points.

Conventions follow Piegl & Tiller, *The NURBS Book*: a direction with ``n`` control points and degree ``p``
has ``n + p + 1`` knots ``t_0 .. t_{n+p}`` and the parameter domain ``[t_p, t_n]``. Knot vectors may be
clamped or not, uniform or not, with interior multiplicities up to ``p + 1``.

Evaluation works on homogeneous coordinates ``[w x, w y, w z, w]``: scipy's compiled de Boor recursion
(``scipy.interpolate.NdBSpline``) gives the polynomial part and its partial derivatives, and the quotient rule
turns them into the rational surface's points and derivatives. Writing that recursion again in numpy was
measured 3-4x slower (gathers of (p+1)(q+1) control points per point dominate), so we use the library.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import NdBSpline
from scipy.spatial import cKDTree

from ..errors import DomainError, SurfaceError

__all__ = ["NurbsSurface"]

_CHUNK = 1 << 18  # points evaluated per block: bounds temporary memory to a few tens of MB
_ORDERS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))  # derivative orders in the order S, Su, Sv, ...


def _as_float_array(value, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)  # a copy: the caller keeps a writable input
    except (TypeError, ValueError) as exc:
        raise SurfaceError(f"{name}: expected numbers ({exc})") from None
    return arr


def _validate_knots(knots: np.ndarray, degree: int, n_ctrl: int, axis: str) -> None:
    if knots.ndim != 1:
        raise SurfaceError(f"knots[{axis}]: expected a flat list of numbers")
    if knots.size != n_ctrl + degree + 1:
        raise SurfaceError(
            f"knots[{axis}]: {knots.size} knots given, but {n_ctrl} control points of degree {degree} "
            f"need {n_ctrl + degree + 1} (count = control points + degree + 1)"
        )
    if not np.all(np.isfinite(knots)):
        raise SurfaceError(f"knots[{axis}]: contains NaN or infinity")
    steps = np.diff(knots)
    if np.any(steps < 0):
        i = int(np.argmax(steps < 0))
        raise SurfaceError(f"knots[{axis}]: decreasing at index {i + 1} ({knots[i]} > {knots[i + 1]})")
    if not knots[degree] < knots[n_ctrl]:
        raise SurfaceError(
            f"knots[{axis}]: empty domain [t_{degree}, t_{n_ctrl}] = [{knots[degree]}, {knots[n_ctrl]}]"
        )
    _, counts = np.unique(knots, return_counts=True)
    if counts.max() > degree + 1:
        raise SurfaceError(
            f"knots[{axis}]: a knot value repeats {counts.max()} times; at most degree + 1 = {degree + 1}"
        )


@dataclass(frozen=True, eq=False)
class NurbsSurface:
    """A rational B-spline surface on its parameter domain.

    Parameters
    ----------
    degree : (int, int)
        Degrees (p, q) in u and v, each >= 1.
    knots : ((nu + p + 1,) float, (nv + q + 1,) float)
        Full textbook knot vectors, non-decreasing.
    control_points : (nu, nv, 3) float, in ``units``
        Control net; ``control_points[i, j]`` belongs to basis ``N_i(u) M_j(v)``.
    weights : (nu, nv) float, optional
        Positive weights; all ones (a polynomial B-spline surface) when omitted.
    units : str
        Length unit of the control points, default "mm".
    name : str
        A label for reports.

    Raises
    ------
    SurfaceError
        On any inconsistent or non-finite definition.
    """

    degree: tuple[int, int]
    knots: tuple[np.ndarray, np.ndarray]
    control_points: np.ndarray
    weights: np.ndarray | None = None
    units: str = "mm"
    name: str = ""
    _spline: NdBSpline = field(init=False, repr=False)
    _top: tuple[float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        try:
            if isinstance(self.degree, str) or any(isinstance(d, (str, bool, np.bool_)) for d in self.degree):
                raise TypeError
            degree = tuple(int(d) for d in self.degree)
        except (TypeError, ValueError):
            raise SurfaceError(f"degree: expected two integers, got {self.degree!r}") from None
        if len(degree) != 2 or any(float(d) != float(g) for d, g in zip(degree, self.degree, strict=True)):
            raise SurfaceError(f"degree: expected two integers [du, dv], got {self.degree!r}")
        cps = _as_float_array(self.control_points, "control_points")
        if cps.ndim != 3 or cps.shape[2] != 3:
            raise SurfaceError(
                f"control_points: expected a grid of [x, y, z] points with shape (nu, nv, 3), got shape "
                f"{cps.shape}"
            )
        if not np.all(np.isfinite(cps)):
            bad = np.argwhere(~np.isfinite(cps))[0]
            raise SurfaceError(f"control_points[{bad[0]}][{bad[1]}]: contains NaN or infinity")
        nu, nv = cps.shape[:2]
        for axis, d, n in (("u", degree[0], nu), ("v", degree[1], nv)):
            if d < 1:
                raise SurfaceError(f"degree[{axis}]: must be at least 1, got {d}")
            if n < d + 1:
                raise SurfaceError(
                    f"degree[{axis}]: degree {d} needs at least {d + 1} control points, the net has {n}"
                )
        if not isinstance(self.knots, (tuple, list)) or len(self.knots) != 2:
            raise SurfaceError("knots: expected two knot vectors [ku, kv]")
        ku = _as_float_array(self.knots[0], "knots[u]")
        kv = _as_float_array(self.knots[1], "knots[v]")
        _validate_knots(ku, degree[0], nu, "u")
        _validate_knots(kv, degree[1], nv, "v")
        if self.weights is None:
            w = np.ones((nu, nv))
        else:
            w = _as_float_array(self.weights, "weights")
            if w.shape != (nu, nv):
                raise SurfaceError(f"weights: expected shape ({nu}, {nv}) to match the control net, got {w.shape}")
            if not np.all(np.isfinite(w)):
                bad = np.argwhere(~np.isfinite(w))[0]
                raise SurfaceError(f"weights[{bad[0]}][{bad[1]}]: contains NaN or infinity")
            if np.any(w <= 0):
                bad = np.argwhere(w <= 0)[0]
                raise SurfaceError(f"weights[{bad[0]}][{bad[1]}]: must be positive, got {w[bad[0], bad[1]]}")
        for arr in (ku, kv, cps, w):
            arr.setflags(write=False)
        hom = np.concatenate([cps * w[..., None], w[..., None]], axis=2)
        object.__setattr__(self, "degree", degree)
        object.__setattr__(self, "knots", (ku, kv))
        object.__setattr__(self, "control_points", cps)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "units", str(self.units))
        object.__setattr__(self, "_spline", NdBSpline((ku, kv), hom, degree, extrapolate=False))
        # scipy evaluates t = t_n on the span [t_{n-1}, t_n], empty when the domain's end knot is repeated
        # there (unclamped vectors); the largest float below t_n lies in the last non-empty span instead
        object.__setattr__(self, "_top", tuple(
            float(k[n]) if k[n - 1] < k[n] else float(np.nextafter(k[n], -np.inf))
            for k, n in ((ku, nu), (kv, nv))
        ))

    # ------------------------------------------------------------------ properties
    @property
    def shape(self) -> tuple[int, int]:
        """(nu, nv): control points in u and v."""
        return self.control_points.shape[0], self.control_points.shape[1]

    @property
    def domain(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((u0, u1), (v0, v1)) = ([t_p, t_n] in u, [t_q, t_m] in v)."""
        (p, q), (nu, nv) = self.degree, self.shape
        ku, kv = self.knots
        return (float(ku[p]), float(ku[nu])), (float(kv[q]), float(kv[nv]))

    @property
    def is_rational(self) -> bool:
        """True when the weights are not all equal."""
        return bool(np.ptp(self.weights) > 0)

    def __repr__(self) -> str:
        (u0, u1), (v0, v1) = self.domain
        return (
            f"NurbsSurface(name={self.name!r}, degree={self.degree}, shape={self.shape}, "
            f"domain=(({u0:g}, {u1:g}), ({v0:g}, {v1:g})), units={self.units!r}, rational={self.is_rational})"
        )

    # ------------------------------------------------------------------ evaluation
    def _params(self, u, v, clamp: bool) -> tuple[np.ndarray, np.ndarray]:
        try:
            u = np.atleast_1d(np.asarray(u, dtype=np.float64)).ravel()
            v = np.atleast_1d(np.asarray(v, dtype=np.float64)).ravel()
        except (TypeError, ValueError) as exc:
            raise DomainError(f"u, v: expected numbers ({exc})") from None
        if u.shape != v.shape:
            raise DomainError(f"u and v must have the same length, got {u.size} and {v.size}")
        (u0, u1), (v0, v1) = self.domain
        ut, vt = self._top
        if clamp:
            return np.clip(u, u0, ut), np.clip(v, v0, vt)
        for name, t, lo, hi in (("u", u, u0, u1), ("v", v, v0, v1)):
            eps = 1e-12 * max(1.0, abs(lo), abs(hi))
            bad = ~((t >= lo - eps) & (t <= hi + eps))
            if np.any(bad):
                i = int(np.argmax(bad))
                raise DomainError(
                    f"{name}[{i}] = {float(t[i])!r} is outside the domain [{lo:g}, {hi:g}] "
                    f"({int(bad.sum())} value(s) outside; pass clamp=True to clamp them)"
                )
        return np.clip(u, u0, ut), np.clip(v, v0, vt)

    def _homogeneous(self, u: np.ndarray, v: np.ndarray, order: int) -> dict[tuple[int, int], np.ndarray]:
        """Partial derivatives d^(a+b)/du^a dv^b of A(u, v) = sum N_i M_j w_ij [P_ij, 1], each (k, 4)."""
        x = np.column_stack([u, v])
        return {ab: self._spline(x, nu=ab) for ab in _ORDERS[: (1, 3, 6)[order]]}

    def _rational_derivatives(self, u: np.ndarray, v: np.ndarray, order: int) -> list[np.ndarray]:
        """[S] or [S, Su, Sv] or [S, Su, Sv, Suu, Suv, Svv] for parameters already inside the domain."""
        h = self._homogeneous(u, v, order)
        a = {ab: d[:, :3] for ab, d in h.items()}
        w = {ab: d[:, 3:] for ab, d in h.items()}
        inv = 1.0 / w[0, 0]
        s = a[0, 0] * inv
        if order == 0:
            return [s]
        su = (a[1, 0] - w[1, 0] * s) * inv
        sv = (a[0, 1] - w[0, 1] * s) * inv
        if order == 1:
            return [s, su, sv]
        suu = (a[2, 0] - 2.0 * w[1, 0] * su - w[2, 0] * s) * inv
        suv = (a[1, 1] - w[1, 0] * sv - w[0, 1] * su - w[1, 1] * s) * inv
        svv = (a[0, 2] - 2.0 * w[0, 1] * sv - w[0, 2] * s) * inv
        return [s, su, sv, suu, suv, svv]

    def _chunked(self, u, v, order: int, clamp: bool) -> list[np.ndarray]:
        u, v = self._params(u, v, clamp)
        k = u.size
        outs = [np.empty((k, 3)) for _ in range((1, 3, 6)[order])]
        for start in range(0, k, _CHUNK):
            sl = slice(start, start + _CHUNK)
            for dst, src in zip(outs, self._rational_derivatives(u[sl], v[sl], order), strict=True):
                dst[sl] = src
        return outs

    def evaluate(self, u, v, *, clamp: bool = False) -> np.ndarray:
        """Surface points.

        Parameters
        ----------
        u, v : (k,) float
            Parameters inside the domain (scalars are accepted).
        clamp : bool
            Clamp parameters into the domain instead of raising :class:`DomainError`.

        Returns
        -------
        (k, 3) float, in ``units``
        """
        return self._chunked(u, v, 0, clamp)[0]

    def first_derivatives(self, u, v, *, clamp: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """S, Su, Sv: each (k, 3)."""
        s, su, sv = self._chunked(u, v, 1, clamp)
        return s, su, sv

    def derivatives(self, u, v, *, clamp: bool = False) -> tuple[np.ndarray, ...]:
        """S, Su, Sv, Suu, Suv, Svv: points and first and second partial derivatives, each (k, 3)."""
        return tuple(self._chunked(u, v, 2, clamp))

    def normal(self, u, v, *, clamp: bool = False) -> np.ndarray:
        """Unit normals Su x Sv / |Su x Sv|, (k, 3). Degenerate points (|Su x Sv| = 0) give NaN rows."""
        _, su, sv = self.first_derivatives(u, v, clamp=clamp)
        n = np.cross(su, sv)
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return n / norm

    # ------------------------------------------------------------------ closest point
    def sample_grid(self, per_span: int = 8, max_per_axis: int = 512) -> tuple[np.ndarray, np.ndarray]:
        """Parameters of a sample grid: ``per_span`` samples in every non-empty knot span.

        Returns
        -------
        u : (a,) float, v : (b,) float
        """
        grids = []
        for knots, (lo, hi) in zip(self.knots, self.domain, strict=True):
            inner = np.unique(knots[(knots >= lo) & (knots <= hi)])
            n = max(2, min(max_per_axis, per_span * (inner.size - 1) + 1))
            # uniform in each span, spans' edges included
            t = np.unique(
                np.concatenate([np.linspace(a, b, per_span + 1) for a, b in zip(inner[:-1], inner[1:], strict=True)])
            )
            if t.size > n:
                t = np.linspace(lo, hi, n)
            grids.append(t)
        return grids[0], grids[1]

    def closest_point(
        self, points, *, iterations: int = 30, tol: float = 1e-10
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface point to each of ``points``.

        A global search on a sample grid (a k-d tree over every knot span) seeds a bounded Newton solve of
        min |S(u, v) - x|^2 on the domain; coordinates that reach an edge with the gradient pointing outward are
        held there (active set), so points beyond edges and corners project onto the edge or corner. On surfaces
        with creases (see :meth:`breaks`) Newton works inside one smooth patch at a time, with one-sided
        derivatives, hopping across a crease while that lowers the distance; each patch met among the 16 nearest
        samples is tried (up to 4), since a point near a crease may have a foot on either side.
        Far from a strongly curved surface two feet can be nearly equally distant; the nearest sample then
        decides which one is found.

        Parameters
        ----------
        points : (k, 3) float
        iterations : int, Newton iterations at most
        tol : float, step size in parameter space (relative to the domain) at which a point has converged; at
            1e-7 a node 1e-8 inside an edge was left on the edge, 3.7e-5 mm off the surface

        Returns
        -------
        uv : (k, 2) float, xyz : (k, 3) float, distance : (k,) float
        """
        x = _as_float_array(points, "points")
        if x.ndim == 1 and x.size == 3:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != 3:
            raise SurfaceError(f"points: expected shape (k, 3), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise SurfaceError("points: contains NaN or infinity")
        gu, gv = self.sample_grid()
        uu, vv = np.meshgrid(gu, gv, indexing="ij")
        samples = self.evaluate(uu.ravel(), vv.ravel())
        bu, bv = self.breaks()
        if bu.size == 2 and bv.size == 2:  # one smooth patch: the nearest sample seeds Newton
            _, idx = cKDTree(samples).query(x)
            uv = np.column_stack([uu.ravel()[idx], vv.ravel()[idx]])
            uv = self._project_by_patches(x, uv, iterations, tol)
        else:  # creases: seed every patch met among the nearest samples (a point may have a foot on each side)
            uv = self._multi_seed(x, uu.ravel(), vv.ravel(), samples, bu, bv, iterations, tol)
        xyz = self.evaluate(uv[:, 0], uv[:, 1])
        return uv, xyz, np.linalg.norm(xyz - x, axis=1)

    def _multi_seed(self, x, su, sv, samples, bu, bv, iterations, tol, k_near=16, per_point=4) -> np.ndarray:
        """Projection from the nearest sample of each of up to ``per_point`` patches found among the ``k_near``
        nearest samples; the best result per point; (k, 2)."""
        k_near = min(k_near, samples.shape[0])
        _, idx = cKDTree(samples).query(x, k=k_near)
        idx = idx.reshape(x.shape[0], k_near)
        iu = np.clip(np.searchsorted(bu, su, side="right") - 1, 0, bu.size - 2)
        iv = np.clip(np.searchsorted(bv, sv, side="right") - 1, 0, bv.size - 2)
        patch = (iu * (bv.size - 1) + iv)[idx]  # (k, k_near)
        first = np.ones_like(patch, dtype=bool)
        for j in range(1, k_near):
            first[:, j] = ~(patch[:, :j] == patch[:, j : j + 1]).any(axis=1)
        first &= np.cumsum(first, axis=1) <= per_point
        point, col = np.nonzero(first)
        seeds = idx[point, col]
        cand = self._project_by_patches(x[point], np.column_stack([su[seeds], sv[seeds]]), iterations, tol)
        f = self._half_sq_dist(cand, x[point])
        order = np.lexsort((f, point))  # per point, best first
        best = order[np.searchsorted(point[order], np.arange(x.shape[0]))]
        return cand[best]

    def breaks(self) -> tuple[np.ndarray, np.ndarray]:
        """Parameters where the surface may have a crease, per direction: the domain's ends and every interior
        knot of multiplicity >= degree (first derivatives may jump there). Between consecutive breaks the
        surface is C1 or smoother.

        Returns
        -------
        bu : (a,) float, bv : (b,) float, ascending, ends included
        """
        out = []
        for knots, d, (lo, hi) in zip(self.knots, self.degree, self.domain, strict=True):
            vals, counts = np.unique(knots[(knots > lo) & (knots < hi)], return_counts=True)
            out.append(np.concatenate([[lo], vals[counts >= d], [hi]]))
        return out[0], out[1]

    def _project_by_patches(self, x: np.ndarray, uv: np.ndarray, iterations: int, tol: float) -> np.ndarray:
        """Bounded Newton within each seed's smooth patch (between creases), then hops to a neighbouring patch
        while the one-sided gradient on a crease points into it and the distance decreases; (k, 2)."""
        bu, bv = self.breaks()
        iu = np.clip(np.searchsorted(bu, uv[:, 0], side="right") - 1, 0, bu.size - 2)
        iv = np.clip(np.searchsorted(bv, uv[:, 1], side="right") - 1, 0, bv.size - 2)
        box = np.column_stack([iu, iv])
        uv = self._newton_project(x, uv, iterations, tol, *self._box_bounds(box, bu, bv))
        f = self._half_sq_dist(uv, x)
        todo = np.arange(x.shape[0]) if bu.size > 2 or bv.size > 2 else np.zeros(0, dtype=np.int64)
        for _ in range(bu.size + bv.size):
            if todo.size == 0:
                break
            lo, hi = self._box_bounds(box[todo], bu, bv)
            p = uv[todo]
            g = self._gradient(p, x[todo], hi)
            nb = np.array([bu.size - 2, bv.size - 2])
            down = (p <= lo) & (g > 0) & (box[todo] > 0)
            up = (p >= hi) & (g < 0) & (box[todo] < nb)
            hop = down | up
            moving = hop.any(axis=1)
            todo, p, hop_box = todo[moving], p[moving], box[todo[moving]] + up[moving] - down[moving]
            if todo.size == 0:
                break
            cand = self._newton_project(x[todo], p, iterations, tol, *self._box_bounds(hop_box, bu, bv))
            fc = self._half_sq_dist(cand, x[todo])
            better = fc < f[todo]
            todo = todo[better]
            uv[todo], f[todo], box[todo] = cand[better], fc[better], hop_box[better]
        return uv

    @staticmethod
    def _box_bounds(box: np.ndarray, bu: np.ndarray, bv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-point parameter bounds (k, 2), (k, 2) of the patches ``box`` (k, 2) between breaks."""
        lo = np.column_stack([bu[box[:, 0]], bv[box[:, 1]]])
        hi = np.column_stack([bu[box[:, 0] + 1], bv[box[:, 1] + 1]])
        return lo, hi

    def _gradient(self, uv: np.ndarray, x: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Gradient of |S - x|^2 / 2 at ``uv`` (k, 2), one-sided from below at upper bounds ``hi``; (k, 2)."""
        e = self._eval_params(uv, hi)
        s, su, sv = self.first_derivatives(e[:, 0], e[:, 1])
        r = s - x
        return np.column_stack([_dot(r, su), _dot(r, sv)])

    def _eval_params(self, uv: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """``uv`` with values on an interior upper bound moved one float below it, so that evaluation uses the
        patch below the crease (scipy evaluates a knot with the span above it)."""
        (_, u1), (_, v1) = self.domain
        top = np.array([u1, v1])
        below = np.where(hi < top, np.nextafter(hi, -np.inf), hi)
        return np.minimum(uv, below)

    def _newton_project(self, x: np.ndarray, uv: np.ndarray, iterations: int, tol: float,
                        lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Bounded, safeguarded Newton on f = |S(uv) - x|^2 / 2 from the seeds ``uv`` (k, 2) within the per-point
        bounds ``lo``, ``hi`` (k, 2) of smooth patches; returns (k, 2)."""
        (u0, u1), (v0, v1) = self.domain
        scale = np.array([u1 - u0, v1 - v0])
        uv = np.clip(uv, lo, hi)
        active = np.arange(x.shape[0])
        for _ in range(iterations):
            if active.size == 0:
                break
            p, xa, la, ha = uv[active], x[active], lo[active], hi[active]
            e = self._eval_params(p, ha)
            s, su, sv, suu, suv, svv = self.derivatives(e[:, 0], e[:, 1])
            r = s - xa
            f = 0.5 * _dot(r, r)
            g = np.column_stack([_dot(r, su), _dot(r, sv)])
            guu, gvv = _dot(su, su), _dot(sv, sv)
            huu, huv, hvv = guu + _dot(r, suu), _dot(su, sv) + _dot(r, suv), gvv + _dot(r, svv)
            # active set: hold a coordinate on its bound when descent would leave the patch
            held = ((p <= la) & (g > 0)) | ((p >= ha) & (g < 0))
            g = np.where(held, 0.0, g)
            huu = np.where(held[:, 0], guu, huu)
            hvv = np.where(held[:, 1], gvv, hvv)
            huv = np.where(held.any(axis=1), 0.0, huv)
            # Levenberg-Marquardt shift (scaled by the metric diagonal) where the Newton model is not
            # safely positive definite: smallest eigenvalue of D^-1/2 H D^-1/2 kept >= 1e-3
            a, b, c = huu / guu, huv / np.sqrt(guu * gvv), hvv / gvv
            lam_min = 0.5 * (a + c - np.sqrt((a - c) ** 2 + 4.0 * b * b))
            shift = np.maximum(1e-3 - lam_min, 0.0)
            huu, hvv = huu + shift * guu, hvv + shift * gvv
            det = huu * hvv - huv * huv
            step = np.column_stack([huv * g[:, 1] - hvv * g[:, 0], huv * g[:, 0] - huu * g[:, 1]]) / det[:, None]
            new = np.clip(p + step, la, ha)
            fn = self._half_sq_dist(self._eval_params(new, ha), xa)
            worse = fn > f
            for _ in range(16):  # backtrack only the points whose step made things worse
                if not np.any(worse):
                    break
                i = np.flatnonzero(worse)
                step[i] *= 0.5
                new[i] = np.clip(p[i] + step[i], la[i], ha[i])
                fn[i] = self._half_sq_dist(self._eval_params(new[i], ha[i]), xa[i])
                worse[i] = fn[i] > f[i]
            new[worse] = p[worse]
            moved = np.max(np.abs(new - p) / scale, axis=1)
            uv[active] = new
            active = active[moved > tol]
        return uv

    def _half_sq_dist(self, uv: np.ndarray, x: np.ndarray) -> np.ndarray:
        d = self.evaluate(uv[:, 0], uv[:, 1]) - x
        return 0.5 * _dot(d, d)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of two (k, 3) arrays, (k,)."""
    return np.einsum("ij,ij->i", a, b)
