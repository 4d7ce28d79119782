"""`eval spatial`, `bench spatial`, `export spatial` end to end on a one-scene test split."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from assistant.cli import main
from assistant.dataset.generate import GenerationRequest, generate_dataset
from assistant.models.checkpoint import save_checkpoint
from assistant.models.spatial_relnet import SpatialRelNet, SpatialRelNetConfig
from assistant.models.spatial_weights import SPATIAL_CHECKPOINT_FORMAT, load_spatial_relnet


@pytest.fixture(scope="module")
def test_split(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("test_split")
    generate_dataset(GenerationRequest(out=out, split="test", scenes=1, views=1, seed=3, workers=1), progress=False)
    return out


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    model = SpatialRelNet(SpatialRelNetConfig(width_multiplier=0.25))
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    save_checkpoint(path, {"config": model.config.to_json(), "model": model.state_dict(), "step": 3},
                    SPATIAL_CHECKPOINT_FORMAT)
    return path


@pytest.mark.slow
def test_eval_spatial_scores_every_method_and_writes_table_and_figure(tmp_path, test_split, tiny_checkpoint, capsys):
    md, fig = tmp_path / "table.md", tmp_path / "fig.png"
    code = main(["eval", "spatial", "--data", str(test_split), "--spatial-weights", f"Tiny={tiny_checkpoint}", "--json",
                 "--quiet", "--markdown", str(md), "--figure", str(fig), "--figure-rows", "1", "--threads", "1"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["results"]) == {"Tiny", "Uniform", "Oracle region", "Oracle on the teacher's grid",
                                      "Annotators again"}
    assert report["cases"] > 0 and report["images"] == 1
    oracle, uniform = report["results"]["Oracle region"]["mean"], report["results"]["Uniform"]["mean"]
    # the region the annotators sprayed into is far closer to their distribution than a flat map
    assert oracle["iou_50"] > uniform["iou_50"] and oracle["js"] < uniform["js"]
    assert uniform["iou_25"] < 0.2  # a flat map thresholds to the whole image
    on_grid = report["results"]["Oracle on the teacher's grid"]["mean"]
    assert on_grid["js"] < uniform["js"] and on_grid["mode_px"] < uniform["mode_px"]
    again = report["results"]["Annotators again"]["mean"]
    assert again["iou_50"] > uniform["iou_50"] and again["mode_px"] < uniform["mode_px"]
    text = md.read_text()
    assert "| Method |" in text and "**Tiny**" in text and "| IoU 0.25 |" in text
    image = cv2.imread(str(fig))
    assert image is not None and image.shape[1] > 7 * 320  # input + six maps side by side


def test_bench_and_export(tmp_path, tiny_checkpoint, capsys):
    assert main(["bench", "spatial", "--spatial-weights", str(tiny_checkpoint), "--repeats", "3", "--threads", "1",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["camera_size"] == [320, 240] and report["stages"]["total"]["median_ms"] > 0
    out = tmp_path / "w.pt"
    assert main(["export", "spatial", "--checkpoint", str(tiny_checkpoint), "--out-file", str(out)]) == 0
    assert out.stat().st_size < tiny_checkpoint.stat().st_size  # float16


def test_an_exported_imagenet_network_loads_with_its_backbone_and_maps(tmp_path):
    """A fast_scnn_lite0 checkpoint exports to float16 and loads back as the same network: the
    backbone comes from the file's config, and the maps match the float32 ones to float16 rounding."""
    torch.manual_seed(0)
    model = SpatialRelNet(SpatialRelNetConfig(width_multiplier=0.25, backbone="fast_scnn_lite0")).eval()
    checkpoint = tmp_path / "lite.pt"
    save_checkpoint(checkpoint, {"config": model.config.to_json(), "model": model.state_dict(), "step": 3},
                    SPATIAL_CHECKPOINT_FORMAT)
    out = tmp_path / "lite_w.pt"
    assert main(["export", "spatial", "--checkpoint", str(checkpoint), "--out-file", str(out)]) == 0
    loaded, _ = load_spatial_relnet(out)
    assert loaded.config.backbone == "fast_scnn_lite0" and loaded.config.imagenet_width == 40
    x = torch.rand(1, 4, 96, 128)
    with torch.inference_mode():
        assert torch.allclose(loaded.eval()(x), model(x), atol=2e-2)


