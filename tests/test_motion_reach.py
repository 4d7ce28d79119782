"""The coarse reach map: agrees with exact IK probes, and is cached on disk by profile."""

from __future__ import annotations

import numpy as np
import pytest

from assistant.motion.ik import reachable_top_down
from assistant.motion.profiles import get_profile
from assistant.motion.reach import TCP_ABOVE_SURFACE, load_reach_map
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
