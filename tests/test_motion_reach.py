"""The coarse reach map: agrees with exact IK probes, and is cached on disk by profile."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.ik import reachable_top_down
from assistant.motion.profiles import get_profile
from assistant.motion.reach import HEIGHTS, TCP_ABOVE_SURFACE, reach_grid, read_cached_reach_map, load_reach_map
from assistant.motion.robot import Kinematics
from assistant.scene.world import TABLE_HEIGHT


@pytest.mark.slow
def test_reach_map_matches_exact_probes_and_is_cached(tmp_path, monkeypatch):
    """>= 85 % agreement with exact top-down IK on random table points; the second load reads the cache."""
    monkeypatch.setenv("ASSISTANT_CACHE", str(tmp_path))
    kinematics = Kinematics(get_profile("panda"))
    reach = load_reach_map(kinematics)
    files = list((tmp_path / "reach").glob("panda-*.npz"))
    assert len(files) == 1
    rng = np.random.default_rng(3)
    points = np.c_[rng.uniform(0.0, 1.0, 80), rng.uniform(-0.7, 0.7, 80), np.full(80, TABLE_HEIGHT)]
    exact = np.array([reachable_top_down(kinematics, p + [0, 0, TCP_ABOVE_SURFACE]).success for p in points])
    assert exact.any() and not exact.all(), "the sample spans reachable and unreachable spots"
    assert (reach(points) == exact).mean() >= 0.85
    again = load_reach_map(kinematics)
    np.testing.assert_array_equal(again.reachable, reach.reachable)
    assert not reach(np.array([[5.0, 5.0, TABLE_HEIGHT]]))[0], "off the table is never reachable"



def _damage(path, how: str) -> None:
    good = path.read_bytes()
    if how == "empty":
        path.write_bytes(b"")
    elif how == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif how == "another shape":
        np.savez_compressed(path, reachable=np.zeros((1, 3, 3), bool), x0=0.0, y0=0.0)
    else:
        path.write_text("not a map")


@pytest.mark.parametrize("how", ["empty", "truncated", "another shape", "text"])
def test_a_damaged_cache_file_is_not_read(how, tmp_path):
    """An empty, truncated, wrongly shaped or foreign cache file reads as no map (so it is rebuilt), never a traceback
    or a map of the wrong grid that would call every spot unreachable."""
    xs, ys = reach_grid()
    path = tmp_path / "panda-0.npz"
    np.savez_compressed(path, reachable=np.ones((len(HEIGHTS), len(xs), len(ys)), bool), x0=xs[0], y0=ys[0])
    assert read_cached_reach_map(path).reachable.all()
    _damage(path, how)
    assert read_cached_reach_map(path) is None


@pytest.mark.slow
def test_a_damaged_cache_is_rebuilt_and_an_unwritable_one_is_a_note(tmp_path, monkeypatch):
    """A truncated cache file is rebuilt and replaced; a cache folder that cannot be written leaves the map in
    memory and says so in the notes."""
    monkeypatch.setenv("ASSISTANT_CACHE", str(tmp_path))
    kinematics = Kinematics(get_profile("panda"))
    reach = load_reach_map(kinematics)
    (path,) = (tmp_path / "reach").glob("panda-*.npz")
    _damage(path, "truncated")
    notes: list[str] = []
    np.testing.assert_array_equal(load_reach_map(kinematics, notes).reachable, reach.reachable)
    assert notes == []
    np.testing.assert_array_equal(read_cached_reach_map(path).reachable, reach.reachable)  # the file was replaced
    assert sorted(p.name for p in (tmp_path / "reach").iterdir()) == [path.name], "no temporary file is left"
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setenv("ASSISTANT_CACHE", str(blocked))  # the cache folder would lie below a file
    np.testing.assert_array_equal(load_reach_map(kinematics, notes).reachable, reach.reachable)
    assert len(notes) == 1 and "could not store the reach map" in notes[0] and "$ASSISTANT_CACHE" in notes[0]
