"""The paper's Fig. 5 as a PNG grid: per test scene the input, then the six placement maps.

Each row is one (image, reference): the camera image with the reference box drawn, then one panel
per relation with the map blended over the image in the JET colour map on an absolute [0, 1]
scale (so a flat, unsure map looks pale and a confident one saturated). Optional extra rows
(e.g. the ground truth) follow the same layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from assistant.perception.boxes import Box
from assistant.pipeline.images import heatmap_overlay
from assistant.relation import Relation

TITLE_HEIGHT = 22


@dataclass(frozen=True)
class FigureRow:
    rgb: np.ndarray
    """uint8 (H, W, 3)."""
    reference_box: Box
    maps: np.ndarray
    """float32 (6, H, W) in [0, 1]."""
    label: str


def _title(panel: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((TITLE_HEIGHT, panel.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (4, TITLE_HEIGHT - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, panel], axis=0)


def figure_grid(rows: list[FigureRow], gap: int = 4) -> np.ndarray:
    """RGB uint8 image of the grid (rows x 7 panels)."""
    if not rows:
        raise ValueError("figure_grid needs at least one row")
    lines = []
    for row in rows:
        first = row.rgb.copy()
        b = row.reference_box
        cv2.rectangle(first, (b.u0, b.v0), (b.u1 - 1, b.v1 - 1), (255, 255, 0), 2)
        panels = [_title(first, row.label)]
        for relation in Relation:
            panels.append(_title(heatmap_overlay(row.rgb, row.maps[relation.channel], alpha=0.7, peak=1.0),
                                 relation.phrase))
        spacer = np.full((panels[0].shape[0], gap, 3), 255, np.uint8)
        line = panels[0]
        for panel in panels[1:]:
            line = np.concatenate([line, spacer, panel], axis=1)
        lines.append(line)
    width = max(line.shape[1] for line in lines)
    out = []
    for line in lines:
        pad = np.full((line.shape[0], width - line.shape[1], 3), 255, np.uint8)
        out.append(np.concatenate([line, pad], axis=1))
        out.append(np.full((gap, width, 3), 255, np.uint8))
    return np.concatenate(out[:-1], axis=0)
