"""The depth sensor model and the calibration error: their statistics, their seeds, and that `none` changes nothing."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from assistant.errors import UsageError
from assistant.scene.camera import Intrinsics, Observation, named_viewpoints
from assistant.scene.camera_calibration import TYPICAL_ROTATION_DEG, TYPICAL_TRANSLATION, CalibrationError
from assistant.scene.depth_sensor import KINECT_V1, edge_band, surface_angles, valid_depth
from assistant.scene.sensing import SensorSettings, sense

INTRINSICS = Intrinsics.from_fov(320, 240, 58.0)
GREY = 128
CENTRE = (slice(80, 160), slice(120, 200))
"""Pixels within about 11 degrees of the optical axis: the angle term of the noise is negligible there."""


def frame(depth: np.ndarray, rgb: np.ndarray | None = None) -> Observation:
    """A synthetic camera frame with the given depth (mid-grey unless `rgb` is given)."""
    height, width = depth.shape
    viewpoint = named_viewpoints(0.626)["oblique"]
    return Observation(
        rgb=np.full((height, width, 3), GREY, np.uint8) if rgb is None else rgb,
        depth=depth.astype(np.float32), segmentation=np.zeros((height, width), np.int32),
        intrinsics=INTRINSICS, world_T_camera=viewpoint.world_T_camera(), viewpoint=viewpoint,
    )


def plane(z: float) -> np.ndarray:
    """A wall facing the camera at depth z (metres along the optical axis)."""
    return np.full((240, 320), z, np.float32)


def nguyen_sigma(z: float) -> float:
    """Nguyen et al. 2012, axial noise of a surface facing the camera."""
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def errors(model, z: float, frames: int = 6) -> np.ndarray:
    """Depth errors at the image centre over several seeded frames of a wall at depth z."""
    out = []
    for seed in range(frames):
        noisy = model.apply(plane(z), np.full((240, 320, 3), GREY, np.uint8), INTRINSICS, np.random.default_rng(seed))
        out.append(noisy[CENTRE].astype(float) - z)
    return np.concatenate([e.ravel() for e in out])


@pytest.mark.parametrize("z", [0.5, 0.8, 1.2, 1.8])
def test_axial_noise_follows_nguyen_with_distance_squared(z):
    """Without quantisation, the spread of the depth is sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 (within 3 %), unbiased."""
    e = errors(replace(KINECT_V1, subpixel=None), z)
    assert np.isfinite(e).all()
    assert e.std() == pytest.approx(nguyen_sigma(z), rel=0.03)
    assert abs(e.mean()) < 0.05 * nguyen_sigma(z)


@pytest.mark.parametrize("z", [0.6, 1.0, 1.4])
def test_quantised_depth_adds_the_step_variance(z):
    """With 1/8-pixel disparity steps the spread is sqrt(sigma_z^2 + step^2 / 12) (within 5 %)."""
    step = float(KINECT_V1.quantisation_step(z))
    e = errors(KINECT_V1, z)
    assert e.std() == pytest.approx(math.sqrt(nguyen_sigma(z) ** 2 + step**2 / 12), rel=0.05)


@pytest.mark.parametrize("z", [0.7, 1.0, 2.0])
def test_reported_depths_sit_on_the_disparity_lattice(z):
    """Every reported depth is b f / (k / 8) for a whole k; neighbouring values lie z^2 / (8 b f) apart."""
    bf = KINECT_V1.baseline * KINECT_V1.native_focal_px
    values = np.unique(errors(KINECT_V1, z, frames=2) + z)
    steps = bf / values / KINECT_V1.subpixel
    assert np.abs(steps - np.rint(steps)).max() < 1e-3
    near = values[np.abs(values - z) < 2 * float(KINECT_V1.quantisation_step(z))]
    assert np.median(np.diff(near)) == pytest.approx(z**2 * KINECT_V1.subpixel / bf, rel=0.05)
    assert float(KINECT_V1.quantisation_step(1.0)) == pytest.approx(0.0029, abs=0.0001)


def test_lateral_noise_is_nguyens_scaled_to_the_image():
    """sigma_L is 0.8 native pixels facing the camera, grows with the surface angle, and scales with the focal length."""
    assert float(KINECT_V1.lateral_sigma_px(0.0, 580.0)) == pytest.approx(0.8)
    assert float(KINECT_V1.lateral_sigma_px(0.0, INTRINSICS.fx)) == pytest.approx(0.8 * INTRINSICS.fx / 580.0)
    sixty = math.radians(60)
    assert float(KINECT_V1.lateral_sigma_px(sixty, 580.0)) == pytest.approx(0.8 + 0.035 * sixty / (math.pi / 2 - sixty))


def test_lateral_noise_makes_a_step_ragged_but_keeps_both_sides():
    """Across a depth step, some pixels report the other side's depth; nothing reports a depth in between."""
    depth = plane(1.0)
    depth[:, 160:] = 0.8
    model = replace(KINECT_V1, axial_base=0.0, axial_quadratic=0.0, axial_angle=0.0, subpixel=None, edge_dropout=0.0)
    noisy = model.apply(depth, np.full((240, 320, 3), GREY, np.uint8), INTRINSICS, np.random.default_rng(0))
    assert set(np.unique(noisy)) <= {np.float32(0.8), np.float32(1.0)}
    swapped = noisy != depth
    assert 0.02 < swapped[:, 158:162].mean() < 0.3
    assert not swapped[:, :150].any() and not swapped[:, 170:].any()


