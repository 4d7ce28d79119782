"""The paste baseline: where pasted pixels land, the following mask, batching, and the paste teacher cache."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from assistant.dataset.format import Dataset
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.errors import UsageError
from assistant.models.hallucination import MaskMode, grid_cells, moved_box
from assistant.models.paste import Paster, subject_pixels
from assistant.models.relnet import RelNet, RelNetConfig
from assistant.models.relnet_input import attention_mask, encode, rgb_channels
from assistant.perception.boxes import Box

CFG = RelNetConfig(width=64, height=48, base_width=8)
SUBJECT = Box(16, 8, 24, 16)  # centre (19.5, 11.5): exactly the centre of cell (2, 1)
REFERENCE = Box(36, 20, 52, 40)
OWN_CELL = (2, 1)


@pytest.fixture(scope="module")
def model() -> RelNet:
    torch.manual_seed(0)
    return RelNet(CFG).eval()


@pytest.fixture(scope="module")
def scene() -> tuple[np.ndarray, np.ndarray]:
    """A random image (values below 200) with a magenta subject: an irregular blob inside SUBJECT."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 200, (48, 64, 3), dtype=np.uint8)
    pixels = np.zeros((48, 64), bool)
    pixels[SUBJECT.v0:SUBJECT.v1, SUBJECT.u0:SUBJECT.u1] = rng.random((SUBJECT.height, SUBJECT.width)) < 0.7
    pixels[SUBJECT.v0, SUBJECT.u0] = pixels[SUBJECT.v1 - 1, SUBJECT.u1 - 1] = True
    rgb[pixels] = (255, 0, 255)
    return rgb, pixels


def reference_paste(rgb: np.ndarray, pixels: np.ndarray, du: int, dv: int) -> np.ndarray:
    """Pixel-by-pixel paste, translation (du, dv), clipped at the borders."""
    out = rgb.copy()
    h, w = pixels.shape
    for r, c in zip(*np.nonzero(pixels)):
        if 0 <= r + dv < h and 0 <= c + du < w:
            out[r + dv, c + du] = rgb[r, c]
    return out


def test_paste_at_the_subjects_own_cell_changes_nothing(model, scene):
    """At the cell the subject's box is centred on, the paste is idempotent: image and input are the original."""
    rgb, pixels = scene
    paster = Paster(model, rgb, pixels, SUBJECT, REFERENCE)
    assert moved_box(SUBJECT, OWN_CELL, 64, 48) == SUBJECT
    assert np.array_equal(paster.images(torch.tensor([OWN_CELL]))[0], rgb)
    assert torch.equal(paster.inputs(torch.tensor([OWN_CELL]))[0], encode(rgb, REFERENCE, SUBJECT, CFG))


@pytest.mark.parametrize("cell", [(6, 4), (0, 0), (7, 5), (5, 1)])
def test_pasted_pixels_land_at_the_moved_place_and_only_there(model, scene, cell):
    """The cut-out moves to moved_box (clipped at the borders, no wrap-around); the original subject stays."""
    rgb, pixels = scene
    moved = moved_box(SUBJECT, cell, 64, 48)
    du, dv = moved.u0 - SUBJECT.u0, moved.v0 - SUBJECT.v0
    image = Paster(model, rgb, pixels, SUBJECT, REFERENCE, batch=3).images(torch.tensor([cell]))[0]
    assert np.array_equal(image, reference_paste(rgb, pixels, du, dv))
    landed = np.zeros_like(pixels)
    rows, cols = np.nonzero(pixels)
    ok = (rows + dv >= 0) & (rows + dv < 48) & (cols + du >= 0) & (cols + du < 64)
    landed[rows[ok] + dv, cols[ok] + du] = True
    assert landed.any()
    changed = (image != rgb).any(-1)
    assert not (changed & ~landed).any()  # nothing changes outside the pasted pixels
    assert (image[landed] == (255, 0, 255)).all()
    assert (image[pixels] == (255, 0, 255)).all()  # the original subject is still there


