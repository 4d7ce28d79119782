"""The dataset writer: format, determinism, resumption, splits and its refusals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from assistant.dataset.format import DATASET_FORMAT, SEGMENTATION_TABLE, Dataset, ImageRecord, read_manifest
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.errors import DatasetError, UsageError
from assistant.relation import Relation
from assistant.scene.catalog import CATALOG
from assistant.scene.scene_file import load_scene
from assistant.scene.surfaces import TABLECLOTHS

SMALL = dict(width=96, height=72)


def _generate(out: Path, scenes: int = 3, views: int = 2, split: str = "train", seed: int = 5, workers: int = 1):
    return generate_dataset(GenerationRequest(out=out, split=split, scenes=scenes, views=views, seed=seed,
                                              workers=workers, **SMALL), progress=False)


def _content(folder: Path) -> dict[str, object]:
    """Every file of a dataset except the manifest, decoded where it is an image."""
    dataset = Dataset(folder)
    content: dict[str, object] = {}
    for image_id in dataset.image_ids:
        content[f"{image_id}.json"] = (folder / "annotations" / f"{image_id}.json").read_text()
        content[f"{image_id}.rgb"] = dataset.rgb(image_id).tobytes()
        content[f"{image_id}.depth"] = dataset.depth(image_id).tobytes()
        content[f"{image_id}.seg"] = dataset.segmentation(image_id).tobytes()
    for scene in sorted((folder / "scenes").glob("*.json")):
        content[scene.name] = scene.read_text()
    return content


@pytest.fixture(scope="module")
def train_set(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("train")
    _generate(out, scenes=6, views=2)
    return out


@pytest.mark.slow
def test_records_round_trip_and_match_the_images(train_set: Path):
    """Every annotation parses back into an ImageRecord equal in content, and matches its image files."""
    dataset = Dataset(train_set)
    assert len(dataset) == 12
    for image_id in dataset.image_ids:
        raw = json.loads((train_set / "annotations" / f"{image_id}.json").read_text())
        record = ImageRecord.from_json(raw)
        assert record.to_json() == raw
        assert raw["format"] == DATASET_FORMAT
        rgb, depth, seg = dataset.rgb(image_id), dataset.depth(image_id), dataset.segmentation(image_id)
        assert rgb.shape == (72, 96, 3) and depth.shape == (72, 96) and seg.shape == (72, 96)
        assert record.intrinsics.width == 96 and record.intrinsics.height == 72
        assert (seg == SEGMENTATION_TABLE).any(), "the table is visible"
        for k, obj in enumerate(record.objects, start=1):
            rows, cols = np.nonzero(seg == k)
            assert len(rows) == obj.pixels
            assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (obj.box.u0, obj.box.v0, obj.box.u1, obj.box.v1)
        names = {o.name for o in record.objects}
        assert len(record.pairs) == len(names) * (len(names) - 1), "every ordered pair of visible objects is recorded"
        for pair in record.pairs:
            assert set(pair.relations) == {r for r in Relation if pair.scores[r] > 0.5}


@pytest.mark.slow
def test_primary_relations_are_balanced_and_hold(train_set: Path):
    """Scenes cycle through the six relations, and the oracle confirms each scene's primary pair."""
    dataset = Dataset(train_set)
    primaries = {}
    for record in dataset.records():
        primaries[record.scene] = record.primary[2]
        subject, reference, relation = record.primary
        if relation in (Relation.INSIDE, Relation.ON_TOP):  # view-independent relations
            names = {o.name for o in record.objects}
            if {subject, reference} <= names:
                pair = next(p for p in record.pairs if p.subject == subject and p.reference == reference)
                assert relation in pair.relations
    assert sorted(primaries.values(), key=list(Relation).index) == list(Relation)


@pytest.mark.slow
def test_generation_is_deterministic_whatever_the_workers(train_set: Path, tmp_path: Path):
    """The same seed gives the same files with one worker or two, scene by scene."""
    other = tmp_path / "again"
    _generate(other, scenes=6, views=2, workers=2)
    assert _content(other) == _content(train_set)


@pytest.mark.slow
def test_resume_finishes_an_interrupted_run_with_the_same_content(train_set: Path, tmp_path: Path):
    """A scene without its completion marker is redone; finished scenes are kept; the result equals a clean run."""
    out = tmp_path / "resumed"
    _generate(out, scenes=4, views=2)
    (out / "scenes" / "000002.json").unlink()  # as if killed before scene 2 was marked done
    (out / "annotations" / "000002_1.json").unlink()
    report = _generate(out, scenes=6, views=2)
    assert (report.scenes_made, report.scenes_resumed) == (3, 3)
    assert _content(out) == _content(train_set)
    assert read_manifest(out).complete


