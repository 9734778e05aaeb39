"""The whole run as library calls: surface -> tessellate -> relax -> rationalize -> assess.

>>> import hexframe as hf
>>> from hexframe.pipeline import Settings, run
>>> result = run("thesis", Settings(num=20, lengths=3))      # doctest: +SKIP
>>> result.summary["rationalized"]["lengths"]                # doctest: +SKIP

Units: every stage works in millimetres. A surface in other units (``"m"``, ``"cm"``, ``"in"``, ``"ft"``) is
scaled to mm when it enters :func:`run`; tolerances (``tol``, in mm) are never rescaled. The summary records the
source units and the factor applied (``surface.source_units``, ``surface.scale_to_mm``).

``lengths="auto"`` searches the fewest K for which the rationalisation succeeds (every strut within ``tol`` of its
target and the quality envelope held): K = 1, 2, 4, ... until success (capped at the variations of the relaxed
frame, where plain grouping already meets the tolerance), then bisection between the last failure and the first
success. Success is assumed monotone in K; every K tried is listed in ``summary["lengths_search"]``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from . import metrics
from .checks import angle_range, cell_counts, positive_int, positive_number
from .errors import SettingsError, SurfaceError
from .frame import Frame
from .surface.io import load_surface, surface_from_dict, surface_to_dict
from .surface.nurbs import NurbsSurface
from .tessellate import cell_flattening, tessellate

__all__ = [
    "Settings",
    "RunResult",
    "run",
    "resolve_settings",
    "to_mm",
    "surface_info",
    "check_surface",
    "assess",
    "build_summary",
    "UNIT_SCALE",
    "MAX_RUN_NODES",
    "MERGE_TARGETS_MM",
    "FLATTENED_CELLS",
    "cell_shape_note",
    "RELAX_METHODS",
    "BOUNDARY_MODES",
    "CLUSTER_METHODS",
    "SOLVE_METHODS",
]

log = logging.getLogger("hexframe")

UNIT_SCALE = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4, "ft": 304.8}
MAX_RUN_NODES = 2_000_000  # relaxation and rationalisation hold several sparse (n x n) systems; beyond: refuse
RELAX_METHODS = ("equalize", "thesis", "none")
BOUNDARY_MODES = ("fixed", "slide", "free")
CLUSTER_METHODS = ("kmeans", "sort", "range", "cover")
SOLVE_METHODS = ("solve", "thesis")
LAYOUTS = ("hex", "thesis")
DEFAULT_HEX_CELLS = 400  # without a density, the hex layout aims at about this many regular hexagons
DEFAULT_NUM = 50
FLATTENED_CELLS = (1.25, 0.02)  # a hex frame's cells flattened or stretched beyond 1.25x against regular
# hexagons, with relaxed strut lengths spread by more than 2 % of their mean (std), get a note in the summary

Progress = Callable[[str, str, Any], None]


@dataclass(frozen=True)
class Settings:
    """Every choice of a run. ``None`` means "the default for this surface" (see :func:`resolve_settings`).

    Parameters
    ----------
    layout : {"hex", "thesis"} or None
        Default: "thesis" for the built-in thesis surface or when ``num`` is given, else "hex".
    num : int or None
        Thesis-layout grid size (default 50).
    cells : (int, int) or None
        Hex layout: cells across u and v.
    strut_length : float or None, mm
        Hex layout: the wanted mean strut length. Without cells or strut_length, the length that gives about
        400 regular hexagons on the surface (3 significant digits).
    relax : {"equalize", "thesis", "none"}
        "thesis" is the seed's rule, which keeps the boundary fixed whatever ``boundary`` says.
    boundary : {"fixed", "slide", "free"}
        Boundary mode of the "equalize" relaxation and of the rationalisation.
    lengths : int >= 1 or "auto"
        Number of target lengths K.
    cluster : {"kmeans", "sort", "range", "cover"}
    method : {"solve", "thesis"}
    tol : float > 0, mm
        Length tolerance: a strut is within tolerance when |L - target| <= tol.
    angles : (float, float), degrees
        Quality envelope for node angles.
    node_tol : float > 0, degrees
        Angular tolerance for node types.
    tighten : bool
        Let the rationalisation spend the tolerance on the surface where exact lengths would hold nodes off it
        (:func:`hexframe.rationalize`'s ``tighten``); False keeps the lengths as close to the targets as the
        solve brings them.
    keep_scale : bool
        With a free boundary and the ``equalize`` relaxation, hold the relaxation's mean strut length at the
        drawn frame's (:func:`hexframe.relax`'s ``target_length``) and start the rationalisation from that
        relaxation (``relaxed_start=False``): the frame keeps about its drawn extent. False lets the mean
        length go free, and a free frame then reaches one length by shrinking onto part of the surface (the
        built-in thesis surface's default hex frame: to 24 % of its drawn cell area; held, 97 %). Fixed and
        sliding boundaries hold the extent themselves; this setting does not change them.
    """

    layout: str | None = None
    num: int | None = None
    cells: tuple[int, int] | None = None
    strut_length: float | None = None
    relax: str = "equalize"
    boundary: str = "slide"
    lengths: int | str = 3
    cluster: str = "kmeans"
    method: str = "solve"
    tol: float = 0.1
    angles: tuple[float, float] = (60.0, 165.0)
    node_tol: float = 0.5
    tighten: bool = True
    keep_scale: bool = True

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["cells"] = None if self.cells is None else list(self.cells)
        d["angles"] = list(self.angles)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Settings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise SettingsError(f"settings: unknown key(s) {', '.join(unknown)}")
        kw = dict(d)
        if kw.get("cells") is not None:
            kw["cells"] = tuple(kw["cells"])
        if kw.get("angles") is not None:
            kw["angles"] = tuple(kw["angles"])
        return cls(**kw)


def _choice(value: str, options: tuple[str, ...], name: str) -> str:
    if value not in options:
        raise SettingsError(f"{name}: unknown value {value!r}; choose one of {', '.join(options)}")
    return value


def _flag(value, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise SettingsError(f"{name}: expected true or false, got {value!r}")
    return bool(value)


def resolve_settings(surface: NurbsSurface, settings: Settings) -> Settings:
    """Validate ``settings`` and fill the surface-dependent defaults.

    Raises
    ------
    SettingsError
        Naming the first bad field.
    """
    s = settings
    given_density = s.cells is not None or s.strut_length is not None
    if s.cells is not None and s.strut_length is not None:
        raise SettingsError("density: give either cells or strut_length, not both")
    layout = s.layout
    if layout is None:
        layout = "thesis" if (s.num is not None or (not given_density and surface.name == "thesis")) else "hex"
    _choice(layout, LAYOUTS, "layout")
    num, cells, strut_length = s.num, s.cells, s.strut_length
    if layout == "thesis":
        if given_density:
            raise SettingsError("layout thesis: the density is set by num alone (cells/strut length need --layout hex)")
        num = positive_int(DEFAULT_NUM if num is None else num, "num")
    else:
        if num is not None:
            raise SettingsError("num: only the thesis layout takes num; use cells or strut length for hex")
        if cells is not None:
            cells = cell_counts(cells)
        elif strut_length is not None:
            strut_length = positive_number(strut_length, "strut length")
        else:
            strut_length = _default_strut_length(surface)
    if s.method == "thesis" and layout != "thesis":
        raise SettingsError("method thesis: the seed's release works on the seed's grid; use --layout thesis "
                            "(or --method solve)")
    if s.relax == "thesis" and layout != "thesis":
        raise SettingsError("relax thesis: the seed's D_R() rule works on the seed's grid; use --layout thesis "
                            "(or --relax equalize)")
    lengths = s.lengths
    if lengths != "auto":
        lengths = positive_int(lengths, "lengths")
    lo, hi = angle_range(s.angles)
    return replace(
        s,
        layout=layout,
        num=num,
        cells=cells,
        strut_length=strut_length,
        relax=_choice(s.relax, RELAX_METHODS, "relax"),
        boundary=_choice(s.boundary, BOUNDARY_MODES, "boundary"),
        lengths=lengths,
        cluster=_choice(s.cluster, CLUSTER_METHODS, "cluster"),
        method=_choice(s.method, SOLVE_METHODS, "method"),
        tol=positive_number(s.tol, "tol"),
        angles=(lo, hi),
        node_tol=positive_number(s.node_tol, "node tolerance"),
        tighten=_flag(s.tighten, "tighten"),
        keep_scale=_flag(s.keep_scale, "keep scale"),
    )


# ---------------------------------------------------------------------- surfaces
def to_mm(surface: NurbsSurface) -> tuple[NurbsSurface, float]:
    """``surface`` scaled to millimetres, and the factor applied (1.0 when already in mm).

    Raises
    ------
    SurfaceError
        Unknown units.
    """
    units = surface.units.strip().lower()
    if units not in UNIT_SCALE:
        raise SurfaceError(f"surface {surface.name!r}: unknown units {surface.units!r}; use one of "
                           f"{', '.join(UNIT_SCALE)}")
    k = UNIT_SCALE[units]
    if k == 1.0 and surface.units == "mm":
        return surface, 1.0
    return NurbsSurface(surface.degree, surface.knots, surface.control_points * k, surface.weights, units="mm",
                        name=surface.name), k


def surface_info(surface: NurbsSurface, samples: int = 41) -> dict[str, Any]:
    """Degree, control net, domain, units, bounding box, area and principal curvature range of ``surface``.

    Principal curvatures come from the first (E, F, G) and second (L, M, N) fundamental forms on a
    ``samples x samples`` grid of cell midpoints (so that poles and other degenerate edges are not sampled):
    K = (LN - M^2)/(EG - F^2), H = (EN - 2FM + GL)/(2(EG - F^2)),
    k1,2 = H +- sqrt(H^2 - K). Curvatures are in 1/units; radii in units.
    """
    (u0, u1), (v0, v1) = surface.domain
    tu, tv = (np.linspace(a, b, samples + 1) for a, b in ((u0, u1), (v0, v1)))
    uu, vv = np.meshgrid(0.5 * (tu[1:] + tu[:-1]), 0.5 * (tv[1:] + tv[:-1]), indexing="ij")
    S, Su, Sv, Suu, Suv, Svv = surface.derivatives(uu.ravel(), vv.ravel())
    corners = surface.evaluate(np.array([u0, u0, u1, u1, 0.5 * (u0 + u1)]), np.array([v0, v1, v0, v1, v0]))
    ends = np.vstack([surface.evaluate(tu, np.full_like(tu, v0)), surface.evaluate(tu, np.full_like(tu, v1)),
                      surface.evaluate(np.full_like(tv, u0), tv), surface.evaluate(np.full_like(tv, u1), tv),
                      corners, S])
    n = np.cross(Su, Sv)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12 * max(1.0, float(np.max(norm)))
    n = n[ok] / norm[ok, None]
    E, F, G = (np.einsum("ij,ij->i", a[ok], b[ok]) for a, b in ((Su, Su), (Su, Sv), (Sv, Sv)))
    L, M, N = (np.einsum("ij,ij->i", a[ok], n) for a in (Suu, Suv, Svv))
    den = E * G - F * F
    K = (L * N - M * M) / den
    H = (E * N - 2 * F * M + G * L) / (2 * den)
    disc = np.sqrt(np.maximum(H * H - K, 0.0))
    k1, k2 = H + disc, H - disc
    kmax = np.maximum(np.abs(k1), np.abs(k2))
    cps = surface.control_points.reshape(-1, 3)
    lo, hi = ends.min(axis=0), ends.max(axis=0)
    return {
        "name": surface.name,
        "units": surface.units,
        "degree": list(surface.degree),
        "control_net": list(surface.shape),
        "rational": surface.is_rational,
        "domain": [list(surface.domain[0]), list(surface.domain[1])],
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "bbox_size": (hi - lo).tolist(),
        "control_bbox_size": np.ptp(cps, axis=0).tolist(),
        "samples": int(ok.sum()),
        "degenerate_samples": int((~ok).sum()),
        "k1_range": [float(k1.min()), float(k1.max())] if k1.size else [math.nan, math.nan],
        "k2_range": [float(k2.min()), float(k2.max())] if k2.size else [math.nan, math.nan],
        "gaussian_range": [float(K.min()), float(K.max())] if K.size else [math.nan, math.nan],
        "min_radius": float(1.0 / kmax.max()) if kmax.size and kmax.max() > 0 else math.inf,
        "area": _surface_area(surface),
    }


def check_surface(surface: NurbsSurface, samples: int = 65) -> None:
    """Refuse surfaces a honeycomb cannot be laid on: an edge collapsed to a point, or shorter than 0.1 % of the
    surface's size (a pole, e.g. of a full sphere or a revolved surface touching its axis), or a closed surface
    (opposite edges coincide, e.g. a full cylinder): they would give (near) zero-length struts or duplicate nodes
    on the seam.

    Raises
    ------
    SurfaceError
        Naming the edge; the advice is to trim or split the surface into an open patch.
    """
    (u0, u1), (v0, v1) = surface.domain
    tu, tv = np.linspace(u0, u1, samples), np.linspace(v0, v1, samples)
    edges = {
        f"v = {v0:g}": surface.evaluate(tu, np.full_like(tu, v0)),
        f"v = {v1:g}": surface.evaluate(tu, np.full_like(tu, v1)),
        f"u = {u0:g}": surface.evaluate(np.full_like(tv, u0), tv),
        f"u = {u1:g}": surface.evaluate(np.full_like(tv, u1), tv),
    }
    pts = np.vstack(list(edges.values()))
    size = float(np.linalg.norm(np.ptp(pts, axis=0)))
    eps = 1e-6 * max(size, 1e-300)
    name = surface.name or "surface"
    for edge, p in edges.items():
        length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        if length <= 1e-3 * size:
            what = "collapses to a point (a pole)" if length <= eps else \
                f"nearly collapses to a point ({length:.3g} {surface.units} long, a pole)"
            raise SurfaceError(f"{name}: the edge {edge} {what}; trim the surface to an open patch without poles")
    keys = list(edges)
    for a, b, axis in ((0, 1, "v"), (2, 3, "u")):
        if float(np.abs(edges[keys[a]] - edges[keys[b]]).max()) <= eps:
            raise SurfaceError(f"{name}: the surface is closed in {axis} (edges {keys[a]} and {keys[b]} coincide); "
                               "split it into open patches")


def _surface_area(surface: NurbsSurface, samples: int = 33) -> float:
    """Area of the surface (midpoint rule on a ``samples x samples`` grid), units^2."""
    (u0, u1), (v0, v1) = surface.domain
    tu, tv = (np.linspace(a, b, samples + 1) for a, b in ((u0, u1), (v0, v1)))
    uu, vv = np.meshgrid(0.5 * (tu[1:] + tu[:-1]), 0.5 * (tv[1:] + tv[:-1]), indexing="ij")
    _, su, sv = surface.first_derivatives(uu.ravel(), vv.ravel())
    return float(np.linalg.norm(np.cross(su, sv), axis=1).mean()) * (u1 - u0) * (v1 - v0)


def _default_strut_length(surface: NurbsSurface) -> float:
    """The strut length giving about :data:`DEFAULT_HEX_CELLS` regular hexagons (area 3 sqrt(3)/2 L^2 each),
    rounded to 3 significant digits."""
    length = math.sqrt(_surface_area(surface) / (DEFAULT_HEX_CELLS * 1.5 * math.sqrt(3.0)))
    if not math.isfinite(length) or length <= 0:
        raise SurfaceError(f"{surface.name or 'surface'}: has no area; cannot lay a honeycomb on it")
    return float(f"{length:.3g}")


def _estimate_nodes(surface: NurbsSurface, s: Settings) -> int:
    if s.layout == "thesis":
        return int(0.5 * s.num * s.num)
    if s.cells is not None:
        return (2 * s.cells[0] + 1) * (s.cells[1] + 1)
    return int(2.0 * _surface_area(surface) / (1.5 * math.sqrt(3.0) * s.strut_length**2)) + 1  # 2 nodes per cell


# ---------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything a run produced; :meth:`to_dict` / :meth:`from_dict` make ``frame.json`` lossless.

    Attributes
    ----------
    surface : NurbsSurface, mm
    settings : Settings (resolved)
    initial, relaxed, final : Frame
        Tessellated, relaxed and rationalised frames (same topology, same ids).
    targets : (K,) float, mm, ascending
    assignment : (m,) int64, target index of each strut
    deviation : (n,) float, mm, final node distance to the surface
    relax_report, rationalize_report : dict
        The stages' own reports (JSON-ready).
    timings : dict, seconds per stage
    source : dict, where the surface came from (``source``, ``source_units``, ``scale_to_mm``)
    lengths_search : list of dict, every K tried by ``lengths="auto"`` (one entry otherwise)
    summary : dict, the keys documented in docs/summary.md
    """

    surface: NurbsSurface
    settings: Settings
    initial: Frame
    relaxed: Frame
    final: Frame
    targets: np.ndarray
    assignment: np.ndarray
    deviation: np.ndarray
    relax_report: dict
    rationalize_report: dict
    timings: dict
    source: dict
    lengths_search: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every strut is within tolerance and the quality envelope holds."""
        return bool(self.summary["ok"])

    def to_dict(self) -> dict[str, Any]:
        """The ``frame.json`` document: the final frame's fields plus a ``run`` block with everything else."""
        from . import __version__

        d = self.final.to_dict()
        d["run"] = {
            "hexframe": __version__,
            "surface": surface_to_dict(self.surface),
            "source": _jsonable(self.source),
            "settings": self.settings.to_dict(),
            "initial": {"nodes": self.initial.nodes.tolist(), "uv": self.initial.uv.tolist()},
            "relaxed": {"nodes": self.relaxed.nodes.tolist(), "uv": self.relaxed.uv.tolist()},
            "targets": self.targets.tolist(),
            "assignment": self.assignment.tolist(),
            "deviation": self.deviation.tolist(),
            "relax_report": _jsonable(self.relax_report),
            "rationalize_report": _jsonable(self.rationalize_report),
            "timings_s": _jsonable(self.timings),
            "lengths_search": _jsonable(self.lengths_search),
            "summary": self.summary,
        }
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "frame.json") -> RunResult:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        FrameError, SurfaceFormatError, SettingsError
            Missing or malformed fields, named with ``where``.
        """
        final = Frame.from_dict(d, where=where)
        r = d.get("run")
        if not isinstance(r, Mapping):
            raise SettingsError(f"{where}: missing the 'run' block (was it written by 'hexframe run'?)")
        missing = [k for k in ("surface", "settings", "initial", "relaxed", "targets", "assignment", "deviation",
                               "summary") if k not in r]
        if missing:
            raise SettingsError(f"{where}: 'run' block lacks {', '.join(missing)}")
        surface = surface_from_dict(r["surface"], where=f"{where}: run.surface")
        try:
            initial = final.with_nodes(np.asarray(r["initial"]["nodes"], float), np.asarray(r["initial"]["uv"], float))
            relaxed = final.with_nodes(np.asarray(r["relaxed"]["nodes"], float), np.asarray(r["relaxed"]["uv"], float))
            targets = np.asarray(r["targets"], dtype=np.float64).reshape(-1)
            assignment = np.asarray(r["assignment"], dtype=np.int64).reshape(-1)
            deviation = np.asarray(r["deviation"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, KeyError) as exc:
            raise SettingsError(f"{where}: malformed 'run' arrays ({exc})") from None
        if assignment.shape != (final.n_struts,) or deviation.shape != (final.n_nodes,):
            raise SettingsError(f"{where}: 'run' arrays do not match the frame ({final.n_struts} struts, "
                                f"{final.n_nodes} nodes)")
        if assignment.size and (assignment.min() < 0 or assignment.max() >= targets.size):
            raise SettingsError(f"{where}: run.assignment refers to a target outside 0..{targets.size - 1}")
        return cls(
            surface=surface,
            settings=Settings.from_dict(r["settings"]),
            initial=initial,
            relaxed=relaxed,
            final=final,
            targets=targets,
            assignment=assignment,
            deviation=deviation,
            relax_report=dict(r.get("relax_report", {})),
            rationalize_report=dict(r.get("rationalize_report", {})),
            timings=dict(r.get("timings_s", {})),
            source=dict(r.get("source", {})),
            lengths_search=list(r.get("lengths_search", [])),
            summary=dict(r["summary"]),
        )


def _jsonable(x: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays to Python, NaN and infinity to None."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if x is None or isinstance(x, str):
        return x
    return str(x)


# ---------------------------------------------------------------------- stages
def _relax(frame: Frame, surface: NurbsSurface, s: Settings, callback) -> tuple[Frame, dict]:
    if s.relax == "none":
        return frame, {"method": "none"}
    from .relax import relax
    from .solve import start_angles

    boundary = "fixed" if s.relax == "thesis" else s.boundary  # the seed's D_R() rule keeps the boundary fixed
    target = float(metrics.strut_lengths(frame).mean()) if _holds_scale(s) else None
    # a large sliding frame relaxes a little inside the envelope, so that rationalize can start there with its
    # interior-point pass (solve.start_angles)
    angles = start_angles(frame.n_nodes, boundary, s.angles) if s.method == "solve" else s.angles
    res = relax(frame, surface, method=s.relax, boundary=boundary, angles=angles, tol=s.tol, callback=callback,
                target_length=target)
    return res.frame, dict(res.report)


def _holds_scale(s: Settings) -> bool:
    """Whether the run holds a free frame's mean strut length at the drawn one's (``Settings.keep_scale``)."""
    return s.keep_scale and s.boundary == "free" and s.relax == "equalize"


def _rationalize(frame: Frame, surface: NurbsSurface, s: Settings, k: int, callback):
    from .solve import rationalize

    # holding the scale: from the relaxation held at the drawn mean length, not from rationalize's own free one
    return rationalize(frame, surface, lengths=k, tol=s.tol, boundary=s.boundary, method=s.method,
                       cluster=s.cluster, angles=s.angles, callback=callback, tighten=s.tighten,
                       relaxed_start=False if _holds_scale(s) else None)


# targets closer than this are one stock length: the cut list prints 4 decimals (mm), and at 1e-6 two targets
# 5e-6 mm apart (an already even frame asked for K = 3) were listed as two classes of the same printed length;
# the merged targets are re-checked against the tolerance by assess()
MERGE_TARGETS_MM = 1e-4


def _sorted_targets(targets: np.ndarray, assignment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Targets in ascending order (class A is the shortest), equal targets (within :data:`MERGE_TARGETS_MM`)
    merged into one class, and the assignment renumbered to match."""
    targets = np.asarray(targets, dtype=np.float64).reshape(-1)
    order = np.argsort(targets, kind="stable")
    t = targets[order]
    new = np.concatenate([[True], np.diff(t) > MERGE_TARGETS_MM]) if t.size else np.zeros(0, bool)
    cls = np.cumsum(new) - 1  # merged class of each sorted target
    merged = np.bincount(cls, weights=t) / np.bincount(cls)
    rank = np.empty(order.size, dtype=np.int64)
    rank[order] = cls
    return merged, rank[np.asarray(assignment, dtype=np.int64)]


