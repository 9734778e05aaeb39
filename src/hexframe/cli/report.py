"""``hexframe report FRAME.json --out DIR``: re-export a saved result into a fresh output folder."""

from __future__ import annotations

from pathlib import Path

from ..frame import load_frame
from ..pipeline import RunResult
from ._common import Parser, Progress, write_and_print

__all__ = ["main"]


def main(argv: list[str]) -> int:
    p = Parser(prog="hexframe report", description="Rebuild every output file from a frame.json written by "
               "'hexframe run' (the frame, targets, assignment, settings, summary and surface it holds).")
    p.add_argument("frame", metavar="FRAME.json", help="a frame.json from an output folder")
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.add_argument("--connectors", action="store_true",
                   help="also write one illustrative connector STL per node type (connectors/, ~0.07 s per type)")
    p.add_argument("--quiet", action="store_true", help="no progress bars and no closing table")
    p.add_argument("--json", action="store_true", help="print summary.json on stdout instead of the table")
    a = p.parse_args(argv)
    out = Path(a.out)
    progress = Progress(enabled=not a.quiet)

    def rebuild() -> RunResult:
        _, doc = load_frame(a.frame)
        return RunResult.from_dict(doc, where=str(a.frame))

    return write_and_print(rebuild, out, a, progress)
