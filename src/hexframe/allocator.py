"""The C allocator's settings for the solvers' short-lived arrays: :func:`keep_freed_memory` (glibc only).

The solvers make and drop many large arrays per iteration (on the thesis case the Gram assembly's products alone
are 1.5 MB). By default glibc hands memory freed at the top of its heap back to the system once more than its
trim threshold is free, and it maps large blocks afresh. Each such array is then paid for again in page faults,
with the kernel zeroing every page. A thesis-case relaxation (``relax(..., "equalize", "slide")``) took
40,000-47,000 page faults, 0.10-0.12 s of system time in runs of 1.17-1.22 s; with these settings it took 0-10,
in 0.98-1.10 s (docs/benchmarks.md, session 22).

The settings are process-wide and last until the process ends, so the library never changes them by itself.
The command line calls :func:`keep_freed_memory` before it runs a command, and so do the benchmarks. A program
or a notebook can call it once at its start.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import platform

from .errors import SettingsError

# mallopt's parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
_MB = 1 << 20
_MAX_MB = 2048  # the settings are C ints of bytes


def keep_freed_memory(mmap_threshold_mb: int = 32, trim_threshold_mb: int = 1024, top_pad_mb: int = 64) -> bool:
    """Have glibc keep freed memory for the next arrays instead of returning it to the system.

    Parameters
    ----------
    mmap_threshold_mb : int
        Blocks from this size on (MB) are mapped on their own and unmapped when freed. 32 MB is glibc's largest
        adaptive value; a fixed value also stops the adaptation.
    trim_threshold_mb : int
        Free memory at the top of the heap (MB) kept before any is handed back to the system.
    top_pad_mb : int
        Extra memory (MB) taken from the system each time the heap grows.

    Returns
    -------
    bool
        True where the C library is glibc and took all three settings; False elsewhere (nothing changes).

    Notes
    -----
    The cost is memory that the process holds on to: up to ``trim_threshold_mb`` of freed heap, and blocks freed
    inside the heap. On the 10^5-node rationalisation benchmark (``benchmarks/bench_rationalize_1e5.py``) the peak
    resident memory went from 1,916 MB to 2,254-2,303 MB in three runs with settings of this kind
    (docs/benchmarks.md, session 22).
    """
    for name, value in (("mmap_threshold_mb", mmap_threshold_mb), ("trim_threshold_mb", trim_threshold_mb),
                        ("top_pad_mb", top_pad_mb)):
        if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < _MAX_MB:
            raise SettingsError(f"{name}: expected an int in [0, {_MAX_MB - 1}] (MB: mallopt takes a C int), "
                                f"got {value!r}")
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    mallopt = ctypes.CDLL(name).mallopt
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    settings = ((_M_MMAP_THRESHOLD, mmap_threshold_mb), (_M_TRIM_THRESHOLD, trim_threshold_mb),
                (_M_TOP_PAD, top_pad_mb))
    return all([mallopt(param, mb * _MB) == 1 for param, mb in settings])