def assess(frame: Frame, surface: NurbsSurface, targets: np.ndarray, assignment: np.ndarray, tol: float,
           angles: tuple[float, float]) -> dict[str, Any]:
    """Independent check of a rationalised frame: length errors against the targets and the quality envelope.

    Returns
    -------
    dict
        ``max_length_error`` (mm), ``within_tolerance`` (fraction of struts with |L - target| <= tol),
        ``out_of_tolerance`` (count), ``quality`` (:func:`hexframe.metrics.quality`), ``ok``.
    """
    lengths = metrics.strut_lengths(frame)
    err = np.abs(lengths - targets[assignment])
    within = err <= tol * (1.0 + 1e-9)
    q = metrics.quality(frame, surface, angles)
    return {
        "max_length_error": float(err.max()) if err.size else 0.0,
        "within_tolerance": float(within.mean()) if err.size else 1.0,
        "out_of_tolerance": int((~within).sum()),
        "quality": q,
        "ok": bool(within.all() and q["ok"]),
    }


def _attempt(relaxed, surface, s, k, callback):
    rat = _rationalize(relaxed, surface, s, k, callback)
    targets, assignment = _sorted_targets(rat.targets, rat.assignment)
    check = assess(rat.frame, surface, targets, assignment, s.tol, s.angles)
    check["returned_targets"] = int(np.asarray(rat.targets).size)
    entry = {"lengths": int(k), "targets": int(np.asarray(rat.targets).size), "distinct_targets": int(targets.size),
             "ok": check["ok"],
             "max_length_error": check["max_length_error"], "within_tolerance": check["within_tolerance"],
             "envelope_ok": check["quality"]["ok"]}
    return rat, targets, assignment, check, entry


