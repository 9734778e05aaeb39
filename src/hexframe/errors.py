"""The single error hierarchy of hexframe.

Every error the library raises on bad input is a :class:`HexframeError`; the CLI turns it into a one-line
message and exit status 2. Messages name what was wrong and where (file, field, index).
"""

__all__ = [
    "HexframeError",
    "SurfaceError",
    "SurfaceFormatError",
    "DomainError",
    "FrameError",
    "SettingsError",
    "MissingDependencyError",
]


class HexframeError(Exception):
    """Base of every error hexframe raises on bad input."""


class SurfaceError(HexframeError):
    """An invalid surface definition (degree, knots, control net, weights)."""


class SurfaceFormatError(SurfaceError):
    """A surface file that cannot be read: missing, empty, malformed, or with wrong fields."""


class DomainError(HexframeError):
    """Surface parameters outside the surface's domain."""


class FrameError(HexframeError):
    """An invalid frame: inconsistent arrays, bad indices, or an unreadable frame file."""


class SettingsError(HexframeError):
    """An invalid setting: non-positive tolerance, unknown method name, impossible density."""


class MissingDependencyError(HexframeError):
    """An optional dependency (rhino3dm, ezdxf, matplotlib, ...) is needed but not installed."""
