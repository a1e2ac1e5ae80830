"""Object categories built in code from primitives and generated meshes (§4.4.2, §5.4 scenes).

Each category gives its parts in the object's frame (origin at the bottom centre, resting on z = 0,
x forward), scaled by the size class; a palette of named colours; the mass (kg) and sliding
friction at medium size. ``CATEGORIES`` is the registry; ``get_category`` names the known ones.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ela.sim.world import shapes as sh
from ela.sim.world.shapes import Part

# name -> RGBA (0..1). Colour words are what the scene graph and the dialogs say.
COLORS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.10, 0.10, 1.0),
    "green": (0.10, 0.65, 0.15, 1.0),
    "blue": (0.10, 0.25, 0.85, 1.0),
    "yellow": (0.95, 0.85, 0.10, 1.0),
    "orange": (0.98, 0.50, 0.05, 1.0),
    "purple": (0.50, 0.15, 0.65, 1.0),
    "pink": (0.98, 0.50, 0.70, 1.0),
    "white": (0.95, 0.95, 0.95, 1.0),
    "black": (0.08, 0.08, 0.08, 1.0),
    "grey": (0.50, 0.50, 0.52, 1.0),
    "brown": (0.45, 0.27, 0.10, 1.0),
    "cyan": (0.10, 0.80, 0.85, 1.0),
    "beige": (0.90, 0.82, 0.65, 1.0),
    "silver": (0.75, 0.76, 0.78, 1.0),
}
SIZE_SCALES: dict[str, float] = {"small": 0.8, "medium": 1.0, "large": 1.25}  # size class -> scale


@dataclass(frozen=True)
class Category:
    """An object category: how to build it and what it may look like."""

    name: str  # registry key, also the noun in the scene graph ("toy_car" -> "toy car")
    build: Callable[[float], list[Part]]  # scale -> parts in the object frame
    colors: tuple[str, ...]  # palette of COLORS names
    mass: float  # kg at medium size (scales with size^3)
    friction: float = 0.8  # sliding friction coefficient
    group: str = "misc"  # "kitchen" | "food" | "office" | "electronics" | "toy" | "misc"

    def parts(self, size: str = "medium") -> list[Part]:
        """The parts of a ``size`` (small|medium|large) instance."""
        return self.build(size_scale(size))

    def extents(self, size: str = "medium") -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) corners of the object's bounding box in its frame (m)."""
        lo, hi = _bounds(self, size)
        return lo.copy(), hi.copy()

    def footprint(self, size: str = "medium") -> float:
        """Radius (m) of the circle about the origin that covers the object seen from above."""
        pts = np.concatenate([p.corners() for p in self.parts(size)])
        return float(np.hypot(pts[:, 0], pts[:, 1]).max())


