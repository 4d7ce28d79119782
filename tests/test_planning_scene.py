"""The perceived planning scene: obstacles built from the depth frame, in a collision world of their own."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.ik import solve_top_down
from assistant.motion.place import place
from assistant.motion.planning import (
    MotionStatus,
    get_collision_fn,
    get_extend_fn,
    path_is_free,
    plan_joint_motion,
    segment_is_free,
    world_obstacles,
)
from assistant.motion.planning_scene import HeldShape, PlanningScene, prisms_body, container_prisms
from assistant.perception.polygons import points_in_polygon_by
from assistant.motion.profiles import get_profile
from assistant.pipeline.run import robot_holding
from assistant.pipeline.scene_knowledge import scene_model
from assistant.scene.scene_file import parse_scene
from assistant.scene.world import TABLE_HEIGHT

BOX_AT = (0.5, 0.0)


@pytest.fixture
def seen_then_removed():
    """A box seen by the camera, then taken out of the physics world: it remains only in the planning scene.

    Yields (world, robot, planning); the Panda holds a cube at home.
    """
    spec = parse_scene({"objects": [{"name": "box", "position": list(BOX_AT)}], "viewpoint": "oblique"})
    world = spec.build()
    robot = robot_holding(world, get_profile("panda"), "cube")
    observation = world.render(spec.viewpoint)
    scene = scene_model(world, observation, "perceived", own_segments=(robot.body,))
    planning = PlanningScene(robot.profile, HeldShape("cube", world.objects["cube"].otype))
    planning.update(scene, exclude=("cube",))
    world.remove_object("box")
    yield world, robot, planning
    planning.close()
    world.close()


def _low_configurations(robot):
    """Two top-down configurations 7 cm above the table on either side of the box (the held cube low)."""
    kin = robot.kinematics
    qa = solve_top_down(kin, np.array([BOX_AT[0], 0.17, TABLE_HEIGHT + 0.075]), [0.0], prefer=kin.home)[0].q
    qb = solve_top_down(kin, np.array([BOX_AT[0], -0.17, TABLE_HEIGHT + 0.075]), [0.0], prefer=qa)[0].q
    return qa, qb


@pytest.mark.slow
def test_perceived_planning_routes_around_an_object_seen_only_in_depth(seen_then_removed):
    """The straight way across the box is free in the physics world (the box is gone) but not in the
    planning scene built from depth; planning with the planning scene's validity function goes around."""
    world, robot, planning = seen_then_removed
    assert planning.client != world.client
    qa, qb = _low_configurations(robot)
    extend = get_extend_fn(0.02)
    exact = get_collision_fn(robot, world_obstacles(robot))
    perceived = get_collision_fn(planning.robot, world_obstacles(planning.robot))
    with robot.saved_state():
        assert segment_is_free(qa, qb, extend, exact), "the physics world no longer has the box"
    with planning.robot.saved_state():
        assert not segment_is_free(qa, qb, extend, perceived), "the planning scene still has it"
        result = plan_joint_motion(qa, qb, lower=robot.kinematics.lower, upper=robot.kinematics.upper,
                                   collision_fn=perceived, timeout=3.0)
        if result.ok:  # routed around: not the straight segment, and free in the planning scene
            assert len(result.path) > 2
            assert path_is_free(result.path, extend, perceived)  # at the resolution the planner checks
        else:
            assert result.status is MotionStatus.NO_PATH


@pytest.mark.slow
def test_a_place_into_an_object_seen_only_in_depth_is_refused_before_the_arm_moves(seen_then_removed):
    """`place` with the planning scene refuses a target where only the planning scene has the box: its
    validity checks are the planning scene's, and the arm has not moved."""
    world, robot, planning = seen_then_removed
    before = robot.configuration()
    outcome = place(world, robot, "cube", (BOX_AT[0], BOX_AT[1], TABLE_HEIGHT), planning=planning)
    assert outcome.stages[0].stage == "ik" and outcome.status is MotionStatus.IN_COLLISION
    assert np.allclose(robot.configuration(), before, atol=1e-6)
    assert robot.held is not None and robot.held.name == "cube"


