"""The one colour table: colour name -> RGBA in [0, 1].

Object defaults and colour variants (``get(name, color=...)``) take their
names from here, so language (RERE), rendering and segmentation share one
vocabulary. "clear" is the only translucent entry (glass, clear plastic).
"""

from __future__ import annotations

from edgs_jax.errors import InputError

COLORS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.80, 0.10, 0.10, 1.0),
    "orange": (0.95, 0.50, 0.10, 1.0),
    "yellow": (0.95, 0.85, 0.15, 1.0),
    "green": (0.20, 0.65, 0.20, 1.0),
    "blue": (0.15, 0.35, 0.85, 1.0),
    "purple": (0.45, 0.15, 0.55, 1.0),
    "pink": (0.95, 0.60, 0.65, 1.0),
    "brown": (0.55, 0.35, 0.18, 1.0),
    "beige": (0.85, 0.75, 0.58, 1.0),
    "white": (0.95, 0.95, 0.95, 1.0),
    "grey": (0.55, 0.55, 0.55, 1.0),
    "black": (0.08, 0.08, 0.08, 1.0),
    "clear": (0.85, 0.92, 0.95, 0.35),
}


def rgba(name: str) -> tuple[float, float, float, float]:
    """RGBA of the colour ``name``; unknown names raise naming the valid ones."""
    if name not in COLORS:
        raise InputError(f"unknown colour {name!r}; valid colours: {', '.join(COLORS)}")
    return COLORS[name]
