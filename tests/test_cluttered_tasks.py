"""The cluttered task set of `eval placement`: the same tasks among test-only distractors, seen from elsewhere."""

from __future__ import annotations

import pytest

from assistant.cli import main
from assistant.pipeline.evaluate import (
    CLUTTER_AZIMUTH,
    CLUTTER_ELEVATION,
    CLUTTER_GAP,
    CLUTTER_OBJECTS,
    _placed_footprint,
    cluttered_task,
    placement_task,
    task_for,
)
from assistant.scene.catalog import CATALOG
from assistant.scene.geometry import polygon_gap
from assistant.scene.surfaces import TABLECLOTHS


def _check(seed: int) -> None:
    instruction, standard = placement_task(seed)
    same, cluttered = cluttered_task(seed)
    assert same == instruction  # the same instruction, so the two sets compare task by task
    assert cluttered.objects[:len(standard.objects)] == standard.objects  # the task's own scene is kept as it is
    added = cluttered.objects[len(standard.objects):]
    assert CLUTTER_OBJECTS[0] <= len(cluttered.objects) <= CLUTTER_OBJECTS[1]
    assert added and all(CATALOG[o.name].held_out for o in added)
    assert instruction.subject not in {o.name for o in cluttered.objects}
    footprints = [_placed_footprint(o) for o in cluttered.objects]
    for i in range(len(standard.objects), len(footprints)):
        assert all(polygon_gap(footprints[i], other) >= CLUTTER_GAP - 1e-9 for j, other in enumerate(footprints) if j != i)
    assert TABLECLOTHS[cluttered.tablecloth].held_out
    assert CLUTTER_AZIMUTH[0] <= abs(cluttered.viewpoint.azimuth) <= CLUTTER_AZIMUTH[1]
    assert CLUTTER_ELEVATION[0] <= cluttered.viewpoint.elevation <= CLUTTER_ELEVATION[1]
    assert task_for("cluttered", seed) == (instruction, cluttered)  # deterministic, and the set's name finds it


def test_cluttered_task_adds_test_only_distractors_clear_of_the_scene():
    _check(3)


@pytest.mark.slow
def test_cluttered_tasks_over_a_relation_cycle():
    for seed in (0, 1, 2, 4, 5, 6, 7):
        _check(seed)


def test_eval_placement_refuses_an_unknown_task_set(capsys):
    assert main(["eval", "placement", "--task-set", "messy", "--scenes", "1"]) == 2
    assert "cluttered" in capsys.readouterr().err
