"""The benchmark rows that reach into the solvers' internals (``make bench`` is not part of ``make test``): the
rationalisation's kernel row calls the LM stages' function directly, whose Jacobian is made on request."""

import json
import sys
from pathlib import Path

import hexframe as hf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_rationalize  # noqa: E402  (benchmarks/ is not a package)


def test_the_kernel_row_times_residuals_jacobian_and_factorisations(thesis, capsys):
    bench_rationalize._kernels(thesis, hf.tessellate(thesis, cells=(4, 4)))
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    cases = [row["case"] for row in rows]
    assert any("residuals + Jacobian" in c for c in cases) and any("LDL^T" in c for c in cases)
    assert all(row["value"] > 0 for row in rows)