def test_surface_angles_of_a_wall_and_a_tilted_floor():
    """A wall facing the camera is at 0 degrees at the centre; a floor seen at 35 degrees elevation at about 55."""
    assert np.degrees(surface_angles(plane(1.0), INTRINSICS))[120, 160] == pytest.approx(0.0, abs=0.5)
    v, u = np.mgrid[0:240, 0:320]
    # a plane tilted 55 degrees about the camera's x axis: z = z0 / (1 - tan(55) (v - cy) / fy)
    tilt = math.tan(math.radians(55))
    floor = 1.0 / (1 - tilt * (v - INTRINSICS.cy) / INTRINSICS.fy)
    floor = np.where(floor > 0, floor, 10.0)
    assert np.degrees(surface_angles(floor, INTRINSICS))[120, 160] == pytest.approx(55.0, abs=1.0)


def test_pixels_at_depth_edges_drop_out_at_the_edge_rate():
    """In the band around a box's silhouette about `edge_dropout` of the pixels lose their depth; elsewhere none do."""
    depth = plane(1.0)
    depth[70:170, 110:210] = 0.8
    band = edge_band(depth, KINECT_V1.edge_jump, KINECT_V1.edge_band_px)
    assert band.sum() == (4 * 100 - 4) + 4 * 100  # the box's border ring and the ring of 4-neighbours outside it
    missing = np.mean([~valid_depth(sense(frame(depth), SensorSettings("kinect"), seed).depth) for seed in range(4)], axis=0)
    assert missing[band].mean() == pytest.approx(KINECT_V1.edge_dropout, abs=0.05)
    assert missing[~band].max() == 0.0


def test_dark_and_specular_surfaces_lose_depth_at_their_rates():
    """Black pixels (RGB) lose `dark_dropout` of their depth, half as dark ones half as many, shiny bodies
    `specular_dropout`; mid-grey keeps all."""
    rgb = np.full((240, 320, 3), GREY, np.uint8)
    rgb[:, :50] = 0
    rgb[:, 50:100] = KINECT_V1.dark_luminance / 2
    truth = frame(plane(1.0), rgb)
    truth = replace(truth, segmentation=np.where(np.arange(320)[None, :] >= 220, 7, 3).repeat(240, axis=0).astype(np.int32))
    missing = np.mean([~valid_depth(sense(truth, SensorSettings("kinect"), seed, specular=frozenset({7})).depth)
                       for seed in range(4)], axis=0)
    assert missing[:, :50].mean() == pytest.approx(KINECT_V1.dark_dropout, abs=0.03)
    assert missing[:, 50:100].mean() == pytest.approx(KINECT_V1.dark_dropout / 2, abs=0.03)
    assert missing[:, 220:].mean() == pytest.approx(KINECT_V1.specular_dropout, abs=0.03)
    assert missing[:, 100:220].max() == 0.0


def test_depth_out_of_range_is_missing_and_missing_is_nan():
    """Closer than 0.4 m or beyond 3.5 m (the renderer's far plane: nothing hit) gives no depth, as NaN, never 0."""
    depth = plane(1.0)
    depth[:, :50] = 0.3
    depth[:, -50:] = 4.0
    noisy = sense(frame(depth), SensorSettings("kinect"), 0).depth
    assert np.isnan(noisy[:, :48]).all() and np.isnan(noisy[:, -48:]).all()
    assert not (noisy == 0).any()
    assert valid_depth(noisy).sum() == np.isfinite(noisy).sum()
    assert noisy.dtype == np.float32


