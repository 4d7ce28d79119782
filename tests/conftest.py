"""Fixtures shared by the test modules."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.pipeline.evaluate import placement_task
from assistant.pipeline.run import robot_holding
from assistant.scene.world import World


@pytest.fixture
def ur5_holding() -> Iterator[Callable[[int], tuple[World, Robot, str]]]:
    """`ur5_holding(seed)`: placement task `seed`'s world with the UR5 at home holding its subject.

    Returns (world, robot, subject); every world made is closed after the test.
    """
    worlds: list[World] = []

    def make(seed: int) -> tuple[World, Robot, str]:
        instruction, spec = placement_task(seed)
        world = spec.build()
        worlds.append(world)
        return world, robot_holding(world, get_profile("ur5"), instruction.subject), instruction.subject

    yield make
    for world in worlds:
        world.close()
