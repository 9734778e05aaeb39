"""What every subcommand shares: an argument parser whose errors are one line, error reporting, progress bars."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from ..errors import HexframeError
from ..export import FILES, check_target, write_all

__all__ = ["UsageError", "Parser", "positive_float", "positive_int", "angle", "lengths_arg", "Progress", "fail",
           "closing_table", "write_and_print"]


class UsageError(Exception):
    """Bad command-line usage; the message is printed as one line and the exit status is 2."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises :class:`UsageError` instead of printing usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message}")


def positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(x) or x <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return x


def positive_int(text: str) -> int:
    try:
        x = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}") from None
    if x < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return x


def angle(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an angle in degrees, got {text!r}") from None
    if not math.isfinite(x) or not 0 <= x <= 180:
        raise argparse.ArgumentTypeError(f"expected an angle between 0 and 180 degrees, got {text!r}")
    return x


def lengths_arg(text: str) -> int | str:
    if text == "auto":
        return "auto"
    try:
        return positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a positive whole number or 'auto', got {text!r}") from None


def fail(message: str) -> int:
    """Print a one-line error on stderr; exit status 2."""
    print(f"hexframe: error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


class Progress:
    """Progress bars on stderr (tqdm, imported lazily), one per stage; silent when ``enabled`` is False, when
    stderr is not a terminal or when tqdm is missing."""

    def __init__(self, enabled: bool = True) -> None:
        self._tqdm = None
        if enabled and sys.stderr.isatty():
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            self._tqdm = tqdm
        self._bar = None

    def __call__(self, stage: str, event: str, info) -> None:
        if self._tqdm is None:
            return
        if event == "start":
            self._bar = self._tqdm(desc=f"{stage:<12}", total=None, file=sys.stderr, leave=False, unit="it")
        elif event == "step" and self._bar is not None:
            self._bar.update(1)
        elif event == "end" and self._bar is not None:
            self._bar.close()
            self._bar = None

    def files(self, total: int):
        """A callable(file name) that advances a bar over ``total`` files."""
        if self._tqdm is None:
            return None
        bar = self._tqdm(desc=f"{'export':<12}", total=total, file=sys.stderr, leave=False, unit="file")

        def step(name: str) -> None:
            bar.set_postfix_str(name)
            bar.update(1)
            if bar.n >= total:
                bar.close()

        return step


def _areas(initial: dict, relaxed: dict, final: dict) -> str:
    """The cells' total area drawn, relaxed and final (m^2), the last two as shares of the drawn one: a free
    boundary may shrink a frame to a fraction of the surface it was drawn on."""
    drawn = initial["cell_area"]

    def share(a: float) -> str:
        return f" ({100.0 * a / drawn:.0f} %)" if drawn > 0 else ""

    return (f"drawn {drawn / 1e6:.3g} m2, relaxed {relaxed['cell_area'] / 1e6:.3g} m2{share(relaxed['cell_area'])}, "
            f"final {final['cell_area'] / 1e6:.3g} m2{share(final['cell_area'])}")


def closing_table(summary: dict, folder) -> str:
    """The key figures of a run, as printed after ``hexframe run`` and ``hexframe report``."""
    r, i, x = summary["rationalized"], summary["initial"], summary["relaxed"]
    tol = summary["tolerance"]

    def n(v, d=2):
        return "n/a" if v is None else f"{v:.{d}f}"

    shown = 8
    classes = ", ".join(f"{lab} {tg:.2f} mm x{c}" for lab, tg, c in zip(r["labels"][:shown], r["lengths"][:shown],
                                                                          r["counts"][:shown], strict=True))
    if len(r["lengths"]) > shown:
        classes += f", ... ({len(r['lengths'])} classes: see cutlist.csv)"
    if r.get("merged_targets"):
        classes += f" ({r['merged_targets']} equal target(s) merged)"
    asked = summary["settings"].get("lengths")
    if isinstance(asked, int) and asked > len(r["lengths"]) + r.get("merged_targets", 0):
        classes += f" ({asked} asked: the frame needs fewer)"
    rows = [
        ("surface", f"{summary['surface']['name']} ({summary['surface']['source_units']}"
                    + (f", scaled x{summary['surface']['scale_to_mm']:g} to mm)" if summary['surface']['scale_to_mm']
                       != 1 else ")")),
        ("nodes / struts / cells", f"{summary['nodes']} / {summary['struts']} / {summary['cells']}"),
        (f"variations at {tol:g} mm", f"initial {i['variations']}, relaxed {x['variations']}"),
        (f"strut lengths (K={len(r['lengths'])})", classes),
        *([("fewest lengths search", ", ".join(f"K={e['lengths']} {'ok' if e['ok'] else 'missed'}"
                                               for e in summary["lengths_search"]))]
          if summary["settings"]["lengths"] == "auto" else []),
        ("max length error", f"{n(r['max_length_error'], 3)} mm (tolerance {tol:g} mm), "
                             f"{summary['struts'] - r['out_of_tolerance']} of {summary['struts']} struts within"),
        ("deviation mean / max", f"{n(r['deviation_mean'], 3)} / {n(r['deviation_max'], 3)} mm"),
        ("cell area", _areas(i, x, r)),
        ("node angles", f"{n(r['node_angle_min'], 1)} .. {n(r['node_angle_max'], 1)} deg, "
                        f"{r['inverted_cells']} inverted cells"),
        ("node types", str(summary["node_types"])),
        ("time", f"{summary['timings_s'].get('total', 0.0):.1f} s"),
        ("status", "OK: within tolerance and envelope" if summary["ok"] else "MISSED: " + "; ".join(summary["flags"])),
        *(("note", text) for text in summary.get("notes", [])),
        ("outputs", str(folder)),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def write_and_print(make_result: Callable[[], Any], out: Path, args: argparse.Namespace, progress: Progress) -> int:
    """Build the run's result, write its folder atomically, print the closing table (or the summary with
    ``--json``); the exit status: 0 within tolerance and envelope, 1 missed (outputs written), 2 bad input."""
    try:
        check_target(out, args.force)
        result = make_result()
        folder = write_all(result, out, force=args.force, progress=progress.files(len(FILES) + args.connectors),
                           connectors=args.connectors)
    except HexframeError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"{out}: cannot write the outputs ({exc.strerror or exc})")
    if args.json:
        print(json.dumps(result.summary, indent=2))
    elif not args.quiet:
        print(closing_table(result.summary, folder.resolve()))
    if not result.ok:
        print(f"hexframe: warning: {'; '.join(result.summary['flags'])}", file=sys.stderr)
    if not args.quiet:
        for text in result.summary.get("notes", []):
            print(f"hexframe: note: {text}", file=sys.stderr)
    return 0 if result.ok else 1
