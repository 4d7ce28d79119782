"""Barge-in: a halt asked for while the arm moves stops it where it is, before the next waypoint, and it holds
there; the listener hears "stop" while a step runs and asks for the halt, and queues anything else it hears."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from assistant.motion.execution import execute, time_parameterize
from assistant.motion.planning import MotionStatus
from assistant.motion.profiles import get_profile
from assistant.motion.robot import Robot
from assistant.scene.world import World


@pytest.fixture()
def panda_world():
    with World() as world:
        yield world, Robot(world, get_profile("panda"))


def _shoulder_sweep(robot: Robot) -> np.ndarray:
    """Six waypoints turning the first joint by 0.2 rad each from home."""
    home = robot.kinematics.home
    return np.stack([home + np.eye(len(home))[0] * 0.2 * i for i in range(6)])


def test_a_halt_stops_the_arm_before_the_next_waypoint_and_it_holds_there(panda_world):
    world, robot = panda_world
    path = _shoulder_sweep(robot)
    start = path[0][0]
    result = execute(robot, time_parameterize(path, 1.0), halt=lambda: robot.configuration()[0] >= start + 0.45)
    assert result.status is MotionStatus.HALTED and result.halted and not result.ok
    assert result.waypoint == 2, result.message
    held = np.asarray(result.halted_at)
    assert start + 0.45 <= held[0] < start + 0.6  # past waypoint 2, short of waypoint 3
    assert result.final_error > 0.35  # nowhere near the goal
    world.step(int(0.5 / world.timestep))  # and it stays there, still commanded to hold
    assert np.max(np.abs(robot.configuration() - held)) < 0.01
    assert result.stopping_seconds < 0.5


def test_a_halt_asked_for_before_the_motion_leaves_the_arm_where_it_is(panda_world):
    world, robot = panda_world
    path = _shoulder_sweep(robot)
    halt = threading.Event()
    halt.set()
    result = execute(robot, time_parameterize(path, 1.0), halt=halt.is_set)
    assert result.halted and result.waypoint == 0
    assert np.max(np.abs(robot.configuration() - path[0])) < 0.01


def test_without_a_halt_the_arm_reaches_the_goal(panda_world):
    world, robot = panda_world
    path = _shoulder_sweep(robot)
    result = execute(robot, time_parameterize(path, 1.0), halt=threading.Event().is_set)
    assert result.ok and result.halted_at is None
    assert np.max(np.abs(robot.configuration() - path[-1])) < 0.02


def _recognizer(vocabulary):
    """PocketSphinx as the session uses it, its confidence rejection and verification off: espeak-ng's voice scores
    below the thresholds calibrated for the grammar of a 4-object scene, and what is tested here is the loop."""
    from dataclasses import replace

    from assistant.speech.pocketsphinx_engine import PocketSphinxConfig, PocketSphinxRecognizer

    return PocketSphinxRecognizer(vocabulary, replace(PocketSphinxConfig(), min_confidence=0.0, min_speech_margin=-math.inf))


STOP = "stop"
"""The control word said in these tests (espeak-ng, en-us, 150 wpm)."""


def _say(tmp_path, *texts: str) -> list:
    """Each text synthesized by espeak-ng into tmp_path."""
    from assistant.session.speaker import espeak_path, synthesize

    if espeak_path() is None:
        pytest.skip("espeak-ng is not installed")
    paths = []
    for i, text in enumerate(texts):
        synthesize(text, tmp_path / f"{i}.wav")
        paths.append(tmp_path / f"{i}.wav")
    return paths


def _default_scene_context():
    """What a session on the default scene listens for (`Session.listening_context`)."""
    from assistant.language.context import SceneContext
    from assistant.scene.catalog import CATALOG

    return SceneContext(frozenset(n for n, t in CATALOG.items() if t.graspable),
                        frozenset(("box", "bowl", "book", "plate", "can")), controls=True)


def test_the_listener_halts_on_stop_during_a_step_and_queues_what_else_is_heard(tmp_path):
    """Three clips; the last two wait until the step's motion polls the halt. "stop" sets the halt (consumed);
    "undo" heard during the same step is the next utterance, after the step, not lost."""
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.session.barge_in import HALT, NEXT, BargeIn
    from assistant.session.sources import AudioUtterances, WavPlayback

    paths = _say(tmp_path, "put the can on top of the plate", STOP, "undo")
    vocabulary = load_vocabulary()
    context = _default_scene_context()
    parser = Parser(vocabulary)
    playback = WavPlayback(paths)
    listener = BargeIn(AudioUtterances(playback, "wav playback"), _recognizer(vocabulary), parser)
    playback.cues.update({1: listener.moving, 2: listener.moving})
    utterances = iter(listener)
    first = next(utterances)
    with listener.step(context):
        while not listener.halt_requested():  # the "motion": polls until the halt comes
            assert listener.moving.is_set()
            threading.Event().wait(0.01)
        deadline = threading.Event()
        while len(listener._during) < 2 and not deadline.wait(0.05):  # "undo" is heard during the step too
            pass
    assert first.audio is not None
    assert [(h.transcript, h.action) for h in listener.heard] == [(STOP, HALT), ("undo", NEXT)]
    second = next(utterances)  # the undo, handed on after the step
    assert second.audio is not None and second.where.endswith("utterance 3")
    assert list(utterances) == []
    listener.close()


def test_a_stop_heard_in_a_step_that_moved_nothing_is_answered_on_its_own(tmp_path):
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.session.barge_in import STOP as STOP_ACTION
    from assistant.session.barge_in import BargeIn
    from assistant.session.sources import AudioUtterances, WavPlayback

    paths = _say(tmp_path, "undo", STOP)
    vocabulary = load_vocabulary()
    parser = Parser(vocabulary)
    step_started = threading.Event()
    playback = WavPlayback(paths, cues={1: step_started})
    listener = BargeIn(AudioUtterances(playback, "wav playback"), _recognizer(vocabulary), parser)
    utterances = iter(listener)
    next(utterances)
    with listener.step(_default_scene_context()):
        step_started.set()
        while not listener.halt.is_set():  # heard and decoded; nothing polls it: no motion in this step
            threading.Event().wait(0.02)
    assert [(h.transcript, h.action) for h in listener.heard] == [(STOP, STOP_ACTION)]
    assert next(utterances).where.endswith("utterance 2")  # the stop itself comes next
    listener.close()


@pytest.mark.slow
def test_stop_said_while_the_arm_moves_halts_it_holding_the_object_and_the_session_goes_on(tmp_path):
    """The --mic loop on WAV playback, the world stepping in real time as with --mic: "put the mug to the left of
    the plate" (handed over), "stop" played once the arm starts moving, then the instruction once more. The first
    step ends halted on the approach, the mug still in the hand, far from the place; the log's table matches the
    world; the second step places the mug from where the arm stopped."""
    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.pipeline.run import Workspace, default_scene, make_provider
    from assistant.session.barge_in import HALT, BargeIn
    from assistant.session.log import SessionLog, read_log
    from assistant.session.loop import converse
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import AudioUtterances, WavPlayback

    instruction = "put the mug to the left of the plate"
    paths = _say(tmp_path, instruction, STOP, instruction)
    vocabulary = load_vocabulary()
    parser = Parser(vocabulary)
    with Workspace(default_scene(), "default", "panda") as workspace:
        world = workspace.world
        world.realtime = True  # as with --mic: the arm moves at its own speed while someone can say "stop"
        provider, _ = make_provider("oracle", world)
        playback = WavPlayback(paths)
        listener = BargeIn(AudioUtterances(playback, "wav playback"), _recognizer(vocabulary), parser)
        playback.cues[1] = listener.moving
        session = Session(workspace, SessionSettings(heatmaps="oracle"), provider, parser, listener.recognizer,
                          halt=listener.halt_requested)
        log = SessionLog.create(tmp_path / "session.jsonl", {"objects": session.table()})
        truth = []
        for record in converse(session, listener, log):
            truth.append({name: world.pose(name)[0] for name in world.objects})
        listener.close()
        log.close("end of input")
        steps = read_log(tmp_path / "session.jsonl").steps
    assert len(steps) == 2, [(s["utterance"], s["status"]) for s in steps]
    halted, again = steps
    assert halted["utterance"] == instruction and halted["status"] == "halted", halted["reply"]
    assert halted["reply"] == "Stopped. I am holding the mug." and halted["held"] == "mug"
    assert halted["objects"]["mug"] == "gripper"
    assert {"heard": STOP, "action": HALT} == {k: v for k, v in halted["heard_during_step"][0].items()
                                                 if k != "decode_seconds"}
    stages = {s["stage"]: s for s in halted["trial"]["stages"]}
    assert stages["approach"]["status"] == "halted" and "release" not in stages, list(stages)
    target = np.asarray(halted["trial"]["target"])
    assert np.hypot(*(truth[0]["mug"][:2] - target[:2])) > 0.05  # it stopped short of the place
    assert again["status"] == "ok" and again["success"] and again["held"] is None, again["reply"]
    for step, seen in zip(steps, truth):  # the log's account of the table against the physics world
        for name, logged in step["objects"].items():
            if logged != "gripper":
                assert np.hypot(*(np.asarray(logged[:2]) - seen[name][:2])) < 0.03, (step["step"], name, logged)


@pytest.mark.slow
def test_a_pick_halted_on_the_lift_keeps_the_object_in_the_hand_and_the_session_goes_on():
    """The halt comes as soon as the fingers hold the can (the lift's first poll): the step ends halted with the can
    in the hand, nothing released; the same instruction then places it from there (the hand first straight up out
    of the margins the planner would refuse to start in), and undo puts it back where the assistant first saw it
    (the halted step was the move to undo)."""
    import time

    from assistant.language.grammar import load_vocabulary
    from assistant.language.parser import Parser
    from assistant.pipeline.run import Workspace, default_scene, make_provider
    from assistant.session.session import Session, SessionSettings
    from assistant.session.sources import Utterance

    def said(text: str) -> Utterance:
        return Utterance(text, None, "typed", time.perf_counter())

    with Workspace(default_scene(), "default", "panda") as workspace:
        robot, world = workspace.robot, workspace.world
        provider, _ = make_provider("oracle", world)
        session = Session(workspace, SessionSettings(heatmaps="oracle"), provider, Parser(load_vocabulary()),
                          halt=lambda: robot.held is not None)
        start = world.pose("can")[0]
        halted = session.handle(said("put the can on top of the plate"))
        stages = [(s["stage"], s["status"]) for s in halted["trial"]["stages"]]
        assert halted["status"] == "halted" and halted["reply"] == "Stopped. I am holding the can.", halted["reply"]
        assert ("lift", "halted") in stages and not any(s in ("lift_check", "release") for s, _ in stages), stages
        assert halted["held"] == "can" and halted["objects"]["can"] == "gripper"
        assert np.hypot(*(world.pose("can")[0][:2] - start[:2])) < 0.02  # held where it stood, not carried off
        session.halt = None
        placed = session.handle(said("put the can on top of the plate"))
        assert placed["success"] and placed["held"] is None, placed["reply"]
        names = [s["stage"] for s in placed["trial"]["stages"]]
        assert names.index("clear") < names.index("plan_approach"), names  # first up out of the margins
        undone = session.handle(said("undo"))
        assert undone["success"], undone["reply"]
        assert np.hypot(*(world.pose("can")[0][:2] - start[:2])) < 0.03


def test_the_listeners_own_decode_keeps_the_speech_and_a_tenth_of_a_second_either_side():
    from assistant.session.barge_in import speech_only
    from assistant.speech.audio import Audio

    rate = 16000
    quiet = np.zeros(rate, np.int16)
    tone = (8000 * np.sin(np.arange(rate // 2) * 2 * np.pi * 440 / rate)).astype(np.int16)
    trimmed = speech_only(Audio(np.concatenate([quiet, tone, quiet]), rate, "test"))
    assert 0.65 <= trimmed.seconds <= 0.76
    assert speech_only(Audio(quiet, rate, "silence")).seconds == 1.0  # nothing loud: all of it


def test_wav_playback_in_real_time_takes_as_long_as_the_sound_and_a_cue_holds_a_clip_back():
    import time
    from pathlib import Path

    from assistant.session.sources import WavPlayback
    from assistant.speech.audio import read_wav

    path = Path(__file__).resolve().parents[1] / "recordings" / "neg_174.wav"  # a short one: 1.2 s of "what time is it"
    seconds = read_wav(path).seconds + 0.1 + 0.2  # the gap before it and the quiet after
    started = time.perf_counter()
    playback = WavPlayback([path], gap=0.1, realtime=True)
    samples = 0
    while (block := playback.read(1600)) is not None:
        samples += len(block)
    assert abs(samples / 16000 - seconds) < 0.01
    assert time.perf_counter() - started > 0.9 * seconds
    cue = threading.Event()
    held = WavPlayback([path, path], gap=0.1, cues={1: cue})
    loud = [np.abs(held.read(1600)).max() for _ in range(int(seconds * 10) + 5)]  # the first clip, then quiet
    assert max(loud[-5:]) < 100 and max(loud) > 1000
    cue.set()
    assert max(np.abs(held.read(1600)).max() for _ in range(int(seconds * 10))) > 1000  # now the second
