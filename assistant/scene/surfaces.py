"""Tablecloths and lighting: the appearance variation of the paper's "different tablecloths and rooms".

A tablecloth is a named procedural texture. Four of them are held out for the test split, so
test images show table surfaces never seen in training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class Tablecloth:
    """A procedural table texture: a pattern drawn with two colours."""

    name: str
    pattern: str  # solid | checker | stripes | gingham | dots | noise | wood
    primary: RGB
    secondary: RGB
    cell: int = 6
    """Pattern period in texels of the 512 x 512 texture (the renderer stretches it: 10 texels ~ 7 cm)."""
    held_out: bool = False

    def texture(self, rng: np.random.Generator | None = None, size: int = 512) -> np.ndarray:
        """The texture image, uint8 (size, size, 3). `rng` only adds grain to noise/wood."""
        rng = rng or np.random.default_rng(0)
        v, u = np.mgrid[0:size, 0:size]
        a = np.array(self.primary, float)
        b = np.array(self.secondary, float)
        if self.pattern == "solid":
            weight = np.zeros((size, size))
        elif self.pattern == "checker":
            weight = ((u // self.cell + v // self.cell) % 2).astype(float)
        elif self.pattern == "stripes":
            weight = ((u // self.cell) % 2).astype(float)
        elif self.pattern == "gingham":
            weight = (((u // self.cell) % 2) + ((v // self.cell) % 2)) / 2.0
        elif self.pattern == "dots":
            cu = (u % self.cell) - self.cell / 2
            cv = (v % self.cell) - self.cell / 2
            weight = (cu**2 + cv**2 < (self.cell / 4) ** 2).astype(float)
        elif self.pattern == "noise":
            coarse = rng.random((size // self.cell + 1, size // self.cell + 1))
            weight = np.kron(coarse, np.ones((self.cell, self.cell)))[:size, :size]
        elif self.pattern == "wood":
            grain = np.sin(u / self.cell * 2 * np.pi + 3 * np.sin(v / 37.0)) * 0.5 + 0.5
            weight = grain * 0.6 + rng.random((size, size)) * 0.15
        else:
            raise ValueError(f"unknown tablecloth pattern {self.pattern!r}")
        image = a[None, None] * (1 - weight[..., None]) + b[None, None] * weight[..., None]
        return np.clip(image, 0, 255).astype(np.uint8)


TABLECLOTHS: dict[str, Tablecloth] = {
    t.name: t
    for t in (
        Tablecloth("white", "solid", (235, 235, 230), (235, 235, 230)),
        Tablecloth("grey", "solid", (150, 150, 155), (150, 150, 155)),
        Tablecloth("oak", "wood", (170, 120, 70), (120, 80, 45), cell=10),
        Tablecloth("walnut", "wood", (100, 65, 40), (70, 45, 30), cell=7),
        Tablecloth("red checker", "checker", (200, 40, 40), (240, 240, 240), cell=13),
        Tablecloth("blue checker", "checker", (40, 70, 170), (230, 230, 230), cell=10),
        Tablecloth("green stripes", "stripes", (60, 140, 70), (220, 230, 200), cell=8),
        Tablecloth("beige stripes", "stripes", (210, 190, 150), (180, 160, 120), cell=5),
        Tablecloth("slate", "noise", (90, 95, 105), (120, 125, 135), cell=3),
        Tablecloth("sand", "noise", (200, 180, 140), (225, 205, 165), cell=6),
        Tablecloth("navy", "solid", (30, 40, 80), (30, 40, 80)),
        Tablecloth("mint", "solid", (170, 220, 190), (170, 220, 190)),
        # held out: only test images show these
        Tablecloth("yellow gingham", "gingham", (240, 200, 60), (250, 245, 225), cell=8, held_out=True),
        Tablecloth("polka", "dots", (200, 90, 140), (250, 230, 240), cell=11, held_out=True),
        Tablecloth("teak", "wood", (150, 90, 50), (190, 130, 80), cell=16, held_out=True),
        Tablecloth("charcoal", "noise", (50, 50, 55), (80, 80, 85), cell=5, held_out=True),
    )
}


def tablecloths(*, held_out: bool) -> list[Tablecloth]:
    return [t for t in TABLECLOTHS.values() if t.held_out == held_out]


@dataclass(frozen=True)
class Lighting:
    """Parameters of the tiny renderer's single light."""

    direction: tuple[float, float, float] = (0.4, -0.3, 1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.5
    specular: float = 0.2
    shadow: bool = True

    @staticmethod
    def random(rng: np.random.Generator) -> "Lighting":
        """A plausible room light: from above at a random azimuth, slightly warm or cool."""
        azimuth = rng.uniform(0, 2 * np.pi)
        elevation = rng.uniform(np.radians(35), np.radians(80))
        direction = (
            float(np.cos(azimuth) * np.cos(elevation)),
            float(np.sin(azimuth) * np.cos(elevation)),
            float(np.sin(elevation)),
        )
        tint = rng.uniform(-0.1, 0.1)
        return Lighting(
            direction=direction,
            color=(float(1.0 + tint), 1.0, float(1.0 - tint)),
            ambient=float(rng.uniform(0.45, 0.75)),
            diffuse=float(rng.uniform(0.35, 0.65)),
            specular=float(rng.uniform(0.05, 0.35)),
            shadow=bool(rng.random() < 0.8),
        )

    def to_json(self) -> dict:
        return {"direction": list(self.direction), "color": list(self.color), "ambient": self.ambient,
                "diffuse": self.diffuse, "specular": self.specular, "shadow": self.shadow}

    @staticmethod
    def from_json(data: dict) -> "Lighting":
        return Lighting(direction=tuple(data["direction"]), color=tuple(data["color"]), ambient=float(data["ambient"]),
                        diffuse=float(data["diffuse"]), specular=float(data["specular"]), shadow=bool(data["shadow"]))
