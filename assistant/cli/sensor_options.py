"""The sensor options, one spelling and one meaning in every command that perceives a scene.

    --depth-noise none|kinect                       the depth the assistant perceives (default none)
    --camera-calibration-error none|typical|MM,DEG  the error of the camera pose it believes (default none)
    --scene-knowledge perceived|oracle              on study make / replay: what the decisions know of the scene

See `assistant.scene.sensing` and docs/depth_sensor.md.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from assistant.cli.options import lazy_choices

if TYPE_CHECKING:
    from assistant.scene.sensing import SensorSettings


def add_sensor_arguments(parser: argparse.ArgumentParser, default_help: str = "none") -> None:
    """Add --depth-noise and --camera-calibration-error; `default_help` says what leaving them out means."""
    lazy_choices(parser.add_argument(
        "--depth-noise", default=None,
        help="depth the assistant perceives: none (the perfect render) or kinect (Kinect v1 noise, quantisation and "
        f"missing pixels; docs/depth_sensor.md) (default {default_help})"), "assistant.scene.sensing",
        "DEPTH_NOISE_CHOICES")
    parser.add_argument("--camera-calibration-error", metavar="none|typical|MM,DEG", default=None,
                        help="error of the camera pose the assistant believes: none, typical (4 mm, 0.3 degrees) or "
                        f"MM,DEG, in random directions seeded like the run (default {default_help})")


def sensor_from_args(args: argparse.Namespace, default: SensorSettings | None = None) -> SensorSettings:
    """The SensorSettings the options ask for; an option left out keeps `default`'s part (default: a perfect
    sensor)."""
    from assistant.scene.camera_calibration import CalibrationError
    from assistant.scene.sensing import SensorSettings

    default = SensorSettings() if default is None else default
    noise = args.depth_noise if args.depth_noise is not None else default.depth_noise
    calibration = (CalibrationError.parse(args.camera_calibration_error) if args.camera_calibration_error is not None
                   else default.calibration)
    return SensorSettings(noise, calibration)


def add_scene_knowledge_option(parser: argparse.ArgumentParser, default: str | None = "perceived",
                               default_help: str | None = None) -> None:
    """`--scene-knowledge`, one meaning on every command: what the decisions know of the scene. `default=None`
    leaves it out as None, so `study replay` can fall back on the study file's (`default_help` says so)."""
    lazy_choices(parser.add_argument(
        "--scene-knowledge", default=default,
        help="what the decisions know of the scene: perceived (decide from the camera's scene model and plan in a "
        "collision world built from it) or oracle (the simulator's exact geometry, an upper bound only; "
        f"docs/perception.md) (default {default_help or default})"),
        "assistant.pipeline.scene_knowledge", "SCENE_KNOWLEDGE_CHOICES")
