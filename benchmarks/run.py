"""Run every benchmarks/bench_*.py in its own process and print one table: `make bench`.

Each script prints JSON rows (see common.py); this prints them with the machine's figures beside the targets
and the references measured in the same run. Options: --quick (small sizes), --only NAME (substring filter).
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path

from hexframe.allocator import keep_freed_memory

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    only = argv[argv.index("--only") + 1] if "--only" in argv else ""
    scripts = sorted(p for p in HERE.glob("bench_*.py") if only in p.stem)
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}")
    # common.py makes the same call in each benchmark's process; this one only says whether it takes here
    print(f"allocator: glibc keeps freed memory, as hexframe run has it (hexframe.allocator.keep_freed_memory): "
          f"{'yes' if keep_freed_memory() else 'no (not glibc)'}")
    rows, failed = [], []
    for script in scripts:
        cmd = [sys.executable, str(script)] + (["--quick"] if quick else [])
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=HERE.parent)
        if proc.returncode != 0:
            failed.append((script.name, proc.stderr.strip().splitlines()[-1:] or ["(no message)"]))
        for line in proc.stdout.splitlines():
            if line.startswith("{"):
                rows.append(json.loads(line))
    header = ("benchmark", "case", "measured", "target", "reference (same run)", "ok")
    table = [header] + [
        (r["bench"], r["case"], f"{r['value']:.4g} {r['unit']}", r["target"], r["reference"],
         "" if r["ok"] is None else ("yes" if r["ok"] else "NO"))
        for r in rows
    ]
    widths = [max(len(str(row[i])) for row in table) for i in range(len(header))]
    for k, row in enumerate(table):
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    for name, msg in failed:
        print(f"FAILED {name}: {msg[0]}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