def run(surface: str | NurbsSurface, settings: Settings | None = None, *, surface_name: str | None = None,
        surface_index: int | None = None, progress: Progress | None = None) -> RunResult:
    """Run every stage and return the :class:`RunResult`.

    Parameters
    ----------
    surface : NurbsSurface, built-in name or path (.json / .3dm)
    settings : Settings, optional (defaults: see :class:`Settings`)
    surface_name, surface_index : optional
        Pick an object of a .3dm file.
    progress : callable(stage, event, info), optional
        Called with ``event`` "start", "step" (``info`` is what the stage's callback passed) and "end".

    Raises
    ------
    HexframeError
        Bad surface or settings, named.
    """
    settings = Settings() if settings is None else settings
    if progress is None:
        def progress(stage, event, info):
            return None
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    source_name = surface.name if isinstance(surface, NurbsSurface) else str(surface)
    loaded = load_surface(surface, name=surface_name, index=surface_index)
    source_units = loaded.units
    srf, scale = to_mm(loaded)
    check_surface(srf)
    s = resolve_settings(srf, settings)
    timings["load"] = time.perf_counter() - t0

    n_est = _estimate_nodes(srf, s)
    if n_est > MAX_RUN_NODES:
        raise SettingsError(f"density: about {n_est:,} nodes, more than the {MAX_RUN_NODES:,} a run can hold in "
                            "memory; use fewer cells, a smaller num or a longer strut length")

    def stage(name):
        return lambda *a, **k: progress(name, "step", a[0] if a else k)

    progress("tessellate", "start", None)
    t = time.perf_counter()
    if s.layout == "thesis":
        initial = tessellate(srf, layout="thesis", num=s.num)
    elif s.cells is not None:
        initial = tessellate(srf, layout="hex", cells=s.cells)
    else:
        initial = tessellate(srf, layout="hex", strut_length=s.strut_length)
    timings["tessellate"] = time.perf_counter() - t
    progress("tessellate", "end", None)
    log.info("tessellated: %s", initial)

    progress("relax", "start", None)
    t = time.perf_counter()
    relaxed, relax_report = _relax(initial, srf, s, stage("relax"))
    timings["relax"] = time.perf_counter() - t
    progress("relax", "end", None)

    progress("rationalize", "start", None)
    t = time.perf_counter()
    search: list[dict] = []
    if s.lengths == "auto":
        best = _auto_lengths(relaxed, srf, s, stage("rationalize"), search)
    else:
        best = _attempt(relaxed, srf, s, s.lengths, stage("rationalize"))
        search.append(best[4])
    rat, targets, assignment, check, _ = best
    timings["rationalize"] = time.perf_counter() - t
    progress("rationalize", "end", None)

    result = RunResult(
        surface=srf,
        settings=s,
        initial=initial,
        relaxed=relaxed,
        final=rat.frame,
        targets=targets,
        assignment=assignment,
        deviation=metrics.deviation(rat.frame.nodes, srf),  # measured here, not taken from the solver
        relax_report=_jsonable(relax_report),
        rationalize_report=_jsonable(dict(rat.report)),
        timings=timings,
        source={"source": source_name, "source_units": source_units, "scale_to_mm": scale},
        lengths_search=search,
    )
    t = time.perf_counter()
    summary = build_summary(result, check)
    timings["assess"] = time.perf_counter() - t
    summary["timings_s"] = {k: round(v, 4) for k, v in timings.items()}
    summary["timings_s"]["total"] = round(time.perf_counter() - t0, 4)
    return replace(result, summary=summary)


