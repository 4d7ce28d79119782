"""Perception: boxes from segmentation, attention masks, and pixel <-> 3-D projection (also on real renders)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from assistant.perception.boxes import Box, box_of_mask, boxes_from_segmentation
from assistant.perception.masks import binary_attention_mask, gaussian_attention_mask
from assistant.perception.projection import depth_image_to_world, pixels_to_world, world_to_pixels
from assistant.scene.camera import CameraSettings, Intrinsics, named_viewpoints
from assistant.scene.world import TABLE_HEIGHT, World

VIEWPOINTS = named_viewpoints(TABLE_HEIGHT)


# --- boxes ------------------------------------------------------------------------------


def test_box_of_mask_is_tight_and_inclusive_exclusive():
    """box_of_mask gives columns u0..u1-1 and rows v0..v1-1 of the True pixels; None for an empty mask."""
    mask = np.zeros((20, 30), bool)
    mask[5:9, 10:17] = True
    mask[12, 3] = True  # a stray pixel widens the box
    assert box_of_mask(mask) == Box(3, 5, 17, 13)
    assert box_of_mask(np.zeros((4, 4), bool)) is None
    single = np.zeros((4, 4), bool)
    single[2, 1] = True
    box = box_of_mask(single)
    assert box == Box(1, 2, 2, 3) and box.width == 1 and box.height == 1 and box.center == (1.0, 2.0)


def test_box_center_size_and_json():
    """Box.center is the middle pixel coordinate, width/height count pixels, and JSON round-trips."""
    box = Box(10, 4, 15, 8)
    assert (box.width, box.height) == (5, 4)
    assert box.center == (12.0, 5.5)
    assert Box.from_json(box.to_json()) == box
    assert box.to_json() == [10, 4, 15, 8]


def test_boxes_from_segmentation_keeps_named_bodies_with_enough_pixels():
    """Each named body with >= min_pixels visible pixels gets its box and count; small or absent bodies are left out."""
    seg = np.full((40, 50), -1, np.int32)
    seg[10:20, 5:15] = 3  # 100 px
    seg[30:32, 40:45] = 7  # 10 px
    found = boxes_from_segmentation(seg, {"mug": 3, "cube": 7, "ghost": 9}, min_pixels=20)
    assert found == {"mug": (Box(5, 10, 15, 20), 100)}
    found = boxes_from_segmentation(seg, {"mug": 3, "cube": 7}, min_pixels=10)
    assert found["cube"] == (Box(40, 30, 45, 32), 10)


# --- attention masks ----------------------------------------------------------------------


def test_gaussian_mask_peaks_at_one_at_the_box_centre_and_decreases():
    """The Gaussian mask is 1 at the box centre pixel and falls strictly along every ray out of it."""
    box = Box(20, 10, 41, 31)  # 21 x 21: centre pixel (30, 20)
    mask = gaussian_attention_mask(box, 60, 80)
    assert mask.shape == (60, 80) and mask.dtype == np.float32
    v, u = np.unravel_index(mask.argmax(), mask.shape)
    assert (u, v) == (30, 20)
    assert mask[20, 30] == pytest.approx(1.0)
    assert mask.max() <= 1.0 and mask.min() >= 0.0
    assert np.all(np.diff(mask[20, 30:]) < 0) and np.all(np.diff(mask[20, :31]) > 0)
    assert np.all(np.diff(mask[20:, 30]) < 0) and np.all(np.diff(mask[:21, 30]) > 0)
    diagonal = mask[np.arange(20, 60), np.arange(30, 70)]
    assert np.all(np.diff(diagonal) < 0)


def test_gaussian_mask_scale_follows_the_box():
    """Distances are in half-diagonals: ~exp(-2) at the box corners by default, so bigger boxes give wider masks."""
    small = gaussian_attention_mask(Box(45, 45, 56, 56), 101, 101)
    large = gaussian_attention_mask(Box(30, 30, 71, 71), 101, 101)
    assert large[50, 60] > small[50, 60]
    # the geometric corner of the large box lies half a diagonal from its centre
    corner = large[30, 30]  # corner pixel centre: slightly inside the corner
    assert math.exp(-2.0) < corner < math.exp(-2.0) * 1.2
    assert gaussian_attention_mask(Box(30, 30, 71, 71), 101, 101, sigma=1.0)[30, 30] == pytest.approx(
        math.exp(-0.5 * (math.hypot(20, 20) / (math.hypot(41, 41) / 2)) ** 2), rel=1e-5)


def test_paper_literal_mask_is_the_papers_formula():
    """paper_literal=True evaluates 1/(s sqrt(2 pi)) exp(-1/2 ((1 - d)/s)^2) with s = 2 and d in half-diagonals."""
    box = Box(0, 0, 11, 11)
    mask = gaussian_attention_mask(box, 11, 11, paper_literal=True)
    half_diagonal = math.hypot(11, 11) / 2
    for u, v in ((5, 5), (0, 0), (10, 3)):
        d = math.hypot(u - 5, v - 5) / half_diagonal
        assert mask[v, u] == pytest.approx(math.exp(-0.5 * ((1 - d) / 2) ** 2) / (2 * math.sqrt(2 * math.pi)), rel=1e-5)


def test_binary_mask_is_the_box():
    """The binary mask is 1 exactly on the box's pixels and 0 elsewhere."""
    box = Box(3, 7, 12, 10)
    mask = binary_attention_mask(box, 20, 16)
    assert mask.dtype == np.float32 and mask.shape == (20, 16)
    assert set(np.unique(mask)) == {0.0, 1.0}
    assert mask.sum() == box.width * box.height
    assert box_of_mask(mask > 0) == box