def test_subject_mask_follows_and_the_rest_of_the_input_is_the_pasted_image(model, scene):
    rgb, pixels = scene
    paster = Paster(model, rgb, pixels, SUBJECT, REFERENCE, batch=5)
    cells = torch.tensor([[0, 0], [6, 4], [7, 5], OWN_CELL])
    x = paster.inputs(cells)
    images = paster.images(cells)
    assert x.shape == (4, 5, 48, 64)
    for i, (u, v) in enumerate(cells.tolist()):
        assert torch.equal(x[i, 4], torch.from_numpy(attention_mask(moved_box(SUBJECT, (u, v), 64, 48), CFG)))
        assert torch.equal(x[i, 3], torch.from_numpy(attention_mask(REFERENCE, CFG)))
        assert torch.allclose(x[i, :3], torch.from_numpy(rgb_channels(images[i], CFG)), atol=1e-6)


@pytest.mark.slow
def test_field_equals_per_cell_posteriors(model, scene):
    """field() (all cells, batched in uneven chunks) == the full forward pass of each cell, one at a time."""
    rgb, pixels = scene
    paster = Paster(model, rgb, pixels, SUBJECT, REFERENCE, batch=13)
    field = paster.field()
    assert field.shape == (6, 6, 8) and paster.feature_hw == (6, 8)
    assert torch.allclose(field.sum(0), torch.ones(6, 8), atol=1e-5)
    for u, v in grid_cells((6, 8)).tolist():
        assert torch.allclose(paster.posteriors(torch.tensor([[u, v]]))[0], field[:, v, u], atol=1e-5)
    with torch.no_grad():
        one = torch.from_numpy(rgb_channels(paster.images(torch.tensor([[5, 3]]))[0], CFG))
        x = torch.cat([one, paster.inputs(torch.tensor([[5, 3]]))[0, 3:]])[None]
        assert torch.allclose(torch.softmax(model(x), 1)[0], field[:, 3, 5], atol=1e-5)


def test_subject_pixels_from_the_segmentation():
    """Nearest neighbour to the input size, only the asked label, inside the box; a tiny object never vanishes."""
    seg = np.zeros((72, 96), np.uint8)
    seg[:, 90:] = 255
    seg[12:30, 15:45] = 1
    seg[20:26, 60:66] = 2
    seg[49, 49] = 3  # one pixel that pixel-centre nearest neighbour from 96 to 64 skips
    mask = subject_pixels(seg, 1, Box(10, 8, 30, 20), CFG)
    assert mask.dtype == bool and mask.shape == (48, 64)
    assert mask[8:20, 10:30].sum() == mask.sum() > 0.8 * (12 * 20)
    assert not subject_pixels(seg, 2, Box(0, 0, 64, 48), CFG)[:, :38].any()
    assert subject_pixels(seg, 3, Box(31, 31, 35, 35), CFG).sum() >= 1


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paste_set")
    generate_dataset(GenerationRequest(out=out, split="train", scenes=2, views=1, seed=11, workers=1, width=96,
                                       height=72), progress=False)
    return out


@pytest.fixture(scope="module")
def checkpoint(model, tmp_path_factory) -> Path:
    from assistant.models.checkpoint import save_checkpoint

    path = tmp_path_factory.mktemp("paste_ckpt") / "relnet.pt"
    save_checkpoint(path, {"config": model.config.to_json(), "model": model.state_dict(), "step": 1})
    return path


def test_paste_teacher_cache(tmp_path, tiny_set, checkpoint, model):
    """The paste cache builds, says so in its manifest, equals Paster on the fly, and refuses another teacher."""
    from assistant.training.teacher_cache import (CacheRequest, TeacherCache, benchmark_cache, build_teacher_cache,
                                                  pair_teacher)

    request = CacheRequest(data=tiny_set, checkpoint=checkpoint, out=tmp_path / "paste", pairs_per_image=2,
                           dtype="float32", threads=1, batch=17, teacher="paste")
    report = build_teacher_cache(request, progress=False)
    assert report["teacher"] == "paste" and report["pairs_made"] > 0
    assert json.loads((tmp_path / "paste" / "manifest.json").read_text())["teacher"] == "paste"
    cache = TeacherCache(tmp_path / "paste")
    assert cache.teacher == "paste"
    dataset = Dataset(tiny_set)
    stored = []
    for path in sorted((tmp_path / "paste" / "fields").glob("*.npz")):
        with np.load(path) as data:
            stored += [(path.stem, str(r), str(s)) for r, s in zip(data["references"], data["subjects"])]
    image_id, reference, subject = stored[0]
    live = pair_teacher(model, dataset, dataset.record_by_id(image_id), reference, subject, "paste")
    assert isinstance(live, Paster)
    assert np.allclose(cache.field(image_id, reference, subject), live.field().numpy(), atol=1e-5)
    assert benchmark_cache(request, examples=1, cells_per_example=7)["max_abs_difference"] < 1e-5
    with pytest.raises(UsageError, match=r"other settings \(teacher\)"):
        build_teacher_cache(replace(request, teacher="implant"), progress=False)
    with pytest.raises(UsageError, match="implant teacher"):
        build_teacher_cache(replace(request, out=tmp_path / "x", mask_mode=MaskMode.FIXED), progress=False)
    with pytest.raises(UsageError, match="teacher 'glue'"):
        build_teacher_cache(replace(request, out=tmp_path / "x", teacher="glue"), progress=False)


