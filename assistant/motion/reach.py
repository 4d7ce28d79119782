"""A coarse map of where the arm can place top-down, to mask heatmaps before drawing from them.

The map is a grid over the table top (`CELL` metres) at a few heights above it; a cell is
reachable when a quick top-down IK probe succeeds at its centre (the TCP where a small held
object's bottom would touch that surface). It only prunes: drawn candidates are still checked
exactly (IK with collisions) before the arm moves. Building it costs a few seconds per robot, so
it is cached on disk ($ASSISTANT_CACHE, default ~/.cache/assistant), keyed by the robot profile's
content and the map's settings; a damaged cache file is rebuilt (`load_reach_map`).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import zipfile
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


def reach_grid() -> tuple[np.ndarray, np.ndarray]:
    """The x and y centres of the map's cells over the table top."""
    cx, cy = TABLE_TOP_CENTER
    sx, sy = TABLE_TOP_SIZE
    xs = np.arange(cx - sx / 2 + CELL / 2, cx + sx / 2, CELL)
    ys = np.arange(cy - sy / 2 + CELL / 2, cy + sy / 2, CELL)
    return xs, ys


def build_reach_map(kinematics: Kinematics) -> ReachMap:
    """Probe every cell, sweeping rows so each probe starts from its neighbour's solution (seconds)."""
    xs, ys = reach_grid()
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


def load_reach_map(kinematics: Kinematics, notes: list[str] | None = None) -> ReachMap:
    """The cached map of this robot profile, built and stored on first use.

    A cache file that cannot be read or holds another grid (truncated, empty, another shape) is
    rebuilt and replaced. A cache folder that cannot be written costs nothing but the time to
    build the map again next run: the map is used from memory, and a note saying so is appended
    to `notes` (the run's notes, which the user sees).
    """
    settings = f"{MAP_VERSION} {CELL} {HEIGHTS} {TCP_ABOVE_SURFACE} {TABLE_HEIGHT}\n{kinematics.profile!r}"
    key = hashlib.sha256(settings.encode()).hexdigest()[:16]
    path = cache_dir() / f"{kinematics.profile.name}-{key}.npz"
    cached = read_cached_reach_map(path)
    if cached is not None:
        return cached
    reach = build_reach_map(kinematics)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp.npz", dir=path.parent)
        try:
            with os.fdopen(handle, "wb") as file:
                np.savez_compressed(file, reachable=reach.reachable, x0=reach.x0, y0=reach.y0)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as error:
        if notes is not None:
            notes.append(f"could not store the reach map in {path.parent} ({error.strerror}); it is used from "
                         "memory and built again next time (set $ASSISTANT_CACHE to a writable folder)")
    return reach


def read_cached_reach_map(path: Path) -> ReachMap | None:
    """The map stored at `path`, or None when it is missing, unreadable or of another grid (then rebuilt)."""
    xs, ys = reach_grid()
    try:
        with np.load(path, allow_pickle=False) as data:
            reach = ReachMap(np.asarray(data["reachable"]), float(data["x0"]), float(data["y0"]))
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return None  # missing, empty, truncated, not an npz, or without our arrays
    if (reach.reachable.shape != (len(HEIGHTS), len(xs), len(ys)) or reach.reachable.dtype != bool
            or not math.isclose(reach.x0, xs[0], abs_tol=1e-9) or not math.isclose(reach.y0, ys[0], abs_tol=1e-9)):
        return None
    return reach
