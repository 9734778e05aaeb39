import platform
import subprocess
import sys

import pytest

import hexframe.cli
from hexframe.allocator import keep_freed_memory
from hexframe.errors import SettingsError

GLIBC = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"

# page faults while 50 pairs of 1 MB arrays are made and dropped, after the settings (or without them)
_FAULTS = """
import resource, sys
import numpy as np
from hexframe.allocator import keep_freed_memory
took = keep_freed_memory() if sys.argv[1] == "kept" else None
a = np.ones(1 << 17); b = 2.0 * a; del a, b
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(50):
    a = np.ones(1 << 17); b = 2.0 * a; del a, b
print(took, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", _FAULTS, mode], capture_output=True, text=True, check=True)
    took, faults = out.stdout.split()
    return took, int(faults)


@pytest.mark.skipif(not GLIBC, reason="the settings are glibc's")
def test_kept_freed_memory_costs_no_page_faults_for_the_next_arrays():
    took, kept = _faults("kept")
    assert took == "True"
    # 256 pages a 1 MB array: without the settings every new array faults its pages in again (about 24,000
    # faults on this project's machines)
    assert kept < 256
    _, default = _faults("default")
    assert kept <= default


def test_bad_allocator_settings_are_refused():
    for bad in ({"mmap_threshold_mb": -1}, {"trim_threshold_mb": 1.5}, {"top_pad_mb": True},
                {"trim_threshold_mb": 2048}):
        with pytest.raises(SettingsError, match=next(iter(bad))):
            keep_freed_memory(**bad)


def test_the_command_line_keeps_freed_memory_before_a_command(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(hexframe.cli, "keep_freed_memory", lambda: calls.append(1) or True)
    assert hexframe.cli.main(["examples"]) == 0
    assert calls == [1]
