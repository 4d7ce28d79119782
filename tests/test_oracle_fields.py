"""The oracle teacher: a perfect graded RelNet's field, rebuilt from a dataset's scene files."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from assistant.cli import main
from assistant.dataset.format import Dataset
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.models.relnet import RelNetConfig
from assistant.relation import Relation
from assistant.scene.relations import clarity
from assistant.perception.projection import depth_image_to_world
from assistant.training.oracle_fields import OracleFields, table_plane_points
from assistant.training.teacher_cache import TeacherCache


@pytest.fixture(scope="module")
def test_split(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("oracle_test_split")
    generate_dataset(GenerationRequest(out=out, split="test", scenes=2, views=1, seed=3, workers=1), progress=False)
    return out


@pytest.mark.slow
def test_the_rebuilt_scene_renders_the_datasets_image(test_split):
    dataset = Dataset(test_split)
    with OracleFields(dataset, RelNetConfig().feature_size) as oracle:
        for record in dataset.records():
            rendered = oracle.rendered_rgb(record).astype(int)
            differs = np.abs(rendered - dataset.rgb(record.image_id)).max(axis=2) > 0
            # the scene file keeps position and yaw, not the slight tilt physics left: object edges move
            assert differs.mean() < 0.05, f"{record.image_id}: {differs.mean():.3f} of the pixels differ"


def test_the_field_is_the_ground_truths_clarity_averaged_over_each_cell(test_split):
    dataset = Dataset(test_split)
    hf, wf = RelNetConfig().feature_size
    with OracleFields(dataset, (hf, wf)) as oracle:
        record = dataset.record(0)
        truth = dataset.ground_truth(record.image_id)
        references = list(truth.references)
        fields = oracle.image_fields(record, [(r, "anything") for r in references])
    assert fields.shape == (len(references), len(Relation), hf, wf)
    for slot, reference in enumerate(references):
        stored = clarity(truth.scores[slot].astype(np.float32) / 255.0)
        pooled = np.stack([cv2.resize(c, (wf, hf), interpolation=cv2.INTER_AREA) for c in stored])
        assert np.abs(fields[slot] - pooled).max() < 0.05, reference
    assert fields.max() > 0.5  # some relation holds clearly somewhere


def test_the_table_plane_is_where_the_camera_sees_the_table(test_split):
    dataset = Dataset(test_split)
    record = dataset.record(0)
    with OracleFields(dataset, RelNetConfig().feature_size) as oracle:
        world, observation = oracle._observation(record)
        table = observation.segmentation == world.table
    plane, hits = table_plane_points(observation)
    seen = depth_image_to_world(observation.depth, observation.intrinsics, observation.world_T_camera)
    assert hits[table].all()
    assert np.percentile(np.linalg.norm(plane[table] - seen[table], axis=1), 95) < 0.01  # metres


@pytest.mark.slow
def test_the_field_anywhere_adds_to_the_free_surface_and_takes_nothing_away(test_split):
    dataset = Dataset(test_split)
    grid = RelNetConfig().feature_size
    record = dataset.record(0)
    pairs = [(o.name, "anything") for o in record.objects]
    with OracleFields(dataset, grid) as free, OracleFields(dataset, grid, anywhere=True) as anywhere:
        on_free, everywhere = free.image_fields(record, pairs), anywhere.image_fields(record, pairs)
    assert (everywhere >= on_free - 0.02).all()  # seen free pixels score alike; the rest only adds
    assert everywhere.sum() > on_free.sum()  # over other objects and off the seen table


@pytest.mark.slow
def test_cache_teacher_oracle_feeds_spatial_training(test_split, tmp_path, capsys):
    cache = tmp_path / "oracle_cache"
    assert main(["cache", "teacher", "--teacher", "oracle", "--data", str(test_split), "--out", str(cache),
                 "--pairs-per-image", "2", "--json", "--quiet"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["teacher"] == "oracle" and report["pairs_made"] >= 2
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["checkpoint"] is None and manifest["grid"] == list(RelNetConfig().feature_size)
    teacher = TeacherCache(cache)
    assert teacher.teacher == "oracle" and len(teacher.entries()) == report["pairs_made"]
    # the 2 test scenes stand in for a training set: the loop reads the oracle's cache like any other
    out = tmp_path / "spatial"
    assert main(["train", "spatial", "--data", str(test_split), "--cache", str(cache), "--out", str(out),
                 "--steps", "2", "--batch", "2", "--checkpoint-every", "2", "--threads", "1", "--quiet"]) == 0
    assert (out / "step_000002.pt").exists()


@pytest.mark.parametrize("extra, message", [
    (["--teacher", "oracle", "--relnet-weights", "x.pt"], "asks no RelNet; leave out --relnet-weights"),
    (["--teacher", "oracle", "--benchmark", "2"], "the oracle teacher asks no RelNet"),
    (["--teacher", "oracle", "--mask-mode", "fixed"], "belong to the implant teacher"),
    (["--teacher", "paste"], "no RelNet ships with this installation"),
])
def test_cache_teacher_refuses_settings_that_do_not_fit_the_teacher(test_split, tmp_path, capsys, monkeypatch, extra,
                                                                     message):
    import assistant.models.checkpoint as checkpoints

    monkeypatch.setattr(checkpoints, "SHIPPED_RELNET", tmp_path / "absent.pt")  # an installation without one
    code = main(["cache", "teacher", "--data", str(test_split), "--out", str(tmp_path / "c"), "--quiet", *extra])
    assert code == 2
    assert message in capsys.readouterr().err
