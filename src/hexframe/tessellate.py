"""Honeycomb layouts on a surface's parameter domain.

Two layouts:

``hex``
    A honeycomb whose straight struts run along one parameter direction, mapped affinely onto the domain (or a
    sub-rectangle of it). Its lattice is the "brick wall" form of the honeycomb: nodes ``(i, j)`` for
    ``i = 0..I``, ``j = 0..J``; zig-zag struts ``(i, j)-(i+1, j)``; straight struts ``(i, j)-(i, j+1)`` where
    ``i + j`` is even. In lattice units a node sits at ``x = i sqrt(3)/2``, ``y = 1.5 j + (0.5 if i + j even)``,
    so every strut has unit length before the map. The domain's four edges pass through the outermost nodes:
    the first and last columns, the lower nodes of the first zig-zag row and the upper nodes of the last.
    Those nodes are the boundary (two struts each, except that with an even number of cell rows the two far
    corners carry a single strut); every other node has three; every cell is a hexagon.

``thesis``
    The seed's own grid, transcribed from its Appendix II (see ``docs/method.md`` for every reading made).
"""

from __future__ import annotations

import numpy as np

from .checks import cell_counts, positive_int, positive_number
from .errors import SettingsError
from .frame import Frame
from .surface.nurbs import NurbsSurface

__all__ = ["tessellate", "cell_flattening", "MAX_NODES"]

MAX_NODES = 20_000_000  # a frame this large needs several GB; beyond it we refuse rather than swap


def _check_region(surface: NurbsSurface, region) -> tuple[tuple[float, float], tuple[float, float]]:
    if region is None:
        return surface.domain
    try:
        (a0, a1), (b0, b1) = ((float(region[0][0]), float(region[0][1])), (float(region[1][0]), float(region[1][1])))
    except (TypeError, ValueError, IndexError):
        raise SettingsError(f"region: expected ((u0, u1), (v0, v1)), got {region!r}") from None
    (u0, u1), (v0, v1) = surface.domain
    eps = 1e-12 * max(1.0, abs(u0), abs(u1), abs(v0), abs(v1))
    if not (u0 - eps <= a0 < a1 <= u1 + eps and v0 - eps <= b0 < b1 <= v1 + eps):
        raise SettingsError(
            f"region: (({a0:g}, {a1:g}), ({b0:g}, {b1:g})) must be a non-empty rectangle inside the domain "
            f"(({u0:g}, {u1:g}), ({v0:g}, {v1:g}))"
        )
    return (max(a0, u0), min(a1, u1)), (max(b0, v0), min(b1, v1))


