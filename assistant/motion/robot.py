"""A robot in the world: the same URDF in Pinocchio (kinematics) and in the World's PyBullet client.

`Kinematics` is the Pinocchio side: a model reduced to the profile's arm joints (every other
joint locked at its profile value), and the frames that turn its base-relative forward
kinematics into `world_T_tcp`. It holds the model (fixed) and makes `data` per user (each IK
solver gets its own, as Pinocchio intends).

`Robot` adds the PyBullet body in a `World`: the joint-name mapping between the two engines,
setting and reading configurations, the gripper, a held object (a fixed constraint between the
tool link and the object) and `saved_state()`, a context manager that puts the robot (and a held
object) back as they were after collision probes.

A configuration `q` is always a float array with one angle (or length) per arm joint, in the
profile's `arm_joints` order; continuous joints (Pinocchio's cos/sin pairs) are converted here.
"""

from __future__ import annotations

import math
import os
import sys
import xml.etree.ElementTree as ElementTree
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from os.path import join
from pathlib import Path
from typing import Iterator

import numpy as np
import pinocchio as pin

from assistant.errors import SimulationError
from assistant.motion.profiles import RobotProfile
from assistant.scene.bullet import p
from assistant.scene.world import TABLE_HEIGHT, World


@lru_cache(maxsize=None)
def urdf_path(erd_name: str) -> Path:
    """The URDF file of an example-robot-data robot, without building its model."""
    from example_robot_data.robots_loader import ROBOTS
    from example_robot_data.utils import getModelPath

    try:
        loader = ROBOTS[erd_name]
    except KeyError:
        raise SimulationError(f"example-robot-data has no robot {erd_name!r}; it has: {', '.join(sorted(ROBOTS))}") from None
    relative = join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    return Path(getModelPath(relative)) / relative


def robots_root(urdf: Path) -> Path:
    """The example-robot-data `robots` folder: three levels above the URDF (package:// meshes resolve there)."""
    return urdf.parents[2]


