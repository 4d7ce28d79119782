"""Other objects a place knocks about: the rater notices, and the robot's strip of the table stays free."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from assistant.scene.bullet import p

from assistant.cli import main
from assistant.motion.profiles import PROFILES, get_profile
from assistant.motion.robot import Robot
from assistant.pipeline.run import robot_holding
from assistant.scene.rating import Rating, find_disturbances, with_disturbances
from assistant.study.records import failure_stage_of
from assistant.scene.scene_file import PlacedObject, parse_scene
from assistant.scene.world import ROBOT_ZONE, TABLE_HEIGHT, World

ROBOT_ZONE_SCENE = ('{"format":"assistant-scene/1","objects":[{"name":"box","position":[0.95,0.0]},'
                    '{"name":"bowl","position":[0.45,-0.15]}],"held":"mug"}')


def _poses(world: World, names) -> dict:
    return {name: world.pose(name) for name in names}


def _bottoms(world: World, names) -> dict:
    return {name: world.geometry(name).z_min for name in names}


def test_a_box_where_the_robot_stands_is_found_knocked_off_the_table():
    """The box at x 0.95 (built without the scene-file check) falls when the panda is set up; the rater says so."""
    spec = parse_scene({"objects": [{"name": "bowl", "position": [0.45, -0.15]}]})
    spec = replace(spec, objects=(PlacedObject("box", (0.95, 0.0)),) + spec.objects)
    with spec.build() as world:
        before = _poses(world, world.objects)
        robot_holding(world, get_profile("panda"), "mug")
        world.settle()
        found = find_disturbances(before, _poses(world, before), _bottoms(world, before))
    assert [d.name for d in found] == ["box"]
    assert found[0].fell and "the box fell off the table" in found[0].describe()


def test_a_nudge_is_not_a_disturbance_but_a_push_a_tip_and_a_fall_are():
    """Objects moved in the simulator: 2 cm is tolerated; 5 cm, a 45 degree tip and a drop to the floor are each found."""
    spec = parse_scene({"objects": [{"name": "box", "position": [0.5, 0.0]}, {"name": "can", "position": [0.4, 0.2]},
                                    {"name": "book", "position": [0.6, -0.2]}, {"name": "cube", "position": [0.4, -0.2]},
                                    {"name": "ball", "position": [0.6, 0.2]}]})
    with spec.build() as world:
        before = _poses(world, world.objects)

        def move(name, offset=(0.0, 0.0, 0.0), tilt=0.0):
            position, _ = world.pose(name)
            quaternion = p.getQuaternionFromEuler((tilt, 0.0, 0.0))
            p.resetBasePositionAndOrientation(world.objects[name].body, list(position + np.array(offset)), quaternion,
                                              physicsClientId=world.client)

        move("box", (0.02, 0.0, 0.0))
        move("can", (0.0, 0.05, 0.0))
        move("book", tilt=math.radians(45))
        move("cube", (0.0, 0.0, -TABLE_HEIGHT + 0.02))
        move("ball", tilt=math.radians(90))  # a ball rolled in place: turned, not tipped
        found = {d.name: d for d in find_disturbances(before, _poses(world, before), _bottoms(world, before),
                                                      frozenset({"ball"}))}
    assert set(found) == {"can", "book", "cube"}
    assert not found["can"].tipped and not found["can"].fell and found["can"].moved == pytest.approx(0.05, abs=1e-3)
    assert found["book"].tipped and found["cube"].fell


def test_a_disturbance_makes_the_place_a_failure():
    """A pushed object caps the Likert at 5, a tipped or fallen one makes it 1; the study log calls it 'disturbed'."""
    rating = Rating(success=True, likert=9, score=0.9, upright=True, on_table=True)
    pushed = find_disturbances({"box": (np.zeros(3), np.eye(3))}, {"box": (np.array([0.1, 0, 0]), np.eye(3))},
                               {"box": TABLE_HEIGHT})
    worse = with_disturbances(rating, pushed)
    assert (worse.success, worse.likert) == (False, 5)
    assert worse.to_json()["disturbed"] == [{"name": "box", "moved": 0.1, "tipped": False, "fell": False}]
    fallen = find_disturbances({"box": (np.zeros(3), np.eye(3))}, {"box": (np.zeros(3), np.eye(3))}, {"box": 0.0})
    assert with_disturbances(rating, fallen).likert == 1
    assert with_disturbances(rating, ()) == rating and "disturbed" not in rating.to_json()
    stages = [{"stage": "release", "status": "ok"}, {"stage": "disturbance", "status": "disturbed"}]
    assert failure_stage_of(stages) == "disturbed"
    assert failure_stage_of([{"stage": "descend", "status": "collision"}, *stages[1:]]) == "execution"


def test_run_refuses_a_scene_with_an_object_where_the_robot_stands(tmp_path, capsys):
    """A box where the robot stands (x 0.95) is refused before the arm is set up: exit 2, object and fix named."""
    scene = tmp_path / "s.json"
    scene.write_text(ROBOT_ZONE_SCENE)
    code = main(["run", "--text", "put the mug left of the bowl", "--scene", str(scene), "--heatmaps", "oracle",
                 "--out", str(tmp_path / "out")])
    error = capsys.readouterr().err
    assert code == 2
    assert "objects[0].position [0.95, 0] lets the box hang over the table edge" in error
    assert "x <= 0.77 where a robot works" in error
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PROFILES))
def test_the_robots_strip_holds_every_robot_at_home(name):
    """A wall as tall as each `ROBOT_ZONE` tier, just in front of its x, touches none of the robots at home."""
    with World() as world:
        robot = Robot(world, get_profile(name))
        for height, x in ROBOT_ZONE:
            height = min(height, 0.45)  # the tallest object a scene allows
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.005, 0.74, height / 2],
                                           physicsClientId=world.client)
            wall = p.createMultiBody(0, shape, -1, [x - 0.006, 0.0, TABLE_HEIGHT + height / 2 + 0.001],
                                     physicsClientId=world.client)
            touching = p.getClosestPoints(wall, robot.body, 0.0, physicsClientId=world.client)
            p.removeBody(wall, physicsClientId=world.client)
            assert not touching, f"the {name} at home reaches in front of x {x} at {height} m above the table"
