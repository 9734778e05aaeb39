"""``hexframe examples``: list the built-in surfaces."""

from __future__ import annotations

from ..surface import EXAMPLES
from ._common import Parser

__all__ = ["main"]


def main(argv: list[str]) -> int:
    p = Parser(prog="hexframe examples", description="List the built-in surfaces (usable as SURFACE).")
    p.parse_args(argv)
    width = max(len(k) for k in EXAMPLES)
    for name, (_, text) in EXAMPLES.items():
        print(f"{name:<{width}}  {text}")
    return 0