def srdf_disabled_pairs(robots_dir: Path, srdf: str) -> frozenset[frozenset[str]]:
    """Link pairs an SRDF marks `disable_collisions` (adjacent, never or always in contact)."""
    if not srdf:
        return frozenset()
    root = ElementTree.parse(robots_dir / srdf).getroot()
    return frozenset(frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions"))


@dataclass(frozen=True)
class _JointSlot:
    idx_q: int
    idx_v: int
    continuous: bool


class Kinematics:
    """Pinocchio model of the arm (reduced to `arm_joints`) plus the base and tool frames."""

    def __init__(self, profile: RobotProfile, table_height: float = TABLE_HEIGHT) -> None:
        self.profile = profile
        self.urdf = urdf_path(profile.erd_name)
        full = pin.buildModelFromUrdf(str(self.urdf))
        missing = [j for j in (*profile.arm_joints, *profile.fixed_joints) if not full.existJointName(j)]
        if missing:
            raise SimulationError(f"robot {profile.name!r}: the URDF has no joints {missing}")
        locked_q = pin.neutral(full)
        for name, value in profile.fixed_joints.items():
            joint = full.joints[full.getJointId(name)]
            if joint.nq == 2:
                locked_q[joint.idx_q:joint.idx_q + 2] = (math.cos(value), math.sin(value))
            else:
                locked_q[joint.idx_q] = value
        lock = [full.getJointId(n) for n in full.names[1:] if n not in profile.arm_joints]
        self.model: pin.Model = pin.buildReducedModel(full, lock, locked_q)
        if not self.model.existFrame(profile.tool_frame):
            raise SimulationError(f"robot {profile.name!r}: the URDF has no frame {profile.tool_frame!r}")
        self.tool_frame_id = self.model.getFrameId(profile.tool_frame)
        self._slots = []
        for name in profile.arm_joints:
            joint = self.model.joints[self.model.getJointId(name)]
            self._slots.append(_JointSlot(joint.idx_q, joint.idx_v, joint.nq == 2))
        self._v_order = np.array([s.idx_v for s in self._slots])
        lower, upper = [], []
        for slot, name in zip(self._slots, profile.arm_joints):
            lo = full.lowerPositionLimit[full.joints[full.getJointId(name)].idx_q]
            hi = full.upperPositionLimit[full.joints[full.getJointId(name)].idx_q]
            if slot.continuous or not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
                lo, hi = -profile.continuous_limit, profile.continuous_limit
            lo, hi = profile.joint_limits.get(name, (lo, hi))
            lower.append(lo + profile.joint_limit_margin)
            upper.append(hi - profile.joint_limit_margin)
        self.lower = np.array(lower)
        self.upper = np.array(upper)
        """Joint limits with the profile's margin taken off: IK, sampling and planning stay inside."""
        self.world_T_base = profile.world_T_base(table_height)
        self.tool_T_tcp = profile.tool_T_tcp()
        self.home = np.array(profile.home)
        self.seeds = [np.array(s) for s in profile.ik_seeds]

    @property
    def dof(self) -> int:
        return len(self._slots)

    def pin_configuration(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration vector of joint angles `q` (cos/sin for continuous joints)."""
        out = np.zeros(self.model.nq)
        for slot, value in zip(self._slots, q):
            if slot.continuous:
                out[slot.idx_q], out[slot.idx_q + 1] = math.cos(value), math.sin(value)
            else:
                out[slot.idx_q] = value
        return out

    def within_limits(self, q: np.ndarray, tolerance: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))

    def world_T_tcp(self, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
        """Forward kinematics of the TCP in the world frame (4x4)."""
        data = data if data is not None else self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.pin_configuration(q))
        return self.world_T_base @ data.oMf[self.tool_frame_id].homogeneous @ self.tool_T_tcp

    def jacobian_columns(self, jacobian: np.ndarray) -> np.ndarray:
        """Reorder Jacobian columns (Pinocchio's idx_v) into the profile's joint order."""
        return jacobian[:, self._v_order]


@dataclass(frozen=True)
class HeldObject:
    """An object fixed to the tool: its name, body, pose in the TCP frame and the constraint id."""

    name: str
    body: int
    tcp_T_object: np.ndarray
    constraint: int
    across_fingers: float
    """The object's extent between the fingers, metres."""
    yaw_offset: float
    """Object yaw minus TCP yaw (about world z, for a top-down TCP)."""


def _pose_matrix(position, quaternion) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = np.array(p.getMatrixFromQuaternion(quaternion)).reshape(3, 3)
    pose[:3, 3] = position
    return pose


def _matrix_to_pose(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """(position, quaternion xyzw) of a 4x4 pose."""
    rotation = pose[:3, :3]
    quaternion = _quaternion_from_matrix(rotation)
    return pose[:3, 3].tolist(), quaternion


def _quaternion_from_matrix(r: np.ndarray) -> list[float]:
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = math.sqrt(trace + 1.0) * 2
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    return [x, y, z, w]


@contextmanager
def _quiet_c_output(enabled: bool) -> Iterator[None]:
    """Point the C-level stdout and stderr at /dev/null (PyBullet's b3Warning lines while loading URDFs).

    PyBullet prints them with printf (fd 1 here; NOTES.md saw fd 2), so both are redirected.
    """
    if not enabled:
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    try:
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


class Robot:
    """A robot standing in a `World`: one PyBullet body plus its Pinocchio `Kinematics`."""

    def __init__(self, world: World, profile: RobotProfile, *, quiet: bool = True, visuals: bool = True) -> None:
        """`visuals=False` loads the collision shapes alone: for a world that is never rendered (a
        planning scene), where parsing the visual meshes was nearly all of the URDF's load time."""
        self.world = world
        self.client = world.client
        self.profile = profile
        self.kinematics = Kinematics(profile)
        urdf = self.kinematics.urdf
        p.setAdditionalSearchPath(str(robots_root(urdf)), physicsClientId=self.client)
        position, quaternion = _matrix_to_pose(self.kinematics.world_T_base)
        with _quiet_c_output(quiet):
            self.body = p.loadURDF(str(urdf), position, quaternion, useFixedBase=True,
                                   flags=p.URDF_USE_INERTIA_FROM_FILE | (0 if visuals else p.URDF_IGNORE_VISUAL_SHAPES),
                                   physicsClientId=self.client)
        if self.body < 0:
            raise SimulationError(f"PyBullet could not load {urdf}")
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {p.getBodyInfo(self.body, physicsClientId=self.client)[0].decode(): -1}
        self.link_parent: dict[int, int] = {}
        self.joint_fixed: dict[int, bool] = {}
        for j in range(p.getNumJoints(self.body, physicsClientId=self.client)):
            info = p.getJointInfo(self.body, j, physicsClientId=self.client)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
            self.link_parent[j] = info[16]
            self.joint_fixed[j] = info[2] == p.JOINT_FIXED
        self.link_name = {index: name for name, index in self.link_index.items()}
        self.arm = [self.joint_index[n] for n in profile.arm_joints]
        self.gripper = [self.joint_index[n] for n in profile.gripper_joints]
        self.tool_link = self.link_index[profile.tool_frame]
        self.gripper_link_ids = frozenset(self.link_index[n] for n in profile.gripper_links if n in self.link_index)
        self.disabled_pairs = srdf_disabled_pairs(robots_root(urdf), profile.srdf)
        self.held: HeldObject | None = None
        for name, (lower, upper) in profile.joint_limits.items():  # the simulated joint stops where the real one does
            p.changeDynamics(self.body, self.joint_index[name], jointLowerLimit=lower, jointUpperLimit=upper,
                             physicsClientId=self.client)
        for name, value in profile.fixed_joints.items():
            if name in self.joint_index:
                p.resetJointState(self.body, self.joint_index[name], value, physicsClientId=self.client)
        # joints that are neither planned nor gripper (the profile's fixed ones, the rest at 0) stay
        # where they are: position control with at least 500, or the URDF's effort limit when it is
        # larger (the PR2's torso lift carries ~120 kg of torso, arms and head: 500 N let it sink
        # 20 cm in 4 s, its URDF effort is 10000 N)
        self._hold_still = [j for n, j in self.joint_index.items()
                            if not self.joint_fixed[j] and j not in self.arm and j not in self.gripper]
        for j in self._hold_still:
            position_now = p.getJointState(self.body, j, physicsClientId=self.client)[0]
            effort = float(p.getJointInfo(self.body, j, physicsClientId=self.client)[10])
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=position_now,
                                    force=max(500.0, effort), physicsClientId=self.client)
        self.set_configuration(self.kinematics.home)
        self.command(self.kinematics.home)
        self.set_gripper(profile.gripper_open)
        hidden = [self.link_index[n] for n in profile.camera.hide_links if n in self.link_index and visuals]
        for link in hidden:
            p.changeVisualShape(self.body, link, rgbaColor=[0, 0, 0, 0], physicsClientId=self.client)

    # -- configurations -----------------------------------------------------------------------
    @property
    def dof(self) -> int:
        return len(self.arm)

    def configuration(self) -> np.ndarray:
        """Current arm joint positions (simulation state), profile order."""
        return np.array([s[0] for s in p.getJointStates(self.body, self.arm, physicsClientId=self.client)])

    def set_configuration(self, q: np.ndarray) -> None:
        """Teleport the arm to `q` (zero velocity); a held object follows the tool."""
        for j, value in zip(self.arm, q):
            p.resetJointState(self.body, j, float(value), 0.0, physicsClientId=self.client)
        if self.held is not None:
            self._place_held(self.world_T_tcp(q))

    def command(self, q: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Position-control targets for the arm motors (the simulation moves on `world.step`)."""
        force = self.profile.max_joint_force
        kwargs = {} if velocities is None else {"targetVelocities": [float(v) for v in velocities]}
        p.setJointMotorControlArray(self.body, self.arm, p.POSITION_CONTROL, targetPositions=[float(v) for v in q],
                                    forces=[force] * self.dof, positionGains=[0.3] * self.dof,
                                    velocityGains=[1.0] * self.dof, physicsClientId=self.client, **kwargs)

    def world_T_tcp(self, q: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio forward kinematics of the TCP (at `q`, or at the current configuration)."""
        return self.kinematics.world_T_tcp(self.configuration() if q is None else q)

    def bullet_world_T_link(self, link: int) -> np.ndarray:
        """PyBullet's pose of a link's URDF frame (for cross-checks with Pinocchio)."""
        if link == -1:
            position, quaternion = p.getBasePositionAndOrientation(self.body, physicsClientId=self.client)
            return _pose_matrix(position, quaternion)
        state = p.getLinkState(self.body, link, computeForwardKinematics=True, physicsClientId=self.client)
        return _pose_matrix(state[4], state[5])

    def bullet_world_T_tcp(self) -> np.ndarray:
        return self.bullet_world_T_link(self.tool_link) @ self.kinematics.tool_T_tcp

    # -- gripper ------------------------------------------------------------------------------
    def set_gripper(self, positions: tuple[float, ...] | np.ndarray, *, teleport: bool = True) -> None:
        """Finger joint targets (and positions, when `teleport`)."""
        for j, value in zip(self.gripper, positions):
            if teleport:
                p.resetJointState(self.body, j, float(value), physicsClientId=self.client)
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=float(value), force=40,
                                    physicsClientId=self.client)

    def gripper_for_width(self, width: float) -> np.ndarray:
        """Finger positions that leave `width` between the fingers (interpolated open..closed)."""
        opened, closed = np.array(self.profile.gripper_open), np.array(self.profile.gripper_closed)
        fraction = float(np.clip(width / self.profile.gripper_max_width, 0.0, 1.0))
        return closed + (opened - closed) * fraction

    # -- holding --------------------------------------------------------------------------------
    def hold(self, name: str, *, grasp_depth: float = 0.025) -> HeldObject:
        """Put object `name` into the gripper at the current configuration and fix it there.

        The object hangs below the TCP, its top `grasp_depth` above the fingertip centre (or its
        middle for flat objects), turned so that its narrower horizontal side lies across the
        fingers; the fingers close to that width. Collisions between the object and the robot
        are switched off in the simulation while it is held (the planner checks them itself).
        """
        if self.held is not None:
            self.release()
        handle = self.world.objects[name]
        ex, ey, ez = handle.extents
        yaw_offset = math.pi / 2 if ex <= ey else 0.0  # the narrower horizontal side lies across the fingers (TCP y)
        across = min(ex, ey)
        if across > self.profile.gripper_max_width:
            raise SimulationError(f"the {name} ({across * 100:.0f} cm wide) does not fit the {self.profile.name} gripper "
                                  f"(at most {self.profile.gripper_max_width * 100:.0f} cm)")
        depth = min(grasp_depth, ez / 2)
        tcp_T_object = np.eye(4)
        # the TCP is top-down (z down): object up = -tcp z; object yaw = tcp yaw + yaw_offset
        c, s = math.cos(yaw_offset), math.sin(yaw_offset)
        flip = np.diag([1.0, -1.0, -1.0])  # rotation by pi about x: TCP frame (z down) -> upright
        tcp_T_object[:3, :3] = flip @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        tcp_T_object[:3, 3] = (0.0, 0.0, ez / 2 - depth)
        for link in [-1, *range(p.getNumJoints(self.body, physicsClientId=self.client))]:
            p.setCollisionFilterPair(self.body, handle.body, link, -1, 0, physicsClientId=self.client)
        world_T_object = self.world_T_tcp() @ tcp_T_object
        position, quaternion = _matrix_to_pose(world_T_object)
        p.resetBasePositionAndOrientation(handle.body, position, quaternion, physicsClientId=self.client)
        p.resetBaseVelocity(handle.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        constraint = self._attach(handle.body, world_T_object)
        self.held = HeldObject(name, handle.body, tcp_T_object, constraint, across, yaw_offset)
        self.set_gripper(self.gripper_for_width(max(across - 0.004, 0.0)))
        return self.held

    def grip(self, name: str, body: int) -> HeldObject:
        """Fix `body` to the tool where the closed fingers hold it now (the pick's grip, not a hand-over).

        Unlike `hold`, nothing is moved: the object's pose in the TCP frame is the one it has
        between the fingers, and its contacts with the robot stay on (the lift check feels them);
        `ignore_held_contacts` switches them off for the transport, as `hold` does.
        """
        if self.held is not None:
            self.release()
        position, quaternion = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        world_T_object = _pose_matrix(position, quaternion)
        world_T_tcp = self.world_T_tcp()
        tcp_T_object = np.linalg.inv(world_T_tcp) @ world_T_object
        object_x = world_T_object[:3, 0]
        tcp_x = world_T_tcp[:3, 0]
        yaw_offset = math.atan2(object_x[1], object_x[0]) - math.atan2(tcp_x[1], tcp_x[0])
        constraint = self._attach(body, world_T_object)
        self.held = HeldObject(name, body, tcp_T_object, constraint, self.finger_width(),
                               math.atan2(math.sin(yaw_offset), math.cos(yaw_offset)))
        return self.held

    def ignore_held_contacts(self) -> None:
        """Switch off contacts between the held object and the robot (the planner checks them itself)."""
        if self.held is None:
            return
        for link in [-1, *range(p.getNumJoints(self.body, physicsClientId=self.client))]:
            p.setCollisionFilterPair(self.body, self.held.body, link, -1, 0, physicsClientId=self.client)

    def finger_width(self) -> float:
        """The opening between the fingers now, from the finger joint positions (metres; the inverse of
        `gripper_for_width`); the profile's widest opening for a gripper without moving fingers."""
        if not self.gripper:
            return self.profile.gripper_max_width
        opened, closed = np.array(self.profile.gripper_open), np.array(self.profile.gripper_closed)
        q = np.array([s[0] for s in p.getJointStates(self.body, self.gripper, physicsClientId=self.client)])
        span = np.where(np.abs(opened - closed) > 1e-9, opened - closed, 1.0)
        return float(np.clip(np.mean((q - closed) / span), 0.0, 1.0) * self.profile.gripper_max_width)

    def touching_links(self, body: int) -> frozenset[int]:
        """The gripper links (fingers, palm) in contact with `body` now: the hand's sense of touch."""
        links = self.gripper_link_ids | set(self.gripper)
        contacts = p.getContactPoints(self.body, body, physicsClientId=self.client)
        return frozenset(c[3] for c in contacts if c[3] in links and c[9] > 0.0)

    def _attach(self, body: int, world_T_object: np.ndarray) -> int:
        state = p.getLinkState(self.body, self.tool_link, computeForwardKinematics=True, physicsClientId=self.client)
        world_T_com = _pose_matrix(state[0], state[1])
        object_com = p.getDynamicsInfo(body, -1, physicsClientId=self.client)[3:5]
        object_T_com = _pose_matrix(*object_com)
        com_T_objcom = np.linalg.inv(world_T_com) @ world_T_object @ object_T_com
        position, quaternion = _matrix_to_pose(com_T_objcom)
        constraint = p.createConstraint(self.body, self.tool_link, body, -1, p.JOINT_FIXED, [0, 0, 0],
                                        parentFramePosition=position, childFramePosition=[0, 0, 0],
                                        parentFrameOrientation=quaternion, childFrameOrientation=[0, 0, 0, 1],
                                        physicsClientId=self.client)
        p.changeConstraint(constraint, maxForce=2000, physicsClientId=self.client)
        return constraint

    def _place_held(self, world_T_tcp: np.ndarray) -> None:
        held = self.held
        position, quaternion = _matrix_to_pose(world_T_tcp @ held.tcp_T_object)
        p.resetBasePositionAndOrientation(held.body, position, quaternion, physicsClientId=self.client)
        p.resetBaseVelocity(held.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def release(self) -> str | None:
        """Remove the constraint of the held object and let the robot touch it again; returns its name."""
        held = self.held
        if held is None:
            return None
        p.removeConstraint(held.constraint, physicsClientId=self.client)
        for link in [-1, *range(p.getNumJoints(self.body, physicsClientId=self.client))]:
            p.setCollisionFilterPair(self.body, held.body, link, -1, 1, physicsClientId=self.client)
        self.held = None
        return held.name

    # -- probes -----------------------------------------------------------------------------------
    @contextmanager
    def saved_state(self) -> Iterator[None]:
        """Restore arm, gripper and held-object state on exit (for collision probes and IK checks)."""
        joints = self.arm + self.gripper
        states = p.getJointStates(self.body, joints, physicsClientId=self.client)
        held = self.held
        held_state = None
        if held is not None:
            held_state = (p.getBasePositionAndOrientation(held.body, physicsClientId=self.client),
                          p.getBaseVelocity(held.body, physicsClientId=self.client))
        try:
            yield
        finally:
            for j, state in zip(joints, states):
                p.resetJointState(self.body, j, state[0], state[1], physicsClientId=self.client)
            if held is not None and held_state is not None:
                (position, quaternion), (linear, angular) = held_state
                p.resetBasePositionAndOrientation(held.body, position, quaternion, physicsClientId=self.client)
                p.resetBaseVelocity(held.body, linear, angular, physicsClientId=self.client)

    @contextmanager
    def released_at(self, q: np.ndarray) -> Iterator[int]:
        """A probe of the world after a place: the held object left where `q` puts it, the arm free.

        Yields the object's body, to be passed to the collision checker as an obstacle (its
        contacts with the fingers stay filtered off, which `getClosestPoints` ignores anyway).
        Arm, gripper, object and the holding are all restored on exit: nothing is let go.
        """
        held = self.held
        if held is None:
            raise SimulationError("released_at needs a held object; hold one first (Robot.hold)")
        with self.saved_state():
            self.set_configuration(q)
            self.held = None
            try:
                yield held.body
            finally:
                self.held = held

    # -- structure used by the collision checker --------------------------------------------------
    def moving_links(self) -> list[int]:
        """Links that move when an arm joint moves (the arm below its first joint, the gripper)."""
        arm = set(self.arm)
        moving: list[int] = []
        for j in sorted(self.link_parent):
            chain, k = False, j
            while k != -1:
                if k in arm:
                    chain = True
                    break
                k = self.link_parent[k]
            if chain:
                moving.append(j)
        return moving

    def rigid_group(self, link: int) -> int:
        """The link that a chain of fixed joints ends at (links in one group never move apart)."""
        while link != -1 and self.joint_fixed[link]:
            link = self.link_parent[link]
        return link

    def has_collision_shape(self, link: int) -> bool:
        return len(p.getCollisionShapeData(self.body, link, physicsClientId=self.client)) > 0