@pytest.mark.slow
def test_sigkill_mid_run_then_rerun_gives_the_full_dataset(train_set: Path, tmp_path: Path):
    """Killing the generator (SIGKILL) and running it again yields exactly the clean dataset."""
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "assistant", "dataset", "generate", "--scenes", "6", "--views", "2", "--seed", "5",
               "--out", str(out), "--workers", "1", "--width", "96", "--height", "72", "--quiet"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and len(list((out / "scenes").glob("*.json"))) < 2:
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert len(list((out / "scenes").glob("*.json"))) < 6
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _content(out) == _content(train_set)


def test_test_split_uses_held_out_objects_and_tablecloths_and_carries_ground_truth(tmp_path: Path):
    """The test split shows only unseen object types and table surfaces, and has a ground-truth file per image."""
    out = tmp_path / "test"
    _generate(out, scenes=2, views=1, split="test")
    dataset = Dataset(out)
    for record in dataset.records():
        assert record.has_ground_truth
        assert all(CATALOG[o.name].held_out for o in record.objects)
        assert TABLECLOTHS[record.tablecloth].held_out
        truth = dataset.ground_truth(record.image_id)
        assert set(truth.references) == {o.name for o in record.objects}
        assert truth.scores.shape == (len(truth.references), 6, 72, 96)
    train = tmp_path / "train"
    _generate(train, scenes=2, views=1, split="train")
    for record in Dataset(train).records():
        assert not record.has_ground_truth
        assert not any(CATALOG[o.name].held_out for o in record.objects)
        with pytest.raises(DatasetError, match="only test splits"):
            Dataset(train).ground_truth(record.image_id)


def test_refuses_a_folder_of_another_format_version(tmp_path: Path):
    """An output folder holding a dataset of another format version is refused with the fix in the message."""
    out = tmp_path / "old"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"format": "assistant-dataset/0", "split": "train"}))
    with pytest.raises(DatasetError, match=r"assistant-dataset/0.*regenerate it into an empty folder"):
        _generate(out)


@pytest.mark.slow
def test_refuses_other_settings_and_foreign_folders(train_set: Path, tmp_path: Path):
    """Resuming with another seed or view count, or writing into a non-dataset folder, is refused."""
    with pytest.raises(DatasetError, match="seed 5 .asked 6."):
        _generate(train_set, scenes=6, views=2, seed=6)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        _generate(foreign)
    assert (foreign / "notes.txt").read_text() == "mine"


def test_cli_reports_errors_without_traceback(tmp_path: Path, cli):
    """`assistant dataset generate` into a folder of another version exits non-zero with one clear line."""
    out = tmp_path / "old"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"format": "assistant-dataset/0"}))
    result = cli("dataset", "generate", "--scenes", "1", "--out", out)
    assert result.returncode == DatasetError.exit_code
    assert "Traceback" not in result.stderr
    assert "assistant-dataset/0" in result.stderr


def test_size_jitter_draws_other_sizes_records_them_and_guards_resume(tmp_path: Path):
    """With --size-jitter every object of a scene file carries its factors, the world was built at
    those sizes (the primary relation still held), the manifest records the setting, and resuming
    without it is refused by name."""
    out = tmp_path / "jitter"
    generate_dataset(GenerationRequest(out=out, split="train", scenes=2, views=1, seed=5, workers=1,
                                       size_jitter=0.3, **SMALL), progress=False)
    assert read_manifest(out).size_jitter == 0.3
    assert json.loads((out / "manifest.json").read_text())["size_jitter"] == 0.3
    factors = []
    for scene in sorted((out / "scenes").glob("*.json")):
        for obj in json.loads(scene.read_text())["objects"]:
            assert "scale" in obj, obj
            factors += obj["scale"]
    assert min(factors) >= 0.7 * 0.85 - 1e-4 and max(factors) <= 1.3 * 1.15 + 1e-4
    assert max(abs(f - 1.0) for f in factors) > 0.05  # really drawn, not all 1
    with pytest.raises(DatasetError, match="size_jitter 0.3 .asked 0.0."):
        generate_dataset(GenerationRequest(out=out, split="train", scenes=2, views=1, seed=5, workers=1, **SMALL),
                         progress=False)
    # without jitter nothing is written: old datasets and their manifests stay as they were
    plain = tmp_path / "plain"
    _generate(plain, scenes=1, views=1)
    assert "size_jitter" not in json.loads((plain / "manifest.json").read_text())
    assert all("scale" not in obj for obj in json.loads((plain / "scenes" / "000000.json").read_text())["objects"])


