"""The trial images people look at: the heatmap image's caption is one readable copy of its text."""

from __future__ import annotations

import cv2
import numpy as np

from assistant.pipeline.images import CAPTION_FONT, CAPTION_SCALE, draw_caption

CAPTION = "right box (spatial-relnet)"


def _columns(mask: np.ndarray) -> tuple[int, int]:
    columns = np.flatnonzero(mask.any(axis=0))
    return int(columns[0]), int(columns[-1])


def test_the_caption_outline_hugs_its_letters():
    """The black outline ends where the white letters end (give or take the outline's pixel and anti-aliasing),
    so the caption is not a second, wider copy of the text drawn under the first."""
    image = np.full((60, 400, 3), 128, np.uint8)
    draw_caption(image, CAPTION)
    white = (image > 200).all(axis=2)
    black = (image < 40).all(axis=2)
    (white_left, white_right), (black_left, black_right) = _columns(white), _columns(black)
    assert abs(black_left - white_left) <= 2
    assert abs(black_right - white_right) <= 2
    (width, _), _ = cv2.getTextSize(CAPTION, CAPTION_FONT, CAPTION_SCALE, 1)
    assert abs((white_right - white_left) - width) <= 12  # the white letters span the text's own width


def test_the_caption_is_drawn_where_asked_and_nowhere_else():
    """Only the caption's row of the image changes."""
    image = np.full((200, 400, 3), 128, np.uint8)
    draw_caption(image, CAPTION, origin=(8, 22))
    changed = (image != 128).any(axis=2)
    rows = np.flatnonzero(changed.any(axis=1))
    assert rows.min() >= 22 - 20 and rows.max() <= 22 + 8
