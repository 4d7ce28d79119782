"""2-D bounding boxes of objects, read off the segmentation image."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """Pixel box, inclusive-exclusive: columns u0..u1-1, rows v0..v1-1."""

    u0: int
    v0: int
    u1: int
    v1: int

    @property
    def center(self) -> tuple[float, float]:
        """Centre in pixel coordinates (u, v)."""
        return ((self.u0 + self.u1 - 1) / 2.0, (self.v0 + self.v1 - 1) / 2.0)

    @property
    def width(self) -> int:
        return self.u1 - self.u0

    @property
    def height(self) -> int:
        return self.v1 - self.v0

    def to_json(self) -> list[int]:
        return [self.u0, self.v0, self.u1, self.v1]

    @staticmethod
    def from_json(data: list[int]) -> "Box":
        u0, v0, u1, v1 = (int(x) for x in data)
        return Box(u0, v0, u1, v1)


def box_of_mask(mask: np.ndarray) -> Box | None:
    """Tight box around the True pixels of a mask, or None if there are none."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    return Box(int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)


def boxes_from_segmentation(segmentation: np.ndarray, body_ids: dict[str, int], min_pixels: int = 20) -> dict[str, tuple[Box, int]]:
    """Box and visible pixel count of each named body that shows at least `min_pixels` pixels."""
    found = {}
    for name, body in body_ids.items():
        mask = segmentation == body
        count = int(mask.sum())
        if count >= min_pixels:
            box = box_of_mask(mask)
            assert box is not None
            found[name] = (box, count)
    return found
