"""The sensor options and the flat map: they parse, reach the pipeline, live in study files, and keep holes out of targets."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from assistant.cli import build_parser, main
from assistant.cli.sensor_options import sensor_from_args
from assistant.language.grammar import load_vocabulary
from assistant.perception.boxes import Box
from assistant.perception.projection import depth_image_to_world
from assistant.pipeline.run import HEATMAP_CHOICES, default_scene, make_provider
from assistant.placement.heatmaps import UniformHeatmaps
from assistant.placement.sampler import PlacementMask, sample_candidates
from assistant.relation import Relation
from assistant.scene.camera_calibration import CalibrationError
from assistant.scene.depth_sensor import valid_depth
from assistant.scene.sensing import SensorSettings, sense, specular_bodies
from assistant.study.make import MakeSettings, make_study
from assistant.study.replay import ReplaySettings
from assistant.study.study_file import StudyFileError, parse_study

KINECT_TYPICAL = SensorSettings("kinect", CalibrationError.parse("typical"))


@pytest.mark.parametrize("command", [["run", "--text", "place the mug left of the box"], ["eval", "placement"],
                                     ["study", "make", "--out-file", "s.json"], ["study", "replay", "s.json", "--out", "r"]])
def test_every_command_spells_the_sensor_options_alike(command):
    """The same two options, the same meaning, on every command that perceives a scene; left out, a perfect sensor."""
    parser = build_parser()
    assert sensor_from_args(parser.parse_args(command)) == SensorSettings()
    asked = parser.parse_args(command + ["--depth-noise", "kinect", "--camera-calibration-error", "typical"])
    assert sensor_from_args(asked) == KINECT_TYPICAL
    assert sensor_from_args(parser.parse_args(command + ["--camera-calibration-error", "3,0.2"])) == \
        SensorSettings("none", CalibrationError(0.003, 0.2))


def test_replay_keeps_the_study_files_sensor_unless_an_option_overrides_it():
    args = build_parser().parse_args(["study", "replay", "s.json", "--out", "r", "--depth-noise", "none"])
    assert sensor_from_args(args, default=KINECT_TYPICAL) == SensorSettings("none", KINECT_TYPICAL.calibration)
    args = build_parser().parse_args(["study", "replay", "s.json", "--out", "r"])
    assert sensor_from_args(args, default=KINECT_TYPICAL) == KINECT_TYPICAL


@pytest.mark.parametrize("command", [["run", "--text", "place the mug left of the box"],
                                     ["eval", "placement", "--scenes", "1"]])
def test_a_bad_calibration_error_is_one_line_and_exit_2(command, capsys):
    """Refused before any world is built, with the spelling to use."""
    assert main(command + ["--camera-calibration-error", "4mm"]) == 2
    err = capsys.readouterr().err
    assert err.count("assistant: error:") == 1 and "MM,DEG" in err and "Traceback" not in err


def test_the_heatmaps_option_offers_a_flat_map():
    assert "uniform" in HEATMAP_CHOICES
    for command in (["run", "--text", "x"], ["eval", "placement"], ["study", "replay", "s.json", "--out", "r"]):
        assert build_parser().parse_args(command + ["--heatmaps", "uniform"]).heatmaps == "uniform"


def test_a_study_file_keeps_its_sensor_and_an_older_one_still_loads():
    """`sensor` round-trips through the study file; a file without it (made before it existed) is a perfect sensor."""
    study = replace(make_study(MakeSettings(1, 2, 3), load_vocabulary()), sensor=KINECT_TYPICAL)
    data = json.loads(study.to_text())
    assert data["sensor"] == {"depth_noise": "kinect", "camera_calibration_error": "typical"}
    again = parse_study(data)
    assert again.sensor == KINECT_TYPICAL and again.to_text() == study.to_text()
    assert again.digest() == study.digest(), "the fingerprint is the trials'; the replay manifest records the sensor"
    del data["sensor"]
    assert parse_study(data).sensor == SensorSettings()
    data["sensor"] = {"depth_noise": "sonar"}
    with pytest.raises(StudyFileError, match="sensor.depth_noise 'sonar'"):
        parse_study(data, where="s.json")


def test_the_replay_manifest_names_the_sensor_only_when_it_is_not_perfect():
    """So replays made before the option existed still resume, and a noisy replay is never mixed with a clean one."""
    assert "sensor" not in ReplaySettings().to_json()
    assert "sensor" not in ReplaySettings(sensor=SensorSettings()).to_json()
    assert ReplaySettings(sensor=KINECT_TYPICAL).to_json()["sensor"] == KINECT_TYPICAL.to_json()


@pytest.fixture(scope="module")
def default_frame():
    """The default scene's camera frame, its table body, and its shiny bodies."""
    spec = default_scene()
    world = spec.build()
    try:
        yield world.render(spec.viewpoint), world.table, specular_bodies(world)
    finally:
        world.close()


