"""The same-colour distractor evaluation: its cases tempt the colour mistake, and its rating is geometric."""

from __future__ import annotations

import json
import math

import pytest

from assistant.cli import main
from assistant.pipeline.evaluate_distractors import (
    DISTRACTOR_GAP,
    REFERENCE_TYPES,
    DistractorReport,
    DistractorResult,
    distractor_case,
)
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
    control = distractor_case(seed, same_colour=False)
    assert control.scene.objects[0] == reference and control.scene.objects[2:] == case.scene.objects[2:]
    assert control.scene.objects[1].position == distractor.position
    assert control.scene.objects[1].color != reference.color
    assert control.scene.objects[1].color in CATALOG[case.distractor].colors


@pytest.mark.slow
def test_the_oracle_map_stays_with_the_reference_on_top_and_inside(capsys):
    """The oracle knows which object is the reference: its on-top / inside modes lie on the reference."""
    assert main(["eval", "distractors", "--heatmaps", "oracle", "--scenes", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["cases"] >= 1 and report["maps"] >= 4
    for result in report["results"]:
        if result["relation"] in ("on_top", "inside"):
            assert result["to_reference"] == 0.0 and result["to_distractor"] > 0.0
            assert result["place_to_reference"] == 0.0 and result["place_to_distractor"] > 0.0
    assert report["placeable"]["maps"] == report["maps"]


def test_the_report_rates_the_mode_and_the_placeable_mode_apart():
    """A mode off the table drawn to the distractor, its placeable mode on the reference: counted once each."""
    results = (DistractorResult(0, "box", "tray", Relation.BEHIND, 2.0, 1.9, 0.05, 0.2),
               DistractorResult(0, "box", "tray", Relation.LEFT, 0.1, 0.3, None, None),
               DistractorResult(1, "bowl", "book", Relation.LEFT, 0.1, 0.05, 0.12, 0.02))
    report = DistractorReport("model", results, 1.0)
    assert report.rate() == pytest.approx(2 / 3)
    assert report.rate(placeable=True) == pytest.approx(1 / 2)  # no placeable pixel: not rated
    assert report.rate(Relation.BEHIND) == 1.0 and report.rate(Relation.BEHIND, placeable=True) == 0.0
    assert report.rate(Relation.INSIDE) is None
    data = report.to_json()
    assert data["placeable"]["maps"] == 2 and data["placeable"]["median_to_reference_m"] == pytest.approx(0.085)
    assert data["results"][1]["place_to_reference"] is None
