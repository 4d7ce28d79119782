"""The session: its log survives a kill, the microphone loop endpoints WAV files as it would speech, replies
are spoken (or written, or printed when espeak-ng is missing), grasps come from the perceived object, and a
scripted session ends with every object where its log says it is."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from assistant.cli import main
from assistant.motion.grasp import TooBigToGraspError, grasp_target
from assistant.motion.profiles import get_profile
from assistant.perception.scene_model import PerceivedObject, TablePlane
from assistant.session.chains import next_instruction, pickable
from assistant.session.log import SessionLog, read_log
from assistant.session.sources import AudioUtterances, WavPlayback
from assistant.session.speaker import Speaker, espeak_path
from assistant.speech.audio import read_wav

RECORDINGS = Path(__file__).resolve().parents[1] / "recordings"


def test_a_killed_session_leaves_a_readable_log_naming_the_cut_step(tmp_path: Path):
    """Steps are begin/end pairs, each line fsynced: a begin without its end (and a torn last line) is the cut step."""
    path = tmp_path / "session.jsonl"
    log = SessionLog.create(path, {"scene": "default"})
    log.begin(1, "put the can on top of the plate")
    log.end(1, {"status": "ok", "objects": {"can": [0.36, 0.2, 0.64]}})
    log.begin(2, "undo")
    with open(path, "a") as handle:  # the process died while writing the next line
        handle.write('{"event": "end", "step": 2, "sta')
    report = read_log(path)
    assert [s["step"] for s in report.steps] == [1] and report.steps[0]["objects"]["can"] == [0.36, 0.2, 0.64]
    assert report.cut["step"] == 2 and not report.finished
    assert "step 2 ('undo') was cut" in report.describe_cut()
    assert report.notes and "torn" in report.notes[0]


def test_a_signal_is_written_down_as_the_reason_a_step_was_cut(tmp_path: Path):
    path = tmp_path / "session.jsonl"
    log = SessionLog.create(path, {})
    log.begin(1, "put the can on top of the plate")
    log.cut(1, "stopped by signal SIGTERM")
    log.close("stopped by signal SIGTERM")
    report = read_log(path)
    assert report.cut["step"] == 1 and "SIGTERM" in report.describe_cut() and report.finished


def test_wav_files_played_as_a_microphone_are_endpointed_one_utterance_each():
    """The --mic loop (0.1 s blocks through the energy endpointer, then listen again) on two recordings."""
    paths = sorted(RECORDINGS.glob("pos_*.wav"))[:2]
    assert len(paths) == 2
    clips = [read_wav(p) for p in paths]
    utterances = list(AudioUtterances(WavPlayback(paths), "wav playback"))
    assert len(utterances) == 2
    for utterance, clip in zip(utterances, clips):
        assert utterance.text is None and utterance.audio.sample_rate == 16000
        assert 0.5 * clip.seconds < utterance.audio.seconds < clip.seconds + 1.5  # the speech, not the gaps


def test_mic_without_a_sound_card_is_a_clear_message_before_any_work(tmp_path: Path, capsys):
    """No PortAudio, no sounddevice or no input device here: exit 6, a message saying what to do, no traceback."""
    code = main(["session", "--mic", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 6, err
    assert "microphone" in err and ("--script" in err) and "Traceback" not in err
    assert not (tmp_path / "s" / "session.jsonl").exists()  # refused before a session started


def test_speak_without_espeak_ng_says_so_and_goes_on(tmp_path: Path, capsys, monkeypatch):
    """--speak where espeak-ng is missing: a note with the install line; the command carries on (here it then
    stops at the missing microphone, which shows the note came first and nothing broke)."""
    monkeypatch.setenv("PATH", str(tmp_path))  # no espeak-ng on it
    speaker = Speaker.open(tmp_path)
    assert not speaker.available and "espeak-ng is not installed" in speaker.notes[0]
    assert speaker.say("hello") is None
    code = main(["session", "--speak", "--mic"])
    err = capsys.readouterr().err
    assert "--speak: espeak-ng is not installed, so replies are printed only" in err and code == 6


@pytest.mark.skipif(espeak_path() is None, reason="espeak-ng is not installed")
def test_replies_are_written_to_wav_files_without_a_sound_card(tmp_path: Path):
    speaker = Speaker.open(tmp_path, sound_card=False)
    assert speaker.available and "no sound card" in speaker.notes[0]
    path = speaker.say("Done: the can is on top of the plate.")
    audio = read_wav(path)
    assert path.parent == tmp_path / "replies" and audio.seconds > 1.0
    assert np.abs(audio.samples.astype(float)).max() > 1000  # speech, not silence


def _perceived(name: str, top: np.ndarray, height: float, seen: np.ndarray | None = None) -> PerceivedObject:
    seen = top if seen is None else seen
    empty = np.zeros(0, int)
    return PerceivedObject(name, 7, empty, np.zeros((0, 3)), seen, seen, height, top, 0.625 + height, empty,
                           (128.0, 128.0, 128.0))


def _rectangle(center, long: float, narrow: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[long, narrow], [-long, narrow], [-long, -narrow], [long, -narrow]]) / 2
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(center)


PLANE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.625, 1000)


def test_a_grasp_closes_across_the_narrow_side_of_the_perceived_top():
    """Width, yaw and depth come from the perceived object: a 9 x 5 cm block turned 30 degrees."""
    block = _perceived("block", _rectangle((0.5, 0.1), 0.09, 0.05, math.radians(30)), 0.05)
    target = grasp_target(block, "box", get_profile("panda"), PLANE)
    assert target.width == pytest.approx(0.05, abs=1e-3) and target.center == pytest.approx((0.5, 0.1), abs=1e-3)
    yaw = target.yaws[0] % math.pi  # the TCP x axis (the fingers close along y) lies along the long side
    assert min(abs(yaw - math.radians(30)), math.pi - abs(yaw - math.radians(30))) < 0.02
    assert target.tcp_z == pytest.approx(0.625 + 0.05 - 0.025) and target.bottom_z == pytest.approx(0.625)


def test_grasp_yaws_put_the_fingers_away_from_a_perceived_neighbour_and_open_no_wider_than_needed():
    """A can with a box just beside it along world y: the first yaw closes the fingers along x, clear of the box."""
    can = _perceived("can", _rectangle((0.5, 0.0), 0.05, 0.05, 0.0), 0.12)
    box = _perceived("box", _rectangle((0.5, 0.075), 0.12, 0.05, 0.0), 0.10)
    target = grasp_target(can, "cylinder", get_profile("panda"), PLANE, neighbours=[box])
    across = np.array([math.sin(target.yaws[0]), -math.cos(target.yaws[0])])  # the fingers' closing direction
    assert abs(across[1]) < 0.75 and target.clearances[0] >= 0.02 > target.clearances[-1]
    assert target.opening == pytest.approx(0.05 + 2 * 0.015, abs=1e-3)


def test_a_grasp_of_an_object_standing_on_another_stops_above_that_one():
    """A ball on a book: the book is its support (the fingers may come as close to it as to the table), and the
    grasp depth is measured from the book's top, not the table."""
    book = _perceived("book", _rectangle((0.6, 0.2), 0.20, 0.14, 0.0), 0.04)
    ball = _perceived("ball", _rectangle((0.6, 0.2), 0.06, 0.06, 0.0), 0.10)  # top 10 cm above the table
    ball = replace(ball, points=np.array([[0.6, 0.2, 0.625 + 0.04], [0.6, 0.2, 0.625 + 0.10]]))  # foot on the book
    target = grasp_target(ball, "sphere", get_profile("panda"), PLANE, neighbours=[book])
    assert target.support == "book" and target.bottom_z == pytest.approx(0.665)
    assert target.tcp_z == pytest.approx(0.665 + 0.03) and target.height == pytest.approx(0.06)