@functools.cache
def _bounds(cat: Category, size: str) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of a category at a size, computed once (placement asks for it many times)."""
    pts = np.concatenate([p.corners() for p in cat.parts(size)])
    return pts.min(axis=0), pts.max(axis=0)


def size_scale(size: str) -> float:
    """The scale factor of a size class; an unknown class names the known ones."""
    if size not in SIZE_SCALES:
        raise KeyError(f"unknown size {size!r}; expected one of {', '.join(SIZE_SCALES)}")
    return SIZE_SCALES[size]


_BRIGHT = ("red", "green", "blue", "yellow", "orange", "purple", "pink", "white", "black", "cyan")
_DARK = ("black", "grey", "white", "silver", "blue")


def _cat(build, colors, mass, friction=0.8, group="misc") -> Category:
    return Category(build.__name__, build, tuple(colors), mass, friction, group)


CATEGORIES: dict[str, Category] = {
    c.name: c
    for c in [
        _cat(sh.mug, _BRIGHT, 0.3, group="kitchen"),
        _cat(sh.cup, _BRIGHT, 0.05, group="kitchen"),
        _cat(sh.bowl, _BRIGHT, 0.25, group="kitchen"),
        _cat(sh.plate, ("white", "blue", "green", "beige", "red"), 0.3, group="kitchen"),
        _cat(sh.bottle, ("green", "blue", "brown", "white", "cyan"), 0.4, group="kitchen"),
        _cat(sh.can, ("red", "blue", "silver", "green", "yellow"), 0.35, group="kitchen"),
        _cat(sh.jar, ("red", "orange", "yellow", "brown", "purple"), 0.4, group="kitchen"),
        _cat(sh.spoon, ("silver", "white", "black"), 0.04, group="kitchen"),
        _cat(sh.fork, ("silver", "white", "black"), 0.04, group="kitchen"),
        _cat(sh.sponge, ("yellow", "pink", "blue"), 0.02, 1.0, group="kitchen"),
        _cat(sh.tissue_box, ("blue", "white", "pink", "green"), 0.15, group="kitchen"),
        _cat(sh.milk_carton, ("white", "blue", "red"), 0.5, group="kitchen"),
        _cat(sh.kettle, ("silver", "white", "red", "black"), 0.8, group="kitchen"),
        _cat(sh.apple, ("red", "green", "yellow"), 0.18, group="food"),
        _cat(sh.orange, ("orange",), 0.2, group="food"),
        _cat(sh.lemon, ("yellow", "green"), 0.1, group="food"),
        _cat(sh.kiwi, ("brown",), 0.08, group="food"),
        _cat(sh.pear, ("green", "yellow", "brown"), 0.18, group="food"),
        _cat(sh.peach, ("orange", "pink"), 0.15, group="food"),
        _cat(sh.banana, ("yellow", "green"), 0.12, group="food"),
        _cat(sh.strawberry, ("red",), 0.02, group="food"),
        _cat(sh.carrot, ("orange",), 0.07, group="food"),
        _cat(sh.egg, ("white", "beige", "brown"), 0.06, group="food"),
        _cat(sh.donut, ("pink", "brown", "beige", "white"), 0.07, group="food"),
        _cat(sh.bread, ("beige", "brown"), 0.3, group="food"),
        _cat(sh.pen, ("blue", "black", "red", "green"), 0.015, group="office"),
        _cat(sh.pencil, ("yellow", "red", "green", "blue"), 0.01, group="office"),
        _cat(sh.marker, ("red", "blue", "green", "black", "orange"), 0.02, group="office"),
        _cat(sh.book, _BRIGHT, 0.5, group="office"),
        _cat(sh.notebook, _BRIGHT, 0.2, group="office"),
        _cat(sh.stapler, ("red", "black", "blue", "grey"), 0.25, group="office"),
        _cat(sh.scissors, ("red", "blue", "black", "orange", "green"), 0.08, group="office"),
        _cat(sh.stamp, ("red", "blue", "brown", "black"), 0.06, group="office"),
        _cat(sh.eraser, ("pink", "white", "blue"), 0.02, 1.0, group="office"),
        _cat(sh.ruler, ("white", "yellow", "silver", "blue"), 0.02, group="office"),
        _cat(sh.tape, ("white", "beige", "yellow", "silver"), 0.05, group="office"),
        _cat(sh.calculator, ("black", "grey", "silver", "white"), 0.1, group="office"),
        _cat(sh.phone, _DARK, 0.17, group="electronics"),
        _cat(sh.charger, ("white", "black"), 0.08, group="electronics"),
        _cat(sh.remote, ("black", "grey", "silver", "white"), 0.12, group="electronics"),
        _cat(sh.keyboard, ("black", "white", "grey"), 0.5, group="electronics"),
        _cat(sh.mouse, ("black", "white", "grey", "silver"), 0.08, group="electronics"),
        _cat(sh.headphones, ("black", "white", "red", "blue"), 0.2, group="electronics"),
        _cat(sh.battery, ("orange", "silver", "green", "black"), 0.025, group="electronics"),
        _cat(sh.game_controller, ("black", "white", "blue", "red"), 0.2, group="electronics"),
        _cat(sh.dice, ("red", "blue", "green", "yellow", "white", "black"), 0.01, group="toy"),
        _cat(sh.toy_car, ("red", "blue", "yellow", "green", "orange"), 0.1, group="toy"),
        _cat(sh.ball, _BRIGHT, 0.06, group="toy"),
        _cat(sh.block, _BRIGHT, 0.05, group="toy"),
        _cat(sh.star, ("yellow", "red", "blue", "green"), 0.03, group="toy"),
        _cat(sh.rubber_duck, ("yellow",), 0.05, group="toy"),
        _cat(sh.box, ("brown", "red", "blue", "green", "white", "yellow"), 0.2, group="misc"),
        _cat(sh.toothbrush, ("blue", "green", "pink", "white", "purple"), 0.02, group="misc"),
        _cat(sh.toothpaste, ("white", "red", "blue"), 0.1, group="misc"),
        _cat(sh.soap, ("white", "pink", "green", "yellow"), 0.1, group="misc"),
        _cat(sh.candle, ("white", "red", "beige", "purple"), 0.15, group="misc"),
        _cat(sh.vase, ("blue", "white", "green", "purple", "red"), 0.5, group="misc"),
        _cat(sh.wallet, ("brown", "black", "red"), 0.1, group="misc"),
    ]
}


def get_category(name: str) -> Category:
    """The registered category ``name``; an unknown name lists the known ones."""
    if name not in CATEGORIES:
        raise KeyError(f"unknown object category {name!r}; known categories: {', '.join(sorted(CATEGORIES))}")
    return CATEGORIES[name]


def color_rgba(name: str) -> tuple[float, float, float, float]:
    """RGBA of a named colour; an unknown name lists the known ones."""
    if name not in COLORS:
        raise KeyError(f"unknown colour {name!r}; known colours: {', '.join(COLORS)}")
    return COLORS[name]
