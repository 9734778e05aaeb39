"""Surfaces: NURBS evaluation, file formats and built-in examples."""

from .nurbs import NurbsSurface

__all__ = ["NurbsSurface"]
