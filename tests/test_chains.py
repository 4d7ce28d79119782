"""Chains of instructions: scored as CALVIN scores them, reported with picks by cause, run through the CLI."""

from __future__ import annotations

import json

import pytest

from assistant.session.chains import ChainResult, ChainsReport


def _step(success: bool, status: str = "ok", pick: str | None = "ok") -> dict:
    stages = [{"stage": "grasp_ik", "status": "ok" if pick != "grasp_ik" else "in_collision"}]
    if pick != "grasp_ik":
        stages += [{"stage": "pregrasp", "status": "ok"},
                   {"stage": "grasp_check", "status": "ok" if pick == "ok" else "grasp_missed"}]
    return {"utterance": "put the can left of the box", "status": status, "success": success,
            "trial": {"stages": stages if pick is not None else [], "likert": 9 if success else 1}}


def test_success_after_k_and_the_average_length_count_instructions_done_in_a_row():
    """A chain's length stops at its first failure, whatever follows; success after k is the share of chains at
    least k long."""
    chains = [ChainResult(0, [_step(True)] * 3),
              ChainResult(1, [_step(True), _step(False, "in_collision", pick="grasp_ik")]),
              ChainResult(2, [_step(False, "wrong_relation"), _step(True)])]
    report = ChainsReport("panda", "text", "oracle", 3, chains, 1.0, skipped=(7,))
    assert [c.length for c in chains] == [3, 1, 0]
    assert report.success_after == pytest.approx([2 / 3, 1 / 3, 1 / 3])
    assert report.average_length == pytest.approx(4 / 3)
    tried, succeeded, failures = report.pick_counts()
    assert (tried, succeeded) == (7, 6) and failures == {"grasp_ik: in_collision": 1}
    data = report.to_json()
    assert data["step_failures"] == {"in_collision": 1, "wrong_relation": 1}
    assert data["skipped_scenes"] == [7] and data["pick_success"] == pytest.approx(6 / 7, abs=1e-4)


@pytest.mark.slow
def test_eval_chains_prints_its_progress_apart_from_the_json(cli):
    """`eval chains --json`: standard output is one JSON report (the progress lines go to stderr), whose chains
    are as long as asked at most and whose figures agree with its chains."""
    result = cli("eval", "chains", "--chains", "2", "--length", "2", "--heatmaps", "oracle", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["chains"] == 2 and len(report["per_chain"]) == 2
    lengths = [c["length"] for c in report["per_chain"]]
    assert all(0 <= n <= 2 for n in lengths)
    assert report["average_length"] == pytest.approx(sum(lengths) / 2)
    assert report["success_after"][0] >= report["success_after"][1]
    assert "step 1:" in result.stderr  # a chain's progress
    text = cli("eval", "chains", "--chains", "1", "--length", "1", "--heatmaps", "oracle")
    assert text.returncode == 0 and "1 chains of 1: success after 1:" in text.stdout


def test_a_chain_draws_no_instruction_the_table_leaves_no_room_for():
    """A tray right up against the teddy bear's left: "left of the teddy bear" has no clear free spot in truth and is
    not drawn, its right is (the benchmark's draw; the assistant still decides from its camera)."""
    from assistant.language.instruction import Instruction
    from assistant.motion.reach import load_reach_map
    from assistant.pipeline.run import Workspace
    from assistant.relation import Relation
    from assistant.scene.scene_file import parse_scene
    from assistant.session.chains import room_in_truth

    teddy, ball = ({"name": "teddy bear", "position": [0.62, -0.05], "yaw": 0.0},
                   {"name": "ball", "position": [0.40, -0.25], "yaw": 0.0})
    tray = {"name": "tray", "position": [0.62, 0.16], "yaw": 0.0}

    def room(*objects) -> dict:
        spec = parse_scene({"objects": list(objects)})
        with Workspace(spec, "test", "panda") as workspace:
            truth = workspace.world.render(spec.viewpoint)
            has_room = room_in_truth(workspace, truth, load_reach_map(workspace.robot.kinematics))
            return {relation: has_room(Instruction("ball", "teddy bear", relation, "")) for relation in Relation}

    crowded, free = room(teddy, tray, ball), room(teddy, ball)
    assert not crowded[Relation.LEFT] and crowded[Relation.RIGHT]
    assert free[Relation.LEFT]  # the tray was what took the room
    assert not crowded[Relation.ON_TOP] and not crowded[Relation.INSIDE]  # not a support, not a container


def test_an_object_standing_on_another_is_sent_beside_it_but_not_on_it_again():
    """The domino on the box: the next draw may take it off again, to a side of the box, never "on top" again; the
    loaded box is no subject."""
    import numpy as np

    from assistant.relation import Relation
    from assistant.session.chains import next_instruction

    draws = [next_instruction(np.random.default_rng(seed), ["box", "domino"], {"box"}, {"domino": "box"}, 0.08)
             for seed in range(20)]
    assert all(d is not None and (d.subject, d.reference) == ("domino", "box") for d in draws)
    assert {d.relation for d in draws} == {Relation.LEFT, Relation.RIGHT, Relation.IN_FRONT, Relation.BEHIND}