# --- projection ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(VIEWPOINTS))
def test_pixels_to_world_and_back(name):
    """Lifting random pixels with random depths and projecting them back returns the same pixels and depths."""
    intrinsics = Intrinsics.from_fov(160, 120, VIEWPOINTS[name].fov)
    pose = VIEWPOINTS[name].world_T_camera()
    rng = np.random.default_rng(5)
    u, v = rng.uniform(0, 159, 500), rng.uniform(0, 119, 500)
    depth = rng.uniform(0.2, 3.0, 500)
    points = pixels_to_world(u, v, depth, intrinsics, pose)
    assert points.shape == (500, 3)
    u2, v2, z2 = world_to_pixels(points, intrinsics, pose)
    np.testing.assert_allclose(u2, u, atol=1e-8)
    np.testing.assert_allclose(v2, v, atol=1e-8)
    np.testing.assert_allclose(z2, depth, atol=1e-10)


@pytest.mark.parametrize("name", list(VIEWPOINTS))
def test_the_look_at_target_projects_to_the_principal_point(name):
    """A viewpoint's target lies on the optical axis at its distance: pixel (cx, cy), depth = distance."""
    viewpoint = VIEWPOINTS[name]
    intrinsics = Intrinsics.from_fov(160, 120, viewpoint.fov)
    u, v, z = world_to_pixels(np.asarray(viewpoint.target), intrinsics, viewpoint.world_T_camera())
    assert (float(u), float(v)) == pytest.approx((intrinsics.cx, intrinsics.cy), abs=1e-9)
    assert float(z) == pytest.approx(viewpoint.distance)


def test_image_axes_follow_opencv():
    """A point to the camera's right has a larger u; a point lower in the world (oblique view) a larger v."""
    viewpoint = VIEWPOINTS["oblique"]
    intrinsics = Intrinsics.from_fov(160, 120, viewpoint.fov)
    pose = viewpoint.world_T_camera()
    target = np.asarray(viewpoint.target)
    u_right, _, _ = world_to_pixels(target + [0, -0.05, 0], intrinsics, pose)  # -y is right
    _, v_near, _ = world_to_pixels(target + [-0.05, 0, 0], intrinsics, pose)  # nearer: lower in the image
    assert u_right > intrinsics.cx and v_near > intrinsics.cy
    _, _, behind = world_to_pixels(pose[:3, 3] - pose[:3, 2], intrinsics, pose)
    assert behind < 0


