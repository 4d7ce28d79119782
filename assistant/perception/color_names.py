"""Colour names from pixels: the basic colour term ("red", "grey", ...) an object's pixels show.

A person calls a mug "the red one" by how it looks under the room's light, so the name is read
from the camera image, never from a scene file's colour: the object's segmented pixels are
converted to CIELAB (perceptual: equal distances look about equally different), the shadowed
and the highlighted ones are dropped (a shadow darkens any colour towards black and brown, a
specular highlight bleaches it towards white), and the rest are compared with the focal colour
of each of the eleven basic colour terms (Berlin and Kay's, the terms every fully developed
language has).

The comparison weighs lightness less than hue and chroma (the light's brightness varies from
room to room, its hue much less), the same for every term: the achromatic terms (white, grey,
black) and brown, a dark orange, are still told apart, by lightness at that lower weight.

    names = color_distances(rgb_pixels)      # term -> distance in weighted CIELAB, smallest first
    best = color_name(rgb_pixels)             # "red"
"""

from __future__ import annotations

import cv2
import numpy as np

FOCAL_COLORS: dict[str, tuple[int, int, int]] = {
    "red": (200, 30, 35),
    "orange": (240, 125, 30),
    "yellow": (245, 215, 40),
    "green": (45, 150, 65),
    "blue": (35, 85, 200),
    "purple": (125, 45, 165),
    "pink": (245, 155, 185),
    "brown": (125, 75, 35),
    "black": (25, 25, 25),
    "white": (240, 240, 238),
    "grey": (118, 118, 118),
}
"""sRGB (0-255) of each term's focal colour, the best example people pick for it."""
LIGHTNESS_WEIGHT = 0.5
"""How much a difference in CIELAB lightness counts against one in a and b (hue and chroma)."""
SHADOW_PERCENTILE, HIGHLIGHT_PERCENTILE = 5.0, 40.0
"""The band of lightness percentiles an object's colour is read from: its faces lit by the room's
diffuse (ambient) light alone. Faces the lamp shines on are brighter, often clipped at white (a
lit yellow turns white-yellow), and their share depends on where the lamp stands."""
EXPOSURE = 0.6
"""The ambient light's strength the focal colours are seen under (a room light's ambient term lies
in 0.45..0.75 of full white): the camera's fixed exposure."""


def to_lab(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 sRGB -> (N, 3) float CIELAB (L 0..100, a and b about -128..127)."""
    pixels = np.asarray(rgb, np.float32).reshape(1, -1, 3) / 255.0
    return cv2.cvtColor(pixels, cv2.COLOR_RGB2LAB).reshape(-1, 3).astype(float)


def _seen(rgb: tuple[int, int, int]) -> np.ndarray:
    """A focal colour as the camera shows a face of it lit by the ambient light alone."""
    return to_lab(np.clip(np.array([rgb], float) * EXPOSURE, 0, 255).astype(np.uint8))[0]


_FOCAL_LAB = {term: _seen(rgb) for term, rgb in FOCAL_COLORS.items()}


def object_color(rgb_pixels: np.ndarray) -> np.ndarray:
    """The CIELAB colour an object shows: the mean of its pixels between the shadow and highlight percentiles."""
    lab = to_lab(rgb_pixels)
    if len(lab) == 0:
        raise ValueError("no pixels to name the colour of")
    lightness = lab[:, 0]
    low, high = np.percentile(lightness, [SHADOW_PERCENTILE, HIGHLIGHT_PERCENTILE])
    lit = lab[(lightness >= low) & (lightness <= high)]
    return (lit if len(lit) else lab).mean(axis=0)


def color_distances(rgb_pixels: np.ndarray) -> dict[str, float]:
    """Each basic colour term's distance from the object's colour (weighted CIELAB), nearest first."""
    lab = object_color(rgb_pixels)
    distances = {}
    for term, focal in _FOCAL_LAB.items():
        d = lab - focal
        distances[term] = float(np.sqrt((LIGHTNESS_WEIGHT * d[0]) ** 2 + d[1] ** 2 + d[2] ** 2))
    return dict(sorted(distances.items(), key=lambda item: item[1]))


def color_name(rgb_pixels: np.ndarray) -> str:
    """The basic colour term nearest the object's pixels."""
    return next(iter(color_distances(rgb_pixels)))