def test_the_same_seed_gives_the_same_frame_and_another_seed_another():
    truth = frame(plane(0.9))
    settings = SensorSettings("kinect", CalibrationError.parse("typical"))
    a, b, c = sense(truth, settings, 3), sense(truth, settings, 3), sense(truth, settings, 4)
    assert np.array_equal(a.depth, b.depth, equal_nan=True) and np.array_equal(a.world_T_camera, b.world_T_camera)
    assert not np.array_equal(a.depth, c.depth, equal_nan=True)
    assert not np.allclose(a.world_T_camera, c.world_T_camera)


def test_none_is_the_identity_and_each_part_touches_only_its_own():
    """A perfect sensor hands the render through; noise leaves the pose, calibration the depth; RGB and segmentation stay."""
    truth = frame(plane(0.9))
    assert sense(truth, SensorSettings(), 5) is truth
    noisy = sense(truth, SensorSettings("kinect"), 5)
    assert noisy.world_T_camera is truth.world_T_camera and noisy.rgb is truth.rgb
    assert noisy.segmentation is truth.segmentation and not np.array_equal(noisy.depth, truth.depth)
    calibrated = sense(truth, SensorSettings("none", CalibrationError.parse("typical")), 5)
    assert calibrated.depth is truth.depth and not np.allclose(calibrated.world_T_camera, truth.world_T_camera)
    # switching the calibration error on does not change the depth noise's draw
    both = sense(truth, SensorSettings("kinect", CalibrationError.parse("typical")), 5)
    assert np.array_equal(both.depth, noisy.depth, equal_nan=True)


def test_the_calibration_error_has_exactly_its_magnitude_in_random_directions():
    """The believed pose is `translation` metres and `rotation_deg` degrees from the true one, in seeded directions."""
    error = CalibrationError.parse("typical")
    assert (error.translation, error.rotation_deg) == (TYPICAL_TRANSLATION, TYPICAL_ROTATION_DEG) == (0.004, 0.3)
    truth = named_viewpoints(0.626)["oblique"].world_T_camera()
    shifts = []
    for seed in range(12):
        believed = error.believed_pose(truth, np.random.default_rng(seed))
        shift = believed[:3, 3] - truth[:3, 3]
        turn = truth[:3, :3].T @ believed[:3, :3]
        angle = math.degrees(math.acos(np.clip((np.trace(turn) - 1) / 2, -1, 1)))
        assert np.linalg.norm(shift) == pytest.approx(0.004, abs=1e-9)
        assert angle == pytest.approx(0.3, abs=1e-6)
        assert np.allclose(believed[:3, :3].T @ believed[:3, :3], np.eye(3)) and np.allclose(believed[3], [0, 0, 0, 1])
        shifts.append(shift / 0.004)
    assert np.linalg.norm(np.mean(shifts, axis=0)) < 0.6, "directions vary with the seed"


@pytest.mark.parametrize(("text", "expected"), [("none", (0.0, 0.0)), ("typical", (0.004, 0.3)), ("5,0.5", (0.005, 0.5)),
                                                ("0,1", (0.0, 1.0)), (" Typical ", (0.004, 0.3))])
def test_calibration_error_spellings(text, expected):
    error = CalibrationError.parse(text)
    assert (error.translation, error.rotation_deg) == pytest.approx(expected)
    assert CalibrationError.parse(error.to_text()) == error


@pytest.mark.parametrize("text", ["5mm", "5", "1,2,3", "-1,0.2", "nan,0.1", "big"])
def test_a_bad_calibration_error_names_the_spelling(text):
    with pytest.raises(UsageError, match="MM,DEG|zero or positive"):
        CalibrationError.parse(text)


def test_sensor_settings_round_trip_and_refuse_unknown_models():
    settings = SensorSettings("kinect", CalibrationError.parse("2,0.1"))
    assert SensorSettings.from_json(settings.to_json()) == settings
    assert SensorSettings.from_json(None) == SensorSettings() == SensorSettings.from_json({})
    with pytest.raises(UsageError, match="choose one of none, kinect"):
        SensorSettings("tof")
    with pytest.raises(UsageError, match="depth_noise 'lidar'"):
        SensorSettings.from_json({"depth_noise": "lidar"})
    with pytest.raises(UsageError, match="unknown field"):
        SensorSettings.from_json({"noise": "kinect"})