def _auto_lengths(relaxed, srf, s, callback, search):
    """Fewest K with success: doubling (capped at the relaxed frame's variations), then bisection. The search
    starts at the number of targets the struts the boundary mode makes immovable need on their own (fewer
    cannot succeed), or at 1."""
    from .cluster import cover_count
    from .solve import immovable_struts

    lengths = metrics.strut_lengths(relaxed)
    cap = max(1, metrics.variations(lengths, s.tol))
    stuck = immovable_struts(relaxed, srf, s.boundary) if s.method == "solve" else np.zeros(lengths.size, bool)
    need = cover_count(lengths[stuck], s.tol)
    tried: dict[int, tuple] = {}

    def attempt(k):
        if k not in tried:
            tried[k] = _attempt(relaxed, srf, s, k, callback)
            search.append(tried[k][4])
        return tried[k]

    lo = max(need - 1, 0)  # largest K known to fail
    k = min(max(need, 1), cap)
    while True:
        if attempt(k)[3]["ok"]:
            break
        lo = k
        if k >= cap:
            best = max(tried.values(), key=lambda a: (a[3]["quality"]["ok"], a[3]["within_tolerance"], -a[1].size))
            return best
        k = min(2 * k, cap)
    hi = k
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if attempt(mid)[3]["ok"]:
            hi = mid
        else:
            lo = mid
    return tried[hi]


