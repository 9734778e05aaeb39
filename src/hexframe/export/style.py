"""Colours and names shared by every export: one colour and one layer name per length class."""

from __future__ import annotations

import colorsys

__all__ = ["class_colours", "class_layer_name", "hex_colour"]

# Okabe-Ito, then Tableau 10: distinguishable, print well, colour-blind friendly for the first eight
_PALETTE = (
    (0, 114, 178), (230, 159, 0), (0, 158, 115), (204, 121, 167), (86, 180, 233), (213, 94, 0), (240, 228, 66),
    (0, 0, 0), (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
    (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)


def class_colours(k: int) -> list[tuple[int, int, int]]:
    """``k`` RGB colours (0-255): the fixed palette, then golden-ratio hues for more classes."""
    out = list(_PALETTE[:k])
    for i in range(len(out), k):
        r, g, b = colorsys.hsv_to_rgb((i * 0.618033988749895) % 1.0, 0.65, 0.85)
        out.append((int(r * 255), int(g * 255), int(b * 255)))
    return out


def hex_colour(rgb: tuple[int, int, int]) -> str:
    """'#rrggbb'."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def class_layer_name(label: str, target: float) -> str:
    """The layer name of a length class, e.g. 'A 51.20 mm'."""
    return f"{label} {target:.2f} mm"
