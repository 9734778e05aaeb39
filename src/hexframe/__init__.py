"""hexframe: turn a freeform surface into a honeycomb space frame built from a few standard strut lengths.

>>> import hexframe as hf
>>> srf = hf.load_surface("thesis")
>>> frame = hf.tessellate(srf, layout="thesis", num=50)
>>> frame.n_nodes
1152
"""

import logging

from . import export, fabricate, metrics, pipeline
from .cluster import Clustering, cluster
from .errors import (
    DomainError,
    FrameError,
    HexframeError,
    MissingDependencyError,
    SettingsError,
    SurfaceError,
    SurfaceFormatError,
)
from .frame import Frame, load_frame, save_frame
from .relax import RelaxResult, relax
from .solve import Rationalization, rationalize
from .surface import EXAMPLES, NurbsSurface, load_surface, save_surface
from .tessellate import tessellate

__version__ = "0.1.0"

logging.getLogger("hexframe").addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    "metrics",
    "pipeline",
    "fabricate",
    "export",
    "HexframeError",
    "SurfaceError",
    "SurfaceFormatError",
    "DomainError",
    "FrameError",
    "SettingsError",
    "MissingDependencyError",
    "Frame",
    "load_frame",
    "save_frame",
    "NurbsSurface",
    "EXAMPLES",
    "load_surface",
    "save_surface",
    "tessellate",
    "relax",
    "RelaxResult",
    "cluster",
    "Clustering",
    "rationalize",
    "Rationalization",
]
