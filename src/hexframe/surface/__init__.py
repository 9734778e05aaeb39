"""Surfaces: NURBS evaluation, file formats and built-in examples."""

from .examples import EXAMPLES, example
from .io import load_surface, save_surface
from .nurbs import NurbsSurface

__all__ = ["NurbsSurface", "EXAMPLES", "example", "load_surface", "save_surface"]
