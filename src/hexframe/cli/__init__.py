"""The ``hexframe`` command: one module per subcommand, each with ``main(argv) -> int``.

Exit status: 0 done and within tolerance; 1 done but the tolerance or the quality envelope was missed (outputs
written, the miss flagged in them); 2 bad input or usage (a one-line message on stderr, nothing written).

Before a command runs, glibc is told to keep freed memory (:func:`hexframe.allocator.keep_freed_memory`): the
solvers' arrays then cost no page faults.
"""

from __future__ import annotations

import sys

from .. import __version__
from ..allocator import keep_freed_memory
from ._common import UsageError, fail

__all__ = ["main", "COMMANDS"]

COMMANDS = {
    "run": "surface -> honeycomb frame in a few strut lengths -> output folder",
    "info": "describe a surface (degree, control net, domain, units, size, curvature)",
    "examples": "list the built-in surfaces",
    "report": "re-export a saved result (frame.json) into an output folder",
}

_USAGE = "usage: hexframe [--version] {run,info,examples,report} ...\n\n" + "\n".join(
    f"  {k:<9} {v}" for k, v in COMMANDS.items()) + "\n\n'hexframe COMMAND --help' for the options of each."


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(_USAGE)
        return 0 if args else 2
    if args[0] == "--version":
        print(f"hexframe {__version__}")
        return 0
    cmd, rest = args[0], args[1:]
    if cmd == "run":
        from .run import main as sub
    elif cmd == "info":
        from .info import main as sub
    elif cmd == "examples":
        from .examples import main as sub
    elif cmd == "report":
        from .report import main as sub
    else:
        return fail(f"unknown command {cmd!r}; choose one of {', '.join(COMMANDS)}")
    keep_freed_memory()
    try:
        return sub(rest)
    except UsageError as exc:
        return fail(str(exc))
    except KeyboardInterrupt:
        print("hexframe: interrupted", file=sys.stderr)
        return 130