def test_eval_spatial_refuses_a_split_without_ground_truth(tmp_path, tiny_checkpoint, capsys):
    data = tmp_path / "train"
    generate_dataset(GenerationRequest(out=data, split="train", scenes=1, views=1, seed=4, workers=1, width=96,
                                       height=72), progress=False)
    code = main(["eval", "spatial", "--data", str(data), "--spatial-weights", f"T={tiny_checkpoint}", "--quiet"])
    assert code == 3
    assert "has no ground truth" in capsys.readouterr().err


def test_train_spatial_refuses_an_init_that_is_not_a_spatial_relnet(tmp_path, capsys):
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    code = main(["train", "spatial", "--data", str(tmp_path / "d"), "--cache", str(tmp_path / "c"), "--out",
                 str(tmp_path / "o"), "--init", str(foreign), "--quiet"])
    err = capsys.readouterr().err
    assert code != 0 and "--init" in err and "Traceback" not in err
    assert not (tmp_path / "o" / "last.pt").exists()


def test_teacher_field_maps_are_the_smallest_subjects_field_upsampled(test_split, tiny_relnet):
    """The teacher-field diagnostic implants the smallest other object and reads the field as training does."""
    from assistant.dataset.format import Dataset
    from assistant.evaluation.spatial_eval import TeacherFieldMaps
    from assistant.models.checkpoint import load_relnet
    from assistant.models.hallucination import ImplantOp, field_to_image
    from assistant.training.teacher_cache import pair_teacher

    dataset = Dataset(test_split)
    relnet, _ = load_relnet(tiny_relnet)
    record = next(r for r in dataset.records() if r.has_ground_truth)
    truth = dataset.ground_truth(record.image_id)
    rgb = dataset.rgb(record.image_id)
    reference = truth.references[0]
    others = [o for o in record.objects if o.name != reference]
    smallest = min(others, key=lambda o: o.box.width * o.box.height).name
    for op in ImplantOp:
        maps = TeacherFieldMaps("t", relnet, dataset, "implant", op).maps(rgb, record, reference, truth)
        field = pair_teacher(relnet, dataset, record, reference, smallest, implant_op=op).field().numpy()
        assert maps.shape == (6,) + rgb.shape[:2]
        assert np.allclose(maps[2], field_to_image(field[2], rgb.shape[1], rgb.shape[0]), atol=1e-6)
        assert maps.min() >= 0.0 and maps.max() <= 1.0


@pytest.mark.slow
def test_eval_spatial_scores_teacher_fields(test_split, tiny_relnet, capsys):
    code = main(["eval", "spatial", "--data", str(test_split), "--no-oracle", "--json", "--quiet", "--threads", "1",
                 "--teacher-field", f"implant:{tiny_relnet}", "--teacher-field", f"replace:{tiny_relnet}",
                 "--teacher-field", f"max:{tiny_relnet}", "--teacher-field", f"paste:{tiny_relnet}"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    names = [f"Teacher field: {kind}, {tiny_relnet.parent.name} step 7" for kind in ("implant", "replace", "max", "paste")]
    assert set(names) <= set(report["results"])
    means = [report["results"][n]["mean"] for n in names]
    assert all(m["mode_px"] > 0 for m in means)
    assert means[0] != means[1] and means[0] != means[2]  # replacing or taking the max is not summing
    assert [m["implant_op"] for m in report["models"][1:]] == ["add", "replace", "max", "add"]


def test_eval_spatial_refuses_a_bad_teacher_field(test_split, tiny_relnet, capsys):
    assert main(["eval", "spatial", "--data", str(test_split), "--teacher-field", f"glue:{tiny_relnet}"]) == 2
    assert "KIND:PATH" in capsys.readouterr().err


@pytest.mark.slow
def test_eval_spatial_without_weights_scores_the_shipped_file(test_split, capsys):
    """No --spatial-weights: the shipped Spatial-RelNet is the row, and it is closer to the annotators than a flat map."""
    from assistant.models.spatial_weights import SHIPPED_WEIGHTS

    assert main(["eval", "spatial", "--data", str(test_split), "--json", "--quiet", "--threads", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    learned = [name for name in report["results"] if name not in
               {"Uniform", "Oracle region", "Oracle on the teacher's grid", "Annotators again"}]
    assert len(learned) == 1, report["results"].keys()
    shipped, uniform = report["results"][learned[0]]["mean"], report["results"]["Uniform"]["mean"]
    assert shipped["js"] < uniform["js"] and shipped["mode_px"] < uniform["mode_px"]
    assert [Path(m["path"]) for m in report["models"]] == [SHIPPED_WEIGHTS]
