"""Fixtures shared by the rationalisation's tests (a module may define its own of the same name)."""

import pytest

import hexframe as hf


@pytest.fixture(scope="module")
def thesis():
    """The seed's surface."""
    return hf.load_surface("thesis")


@pytest.fixture(scope="module")
def seed_frame(thesis):
    """The seed's grid on it, num = 50."""
    return hf.tessellate(thesis, layout="thesis", num=50)
