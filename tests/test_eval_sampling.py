"""`eval sampling`: the sampler's candidates rated by the oracle where they lie, without the arm."""

from __future__ import annotations

import json

import pytest

from assistant.cli import main
from assistant.pipeline.evaluate_sampling import evaluate_sampling
from assistant.placement.sampler import SamplerSettings


@pytest.mark.slow
def test_oracle_maps_best_first_put_every_relation_where_it_holds():
    """Six tasks, one per relation: the oracle's own map, best first, always lands where the relation holds,
    and best-first is never worse on average than taking the first draw."""
    best = evaluate_sampling("oracle", 6, first_seed=100, progress=False).to_json()
    drawn = evaluate_sampling("oracle", 6, first_seed=100, settings=SamplerSettings(best_first=False),
                              progress=False).to_json()
    assert best["tasks"] == 6 and best["no_candidate"] == 0
    assert set(best["per_relation"]) == {"inside", "left", "right", "in_front", "behind", "on_top"}
    assert best["holds_first"] == 1.0
    assert 6 <= best["likert_first"] <= 10
    assert best["likert_first"] >= drawn["likert_first"]


@pytest.mark.slow
def test_the_command_prints_json_and_rejects_bad_options(capsys):
    assert main(["eval", "sampling", "--heatmaps", "oracle", "--scenes", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["tasks"] == 1 and report["settings"]["best_first"] is True
    assert main(["eval", "sampling", "--scenes", "0"]) == 2
    assert "--scenes must be at least 1" in capsys.readouterr().err
    assert main(["eval", "sampling", "--near-scale", "-1"]) == 2
