"""The paper's Fig. 5 layout: per row the image with the reference box, then one map panel per relation."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.evaluation.figures import TITLE_HEIGHT, FigureRow, figure_grid
from assistant.perception.boxes import Box
from assistant.relation import Relation


def _row(label: str, hot: Relation) -> FigureRow:
    rgb = np.full((48, 64, 3), 90, np.uint8)
    maps = np.zeros((len(Relation), 48, 64), np.float32)
    maps[hot.channel, 20:30, 30:40] = 1.0
    return FigureRow(rgb, Box(5, 6, 20, 18), maps, label)


def test_a_grid_has_one_line_per_row_and_seven_titled_panels_each():
    rows = [_row("scene 1: box", Relation.LEFT), _row("scene 2: bowl", Relation.INSIDE)]
    grid = figure_grid(rows, gap=4)
    panel_h, panel_w = 48 + TITLE_HEIGHT, 64
    assert grid.shape == (2 * panel_h + 4, 7 * panel_w + 6 * 4, 3) and grid.dtype == np.uint8
    first = grid[TITLE_HEIGHT:panel_h, :panel_w]
    assert (first[6, 5:20] == (255, 255, 0)).all()  # the reference box, drawn on the image panel only
    # the hot map shows in its relation's panel (saturated on the absolute scale) and not in another's
    def panel(row: int, relation: Relation) -> np.ndarray:
        top, left = row * (panel_h + 4) + TITLE_HEIGHT, (1 + relation.channel) * (panel_w + 4)
        return grid[top:top + 48, left:left + panel_w].astype(int)
    assert np.abs(panel(0, Relation.LEFT)[25, 35] - 90).sum() > 100
    assert np.abs(panel(0, Relation.RIGHT)[25, 35] - panel(0, Relation.RIGHT)[2, 2]).sum() < 10
    assert np.abs(panel(1, Relation.INSIDE)[25, 35] - 90).sum() > 100


def test_a_grid_of_no_rows_is_refused():
    with pytest.raises(ValueError, match="at least one row"):
        figure_grid([])