def drop_manifest_key(folder: Path, key: str):
    """Rewrite a cache manifest as a version from before `key` existed; returns the value it had."""
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    value = manifest.pop(key)
    path.write_text(json.dumps(manifest))
    return value


def test_a_manifest_without_teacher_means_implant(tmp_path, tiny_set, checkpoint):
    """Caches written before the teacher setting resume as implant caches and refuse paste."""
    from assistant.training.teacher_cache import CacheRequest, TeacherCache, build_teacher_cache

    request = CacheRequest(data=tiny_set, checkpoint=checkpoint, out=tmp_path / "old", pairs_per_image=1,
                           max_images=1, threads=1)
    build_teacher_cache(request, progress=False)
    assert drop_manifest_key(tmp_path / "old", "teacher") == "implant"
    assert TeacherCache(tmp_path / "old").teacher == "implant"
    assert build_teacher_cache(request, progress=False)["images_resumed"] == 1
    with pytest.raises(UsageError, match="teacher"):
        build_teacher_cache(replace(request, teacher="paste"), progress=False)


def test_hallucinate_command_with_the_paste_teacher(tmp_path, tiny_set, checkpoint, capsys):
    from assistant.cli import main

    record = next(r for r in Dataset(tiny_set).records() if len(r.objects) >= 2)
    png = tmp_path / "paste.png"
    assert main(["hallucinate", "--data", str(tiny_set), "--image", record.image_id, "--reference",
                 record.objects[0].name, "--subject", record.objects[1].name, "--relation", "left", "--teacher",
                 "paste", "--relnet-weights", str(checkpoint), "--figure", str(png), "--threads", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["teacher"] == "paste" and summary["grid"] == [6, 8] and png.exists()


def test_replace_implant_cache_records_its_operation(tmp_path, tiny_set, checkpoint, model):
    """`--implant replace` reaches the Hallucinator, is kept in the manifest, and old manifests mean "add"."""
    from assistant.models.hallucination import ImplantOp
    from assistant.training.teacher_cache import CacheRequest, TeacherCache, build_teacher_cache, pair_teacher

    request = CacheRequest(data=tiny_set, checkpoint=checkpoint, out=tmp_path / "replace", pairs_per_image=1,
                           threads=1, dtype="float32", implant_op=ImplantOp.REPLACE)
    build_teacher_cache(request, progress=False)
    cache = TeacherCache(tmp_path / "replace")
    assert cache.implant_op == "replace"
    image_id, reference, subject = cache.entries()[0]
    dataset = Dataset(tiny_set)
    record = dataset.record_by_id(image_id)
    replaced = pair_teacher(model, dataset, record, reference, subject, implant_op=ImplantOp.REPLACE).field().numpy()
    added = pair_teacher(model, dataset, record, reference, subject).field().numpy()
    assert np.allclose(cache.field(image_id, reference, subject), replaced, atol=1e-5)
    assert not np.allclose(replaced, added, atol=1e-4)
    with pytest.raises(UsageError, match=r"other settings \(implant_op\)"):
        build_teacher_cache(replace(request, implant_op=ImplantOp.ADD), progress=False)
    with pytest.raises(UsageError, match="implant teacher"):
        build_teacher_cache(replace(request, out=tmp_path / "p", teacher="paste"), progress=False)
    # a manifest from before the setting resumes as a summing cache
    summed = replace(request, out=tmp_path / "old", implant_op=ImplantOp.ADD)
    build_teacher_cache(summed, progress=False)
    assert drop_manifest_key(tmp_path / "old", "implant_op") == "add"
    assert TeacherCache(tmp_path / "old").implant_op == "add"
    assert build_teacher_cache(summed, progress=False)["images_resumed"] == 2
