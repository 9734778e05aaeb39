"""``hexframe report FRAME.json --out DIR``: re-export a saved result into a fresh output folder."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import HexframeError
from ..export import FILES, check_target, write_all
from ..frame import load_frame
from ..pipeline import RunResult
from ._common import Parser, Progress, closing_table, fail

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
    try:
        check_target(out, a.force)
        _, doc = load_frame(a.frame)
        result = RunResult.from_dict(doc, where=str(a.frame))
        folder = write_all(result, out, force=a.force, progress=progress.files(len(FILES) + a.connectors),
                           connectors=a.connectors)
    except HexframeError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"{out}: cannot write the outputs ({exc.strerror or exc})")
    if a.json:
        print(json.dumps(result.summary, indent=2))
    elif not a.quiet:
        print(closing_table(result.summary, folder.resolve()))
    if not result.ok:
        print(f"hexframe: warning: {'; '.join(result.summary['flags'])}", file=sys.stderr)
    return 0 if result.ok else 1