def _length_block(frame: Frame, tol: float) -> dict[str, Any]:
    """A frame's strut-length figures at ``tol`` and its cells' total area (mm^2)."""
    st = metrics.length_stats(metrics.strut_lengths(frame), tol)
    return {"variations": int(st["variations"]), "distinct": int(st["distinct"]), "mean": float(st["mean"]),
            "std": float(st["std"]), "min": float(st["min"]), "max": float(st["max"]),
            "cell_area": metrics.cell_area(frame)}


def cell_shape_note(initial: Frame, relaxed: Frame, surface: NurbsSurface, relaxed_by: str) -> str | None:
    """A note for a hex frame whose cells are drawn far from regular hexagons (:data:`FLATTENED_CELLS`), naming
    the cell counts that draw near-regular ones with about the same mean strut; None otherwise. Such cells need
    node angles far from 120 degrees for equal struts, so the envelope leaves the relaxation a wider spread (thesis
    surface, slide: --cells 10 20, 1.73x flattened, std 13.7 mm; the 13 x 14 this names, 1.9 mm)."""
    factor, spread = FLATTENED_CELLS
    flattening = cell_flattening(initial)
    if not (flattening < 1.0 / factor or flattening > factor):  # NaN (not a hex frame) included
        return None
    lengths = metrics.strut_lengths(relaxed)
    mean, std = float(lengths.mean()), float(lengths.std())
    if std <= spread * mean:
        return None
    drawn = float(metrics.strut_lengths(initial).mean())
    params = initial.params
    regular = tessellate(surface, layout="hex", strut_length=drawn, orientation=params.get("orientation", "v"),
                         region=params.get("region"))
    cells, counts = list(params.get("cells", [])), list(regular.params["cells"])
    if len(cells) != 2 or counts == cells:  # a hex frame without its counts (built by hand) gets no note
        return None
    shape = "flattened" if flattening < 1.0 else "stretched"
    stage = "relaxed" if relaxed_by != "none" else "drawn"
    return (f"the {cells[0]} x {cells[1]} cells are {shape} {max(flattening, 1.0 / flattening):.2f}x along their "
            f"straight struts against regular hexagons, and the {stage} strut lengths spread by {std:.3g} mm (std, "
            f"{100.0 * std / mean:.0f} % of the mean); --cells {counts[0]} {counts[1]} draws near-regular cells "
            f"with about the same mean strut ({float(metrics.strut_lengths(regular).mean()):.1f} mm against "
            f"{drawn:.1f} mm)")


