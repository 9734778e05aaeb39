"""Per-strut and per-node tables of a run, computed once for every exporter."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import metrics
from ..fabricate import class_labels, cut_list, node_schedule, node_types
from ..pipeline import RunResult

__all__ = ["Tables", "tables"]


@dataclass(frozen=True, eq=False)
class Tables:
    """Arrays behind the CSV files, plots and drawings (mm and degrees).

    lengths (m,), target (m,), error (m,) = lengths - target, labels (K,) str, strut_class (m,) str,
    initial_lengths (m,), relaxed_lengths (m,), displacement (n,) distance from the relaxed (pre-release)
    position, schedule (see :func:`hexframe.fabricate.node_schedule`), types (see
    :func:`hexframe.fabricate.node_types`), cut (see :func:`hexframe.fabricate.cut_list`).
    """

    lengths: np.ndarray
    target: np.ndarray
    error: np.ndarray
    labels: list
    strut_class: np.ndarray
    initial_lengths: np.ndarray
    relaxed_lengths: np.ndarray
    displacement: np.ndarray
    schedule: dict
    types: dict
    cut: list


def tables(result: RunResult) -> Tables:
    """Compute the :class:`Tables` of ``result``."""
    f = result.final
    lengths = metrics.strut_lengths(f)
    target = result.targets[result.assignment]
    labels = class_labels(result.targets.size)
    return Tables(
        lengths=lengths,
        target=target,
        error=lengths - target,
        labels=labels,
        strut_class=np.asarray(labels, dtype=object)[result.assignment],
        initial_lengths=metrics.strut_lengths(result.initial),
        relaxed_lengths=metrics.strut_lengths(result.relaxed),
        displacement=np.linalg.norm(f.nodes - result.relaxed.nodes, axis=1),
        schedule=node_schedule(f),
        types=node_types(f, result.settings.node_tol),
        cut=cut_list(result.targets, result.assignment, lengths),
    )
