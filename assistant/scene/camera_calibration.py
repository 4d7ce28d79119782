"""Camera calibration error: the pose the assistant believes its camera has is not quite the true one.

A hand-eye calibration leaves an extrinsic error of a few millimetres and a few tenths of a
degree. `CalibrationError.believed_pose` moves the true camera pose by exactly `translation`
metres in a random direction and turns it by exactly `rotation_deg` degrees about a random axis
(both in the camera frame, drawn from the generator it is given). The render stays at the true
pose: the world is seen from where the camera really is, and the assistant lifts pixels to 3-D
with the pose it believes.

Command-line and study-file spelling (one meaning everywhere): `none`, `typical` (4 mm and
0.3 degrees: a careful calibration with a checkerboard), or `MM,DEG` such as `5,0.5`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from assistant.errors import UsageError

TYPICAL_TRANSLATION = 0.004
"""Metres of a typical hand-eye calibration's position error."""
TYPICAL_ROTATION_DEG = 0.3
"""Degrees of its orientation error."""


@dataclass(frozen=True)
class CalibrationError:
    """How far the believed camera pose is from the true one: exact magnitudes, random directions."""

    translation: float = 0.0
    """Metres."""
    rotation_deg: float = 0.0
    """Degrees."""

    @property
    def is_zero(self) -> bool:
        return self.translation == 0.0 and self.rotation_deg == 0.0

    @staticmethod
    def parse(text: str, where: str = "--camera-calibration-error") -> "CalibrationError":
        """`none`, `typical`, or `MM,DEG` (millimetres, degrees; both zero or positive)."""
        spelled = str(text).strip().lower()
        if spelled == "none":
            return CalibrationError()
        if spelled == "typical":
            return CalibrationError(TYPICAL_TRANSLATION, TYPICAL_ROTATION_DEG)
        parts = spelled.split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            millimetres, degrees = float(parts[0]), float(parts[1])
        except ValueError:
            raise UsageError(f"{where} {text!r}: write none, typical, or MM,DEG (e.g. 5,0.5: 5 mm and 0.5 degrees)") from None
        if not (math.isfinite(millimetres) and math.isfinite(degrees)) or millimetres < 0 or degrees < 0:
            raise UsageError(f"{where} {text!r}: millimetres and degrees must be zero or positive numbers")
        return CalibrationError(millimetres / 1000.0, degrees)

    def to_text(self) -> str:
        """The spelling `parse` reads back: none, typical, or MM,DEG."""
        if self.is_zero:
            return "none"
        if (self.translation, self.rotation_deg) == (TYPICAL_TRANSLATION, TYPICAL_ROTATION_DEG):
            return "typical"
        return f"{self.translation * 1000.0:g},{self.rotation_deg:g}"

    def believed_pose(self, world_T_camera: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """world_T_camera moved by this error (camera frame): true pose @ camera_T_believed."""
        axis = _unit(rng.standard_normal(3))
        direction = _unit(rng.standard_normal(3))
        camera_T_believed = np.eye(4)
        camera_T_believed[:3, :3] = _rotation(axis, math.radians(self.rotation_deg))
        camera_T_believed[:3, 3] = direction * self.translation
        return np.asarray(world_T_camera, float) @ camera_T_believed


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / max(float(np.linalg.norm(vector)), 1e-12)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by `angle` radians about the unit `axis`."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
