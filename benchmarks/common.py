"""Shared helpers for benchmark scripts: timing, peak memory, and the row format ``run.py`` prints.

A benchmark script prints one JSON object per line (use :func:`emit`): ``{"bench", "case", "value", "unit",
"target", "reference", "ok"}``. ``run.py`` runs every ``bench_*.py`` in its own process (so peak memory is the
script's own) and prints the table. Benchmarks never fail the build; they report.

Importing this module tells glibc to keep freed memory (:func:`hexframe.allocator.keep_freed_memory`), as the
command line does, so that every benchmark process measures the solvers as ``hexframe run`` runs them.
"""

from __future__ import annotations

import functools
import json
import resource
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.interpolate import NdBSpline

from hexframe.allocator import keep_freed_memory

keep_freed_memory()  # run.py's header says whether it took


def _timed(fn: Callable[[], Any], repeat: int) -> tuple[list[float], Any]:
    """Wall times of ``repeat`` calls of ``fn`` (s) and the last call's result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return times, out


def best_time(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, Any]:
    """Best wall time of ``repeat`` calls (s) and the last call's result."""
    times, out = _timed(fn, repeat)
    return min(times), out


def median_time(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, list[float], Any]:
    """Median wall time of ``repeat`` calls (s), every call's time, and the last call's result: for the rows
    whose bars a single run of about a second decides, since single runs on the benchmark machine spread by
    up to 40 % within minutes (the median of three is not moved by one slow or one fast run)."""
    times, out = _timed(fn, repeat)
    return float(np.median(times)), times, out


def runs_note(times: list[float]) -> str:
    """The runs behind a :func:`median_time` value, for the reference column."""
    return f"median of {len(times)} runs ({', '.join(f'{t:.3f}' for t in times)} s)"


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def emit(bench: str, case: str, value: float, unit: str, target: str = "", reference: str = "",
         ok: bool | None = None) -> None:
    """Print one result row as a JSON line on stdout."""
    row = {"bench": bench, "case": case, "value": value, "unit": unit, "target": target,
           "reference": reference, "ok": ok}
    print(json.dumps(row), flush=True)


def quick() -> bool:
    """True when run with --quick (smaller sizes, for a smoke run in tests)."""
    return "--quick" in sys.argv


@functools.cache
def machine_reference() -> float:
    """Seconds scipy's NdBSpline takes for 10^6 points of a cubic 10 x 10 surface (best of 3): the same-run
    reference printed beside timed rows, since this machine's speed drifts by about 2x during a day."""
    rng = np.random.default_rng(0)
    knots = np.concatenate([np.zeros(3), np.linspace(0.0, 1.0, 8), np.ones(3)])
    spline = NdBSpline((knots, knots), rng.random((10, 10, 4)), 3)
    uv = rng.random((1_000_000, 2))
    return best_time(lambda: spline(uv))[0]


def reference_note(extra: str = "") -> str:
    """``extra`` and the machine reference, for the reference column of a timed row."""
    ref = f"machine ref {machine_reference():.3f} s (NdBSpline 10^6 pts)"
    return f"{extra}; {ref}" if extra else ref
