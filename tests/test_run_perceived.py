"""`assistant run` deciding from the perceived scene (the default): unseen references, the record, end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import assistant.pipeline.run as run_module
from assistant.language.grammar import load_vocabulary
from assistant.language.parser import Parser
from assistant.perception.scene_model import CannotSeeError
from assistant.pipeline.run import RunRequest, default_scene, run_instruction
from assistant.scene.scene_file import parse_scene

PARSER = Parser(load_vocabulary())
HIDDEN_CUBE = {"objects": [{"name": "box", "position": [0.45, 0.0]}, {"name": "cube", "position": [0.58, 0.0]}],
               "viewpoint": "oblique"}
"""The box hides the cube from the oblique camera."""


@pytest.mark.slow
@pytest.mark.parametrize("knowledge", ["perceived", "oracle"])
def test_a_reference_the_camera_cannot_see_stops_before_the_arm_moves(monkeypatch, knowledge):
    """"left of the cube" with the cube hidden: CannotSeeError naming it (exit 8), and `place` is never called."""
    calls = []
    monkeypatch.setattr(run_module, "place", lambda *a, **kw: calls.append(a))
    instruction = PARSER.parse("place the ball left of the cube")
    with pytest.raises(CannotSeeError, match="I cannot see the cube from here") as raised:
        run_instruction(RunRequest(instruction, parse_scene(HIDDEN_CUBE), "hidden cube", heatmaps="oracle",
                                   scene_knowledge=knowledge))
    assert raised.value.exit_code == 8
    assert calls == []


@pytest.mark.slow
def test_the_cli_says_it_cannot_see_the_reference_and_exits_8(tmp_path):
    """From the command line: exit code 8 and the message, no traceback."""
    scene = tmp_path / "hidden.json"
    scene.write_text(json.dumps(HIDDEN_CUBE))
    done = subprocess.run([sys.executable, "-m", "assistant", "run", "--text", "place the ball left of the cube",
                           "--scene", str(scene), "--heatmaps", "oracle"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 8, done.stderr
    assert "I cannot see the cube from here" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.slow
def test_the_default_instruction_succeeds_with_perceived_knowledge():
    """`assistant run --text "place the mug to the right of the box" --json` decides from the camera and succeeds."""
    done = subprocess.run([sys.executable, "-m", "assistant", "run", "--text", "place the mug to the right of the box",
                           "--json"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert record["scene_knowledge"] == "perceived" and record["success"], record["stages"]
    assert any(s["stage"] == "planning_scene" for s in record["stages"])


@pytest.mark.slow
def test_oracle_knowledge_is_labelled_an_upper_bound():
    """With --scene-knowledge oracle the trial says so, in its field and in its notes."""
    instruction = PARSER.parse("place the mug to the right of the box")
    trial = run_instruction(RunRequest(instruction, default_scene(), "default", heatmaps="oracle",
                                       scene_knowledge="oracle"))
    assert trial.scene_knowledge == "oracle" and trial.success
    assert any("upper bound" in note for note in trial.notes)
    assert not any(s.stage == "planning_scene" for s in trial.stages)
