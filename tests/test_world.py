"""The simulated world: one PyBullet client per World, renders at the set resolution, metric depth, determinism."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pybullet as p
import pytest

from assistant.errors import SimulationError, UnknownObjectError
from assistant.scene.camera import CameraSettings, named_viewpoints
from assistant.scene.scene_file import PlacedObject, SceneSpec
from assistant.scene.world import TABLE_HEIGHT, World

VIEWPOINTS = named_viewpoints(TABLE_HEIGHT)
SMALL = CameraSettings(width=160, height=120)

def _ray_depths(obs, plane_point: np.ndarray, plane_normal: np.ndarray) -> np.ndarray:
    """Depth along the optical axis at which each pixel's ray (from obs.intrinsics) meets a plane, (H, W)."""
    k = obs.intrinsics
    v, u = np.mgrid[0:k.height, 0:k.width]
    rays = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones(u.shape)], axis=-1) @ obs.world_T_camera[:3, :3].T
    origin = obs.world_T_camera[:3, 3]
    return ((plane_point - origin) @ plane_normal) / (rays @ plane_normal)


def _eroded(mask: np.ndarray) -> np.ndarray:
    return cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def test_two_worlds_coexist_independently():
    """Two Worlds have different client ids, their own objects, and stepping one leaves the other as it was."""
    with World() as a, World() as b:
        assert a.client != b.client
        a.add_object("box", (0.5, 0.0))
        b.add_object("ball", (0.5, 0.0), bottom_z=TABLE_HEIGHT + 0.2)  # held in the air until b steps
        assert set(a.objects) == {"box"} and set(b.objects) == {"ball"}
        ball_start, _ = b.pose("ball")
        a.step(120)
        np.testing.assert_array_equal(b.pose("ball")[0], ball_start)
        b.settle()
        assert b.pose("ball")[0][2] < ball_start[2] - 0.15  # it fell onto b's table
        assert a.pose("box")[0][2] == pytest.approx(TABLE_HEIGHT + 0.05, abs=0.005)
        a.close()
        b.render(VIEWPOINTS["top_down"])  # b still works once a is gone
    a.close()  # closing twice is harmless


def test_adding_objects_checks_names():
    """Unknown names raise UnknownObjectError; a second object of the same type raises SimulationError."""
    with World() as world:
        with pytest.raises(UnknownObjectError, match="known objects are"):
            world.add_object("spoon", (0.5, 0.0))
        world.add_object("cube", (0.5, 0.0))
        with pytest.raises(SimulationError, match="already holds"):
            world.add_object("cube", (0.4, 0.1))
        assert world.name_of_body(world.objects["cube"].body) == "cube"
        assert world.name_of_body(world.table_top) is None


def test_objects_are_set_down_on_what_is_below_them():
    """An object put where another stands lands on its top; one put in a container lands on its floor."""
    with World() as world:
        world.add_object("book", (0.5, 0.1))
        world.add_object("duck", (0.5, 0.1))
        world.add_object("bowl", (0.45, -0.15))
        assert world.surface_height((0.45, -0.15)) == pytest.approx(world.geometry("bowl").interior.z_min)
        world.add_object("ball", (0.45, -0.15))
        assert world.surface_height((0.8, 0.3)) == TABLE_HEIGHT
        world.settle()
        book, duck, ball, bowl = (world.geometry(n) for n in ("book", "duck", "ball", "bowl"))
        assert duck.z_min == pytest.approx(book.z_max, abs=0.005)
        assert ball.z_min == pytest.approx(bowl.interior.z_min, abs=0.005)
        assert book.z_min == pytest.approx(TABLE_HEIGHT, abs=0.002)


def test_render_shapes_and_dtypes_at_the_configured_resolution():
    """render gives uint8 RGB (H, W, 3), float32 depth and int32 segmentation at CameraSettings' size, with the pose."""
    with World(camera=SMALL) as world:
        world.add_object("box", (0.5, 0.0))
        viewpoint = VIEWPOINTS["oblique"]
        obs = world.render(viewpoint)
        assert obs.rgb.shape == (120, 160, 3) and obs.rgb.dtype == np.uint8
        assert obs.depth.shape == (120, 160) and obs.depth.dtype == np.float32
        assert obs.segmentation.shape == (120, 160) and obs.segmentation.dtype == np.int32
        assert (obs.intrinsics.width, obs.intrinsics.height) == (160, 120)
        assert obs.intrinsics.fx == pytest.approx(obs.intrinsics.fy)
        np.testing.assert_array_equal(obs.world_T_camera, viewpoint.world_T_camera())
        assert obs.viewpoint == viewpoint
        ids = set(np.unique(obs.segmentation))
        assert {world.objects["box"].body, world.table_top} <= ids
        assert np.isfinite(obs.depth).all() and (obs.depth > SMALL.near).all()
        background = obs.segmentation == -1  # nothing hit: depth at the far plane
        assert background.any() and (obs.segmentation >= -1).all()
        np.testing.assert_allclose(obs.depth[background], SMALL.far, rtol=1e-5)
        assert (obs.depth[~background] < SMALL.far).all()
        assert obs.rgb.std() > 5  # an image, not a blank


