"""Fixtures shared by the rationalisation's tests (a module may define its own of the same name).

The test process keeps freed memory as the command line does (:func:`hexframe.allocator.keep_freed_memory`):
the solvers then take the same time whichever test calls the CLI first. It changes no result.
"""

import pytest

import hexframe as hf
from hexframe.allocator import keep_freed_memory

keep_freed_memory()


@pytest.fixture(scope="module")
def thesis():
    """The seed's surface."""
    return hf.load_surface("thesis")


@pytest.fixture(scope="module")
def seed_frame(thesis):
    """The seed's grid on it, num = 50."""
    return hf.tessellate(thesis, layout="thesis", num=50)
