"""What the assistant perceives: the rendered frame passed through the sensor model it is run with.

    observation = sense(world.render(viewpoint), SensorSettings("kinect", CalibrationError.parse("typical")),
                        seed=0, specular=specular_bodies(world))

The render is the truth (the rater and the simulator use it); `sense` gives the Observation the
assistant decides from: depth with the noise of `--depth-noise` (`assistant.scene.depth_sensor`),
and `world_T_camera` the pose the assistant believes its camera has
(`--camera-calibration-error`, `assistant.scene.camera_calibration`). RGB and segmentation are
left as rendered (segmentation stands in for an object detector run on the RGB).

Each part draws from its own generator, seeded by the run's seed and the part, so switching
one on does not change the other's draw, and a run with the same seed sees the same frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from assistant.errors import UsageError
from assistant.scene.camera import Observation
from assistant.scene.camera_calibration import CalibrationError
from assistant.scene.catalog import SPECULAR_FINISHES
from assistant.scene.depth_sensor import KINECT_V1, StructuredLightNoise
from assistant.scene.world import World

DEPTH_NOISE_MODELS: dict[str, StructuredLightNoise | None] = {"none": None, "kinect": KINECT_V1}
"""`--depth-noise` choices: the perfect render, or a Kinect v1 / Asus Xtion."""
DEPTH_NOISE_CHOICES = tuple(DEPTH_NOISE_MODELS)

_DEPTH_STREAM, _CALIBRATION_STREAM = 0xD3E7, 0xCA1B
"""Seed-sequence words that keep the two parts' random streams apart."""


@dataclass(frozen=True)
class SensorSettings:
    """The sensor model a run perceives through (default: perfect depth, exact calibration)."""

    depth_noise: str = "none"
    """A key of `DEPTH_NOISE_MODELS`."""
    calibration: CalibrationError = CalibrationError()

    def __post_init__(self) -> None:
        if self.depth_noise not in DEPTH_NOISE_MODELS:
            raise UsageError(f"--depth-noise {self.depth_noise!r}: choose one of {', '.join(DEPTH_NOISE_CHOICES)}")

    @property
    def is_perfect(self) -> bool:
        return self.depth_noise == "none" and self.calibration.is_zero

    def to_json(self) -> dict[str, str]:
        return {"depth_noise": self.depth_noise, "camera_calibration_error": self.calibration.to_text()}

    @staticmethod
    def from_json(data: Any, where: str = "sensor") -> "SensorSettings":
        """Read `to_json`'s object; a missing field is the default (older files have none)."""
        if data is None:
            return SensorSettings()
        if not isinstance(data, dict):
            raise UsageError(f"{where}: expected an object with depth_noise and camera_calibration_error")
        unknown = set(data) - {"depth_noise", "camera_calibration_error"}
        if unknown:
            raise UsageError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; "
                             "the fields are depth_noise and camera_calibration_error")
        noise = str(data.get("depth_noise", "none"))
        if noise not in DEPTH_NOISE_MODELS:
            raise UsageError(f"{where}.depth_noise {noise!r}: choose one of {', '.join(DEPTH_NOISE_CHOICES)}")
        calibration = CalibrationError.parse(str(data.get("camera_calibration_error", "none")),
                                             where=f"{where}.camera_calibration_error")
        return SensorSettings(noise, calibration)


def sense(truth: Observation, settings: SensorSettings, seed: int,
          specular: frozenset[int] = frozenset()) -> Observation:
    """The frame the assistant perceives; `truth` itself when the sensor is perfect.

    `specular`: body ids of shiny objects (`specular_bodies`), which lose part of their depth.
    """
    if settings.is_perfect:
        return truth
    depth, pose = truth.depth, truth.world_T_camera
    model = DEPTH_NOISE_MODELS[settings.depth_noise]
    if model is not None:
        shiny = np.isin(truth.segmentation, sorted(specular)) if specular else None
        depth = model.apply(truth.depth, truth.rgb, truth.intrinsics, _rng(seed, _DEPTH_STREAM), shiny)
    if not settings.calibration.is_zero:
        pose = settings.calibration.believed_pose(truth.world_T_camera, _rng(seed, _CALIBRATION_STREAM))
    return replace(truth, depth=depth, world_T_camera=pose)


def specular_bodies(world: World) -> frozenset[int]:
    """Bodies of the objects with a bare-metal finish (`catalog.SPECULAR_FINISHES`): what a sensor finds shiny."""
    finishes = np.asarray(SPECULAR_FINISHES, float)
    return frozenset(handle.body for handle in world.objects.values()
                     if np.isclose(np.asarray(handle.color, float)[None], finishes, atol=0.01).all(axis=1).any())


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([stream, int(seed) % 2**32])
