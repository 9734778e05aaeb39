"""Test fixtures.

Until the relaxation (hexframe.relax) and rationalisation (hexframe.solve) stages land on main, the CLI and export
tests run against stand-ins that follow their published contract: ``relax(...)`` returns the frame unchanged with a
report, ``rationalize(...)`` picks K targets (the tolerance groups' midpoints when K reaches the number of
variations, else quantiles of the lengths), assigns each strut its nearest target and leaves the nodes where they
are. These are test fixtures only; once the real modules exist they are used instead.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from dataclasses import dataclass

import numpy as np

import hexframe as hf


@dataclass(frozen=True)
class _Relaxed:
    frame: object
    report: dict


@dataclass(frozen=True)
class _Rationalization:
    frame: object
    targets: np.ndarray
    assignment: np.ndarray
    deviation: np.ndarray
    report: dict


def _contract_relax(frame, surface, method="equalize", boundary="fixed", angles=(60, 165), tol=0.1, callback=None):
    if callback is not None:
        callback({"iteration": 0})
    return _Relaxed(frame, {"method": method, "boundary": boundary, "converged": True, "iterations": 0})


def _contract_rationalize(frame, surface, lengths=3, tol=0.1, boundary="fixed", method="solve", cluster="kmeans",
                          targets=None, angles=(60, 165), callback=None):
    lengths_ = hf.metrics.strut_lengths(frame)
    s = np.sort(lengths_)
    starts = hf.metrics.variation_groups(lengths_, tol)
    if lengths >= starts.size:
        ends = np.append(starts[1:], s.size) - 1
        t = 0.5 * (s[starts] + s[ends])
    else:
        t = np.quantile(lengths_, (np.arange(lengths) + 0.5) / lengths)
    assignment = np.argmin(np.abs(lengths_[:, None] - t[None, :]), axis=1)
    err = np.abs(lengths_ - t[assignment])
    if callback is not None:
        callback({"iteration": 1, "max_length_error": float(err.max())})
    dev = surface.closest_point(frame.nodes)[2]
    q = hf.metrics.quality(frame, surface, angles)
    report = {"max_length_error": float(err.max()), "within_tolerance": float((err <= tol).mean()),
              "deviation_mean": float(dev.mean()), "deviation_max": float(dev.max()),
              "angle_min": q["angle_min"], "angle_max": q["angle_max"], "inverted_cells": q["inverted_cells"],
              "converged": True}
    return _Rationalization(frame, t[::-1].copy(), (t.size - 1 - assignment).astype(np.int64), dev, report)


def _install_contract_stand_ins() -> None:
    if importlib.util.find_spec("hexframe.relax") is None:
        mod = types.ModuleType("hexframe.relax")
        mod.relax = _contract_relax
        sys.modules["hexframe.relax"] = mod
    if importlib.util.find_spec("hexframe.solve") is None:
        mod = types.ModuleType("hexframe.solve")
        mod.rationalize = _contract_rationalize
        sys.modules["hexframe.solve"] = mod


_install_contract_stand_ins()