@pytest.mark.parametrize("name", list(VIEWPOINTS))
def test_depth_is_metric_along_the_optical_axis(name):
    """A table pixel's depth is the distance along the optical axis to where its ray meets the table (5 mm)."""
    with World(camera=SMALL) as world:
        obs = world.render(VIEWPOINTS[name])
        table = _eroded(obs.segmentation == world.table_top)
        expected = _ray_depths(obs, np.array([0.0, 0.0, TABLE_HEIGHT]), np.array([0.0, 0.0, 1.0]))
        assert table.sum() > 2000
        assert np.abs(obs.depth[table] - expected[table]).max() < 0.005


def test_rendered_principal_point_matches_the_intrinsics():
    """Rays through obs.intrinsics meet a tilted plate exactly where the render's depth says (0.2 mm), seen top-down."""
    with World(camera=SMALL) as world:
        half = [0.4, 0.4, 0.005]
        centre = np.array([0.5, 0.0, TABLE_HEIGHT + 0.2])
        orientation = p.getQuaternionFromEuler((math.radians(20), math.radians(15), 0.0))
        shape = dict(halfExtents=half, physicsClientId=world.client)
        plate = p.createMultiBody(0, p.createCollisionShape(p.GEOM_BOX, **shape), p.createVisualShape(p.GEOM_BOX, **shape),
                                  centre.tolist(), orientation, physicsClientId=world.client)
        normal = np.array(p.getMatrixFromQuaternion(orientation)).reshape(3, 3)[:, 2]
        obs = world.render(VIEWPOINTS["top_down"])
        seen = _eroded(obs.segmentation == plate)
        assert seen.sum() > 5000
        expected = _ray_depths(obs, centre + half[2] * normal, normal)
        assert np.abs(obs.depth[seen] - expected[seen]).max() < 0.0002


def _stack_spec() -> SceneSpec:
    return SceneSpec(
        objects=(
            PlacedObject("book", (0.5, 0.1), 0.3),
            PlacedObject("duck", (0.5, 0.1), -0.7),
            PlacedObject("bowl", (0.45, -0.15)),
            PlacedObject("apple", (0.45, -0.15)),
            PlacedObject("bottle", (0.62, -0.02), 1.0),
        ),
        viewpoint=VIEWPOINTS["oblique"],
    )


def test_the_same_spec_builds_the_same_world():
    """Building one spec twice gives bit-identical settled poses and bit-identical RGB images."""
    spec = _stack_spec()
    first, second = spec.build(camera=SMALL), spec.build(camera=SMALL)
    try:
        assert first.client != second.client
        for name in first.objects:
            p1, r1 = first.pose(name)
            p2, r2 = second.pose(name)
            np.testing.assert_array_equal(p1, p2)
            np.testing.assert_array_equal(r1, r2)
        o1, o2 = first.render(spec.viewpoint), second.render(spec.viewpoint)
        np.testing.assert_array_equal(o1.rgb, o2.rgb)
        np.testing.assert_array_equal(o1.depth, o2.depth)
    finally:
        first.close()
        second.close()


def test_geometry_follows_the_body_pose():
    """world.geometry's box is centred on the body with the catalog extents; a container's interior sits on its floor."""
    with World() as world:
        world.add_object("basket", (0.5, 0.0), yaw=0.4)
        world.settle()
        position, rotation = world.pose("basket")
        geometry = world.geometry("basket")
        np.testing.assert_allclose(geometry.box.center, position)
        np.testing.assert_allclose(geometry.box.half_extents * 2, world.objects["basket"].extents)
        assert world.yaw("basket") == pytest.approx(0.4, abs=0.01)
        otype = world.objects["basket"].otype
        assert geometry.interior.z_min == pytest.approx(geometry.z_min + otype.wall, abs=1e-6)
        assert geometry.interior.z_max == pytest.approx(geometry.z_max, abs=1e-6)
        assert geometry.container and not geometry.support
