"""A coarse map of where the arm can place top-down, to mask heatmaps before drawing from them.

The map is a grid over the table top (`CELL` metres) at a few heights above it; a cell is
reachable when a quick top-down IK probe succeeds at its centre (the TCP where a small held
object's bottom would touch that surface). It only prunes: drawn candidates are still checked
exactly (IK with collisions) before the arm moves. Building it costs a few seconds per robot, so
it is cached on disk ($ASSISTANT_CACHE, default ~/.cache/assistant), keyed by the robot profile's
content and the map's settings.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assistant.motion.ik import IKSettings, solve_ik, top_down_pose
from assistant.motion.robot import Kinematics
from assistant.scene.world import TABLE_HEIGHT, TABLE_TOP_CENTER, TABLE_TOP_SIZE

CELL = 0.04
HEIGHTS = (0.0, 0.10)
"""Support-surface heights above the table top the map covers (table, low and high tops)."""
TCP_ABOVE_SURFACE = 0.06
"""TCP height above the surface for the probe (a small object held 2.5 cm deep, released 1 cm up)."""
MAP_VERSION = 2


def cache_dir() -> Path:
    return Path(os.environ.get("ASSISTANT_CACHE", Path.home() / ".cache" / "assistant")) / "reach"


@dataclass(frozen=True)
class ReachMap:
    """Boolean grid reachable[height, ix, iy] over the table top."""

    reachable: np.ndarray
    x0: float
    y0: float

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """For world points (N, 3) on support surfaces: does the nearest cell say reachable?"""
        points = np.asarray(points, float)
        ix = np.round((points[:, 0] - self.x0) / CELL).astype(int)
        iy = np.round((points[:, 1] - self.y0) / CELL).astype(int)
        heights = np.asarray(HEIGHTS)
        ih = np.abs((points[:, 2] - TABLE_HEIGHT)[:, None] - heights[None, :]).argmin(axis=1)
        inside = (ix >= 0) & (ix < self.reachable.shape[1]) & (iy >= 0) & (iy < self.reachable.shape[2])
        result = np.zeros(len(points), bool)
        result[inside] = self.reachable[ih[inside], ix[inside], iy[inside]]
        return result


def _grid() -> tuple[np.ndarray, np.ndarray]:
    cx, cy = TABLE_TOP_CENTER
    sx, sy = TABLE_TOP_SIZE
    xs = np.arange(cx - sx / 2 + CELL / 2, cx + sx / 2, CELL)
    ys = np.arange(cy - sy / 2 + CELL / 2, cy + sy / 2, CELL)
    return xs, ys


def build_reach_map(kinematics: Kinematics) -> ReachMap:
    """Probe every cell, sweeping rows so each probe starts from its neighbour's solution (seconds)."""
    xs, ys = _grid()
    reachable = np.zeros((len(HEIGHTS), len(xs), len(ys)), bool)
    settings = IKSettings(random_seeds=0, max_iterations=60)
    yaws = (0.0, math.pi / 2)
    for h, height in enumerate(HEIGHTS):
        for i, x in enumerate(xs):
            warm: np.ndarray | None = None
            for j, y in enumerate(ys):
                tcp = np.array([x, y, TABLE_HEIGHT + height + TCP_ABOVE_SURFACE])
                seeds = ([warm] if warm is not None else []) + [kinematics.seeds[0]]
                for yaw in yaws:
                    result = solve_ik(kinematics, top_down_pose(tcp, yaw), seeds=seeds, settings=settings)
                    if result.success:
                        reachable[h, i, j] = True
                        warm = result.q
                        break
    return ReachMap(reachable, float(xs[0]), float(ys[0]))


def load_reach_map(kinematics: Kinematics) -> ReachMap:
    """The cached map of this robot profile, built and stored on first use."""
    settings = f"{MAP_VERSION} {CELL} {HEIGHTS} {TCP_ABOVE_SURFACE} {TABLE_HEIGHT}\n{kinematics.profile!r}"
    key = hashlib.sha256(settings.encode()).hexdigest()[:16]
    path = cache_dir() / f"{kinematics.profile.name}-{key}.npz"
    if path.exists():
        try:
            with np.load(path) as data:
                return ReachMap(data["reachable"], float(data["x0"]), float(data["y0"]))
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache file is rebuilt
    reach = build_reach_map(kinematics)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, reachable=reach.reachable, x0=reach.x0, y0=reach.y0)
    os.replace(tmp, path)
    return reach