def test_uniform_maps_are_flat_and_go_through_the_same_sampler(default_frame):
    """A flat map in every channel; the sampler draws from it only where the placement mask allows."""
    truth, table, _ = default_frame
    provider, notes = make_provider("uniform", None)
    assert isinstance(provider, UniformHeatmaps) and notes == []
    maps = provider.predict(truth, "box", Box(0, 0, 10, 10))
    assert maps.source == "uniform" and maps.maps.shape == (6,) + truth.depth.shape
    assert np.all(maps.maps == 1.0)
    points = depth_image_to_world(truth.depth, truth.intrinsics, truth.world_T_camera)
    on_table = truth.segmentation == table
    everywhere = np.ones_like(on_table)
    mask = PlacementMask(surface=on_table, clear=everywhere, reachable=everywhere)
    candidates = sample_candidates(maps.of(Relation.LEFT), mask, points, np.random.default_rng(0), count=40)
    assert len(candidates) == 40 and all(on_table[v, u] for u, v in (c.pixel for c in candidates))
    assert len({round(c.probability, 12) for c in candidates}) == 1, "a flat map weighs every allowed pixel alike"


def test_targets_never_come_from_pixels_without_depth(default_frame):
    """With Kinect holes, every drawn candidate sits on a pixel that has depth, and its 3-D target is finite."""
    truth, table, shiny = default_frame
    for seed in range(3):
        seen = sense(truth, SensorSettings("kinect"), seed, shiny)
        assert not valid_depth(seen.depth).all()
        points = depth_image_to_world(seen.depth, seen.intrinsics, seen.world_T_camera)
        everywhere = np.ones(seen.depth.shape, bool)
        mask = PlacementMask(surface=everywhere, clear=everywhere, reachable=everywhere)
        flat = UniformHeatmaps().predict(seen, "box", Box(0, 0, 10, 10)).of(Relation.RIGHT)
        candidates = sample_candidates(flat, mask, points, np.random.default_rng(seed), count=2000)
        assert len(candidates) == 2000
        for candidate in candidates:
            u, v = candidate.pixel
            assert valid_depth(seen.depth)[v, u] and np.isfinite(candidate.point).all()


def test_the_can_of_the_default_scene_is_shiny():
    """Bare-metal finishes mark their bodies specular, rounded scene-file colours included."""
    spec = default_scene()
    world = spec.build(settle=False)
    try:
        assert specular_bodies(world) == {world.objects["can"].body}
    finally:
        world.close()


@pytest.mark.slow
def test_run_and_eval_placement_perceive_through_the_asked_sensor(capsys):
    """End to end from the command line: the trial and the report name the sensor; the place still succeeds."""
    assert main(["run", "--text", "place the mug to the right of the box", "--depth-noise", "kinect",
                 "--camera-calibration-error", "typical", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["sensor"] == KINECT_TYPICAL.to_json() and record["success"] is True
    assert main(["eval", "placement", "--scenes", "1", "--heatmaps", "uniform", "--depth-noise", "kinect", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["heatmaps"] == "uniform" and report["sensor"]["depth_noise"] == "kinect" and report["trials"] == 1


def test_a_study_file_keeps_its_scene_knowledge_and_an_older_one_is_perceived():
    """`scene_knowledge` round-trips through the study file; a file without it (made before it existed) is
    perceived; an unknown value is a StudyFileError naming it."""
    study = replace(make_study(MakeSettings(1, 2, 3), load_vocabulary()), scene_knowledge="oracle")
    data = json.loads(study.to_text())
    assert data["scene_knowledge"] == "oracle"
    again = parse_study(data)
    assert again.scene_knowledge == "oracle" and again.to_text() == study.to_text()
    assert again.digest() == study.digest()
    del data["scene_knowledge"]
    assert parse_study(data).scene_knowledge == "perceived"
    data["scene_knowledge"] = "telepathy"
    with pytest.raises(StudyFileError, match="scene_knowledge 'telepathy'"):
        parse_study(data, where="s.json")


def test_study_make_and_replay_spell_scene_knowledge_like_eval_placement():
    """`--scene-knowledge` on study make and replay; left out on replay it is None (the study file's)."""
    parser = build_parser()
    assert parser.parse_args(["study", "replay", "s.json", "--out", "r"]).scene_knowledge is None
    for command in (["study", "make", "--out-file", "s.json"], ["study", "replay", "s.json", "--out", "r"],
                    ["eval", "placement"]):
        assert parser.parse_args(command + ["--scene-knowledge", "oracle"]).scene_knowledge == "oracle"
    with pytest.raises(SystemExit):
        parser.parse_args(["study", "replay", "s.json", "--out", "r", "--scene-knowledge", "telepathy"])


def test_study_make_writes_the_scene_knowledge(tmp_path):
    out = tmp_path / "s.json"
    assert main(["study", "make", "--participants", "1", "--trials", "2", "--out-file", str(out),
                 "--scene-knowledge", "oracle"]) == 0
    data = json.loads(out.read_text())
    assert data["scene_knowledge"] == "oracle" and "--scene-knowledge oracle" in data["made_by"]["command"]
    assert main(["study", "make", "--participants", "1", "--trials", "2", "--out-file", str(tmp_path / "p.json")]) == 0
    assert json.loads((tmp_path / "p.json").read_text())["scene_knowledge"] == "perceived"


def test_the_replay_manifest_names_the_scene_knowledge_only_when_it_is_oracle():
    """So replays made before the option existed still resume, and an oracle replay is never mixed with a perceived one."""
    assert "scene_knowledge" not in ReplaySettings().to_json()
    assert "scene_knowledge" not in ReplaySettings(scene_knowledge="perceived").to_json()
    assert ReplaySettings(scene_knowledge="oracle").to_json()["scene_knowledge"] == "oracle"
