"""Robot profiles: one commented TOML file per robot in `robots/`, read into a `RobotProfile`.

A profile says which example-robot-data model to load, where its base stands relative to the
table, which joints the planner moves, where the tool centre point is, how the gripper opens and
closes, the home configuration, the joint-limit margin and which camera looks at the scene.
`PROFILES` maps each profile's name to its file; `get_profile(name)` reads one (an unknown
name is an error that lists the known robots).

Frame convention (used everywhere in `assistant.motion`): `a_T_b` is the 4x4 pose of frame b
in frame a, so `world_T_base @ base_T_tool @ tool_T_tcp = world_T_tcp`. The TCP frame of every
robot has z along the approach direction (out of the gripper) and y along the finger closing
direction; a top-down grasp therefore has world_R_tcp[:, 2] = (0, 0, -1).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from assistant.errors import UsageError
from assistant.motion.profile_files import DEFAULT_ROBOT, PROFILES, ROBOTS_DIR, profile_paths


class UnknownRobotError(UsageError):
    """A robot name with no profile in `robots/` (the message lists the known robots)."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name = name
        self.known = list(known)
        super().__init__(f"unknown robot {name!r}; known robots are: {', '.join(sorted(known))}")


class ProfileError(UsageError):
    """A robot profile file that is malformed (the message names the file and the field)."""


@dataclass(frozen=True)
class CameraProfile:
    """Which camera looks at the scene for this robot."""

    kind: str
    """"scene": the World's fixed scene camera (named viewpoints); "head": a camera on a robot link."""
    link: str = ""
    """For "head": the URDF link the camera is mounted on."""
    hide_links: tuple[str, ...] = ()
    """Links that are made invisible in renders (e.g. a head that would sit in front of the lens)."""


@dataclass(frozen=True)
class RobotProfile:
    """Everything the motion stack needs to know about one robot (see the TOML files for comments)."""

    name: str
    description: str
    erd_name: str
    """example_robot_data robot name; its URDF is loaded in both Pinocchio and PyBullet."""
    srdf: str
    """SRDF path relative to the example-robot-data robots folder ("" = none); its
    disable_collisions pairs are skipped by the self-collision check."""
    base_xyz_on_table: tuple[float, float, float]
    """Base position relative to the table-top reference point (0, 0, TABLE_HEIGHT), metres."""
    base_rpy: tuple[float, float, float]
    """Base orientation (roll, pitch, yaw), radians, in the world frame."""
    arm_joints: tuple[str, ...]
    """The joints the IK and the planner move, in configuration order."""
    fixed_joints: Mapping[str, float]
    """Other joints held at a value (PR2 torso, head, the other arm); unnamed joints stay at 0."""
    joint_limit_margin: float
    """Radians kept free inside each arm joint limit by IK, sampling and planning."""
    continuous_limit: float
    """Range (+-) used for joints without limits (continuous joints), radians."""
    joint_limits: Mapping[str, tuple[float, float]]
    """Arm joints whose (lower, upper) range replaces the URDF's, radians: the real robot's where the
    URDF ships a narrower one (`arm.limits`); IK, planning and the simulated joint use it."""
    home: tuple[float, ...]
    """Home configuration of `arm_joints`: out of the camera's view of the workspace."""
    ik_seeds: tuple[tuple[float, ...], ...]
    """IK seeds tried in order before random ones (the SRDF reference posture first)."""
    tool_frame: str
    """URDF link of the tool; `tool_T_tcp` below is relative to it."""
    tool_xyz: tuple[float, float, float]
    tool_rpy: tuple[float, float, float]
    gripper_joints: tuple[str, ...]
    """Finger joints (may be empty: a gripper without moving fingers)."""
    gripper_open: tuple[float, ...]
    gripper_closed: tuple[float, ...]
    gripper_max_width: float
    """Widest object (across the fingers) the gripper can hold, metres."""
    gripper_links: tuple[str, ...]
    """Links that touch a held object (no collision check between them and the object)."""
    max_joint_speed: float
    """Joint speed used to time-parameterise paths, rad/s."""
    max_joint_force: float
    """Position-control force limit per arm joint, N or N m."""
    camera: CameraProfile

    @property
    def dof(self) -> int:
        return len(self.arm_joints)

    def world_T_base(self, table_height: float) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = rpy_matrix(self.base_rpy)
        x, y, z = self.base_xyz_on_table
        pose[:3, 3] = (x, y, table_height + z)
        return pose

    def tool_T_tcp(self) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = rpy_matrix(self.tool_rpy)
        pose[:3, 3] = self.tool_xyz
        return pose


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix of URDF roll-pitch-yaw angles: Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, pch, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(pch), math.sin(pch), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _floats(value: Any, field: str, where: Path, length: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              and math.isfinite(v) for v in value):
        raise ProfileError(f"{where}: {field} must be a list of finite numbers")
    if length is not None and len(value) != length:
        raise ProfileError(f"{where}: {field} must have {length} numbers, not {len(value)}")
    return tuple(float(v) for v in value)