def test_objects_too_big_to_grasp_are_refused_by_name():
    wide = _perceived("book", _rectangle((0.6, 0.2), 0.20, 0.14, 0.0), 0.04)
    with pytest.raises(TooBigToGraspError, match="the book is too big to grasp: 14.0 cm across"):
        grasp_target(wide, "box", get_profile("panda"), PLANE)
    bowl = _perceived("bowl", _rectangle((0.4, -0.2), 0.05, 0.05, 0.0), 0.06)
    with pytest.raises(TooBigToGraspError, match="the bowl is not something the gripper can pick up"):
        grasp_target(bowl, "round_container", get_profile("panda"), PLANE, graspable=False)


def test_chain_instructions_name_what_the_gripper_can_take_and_what_the_reference_affords():
    rng = np.random.default_rng(3)
    names = ["box", "bowl", "book", "plate", "can", "cube"]
    for _ in range(50):
        instruction = next_instruction(rng, names, loaded={"plate"}, resting_on={"cube": "box"}, max_width=0.08)
        assert instruction.subject in ("can", "cube") and pickable(instruction.subject, 0.08)
        assert instruction.reference != "cube" and instruction.reference != instruction.subject  # cube rests on box
        if instruction.relation.value == "on_top":
            assert instruction.reference in ("box", "book", "plate")
        if instruction.relation.value == "inside":
            assert instruction.reference == "bowl"
    assert next_instruction(rng, ["box", "bowl"], set(), {}, 0.08) is None  # nothing the hand can take