def test_jitter_factors_keep_round_things_round_and_meshes_in_proportion():
    """Round shapes scale x and y together, meshes, spheres and cubes uniformly, boxes within the bounds."""
    from assistant.scene.generator import GeneratorConfig, jitter_factors

    rng = np.random.default_rng(0)
    for _ in range(50):
        bowl = jitter_factors(rng, CATALOG["bowl"], 0.3)
        assert bowl[0] == bowl[1] and 0.7 <= bowl[2] <= 1.3
        for name in ("duck", "ball", "cube"):
            f = jitter_factors(rng, CATALOG[name], 0.3)
            assert f[0] == f[1] == f[2]
        tray = jitter_factors(rng, CATALOG["tray"], 0.3)
        assert 0.7 * 0.85 <= min(tray[:2]) and max(tray[:2]) <= 1.3 * 1.15
    with pytest.raises(ValueError, match="0..0.5"):
        GeneratorConfig(size_jitter=0.6)
    with pytest.raises(UsageError, match="--size-jitter"):
        generate_dataset(GenerationRequest(out=Path("/nonexistent/never"), split="train", scenes=1, views=1, seed=1,
                                           size_jitter=0.9), progress=False)


@pytest.mark.slow
def test_random_shapes_draw_containers_and_supports_anew_and_guard_resume(tmp_path: Path):
    """With --random-shapes 1 every container and support that cannot be held is drawn at a size
    from the random-shape ranges (round ones stay round); the objects
    that can be held keep their catalog size; the manifest records it and a resume without it,
    or a test split with it, is refused by name."""
    from assistant.scene.generator import RANDOM_SHAPE_FOOTPRINT, RANDOM_SHAPE_HEIGHT

    out = tmp_path / "shapes"
    generate_dataset(GenerationRequest(out=out, split="train", scenes=4, views=1, seed=5, workers=1,
                                       random_shapes=1.0, **SMALL), progress=False)
    assert json.loads((out / "manifest.json").read_text())["random_shapes"] == 1.0
    drawn = 0
    for scene in sorted((out / "scenes").glob("*.json")):
        load_scene(scene)  # a person (or `assistant scene show`) can open what was drawn
        for obj in json.loads(scene.read_text())["objects"]:
            otype = CATALOG[obj["name"]]
            if otype.graspable or not (otype.container or otype.support):
                assert "scale" not in obj, obj
                continue
            drawn += 1
            size = [s * f for s, f in zip(otype.size, obj["scale"])]
            lo, hi = RANDOM_SHAPE_FOOTPRINT
            assert all(lo - 1e-3 <= s <= hi + 1e-3 for s in size[:2]), (obj, size)
            z_lo, z_hi = RANDOM_SHAPE_HEIGHT["container" if otype.container else "support"]
            assert z_lo - 1e-3 <= size[2] <= z_hi + 1e-3, (obj, size)
            if otype.shape in ("round_container", "cylinder"):
                assert size[0] == pytest.approx(size[1], abs=1e-3)
    assert drawn >= 4
    with pytest.raises(DatasetError, match="random_shapes 1.0 .asked 0.0."):
        generate_dataset(GenerationRequest(out=out, split="train", scenes=4, views=1, seed=5, workers=1, **SMALL),
                         progress=False)
    with pytest.raises(UsageError, match="test split keeps its held-out objects"):
        generate_dataset(GenerationRequest(out=tmp_path / "t", split="test", scenes=1, views=1, seed=5,
                                           random_shapes=0.5, **SMALL), progress=False)
    with pytest.raises(UsageError, match="--random-shapes"):
        generate_dataset(GenerationRequest(out=tmp_path / "p", split="train", scenes=1, views=1, seed=5,
                                           random_shapes=1.5, **SMALL), progress=False)


def test_random_shapes_take_any_colour_and_the_others_keep_their_palette():
    """A random-shape brick (a red palette) comes in every hue; a plain one stays red."""
    from assistant.scene.generator import SceneTypes

    rng = np.random.default_rng(0)
    brick = CATALOG["brick"]
    drawn = SceneTypes([brick], {"brick": None}, frozenset({"brick"}))
    plain = SceneTypes([brick], {"brick": None}, frozenset())
    random_colours = np.array([drawn.color(rng, brick)[:3] for _ in range(200)])
    plain_colours = np.array([plain.color(rng, brick)[:3] for _ in range(200)])
    assert (plain_colours[:, 0] > plain_colours[:, 1:].max(axis=1)).all()  # red the strongest channel
    strongest = np.bincount(random_colours.argmax(axis=1), minlength=3)
    assert (strongest > 30).all(), strongest  # each channel the strongest in a good share of draws