def build_summary(result: RunResult, check: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``summary.json`` document (keys documented in docs/summary.md); ``check`` from :func:`assess`."""
    from . import __version__
    from .fabricate import class_labels, node_types

    r, s = result, result.settings
    if check is None:
        check = assess(r.final, r.surface, r.targets, r.assignment, s.tol, s.angles)
    q = check["quality"]
    counts = np.bincount(r.assignment, minlength=r.targets.size)
    disp = metrics.displacement(r.final.nodes, r.relaxed.nodes)
    types = node_types(r.final, s.node_tol)
    rat = _length_block(r.final, s.tol)
    rat.update({
        "lengths": r.targets.tolist(),
        "labels": class_labels(r.targets.size),
        "merged_targets": int(check.get("returned_targets", r.targets.size) - r.targets.size),
        "counts": counts.tolist(),
        "max_length_error": check["max_length_error"],
        "within_tolerance": check["within_tolerance"],
        "out_of_tolerance": check["out_of_tolerance"],
        "deviation_mean": float(r.deviation.mean()) if r.deviation.size else 0.0,
        "deviation_max": float(r.deviation.max()) if r.deviation.size else 0.0,
        "displacement_mean_abs_xyz": disp["mean_abs_xyz"],
        "displacement_max": disp["max"],
        "node_angle_min": q["angle_min"],
        "node_angle_max": q["angle_max"],
        "angle_violations": q["angle_violations"],
        "inverted_cells": q["inverted_cells"],
        "self_intersecting_cells": q["self_intersecting_cells"],
        "outside_domain": q["outside_domain"],
        "envelope_ok": q["ok"],
        "converged": bool(r.rationalize_report.get("converged", False)),
        "reason": str(r.rationalize_report.get("reason", "")),
    })
    relax_q = metrics.quality(r.relaxed, r.surface, s.angles)
    relaxed = _length_block(r.relaxed, s.tol)
    relaxed.update({"node_angle_min": relax_q["angle_min"], "node_angle_max": relax_q["angle_max"],
                    "converged": bool(r.relax_report.get("converged", s.relax == "none")),
                    "reason": str(r.relax_report.get("reason", "not relaxed" if s.relax == "none" else ""))})
    init_q = metrics.quality(r.initial, r.surface, s.angles)
    initial = _length_block(r.initial, s.tol)
    initial.update({"node_angle_min": init_q["angle_min"], "node_angle_max": init_q["angle_max"],
                    "cell_flattening": cell_flattening(r.initial)})
    note = cell_shape_note(r.initial, r.relaxed, r.surface, s.relax)
    flags = []
    if check["out_of_tolerance"]:
        flags.append(f"{check['out_of_tolerance']} of {r.final.n_struts} struts miss the {s.tol:g} mm tolerance "
                     f"(worst error {check['max_length_error']:.3f} mm)")
    if not q["ok"]:
        flags.append(f"quality envelope missed: {q['angle_violations']} nodes with angles outside "
                     f"{s.angles[0]:g}-{s.angles[1]:g} deg, {q['inverted_cells']} inverted cells, "
                     f"{q['self_intersecting_cells']} self-intersecting cells, {q['outside_domain']} nodes outside "
                     "the domain")
    from .solve import immovable_reason

    held = immovable_reason(r.rationalize_report) if not check["ok"] and s.method == "solve" else None
    if held:
        flags.append(held)
    summary = {
        "hexframe": __version__,
        "ok": check["ok"],
        "flags": flags,
        "notes": [note] if note else [],
        "surface": {"name": r.surface.name, "units": "mm", **_jsonable(r.source)},
        "nodes": r.final.n_nodes,
        "struts": r.final.n_struts,
        "cells": r.final.n_cells,
        "tolerance": s.tol,
        "initial": initial,
        "relaxed": relaxed,
        "rationalized": rat,
        "node_types": types["count"],
        "node_types_by_degree": types["by_degree"],
        "lengths_search": _jsonable(r.lengths_search),
        "settings": s.to_dict(),
        "timings_s": {k: round(v, 4) for k, v in r.timings.items()},
    }
    return _jsonable(summary)