SCRIPT = """\
put the can on top of the plate
undo
put the can to the right of the book
again
stop
blorp the fizzle wumpus
put the mug in front of the box
put the can in front of the bowl
undo
cancel
"""

@pytest.mark.slow
def test_a_scripted_session_ends_with_every_object_where_its_log_says(tmp_path: Path):
    """Ten lines: instructions (a pick from the table, a hand-over), undo twice, again, stop, cancel and a line
    nobody could understand. The log's last account of the table matches the physics world."""
    from assistant.pipeline.run import Workspace, default_scene, make_provider
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import TextSource

    path = tmp_path / "session.jsonl"
    with Workspace(default_scene(), "default", "panda") as workspace:
        provider, _ = make_provider("oracle", workspace.world)
        session = Session(workspace, SessionSettings(heatmaps="oracle"), provider, Parser(load_vocabulary()))
        log = SessionLog.create(path, {"objects": session.table()})
        for utterance in TextSource(SCRIPT.splitlines(), "script"):
            log.begin(session.step + 1, utterance.text)
            log.end(session.step, session.handle(utterance))
        log.close("end of input")
        report = read_log(path)
        kinds = [s["kind"] for s in report.steps]
        assert kinds == ["instruction", "undo", "instruction", "again", "stop", "not_understood", "instruction",
                         "instruction", "undo", "stop"]
        moved = [s for s in report.steps if s.get("moved")]
        assert len(moved) == 7 and all(s["success"] for s in moved), [(s["utterance"], s["status"]) for s in moved]
        assert not any(s.get("moved") for s in report.steps[4:6]) and not report.steps[9].get("moved")
        steps = report.steps
        assert np.hypot(*np.subtract(steps[1]["objects"]["can"][:2], report_start(path)["can"][:2])) < 0.03  # undone
        assert np.hypot(*np.subtract(steps[8]["objects"]["can"][:2], steps[6]["objects"]["can"][:2])) < 0.03
        final = steps[-1]["objects"]
        assert workspace.robot.held is None and "gripper" not in final.values()
        for name, logged in final.items():  # the log's account against the physics world
            centre = workspace.world.pose(name)[0]
            assert np.hypot(*(np.asarray(logged[:2]) - centre[:2])) < 0.03, (name, logged, centre)


def report_start(path: Path) -> dict:
    """The table as the log's start line gives it."""
    return json.loads(path.read_text().splitlines()[0])["objects"]


@pytest.mark.slow
def test_a_reference_hidden_since_the_last_look_is_remembered_and_used():
    """A book set down in front of the flat domino hides it from the camera; fused with the look that saw it, the
    scene remembers the domino, and "left of the domino" is carried out, and rated, against it: the attention box
    is where the domino lay, the sampler keeps clear of its remembered footprint."""
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.perception.fusion import fuse
    from assistant.pipeline.run import RunRequest, Workspace, carry_out, look, make_provider
    from assistant.scene.scene_file import parse_scene

    spec = parse_scene({"objects": [{"name": "domino", "position": [0.552, -0.275], "yaw": 0.0},
                                    {"name": "ball", "position": [0.40, 0.15]},
                                    {"name": "book", "position": [0.45, 0.30]}]})
    instruction = Parser(load_vocabulary()).parse("put the ball to the left of the domino")
    with Workspace(spec, "test", "panda") as workspace:
        request = RunRequest(instruction, spec, "test", heatmaps="oracle")
        before = look(workspace, request)
        workspace.world.remove_object("book")  # someone puts the book down in front of the domino
        workspace.world.add_object("book", (0.48, -0.32))
        workspace.world.settle()
        now = look(workspace, request)
        assert "domino" not in now.scene.objects
        fused = fuse(before.scene, now.scene, touched={"book"})
        assert fused.objects["domino"].remembered
        provider, _ = make_provider("oracle", workspace.world)
        trial = carry_out(workspace, request, provider, replace(now, scene=fused))
        assert trial.success, trial.status