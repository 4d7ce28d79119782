"""The same-colour distractor evaluation: its cases tempt the colour mistake, and its rating is geometric."""

from __future__ import annotations

import json
import math

import pytest

from assistant.cli import main
from assistant.pipeline.evaluate_distractors import DISTRACTOR_GAP, REFERENCE_TYPES, distractor_case
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG


@pytest.mark.parametrize("seed", range(8))
def test_a_case_paints_a_nearby_distractor_in_the_reference_colour(seed):
    case = distractor_case(seed)
    reference, distractor = case.scene.objects[:2]
    assert reference.name == case.reference and distractor.name == case.distractor
    assert case.reference in REFERENCE_TYPES and case.distractor in REFERENCE_TYPES
    assert case.reference != case.distractor and reference.color == distractor.color
    assert math.dist(reference.position, distractor.position) >= DISTRACTOR_GAP[0]
    assert {Relation.LEFT, Relation.RIGHT, Relation.IN_FRONT, Relation.BEHIND} <= set(case.relations)
    assert (Relation.ON_TOP in case.relations) == CATALOG[case.reference].support
    assert distractor_case(seed) == case  # deterministic


@pytest.mark.slow
def test_the_oracle_map_stays_with_the_reference_on_top_and_inside(capsys):
    """The oracle knows which object is the reference: its on-top / inside modes lie on the reference."""
    assert main(["eval", "distractors", "--heatmaps", "oracle", "--scenes", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["cases"] >= 1 and report["maps"] >= 4
    for result in report["results"]:
        if result["relation"] in ("on_top", "inside"):
            assert result["to_reference"] == 0.0 and result["to_distractor"] > 0.0