def _hex_lattice(nu: int, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Brick-wall honeycomb with ``nu`` cells across x and ``nv`` rows of cells across y.

    Returns
    -------
    xy : (n, 2) float in [0, 1]^2 (normalised lattice coordinates)
    struts : (m, 2) int64, a < b
    cells : (c, 6) int64, counter-clockwise in (x, y)
    boundary : (n,) bool
    ij : (n, 2) int64 lattice indices
    """
    ni, nj = 2 * nu + 1, nv + 1  # columns i = 0..2nu, rows j = 0..nv
    i, j = np.meshgrid(np.arange(ni), np.arange(nj), indexing="ij")
    i, j = i.ravel(), j.ravel()
    up = (i + j) % 2 == 0  # node whose straight strut goes up (+y)
    # drop the nodes hanging below the first row and above the last: none, by construction the straight
    # struts below row 0 and above row nv are simply not made
    keep = np.ones(i.size, dtype=bool)
    node_id = np.full((ni, nj), -1, dtype=np.int64)
    node_id[i[keep], j[keep]] = np.arange(int(keep.sum()))
    x = i * (np.sqrt(3.0) / 2.0)
    y = 1.5 * j + np.where(up, 0.5, 0.0)
    # zig-zag struts
    zi, zj = np.meshgrid(np.arange(ni - 1), np.arange(nj), indexing="ij")
    zig = np.column_stack([node_id[zi.ravel(), zj.ravel()], node_id[zi.ravel() + 1, zj.ravel()]])
    # straight struts from up-nodes of rows 0..nv-1
    si, sj = np.meshgrid(np.arange(ni), np.arange(nj - 1), indexing="ij")
    si, sj = si.ravel(), sj.ravel()
    sel = (si + sj) % 2 == 0
    straight = np.column_stack([node_id[si[sel], sj[sel]], node_id[si[sel], sj[sel] + 1]])
    struts = np.vstack([zig, straight])
    struts = np.sort(struts, axis=1)
    # cells: bricks with their left column at i, rows j..j+1, i + j even
    ci, cj = np.meshgrid(np.arange(ni - 2), np.arange(nj - 1), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()
    sel = (ci + cj) % 2 == 0
    ci, cj = ci[sel], cj[sel]
    cells = np.column_stack(
        [
            node_id[ci, cj],
            node_id[ci + 1, cj],
            node_id[ci + 2, cj],
            node_id[ci + 2, cj + 1],
            node_id[ci + 1, cj + 1],
            node_id[ci, cj + 1],
        ]
    )
    xmax = (ni - 1) * np.sqrt(3.0) / 2.0
    ymax = 1.5 * (nj - 1) + 0.5
    xy = np.column_stack([x / xmax, y / ymax])
    degree = np.bincount(struts.ravel(), minlength=xy.shape[0])
    boundary = degree < 3
    return xy, struts.astype(np.int64), cells.astype(np.int64), boundary, np.column_stack([i, j])


def _mean_iso_lengths(surface: NurbsSurface, region, samples: int = 33) -> tuple[float, float]:
    """Mean 3D length of the u-iso and v-iso curves across ``region`` (polyline estimate), in surface units."""
    (u0, u1), (v0, v1) = region
    uu, vv = np.meshgrid(np.linspace(u0, u1, 4 * samples), np.linspace(v0, v1, samples), indexing="ij")
    p = surface.evaluate(uu.ravel(), vv.ravel()).reshape(uu.shape + (3,))
    along_u = np.linalg.norm(np.diff(p, axis=0), axis=2).sum(axis=0).mean()
    uu, vv = np.meshgrid(np.linspace(u0, u1, samples), np.linspace(v0, v1, 4 * samples), indexing="ij")
    p = surface.evaluate(uu.ravel(), vv.ravel()).reshape(uu.shape + (3,))
    along_v = np.linalg.norm(np.diff(p, axis=1), axis=2).sum(axis=1).mean()
    return float(along_u), float(along_v)


def _counts_for_length(surface, region, strut_length: float, orientation: str) -> tuple[int, int]:
    """Cell counts (across the zig-zag direction, across the straight-strut direction) for a mean length."""
    lu, lv = _mean_iso_lengths(surface, region)
    if orientation == "u":  # straight struts run along u: the lattice's y is u
        lu, lv = lv, lu
    # lattice extents in strut lengths: x = 2 nu sqrt(3)/2 = nu sqrt(3), y = 1.5 nv + 0.5
    nx = max(1, int(round(lu / (np.sqrt(3.0) * strut_length))))
    ny = max(1, int(round((lv / strut_length - 0.5) / 1.5)))
    return nx, ny


def cell_flattening(frame: Frame) -> float:
    """How far a hex frame's cells, as tessellated, are from regular hexagons: the lattice's 3D scale along the
    straight struts over its scale across them (1 for regular hexagons; below 1 the cells are flattened, above 1
    stretched). From the median straight strut s and the median zig-zag strut z, which spans sqrt(3)/2 lattice
    units across and 1/2 along: ``z^2 = 3/4 x^2 + 1/4 s^2`` gives the scale across, x. The straight struts are
    those whose two nodes share their u (their v with ``orientation="u"``), which holds for a frame as
    :func:`tessellate` draws it, not after a relaxation has moved its nodes. NaN for a frame of another layout."""
    if frame.layout != "hex" or frame.n_struts == 0:
        return float("nan")
    along = 0 if frame.params.get("orientation", "v") == "v" else 1  # the parameter the straight struts keep
    a, b = frame.struts[:, 0], frame.struts[:, 1]
    straight = frame.uv[a, along] == frame.uv[b, along]
    if not straight.any() or straight.all():
        return float("nan")
    lengths = np.linalg.norm(frame.nodes[b] - frame.nodes[a], axis=1)
    s, z = float(np.median(lengths[straight])), float(np.median(lengths[~straight]))
    across_sq = (z * z - 0.25 * s * s) / 0.75
    return s / np.sqrt(across_sq) if across_sq > 0 else float("inf")


def _hex_frame(surface, region, nx: int, ny: int, orientation: str) -> Frame:
    n_est = (2 * nx + 1) * (ny + 1)
    if n_est > MAX_NODES:
        raise SettingsError(
            f"density: {n_est:,} nodes requested, more than the {MAX_NODES:,} this machine can hold; "
            "use fewer cells or a longer strut length"
        )
    xy, struts, cells, boundary, ij = _hex_lattice(nx, ny)
    (u0, u1), (v0, v1) = region
    if orientation == "v":  # straight struts along v: lattice x -> u, y -> v
        uv = np.column_stack([u0 + (u1 - u0) * xy[:, 0], v0 + (v1 - v0) * xy[:, 1]])
    else:  # straight struts along u: lattice y -> u, x -> v; swapping axes mirrors, so reverse cell order
        uv = np.column_stack([u0 + (u1 - u0) * xy[:, 1], v0 + (v1 - v0) * xy[:, 0]])
        cells = cells[:, ::-1]
    # exact edge values (no rounding drift) for nodes on the edges
    uv[:, 0] = np.clip(uv[:, 0], u0, u1)
    uv[:, 1] = np.clip(uv[:, 1], v0, v1)
    nodes = surface.evaluate(uv[:, 0], uv[:, 1])
    cells_uv = (nx, ny) if orientation == "v" else (ny, nx)
    params = {
        "cells": list(cells_uv),
        "orientation": orientation,
        "region": [[u0, u1], [v0, v1]],
    }
    return Frame(nodes, uv, struts, cells, boundary, layout="hex", params=params)


def _thesis_frame(surface: NurbsSurface, num: int) -> Frame:
    """The seed's grid (Appendix II), with the springs its ``display()`` draws.

    Grid node ``nodes[p][q]`` sits at ``u = 0.25 + 0.5 (p + 0.5) / (num - 1)``, ``v = 0.25 + 0.5 q / (num - 1)``
    (the seed's fixed constants, which assume the seed's domain [0.25, 0.75]; other domains are mapped
    affinely). For ``p = 0..num-2`` and ``q = (p % 2) * 2 + 1, +4, ... < num - 1`` with ``p > 0``, springs go
    from ``(p, q)`` to ``(p-1, q-1)`` (drawn when ``p > 1``), ``(p, q+1)`` (drawn when ``1 < p < num-2`` and
    ``q < num-3``) and ``(p+1, q-1)`` (drawn when ``p < num-2``). Only drawn springs are struts; grid nodes no
    strut uses are dropped. Nodes are numbered in (p, q) order, struts in the seed's loop order.
    """
    if num < 8:
        raise SettingsError(f"num: the thesis layout needs num >= 8, got {num}")
    if num * num > MAX_NODES:
        raise SettingsError(f"num: {num} gives {num * num:,} grid nodes, more than {MAX_NODES:,}")
    # the loop's (p, q) in its own order: p ascending, then q ascending
    pq = np.array(
        [(p, q) for p in range(1, num - 1) for q in range((p % 2) * 2 + 1, num - 1, 4) if q > 0], dtype=np.int64
    )
    p, q = pq[:, 0], pq[:, 1]
    # per (p, q): spring1 -> (p-1, q-1), spring2 -> (p, q+1), spring3 -> (p+1, q-1), with the draw conditions
    ends = np.stack([np.column_stack([p - 1, q - 1]), np.column_stack([p, q + 1]), np.column_stack([p + 1, q - 1])], 1)
    drawn = np.column_stack([p > 1, (p > 1) & (q < num - 3) & (p < num - 2), p < num - 2])
    springs = np.concatenate([np.repeat(pq[:, None, :], 3, axis=1), ends], axis=2)[drawn]  # (m, 4)
    ends = np.vstack([springs[:, :2], springs[:, 2:]])
    key = ends[:, 0] * num + ends[:, 1]
    used = np.unique(key)  # sorted: (p, q) lexicographic order
    grid = np.column_stack([used // num, used % num])
    index = np.full(num * num, -1, dtype=np.int64)
    index[used] = np.arange(used.size)
    a = index[springs[:, 0] * num + springs[:, 1]]
    b = index[springs[:, 2] * num + springs[:, 3]]
    struts = np.sort(np.column_stack([a, b]), axis=1)
    # the seed's parameters in its own domain [0.25, 0.75]^2, mapped onto this surface's domain
    pu = 0.25 + 0.5 * (grid[:, 0] + 0.5) / (num - 1)
    pv = 0.25 + 0.5 * grid[:, 1] / (num - 1)
    (u0, u1), (v0, v1) = surface.domain
    uv = np.column_stack([u0 + (u1 - u0) * (pu - 0.25) / 0.5, v0 + (v1 - v0) * (pv - 0.25) / 0.5])
    nodes = surface.evaluate(uv[:, 0], uv[:, 1])
    cells = _thesis_cells(grid, struts, index, num)
    boundary = np.bincount(struts.ravel(), minlength=used.size) < 3
    return Frame(nodes, uv, struts, cells, boundary, layout="thesis", params={"num": num}, grid=grid)


def _thesis_cells(grid: np.ndarray, struts: np.ndarray, index: np.ndarray, num: int) -> np.ndarray:
    """Hexagons of the seed grid whose six struts all exist, counter-clockwise in (u, v).

    Every grid node ``(p, q)`` is tried as a hexagon's bottom (lowest-q) node; the hexagon is
    ``(p, q) -> (p+1, q+1) -> (p+1, q+2) -> (p, q+3) -> (p-1, q+2) -> (p-1, q+1)``. (Trying only the second
    nodes of the seed's pairs missed the hexagons that rest on the q = 0 nodes.)
    """
    p, q = grid[:, 0], grid[:, 1]
    offsets = [(0, 0), (1, 1), (1, 2), (0, 3), (-1, 2), (-1, 1)]
    cand_p = np.column_stack([p + dp for dp, _ in offsets])
    cand_q = np.column_stack([q + dq for _, dq in offsets])
    inside = (cand_p >= 0) & (cand_p < num) & (cand_q >= 0) & (cand_q < num)
    ok = inside.all(axis=1)
    cand = np.where(inside, index[np.clip(cand_p, 0, num - 1) * num + np.clip(cand_q, 0, num - 1)], -1)[ok]
    cand = cand[(cand >= 0).all(axis=1)]
    n = int(index.max()) + 1
    have = np.unique(struts[:, 0] * n + struts[:, 1])
    e = np.sort(np.stack([cand, np.roll(cand, -1, axis=1)], axis=2), axis=2)
    keys = e[..., 0] * n + e[..., 1]
    complete = np.isin(keys, have).all(axis=1)
    return cand[complete]  # the listed cycle is counter-clockwise in (u, v)


def tessellate(
    surface: NurbsSurface,
    *,
    layout: str = "hex",
    cells: tuple[int, int] | None = None,
    strut_length: float | None = None,
    num: int | None = None,
    orientation: str = "v",
    region=None,
) -> Frame:
    """Lay a honeycomb on ``surface``.

    Parameters
    ----------
    surface : NurbsSurface
    layout : {"hex", "thesis"}
    cells : (int, int), optional
        ``hex``: cells across u and across v.
    strut_length : float, optional
        ``hex``: the wanted mean 3D strut length, in surface units (the cell counts are fitted to it).
    num : int, optional
        ``thesis``: the seed's grid size (``num = 50`` gives the seed's 1,150-node case).
    orientation : {"v", "u"}
        ``hex``: the parameter direction the straight struts run along.
    region : ((u0, u1), (v0, v1)), optional
        ``hex``: a sub-rectangle of the domain to cover (default: the whole domain).

    Returns
    -------
    Frame
        Nodes on the surface; boundary nodes on the region's edges.

    Raises
    ------
    SettingsError
        Unknown layout, missing or non-positive density, a region outside the domain, or a density that
        would not fit in memory.
    """
    if not isinstance(surface, NurbsSurface):
        raise SettingsError(
            f"surface: expected a NurbsSurface (see hexframe.load_surface), got {type(surface).__name__}"
        )
    if layout == "thesis":
        if cells is not None or strut_length is not None or region is not None:
            raise SettingsError("layout 'thesis': density is set by num alone (no cells, strut_length, region)")
        return _thesis_frame(surface, positive_int(50 if num is None else num, "num"))
    if layout != "hex":
        raise SettingsError(f"layout: unknown layout {layout!r}; choose 'hex' or 'thesis'")
    if num is not None:
        raise SettingsError("num: only the 'thesis' layout takes num; use cells or strut_length")
    if orientation not in ("u", "v"):
        raise SettingsError(f"orientation: expected 'u' or 'v', got {orientation!r}")
    reg = _check_region(surface, region)
    if (cells is None) == (strut_length is None):
        raise SettingsError("density: give exactly one of cells=(nu, nv) or strut_length=L")
    if cells is not None:
        cu, cv = cell_counts(cells)
        nx, ny = (cu, cv) if orientation == "v" else (cv, cu)
        return _hex_frame(surface, reg, nx, ny, orientation)
    target = positive_number(strut_length, "strut_length")
    nx, ny = _counts_for_length(surface, reg, target, orientation)
    n_est = (2 * nx + 1) * (ny + 1)
    if n_est > MAX_NODES:
        raise SettingsError(
            f"strut_length: {target:g} {surface.units} needs about {n_est:,} nodes, more than the {MAX_NODES:,} "
            "this machine can hold"
        )
    # refine: the straight and zig-zag struts stretch differently on a curved surface; rescale the counts by
    # the measured mean length and keep the closest of a few candidates
    best = None
    for _ in range(3):
        frame = _hex_frame(surface, reg, nx, ny, orientation)
        lengths = np.linalg.norm(frame.nodes[frame.struts[:, 1]] - frame.nodes[frame.struts[:, 0]], axis=1)
        mean = float(lengths.mean())
        if best is None or abs(mean - target) < abs(best[0] - target):
            best = (mean, frame)
        ratio = mean / target
        nx2, ny2 = max(1, int(round(nx * ratio))), max(1, int(round(ny * ratio)))
        if (nx2, ny2) == (nx, ny):
            break
        nx, ny = nx2, ny2
    frame = best[1]
    return Frame(
        frame.nodes, frame.uv, frame.struts, frame.cells, frame.boundary, "hex",
        {**frame.params, "strut_length": target},
    )