def _number(value: Any, field: str, where: Path, low: float, high: float) -> float:
    """A finite number in low..high (TOML allows nan and inf), or a ProfileError naming the field."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProfileError(f"{where}: {field} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise ProfileError(f"{where}: {field} is {value}; give a number in {low:g}..{high:g}")
    return float(value)


def _joint_limits(value: Any, joints: tuple[str, ...], where: Path) -> Mapping[str, tuple[float, float]]:
    """`arm.limits`: {joint = [lower, upper]} for arm joints, lower < upper, within +-10 rad."""
    if not isinstance(value, dict):
        raise ProfileError(f"{where}: arm.limits must be a table of joint = [lower, upper]")
    limits = {}
    for name, pair in value.items():
        if name not in joints:
            raise ProfileError(f"{where}: arm.limits names {name!r}, which is not one of arm.joints "
                               f"({', '.join(joints)})")
        lower, upper = _floats(pair, f"arm.limits.{name}", where, 2)
        if not -10.0 <= lower < upper <= 10.0:
            raise ProfileError(f"{where}: arm.limits.{name} is [{lower:g}, {upper:g}]; "
                               "give lower < upper within -10..10")
        limits[str(name)] = (lower, upper)
    return MappingProxyType(limits)


def load_profile(path: Path) -> RobotProfile:
    """Read one profile file; malformed fields are a `ProfileError` naming the field."""
    with open(path, "rb") as handle:
        try:
            data = tomllib.load(handle)
        except tomllib.TOMLDecodeError as error:
            raise ProfileError(f"{path}: {error}") from None
    try:
        model, base, arm, tool, grip, motion = (data[k] for k in ("model", "base", "arm", "tool", "gripper", "motion"))
        camera = data.get("camera", {"kind": "scene"})
        joints = tuple(str(j) for j in arm["joints"])
        gripper_joints = tuple(str(j) for j in grip["joints"])
        home = _floats(arm["home"], "arm.home", path, len(joints))
        seeds = tuple(_floats(s, "arm.ik_seeds", path, len(joints)) for s in arm["ik_seeds"])
        profile = RobotProfile(
            name=str(data["name"]),
            description=str(data.get("description", "")),
            erd_name=str(model["erd_name"]),
            srdf=str(model.get("srdf", "")),
            base_xyz_on_table=_floats(base["xyz_on_table"], "base.xyz_on_table", path, 3),
            base_rpy=_floats(base["rpy"], "base.rpy", path, 3),
            arm_joints=joints,
            fixed_joints=MappingProxyType({str(k): _number(v, f"arm.fixed.{k}", path, -10.0, 10.0)
                                           for k, v in arm.get("fixed", {}).items()}),
            joint_limit_margin=_number(arm["joint_limit_margin"], "arm.joint_limit_margin", path, 0.0, 0.5),
            continuous_limit=_number(arm.get("continuous_limit", math.pi), "arm.continuous_limit", path, 0.1, 10.0),
            joint_limits=_joint_limits(arm.get("limits", {}), joints, path),
            home=home,
            ik_seeds=seeds,
            tool_frame=str(tool["frame"]),
            tool_xyz=_floats(tool["xyz"], "tool.xyz", path, 3),
            tool_rpy=_floats(tool["rpy"], "tool.rpy", path, 3),
            gripper_joints=gripper_joints,
            gripper_open=_floats(grip["open"], "gripper.open", path, len(gripper_joints)),
            gripper_closed=_floats(grip["closed"], "gripper.closed", path, len(gripper_joints)),
            gripper_max_width=_number(grip["max_width"], "gripper.max_width", path, 0.001, 0.5),
            gripper_links=tuple(str(link) for link in grip["links"]),
            max_joint_speed=_number(motion["max_joint_speed"], "motion.max_joint_speed", path, 0.01, 10.0),
            max_joint_force=_number(motion["max_joint_force"], "motion.max_joint_force", path, 0.1, 10_000.0),
            camera=CameraProfile(kind=str(camera["kind"]), link=str(camera.get("link", "")),
                                 hide_links=tuple(str(x) for x in camera.get("hide_links", []))),
        )
    except KeyError as error:
        raise ProfileError(f"{path}: missing field {error.args[0]!r}") from None
    except (TypeError, ValueError, AttributeError) as error:  # a table where a list belongs, a list for a table...
        raise ProfileError(f"{path}: a field has the wrong type ({error}); compare with robots/panda.toml") from None
    if profile.name != path.stem:
        raise ProfileError(f"{path}: name {profile.name!r} must match the file name {path.stem!r}")
    if profile.camera.kind not in ("scene", "head"):
        raise ProfileError(f"{path}: camera.kind must be 'scene' or 'head', not {profile.camera.kind!r}")
    return profile


def get_profile(name: str = DEFAULT_ROBOT, profiles: Mapping[str, Path] = PROFILES) -> RobotProfile:
    """The profile of robot `name`; an unknown name is an error that lists the known robots."""
    try:
        path = profiles[name]
    except KeyError:
        raise UnknownRobotError(name, list(profiles)) from None
    return load_profile(path)
