"""The RelNet commands end to end on a tiny dataset: train, resume, eval (Table I), cache, hallucinate, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from assistant.cli import main
from assistant.dataset.format import Dataset
from assistant.dataset.generate import GenerationRequest, generate_dataset


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli_pairs")
    generate_dataset(GenerationRequest(out=out, split="train", scenes=3, views=1, seed=11, workers=1, width=96,
                                       height=72), progress=False)
    return out


@pytest.fixture(scope="module")
def checkpoint(tiny, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli_run") / "run"
    common = ["train", "relnet", "--data", str(tiny), "--out", str(out), "--steps", "2", "--batch", "4",
              "--size", "32x24", "--threads", "1", "--checkpoint-every", "1", "--quiet"]
    assert main(common + ["--stop-at", "1"]) == 0
    assert main(common + ["--resume", "--val", str(tiny)]) == 0
    return out / "last.pt"


@pytest.mark.slow
def test_eval_prints_table_one(tiny, checkpoint, capsys):
    assert main(["eval", "relnet", "--data", str(tiny), "--relnet-weights", str(checkpoint), "--json", "--quiet"]) == 0
    report = json.loads(capsys.readouterr().out)
    result = report["results"][0]
    assert result["variant"] == "full" and result["step"] == 2
    assert set(result["per_relation"]) == {"inside", "left", "right", "in_front", "behind", "on_top"}
    assert report["markdown"].splitlines()[2].startswith("| Full model |")
    assert "by_reference" not in result


@pytest.mark.slow
def test_eval_names_the_run_when_two_models_share_a_label(tiny, checkpoint, tmp_path, capsys):
    twin = tmp_path / "other_run" / "last.pt"
    twin.parent.mkdir()
    twin.write_bytes(checkpoint.read_bytes())
    assert main(["eval", "relnet", "--data", str(tiny), "--relnet-weights", str(checkpoint), str(twin), "--json",
                 "--quiet"]) == 0
    labels = [r["label"] for r in json.loads(capsys.readouterr().out)["results"]]
    assert labels == [f"Full model ({checkpoint.parent.name})", "Full model (other_run)"]


@pytest.mark.slow
def test_eval_by_reference_counts_every_pair_once(tiny, checkpoint, capsys):
    """--by-reference splits the scored pairs by reference type: the groups add up to the per-relation counts."""
    assert main(["eval", "relnet", "--data", str(tiny), "--relnet-weights", str(checkpoint), "--by-reference", "--json",
                 "--quiet"]) == 0
    result = json.loads(capsys.readouterr().out)["results"][0]
    totals: dict[str, int] = {}
    for relations in result["by_reference"].values():
        for relation, group in relations.items():
            totals[relation] = totals.get(relation, 0) + group["pairs"]
            assert 0.0 <= group["accuracy"] <= 1.0
    assert totals == {k: v for k, v in result["counts"].items() if v}
    assert main(["eval", "relnet", "--data", str(tiny), "--relnet-weights", str(checkpoint), "--by-reference", "--quiet"]) == 0
    assert "by reference:" in capsys.readouterr().out


@pytest.mark.slow
def test_cache_and_hallucinate(tiny, checkpoint, tmp_path, capsys):
    assert main(["cache", "teacher", "--data", str(tiny), "--relnet-weights", str(checkpoint), "--out", str(tmp_path / "c"),
                 "--pairs-per-image", "2", "--quiet", "--json", "--benchmark", "2"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["images_made"] == 3
    assert report["benchmark"]["max_abs_difference"] < 5e-4  # float16 cache vs on the fly
    record = next(r for r in Dataset(tiny).records() if len(r.objects) >= 2)
    png = tmp_path / "h.png"
    assert main(["hallucinate", "--data", str(tiny), "--image", record.image_id, "--reference", record.objects[0].name,
                 "--subject", record.objects[1].name, "--relation", "left", "--relnet-weights", str(checkpoint),
                 "--figure", str(png), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grid"] == [3, 4]
    assert cv2.imread(str(png)).shape == (72, 96, 3)


@pytest.mark.parametrize("argv,code,message", [
    (["eval", "relnet", "--data", "{tiny}", "--relnet-weights", "{tmp}/none.pt"], 2, "does not exist"),
    (["eval", "relnet", "--data", "{tmp}/nodata", "--relnet-weights", "{ckpt}"], 3, "no dataset"),
    (["hallucinate", "--data", "{tiny}", "--image", "nope", "--reference", "a", "--subject", "b", "--relation", "left",
      "--relnet-weights", "{ckpt}", "--figure", "{tmp}/x.png"], 2, "not in"),
    (["hallucinate", "--data", "{tiny}", "--image", "000000_0", "--reference", "a", "--subject", "b",
      "--relation", "near", "--relnet-weights", "{ckpt}", "--figure", "{tmp}/x.png"], 2, "unknown relation"),
    (["train", "relnet", "--data", "{tiny}", "--out", "{tmp}/r", "--size", "30x20"], 2, "multiples of 8"),
    (["train", "relnet", "--data", "{tiny}", "--out", "{tmp}/r", "--base-width", "0"], 2, "8 or more channels"),
])
def test_refusals_are_one_line(tiny, tiny_relnet, tmp_path, capsys, argv, code, message):
    argv = [a.format(tiny=tiny, tmp=tmp_path, ckpt=tiny_relnet) for a in argv]  # a RelNet file that loads will do
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


@pytest.mark.slow
def test_imagenet_backbone_trains_resumes_and_exports(tiny, tmp_path, capsys):
    """`--backbone efficientnet_lite0` starts from ImageNet, resumes, and exports a float16 file that loads."""
    import torch

    from assistant.models.checkpoint import load_relnet
    from assistant.models.efficientnet_lite import imagenet_state_dict

    out = tmp_path / "lite"
    common = ["train", "relnet", "--data", str(tiny), "--out", str(out), "--steps", "2", "--batch", "4",
              "--size", "32x24", "--threads", "1", "--checkpoint-every", "1", "--quiet", "--backbone",
              "efficientnet_lite0", "--optimizer", "adamw", "--pretrained-lr-scale", "0.1", "--weight-decay", "0.01"]
    assert main(common + ["--stop-at", "1"]) == 0
    model, meta = load_relnet(out / "last.pt")
    stem = imagenet_state_dict()["_conv_stem.weight"]
    moved = (model.backbone._conv_stem.weight - stem).abs().max()
    assert 0 < moved < 0.05  # one small step away from the ImageNet filters, not a random start
    assert main(common + ["--resume"]) == 0
    assert main(common + ["--resume", "--optimizer", "sgd"]) == 2  # a resume with other settings is refused
    capsys.readouterr()
    exported = tmp_path / "relnet.pt"
    assert main(["export", "relnet", "--checkpoint", str(out / "last.pt"), "--out-file", str(exported)]) == 0
    model, meta = load_relnet(exported)
    assert meta["step"] == 2 and model.config.backbone == "efficientnet_lite0"
    assert all(v.dtype == torch.float32 for v in model.state_dict().values() if v.is_floating_point())


def test_a_pickle_that_would_run_code_is_refused(tmp_path, capsys):
    """Checkpoints load with `weights_only`: a foreign pickle is an error, never executed."""
    import torch

    path = tmp_path / "evil.pt"
    torch.save({"format": "assistant-relnet-checkpoint/1", "config": {}, "model": Exploit(tmp_path / "ran")}, path)
    assert main(["export", "relnet", "--checkpoint", str(path), "--out-file", str(tmp_path / "x.pt")]) == 2
    err = capsys.readouterr().err
    assert "not a readable checkpoint" in err and not (tmp_path / "ran").exists()


class Exploit:
    """An object whose unpickling would write a file (what a malicious checkpoint does)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.touch, (self.path,))


@pytest.mark.slow
def test_eval_without_checkpoint_uses_the_shipped_relnet(tiny, checkpoint, tmp_path, monkeypatch, capsys):
    """No --relnet-weights: the package's RelNet file; without one, a message naming how to get one."""
    import assistant.models.checkpoint as checkpoints

    monkeypatch.setattr(checkpoints, "SHIPPED_RELNET", tmp_path / "absent.pt")
    assert main(["eval", "relnet", "--data", str(tiny), "--quiet"]) == 2
    assert "no RelNet ships with this installation" in capsys.readouterr().err
    shipped = tmp_path / "relnet.pt"
    assert main(["export", "relnet", "--checkpoint", str(checkpoint), "--out-file", str(shipped)]) == 0
    monkeypatch.setattr(checkpoints, "SHIPPED_RELNET", shipped)
    capsys.readouterr()
    assert main(["eval", "relnet", "--data", str(tiny), "--json", "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["results"][0]["checkpoint"] == str(shipped)