def test_container_walls_cover_everything_outside_the_opening_and_nothing_outside_the_outline():
    """A round container's outline minus its opening lies inside the wall prisms; the opening stays free
    above the floor (the hand can reach in); and no prism reaches past the outline (the footprint is
    already the conservative one: what lies beyond it the camera saw empty)."""
    angles = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    outer = 0.085 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    opening = 0.07 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    prisms = container_prisms(outer, opening, 0.0, 0.01, 0.07)
    rng = np.random.default_rng(0)
    samples = rng.uniform(-0.09, 0.09, size=(4000, 2))
    radius = np.linalg.norm(samples, axis=1)

    def covered(points: np.ndarray, z: float) -> np.ndarray:
        inside = np.zeros(len(points), bool)
        for outline, low, high in prisms:
            inside |= (points_in_polygon_by(points, outline) >= -1e-9) & (low <= z <= high)
        return inside

    wall = (radius > 0.0715) & (radius < 0.084)
    assert covered(samples[wall], 0.05).all()
    assert not covered(samples[radius < 0.06], 0.05).any()
    assert covered(samples[radius < 0.06], 0.005).all()  # the floor
    assert not covered(samples[radius > 0.0851], 0.05).any() and not covered(samples[radius > 0.0851], 0.005).any()


def test_a_container_body_stays_inside_its_outline():
    """The body built from the prisms (a base and fixed links) meets a probe inside a wall, not one just
    past the outline, nor one in the opening above the floor; its links' boxes stay within the outline's."""
    import pybullet as p

    outer = np.array([[0.0, 0.0], [0.30, 0.0], [0.30, 0.20], [0.0, 0.20]]) + np.array([0.5, 0.1])
    opening = np.array([[0.015, 0.015], [0.285, 0.015], [0.285, 0.185], [0.015, 0.185]]) + np.array([0.5, 0.1])
    client = p.connect(p.DIRECT)
    try:
        body = prisms_body(client, container_prisms(outer, opening, 0.0, 0.005, 0.035))
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=0.002, physicsClientId=client),
                                  -1, [0, 0, 0], physicsClientId=client)

        def touches(x: float, y: float, z: float) -> bool:
            p.resetBasePositionAndOrientation(probe, [x, y, z], [0, 0, 0, 1], physicsClientId=client)
            return bool(p.getClosestPoints(probe, body, 0.0, physicsClientId=client))

        assert touches(0.507, 0.2, 0.02) and touches(0.793, 0.2, 0.02) and touches(0.65, 0.293, 0.02)
        assert not touches(0.65, 0.2, 0.02) and touches(0.65, 0.2, 0.003)  # the opening, the floor
        assert not touches(0.81, 0.2, 0.02) and not touches(0.65, 0.31, 0.02) and not touches(0.81, 0.31, 0.02)
        for link in range(-1, p.getNumJoints(body, physicsClientId=client)):
            low, high = p.getAABB(body, link, physicsClientId=client)
            assert low[0] > 0.5 - 0.01 and high[0] < 0.8 + 0.01 and low[1] > 0.1 - 0.01 and high[1] < 0.3 + 0.01
    finally:
        p.disconnect(physicsClientId=client)


def test_a_prism_meets_the_scene_at_its_own_faces_not_a_collision_margin_beyond():
    """PyBullet grows a convex mesh shape by a millimetre of collision margin: the perceived prisms (an object's,
    a container's walls) are built so that a distance query meets the prism itself, as a box shape's does, not
    a millimetre beyond it (a hand over a bowl's wall would lose that millimetre)."""
    import pybullet as p

    from assistant.motion.planning_scene import _convex_body

    square = np.array([[0.0, 0.0], [0.10, 0.0], [0.10, 0.10], [0.0, 0.10]])
    outer = 0.085 * np.stack([np.cos(a := np.linspace(0, 2 * np.pi, 32, endpoint=False)), np.sin(a)], axis=1)
    opening = 0.07 * np.stack([np.cos(a), np.sin(a)], axis=1)
    client = p.connect(p.DIRECT)
    try:
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=0.002, physicsClientId=client),
                                  -1, [0, 0, 0], physicsClientId=client)

        def distance(body: int, x: float, y: float, z: float) -> float:
            p.resetBasePositionAndOrientation(probe, [x, y, z], [0, 0, 0, 1], physicsClientId=client)
            return min(point[8] for point in p.getClosestPoints(probe, body, 0.1, physicsClientId=client)) + 0.002

        prism = _convex_body(client, square, 0.0, 0.05)
        box = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05, 0.05, 0.025],
                                                          physicsClientId=client),
                                -1, [0.05, 0.05, 1.025], physicsClientId=client)
        for x, y, z, expected in [(0.13, 0.05, 0.02, 0.03), (0.05, -0.01, 0.02, 0.01), (0.05, 0.05, 0.06, 0.01)]:
            assert distance(prism, x, y, z) == pytest.approx(expected, abs=1e-4)
            assert distance(box, x, y, z + 1.0) == pytest.approx(expected, abs=1e-4)  # what a box shape meets
        bowl = prisms_body(client, container_prisms(outer, opening, 0.0, 0.01, 0.07))
        inner = 0.07 * np.cos(np.pi / 32) - 0.005  # 5 mm short of the middle of the opening's first edge
        assert distance(bowl, inner * np.cos(np.pi / 32), inner * np.sin(np.pi / 32), 0.05) == pytest.approx(
            0.005, abs=1e-4)  # the wall
        assert distance(bowl, 0.0, 0.0, 0.03) == pytest.approx(0.02, abs=1e-4)  # the floor
    finally:
        p.disconnect(physicsClientId=client)