def test_depth_image_to_world_lifts_every_pixel():
    """depth_image_to_world is pixels_to_world at every (u, v) of the image, shape (H, W, 3)."""
    viewpoint = VIEWPOINTS["high"]
    intrinsics = Intrinsics.from_fov(32, 24, viewpoint.fov)
    depth = np.random.default_rng(0).uniform(0.5, 1.5, (24, 32))
    cloud = depth_image_to_world(depth, intrinsics, viewpoint.world_T_camera())
    assert cloud.shape == (24, 32, 3)
    np.testing.assert_allclose(cloud[7, 19], pixels_to_world(19, 7, depth[7, 19], intrinsics, viewpoint.world_T_camera()))


# --- against a real render ----------------------------------------------------------------


@pytest.fixture(scope="module")
def rendered():
    """A settled world (box, can, bowl) and its renders from every named viewpoint at 160 x 120."""
    world = World(camera=CameraSettings(width=160, height=120))
    world.add_object("box", (0.55, 0.12), yaw=0.3)
    world.add_object("can", (0.42, -0.05))
    world.add_object("bowl", (0.60, -0.15))
    world.settle()
    observations = {name: world.render(vp) for name, vp in VIEWPOINTS.items()}
    yield world, observations
    world.close()


@pytest.mark.parametrize("name", list(VIEWPOINTS))
def test_object_points_project_onto_their_own_segment(rendered, name):
    """The top-face centres of the box and the can project onto pixels whose segmentation id is that body."""
    world, observations = rendered
    obs = observations[name]
    for obj in ("box", "can"):
        geometry = world.geometry(obj)
        top = geometry.box.center + geometry.box.rotation @ [0, 0, geometry.box.half_extents[2] - 0.002]
        u, v, z = world_to_pixels(top, obs.intrinsics, obs.world_T_camera)
        pixel = (int(round(float(v))), int(round(float(u))))
        assert obs.segmentation[pixel] == world.objects[obj].body, (obj, pixel)


@pytest.mark.parametrize("name", list(VIEWPOINTS))
def test_segmented_object_pixels_lift_into_the_objects_box(rendered, name):
    """Every pixel segmented as the box lifts (with its depth) to a point inside the box's geometry (1 cm slack)."""
    world, observations = rendered
    obs = observations[name]
    geometry = world.geometry("box")
    v, u = np.nonzero(obs.segmentation == world.objects["box"].body)
    assert len(u) > 50
    points = pixels_to_world(u, v, obs.depth[v, u], obs.intrinsics, obs.world_T_camera)
    local = (points - geometry.box.center) @ geometry.box.rotation  # into the box frame
    assert (np.abs(local) <= geometry.box.half_extents + 0.01).all()


@pytest.mark.parametrize("name", list(VIEWPOINTS))
def test_table_pixels_lift_to_the_table_height(rendered, name):
    """Pixels showing the table top (away from its outline) lift to z = TABLE_HEIGHT within 3 mm."""
    world, observations = rendered
    obs = observations[name]
    table = (obs.segmentation == world.table_top).astype(np.uint8)
    interior = cv2.erode(table, np.ones((3, 3), np.uint8)).astype(bool)
    assert interior.sum() > 2000
    points = depth_image_to_world(obs.depth, obs.intrinsics, obs.world_T_camera)
    heights = points[interior][:, 2]
    assert np.abs(heights - TABLE_HEIGHT).max() < 0.003


def test_boxes_from_a_real_segmentation_hold_the_projected_centres(rendered):
    """The box found in the segmentation for each object contains the projection of its centre; masks peak inside it."""
    world, observations = rendered
    obs = observations["oblique"]
    found = boxes_from_segmentation(obs.segmentation, {n: h.body for n, h in world.objects.items()})
    assert set(found) == {"box", "can", "bowl"}
    for obj, (box, count) in found.items():
        assert count <= box.width * box.height
        u, v, _ = world_to_pixels(world.geometry(obj).box.center, obs.intrinsics, obs.world_T_camera)
        assert box.u0 <= u < box.u1 and box.v0 <= v < box.v1, obj
        mask = gaussian_attention_mask(box, *obs.depth.shape)
        mv, mu = np.unravel_index(mask.argmax(), mask.shape)
        assert box.u0 <= mu < box.u1 and box.v0 <= mv < box.v1