@pytest.mark.parametrize("robot_name", ["panda", "pr2"])
def test_the_planning_robot_has_the_collision_shapes_of_the_real_one_and_no_visuals(robot_name):
    """The planning scene loads its robot without visual meshes (it is never rendered): every link's
    collision shapes are those of the robot the physics world loads, and no visual mesh file is read."""
    import pybullet as p

    spec = parse_scene({"objects": [{"name": "box", "position": list(BOX_AT)}], "viewpoint": "oblique"})
    world = spec.build(settle=False)
    planning = PlanningScene(get_profile(robot_name))
    try:
        real = robot_holding(world, get_profile(robot_name), "cube")
        mine = planning.robot
        links = [-1, *range(p.getNumJoints(real.body, physicsClientId=world.client))]
        assert p.getNumJoints(mine.body, physicsClientId=planning.client) == len(links) - 1

        def shapes(body, client):
            return [[(s[2], tuple(np.round(s[3], 6)), s[4], tuple(np.round(s[5], 6)), tuple(np.round(s[6], 6)))
                     for s in p.getCollisionShapeData(body, link, physicsClientId=client)] for link in links]

        assert shapes(mine.body, planning.client) == shapes(real.body, world.client)
        assert sum(len(s) for s in shapes(mine.body, planning.client)) >= 8  # the arm and hand links at least
        collision_files = {s[4] for link in links for s in p.getCollisionShapeData(real.body, link,
                                                                                   physicsClientId=world.client)}
        real_visual_files = {v[4] for v in p.getVisualShapeData(real.body, physicsClientId=world.client)}
        mine_visual_files = {v[4] for v in p.getVisualShapeData(mine.body, physicsClientId=planning.client)}
        assert mine_visual_files <= collision_files  # PyBullet shows the collision meshes; no visual mesh was read
        assert real_visual_files - collision_files  # the real robot has visual meshes of its own
    finally:
        planning.close()
        world.close()


def test_a_released_copy_rests_on_the_surface_it_drops_onto():
    """The real object drops from the release height onto its target; the planning scene's copy is lowered
    there too (as the way-home check assumed), not left hanging where the hand let go."""
    import pybullet as p

    spec = parse_scene({"objects": [{"name": "box", "position": list(BOX_AT)}], "viewpoint": "oblique"})
    world = spec.build(settle=False)
    try:
        robot = robot_holding(world, get_profile("panda"), "cube")
        planning = PlanningScene(robot.profile, HeldShape("cube", world.objects["cube"].otype))
        try:
            copy = planning.world.objects["cube"]
            (x, y, z), _ = p.getBasePositionAndOrientation(copy.body, physicsClientId=planning.client)
            planning.release(robot.configuration(), rests_on=TABLE_HEIGHT)
            assert planning.robot.held is None
            (x2, y2, z2), _ = p.getBasePositionAndOrientation(copy.body, physicsClientId=planning.client)
            assert (x2, y2) == pytest.approx((x, y), abs=1e-9)
            assert z2 - copy.extents[2] / 2 == pytest.approx(TABLE_HEIGHT, abs=1e-6) and z2 < z
            assert copy.body in world_obstacles(planning.robot)  # an obstacle from now on
        finally:
            planning.close()
    finally:
        world.close()
