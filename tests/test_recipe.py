"""`assistant reproduce weights`: the shipped weights' chain of commands, run, resumed and refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from assistant.cli import main
from assistant.models.spatial_weights import load_spatial_relnet
from assistant.training.recipe import (QUICK_SCALE, BestKept, RecipeScale, RecipeStageFailed, Stage,
                                       best_kept_checkpoint, run_recipe, shipped_weights_recipe)


def _run_with_checkpoints(run: Path, kept: list[int], errors: dict[int, float]) -> None:
    run.mkdir(parents=True)
    for step in kept:
        (run / f"step_{step:06d}.pt").write_bytes(b"")
    (run / "metrics.jsonl").write_text("".join(json.dumps({"step": s, "val_dense_mse": e}) + "\n"
                                               for s, e in errors.items()))


def test_best_kept_checkpoint_is_the_lowest_validation_error_among_the_files_still_there(tmp_path):
    # step 250 scored best but was rotated away; of the kept ones 500 beats 750
    _run_with_checkpoints(tmp_path / "run", kept=[500, 750], errors={250: 0.001, 500: 0.010, 750: 0.012})
    assert best_kept_checkpoint(tmp_path / "run") == tmp_path / "run" / "step_000500.pt"


def test_best_kept_checkpoint_refuses_a_run_without_validation(tmp_path):
    _run_with_checkpoints(tmp_path / "run", kept=[2], errors={})
    with pytest.raises(Exception, match="no kept checkpoint with a validation error"):
        best_kept_checkpoint(tmp_path / "run")


def test_a_stage_resolves_its_placeholder_and_resumes_a_training_under_way(tmp_path):
    _run_with_checkpoints(tmp_path / "prev", kept=[4, 6], errors={4: 0.2, 6: 0.1})
    stage = Stage("s", "", ("train", "spatial", "--init", BestKept(tmp_path / "prev"), "--threads", "2"),
                  run=tmp_path / "out")
    assert stage.argv() == ["train", "spatial", "--init", str(tmp_path / "prev/step_000006.pt"), "--threads", "2"]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "last.pt").write_bytes(b"")
    assert stage.argv()[-1] == "--resume"
    assert "--threads" not in stage.settings() and "2" not in stage.settings()
    assert "<best kept checkpoint of" in stage.shell()


def test_the_recipe_is_the_model_cards_chain():
    stages = {s.name: s for s in shipped_weights_recipe(Path("w"), RecipeScale())}
    assert list(stages)[:4] == ["data_train", "data_val", "data_train_shapes", "data_test"]
    assert "--random-shapes 0.5" in stages["data_train_shapes"].shell()
    full = stages["relnet_full"].shell()
    assert "--steps 6000" in full and "--lr 0.01" in full and "--variant full" in full
    graded = stages["relnet_graded"].shell()
    assert "--graded" in graded and "--init w/relnet_full/last.pt" in graded and "--steps 1500" in graded
    assert "--channel-shuffle 0.5" in stages["relnet_shapes_graded"].shell()
    assert "--limit 600" in stages["cache_graded_train"].shell()
    assert "--limit 800" in stages["cache_shapes_train"].shell()
    assert "--steps 6000" in stages["spatial_graded"].shell()
    shapes = stages["spatial_shapes"]
    assert "--steps 3000" in shapes.shell() and BestKept(Path("w/spatial_graded")) in shapes.args
    assert BestKept(Path("w/spatial_shapes")) in stages["export"].args
    imagenet, control = stages["relnet_imagenet"].shell(), stages["relnet_no_imagenet"].shell()
    assert "--backbone resnet18_lite0" in imagenet and "--backbone resnet18 " in control
    assert imagenet.replace("resnet18_lite0", "X").replace("relnet_imagenet", "R") == \
        control.replace("resnet18 ", "X ").replace("relnet_no_imagenet", "R")  # one schedule, one difference
    more = stages["relnet_imagenet_more"].shell()
    assert "--init w/relnet_imagenet/last.pt" in more and "--steps 2500" in more and "--lr 0.005" in more
    assert "--backbone resnet18_lite0" in more and "--data w/data/train_shapes" in more
    third, fourth = stages["relnet_imagenet_192"].shell(), stages["relnet_imagenet_256"].shell()
    assert "--init w/relnet_imagenet_more/last.pt" in third and "--size 192x144" in third and "--lr 0.003" in third
    assert "--init w/relnet_imagenet_192/last.pt" in fourth and "--size 256x192" in fourth and "--steps 1000" in fourth
    assert "--checkpoint w/relnet_imagenet_256/last.pt" in stages["export_relnet"].shell()
    assert all(f"w/{run}/last.pt" in stages["eval_relnet"].shell() for run in ("relnet_imagenet_more",
                                                                              "relnet_imagenet_192",
                                                                              "relnet_imagenet_256"))


def test_a_failing_stage_stops_the_recipe_without_a_marker(tmp_path):
    stages = [Stage("a", "", ("x",)), Stage("b", "", ("y",)), Stage("c", "", ("z",))]
    ran: list[list[str]] = []

    def invoke(argv: list[str]) -> int:
        ran.append(argv)
        return 7 if argv == ["y"] else 0

    with pytest.raises(RecipeStageFailed, match="stage b failed") as failure:
        run_recipe(stages, tmp_path, invoke, log=lambda line: None)
    assert failure.value.exit_code == 7
    assert ran == [["x"], ["y"]]
    assert sorted(p.name for p in (tmp_path / ".recipe").iterdir()) == ["a.json"]
    # after the fix, a rerun starts at b
    ran.clear()
    reports = run_recipe(stages, tmp_path, lambda argv: ran.append(argv) or 0, log=lambda line: None)
    assert ran == [["y"], ["z"]] and [r.status for r in reports] == ["skipped", "ran", "ran"]


@pytest.mark.slow
def test_quick_recipe_runs_every_stage_then_skips_resumes_and_refuses(tmp_path, capsys):
    work = tmp_path / "toy"
    assert main(["reproduce", "weights", "--quick", "--work", str(work), "--threads", "1"]) == 0
    names = [s.name for s in shipped_weights_recipe(work, QUICK_SCALE)]
    assert sorted(p.stem for p in (work / ".recipe").glob("*.json")) == sorted(names)
    model, meta = load_spatial_relnet(work / "spatial_relnet.pt")
    maps = model(torch.zeros(1, 4, 96, 128))
    assert maps.shape == (1, 6, 96, 128) and torch.all((maps >= 0) & (maps <= 1))
    table = (work / "spatial_eval.md").read_text()
    assert "| reproduced |" in table and "| shipped |" in table
    capsys.readouterr()

    # an interrupted training (its marker missing, its checkpoints there) resumes; the rest is skipped
    (work / ".recipe" / "spatial_shapes.json").unlink()
    assert main(["reproduce", "weights", "--quick", "--work", str(work), "--json"]) == 0
    statuses = {s["name"]: s["status"] for s in json.loads(capsys.readouterr().out)["stages"]}
    assert statuses.pop("spatial_shapes") == "resumed"
    assert set(statuses.values()) == {"skipped"}

    # the full recipe in the same folder is refused, and nothing is touched
    before = (work / ".recipe" / "data_train.json").read_text()
    assert main(["reproduce", "weights", "--work", str(work)]) == 2
    assert "data_train was done with other settings" in capsys.readouterr().err
    assert (work / ".recipe" / "data_train.json").read_text() == before


def test_a_real_stage_failure_names_the_stage_and_keeps_its_exit_code(tmp_path, capsys):
    work = tmp_path / "w"
    (work / "data" / "train").mkdir(parents=True)
    (work / "data" / "train" / "manifest.json").write_text(json.dumps({"format": "someone-else/9"}))
    code = main(["reproduce", "weights", "--quick", "--work", str(work), "--until", "data_train"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "stage data_train failed" in err and "rerun the same" in err
    assert not (work / ".recipe" / "data_train.json").exists()


def test_until_names_a_stage(tmp_path, capsys):
    assert main(["reproduce", "weights", "--quick", "--work", str(tmp_path), "--until", "nope"]) == 2
    assert "the stages are data_train" in capsys.readouterr().err


def test_dry_run_prints_every_command_and_runs_nothing(tmp_path, capsys):
    assert main(["reproduce", "weights", "--dry-run", "--work", str(tmp_path / "w")]) == 0
    out = capsys.readouterr().out
    assert out.count("\nassistant ") + out.startswith("assistant ") == 22
    assert "assistant export spatial --checkpoint '<best kept checkpoint of" in out
    assert not (tmp_path / "w").exists()


def test_a_marker_written_under_old_flag_names_counts_as_the_same_settings():
    """A work folder begun before the flag renames resumes: its markers' old spellings are read as the new."""
    from assistant.training.recipe import current_spelling

    old = ["cache", "teacher", "--data", "d", "--checkpoint", "r.pt", "--max-images", "600", "--out", "c"]
    assert current_spelling(old) == ["cache", "teacher", "--data", "d", "--relnet-weights", "r.pt", "--limit", "600",
                                     "--out", "c"]
    assert current_spelling(["export", "spatial", "--checkpoint", "b.pt", "--out", "w.pt"]) == \
        ["export", "spatial", "--checkpoint", "b.pt", "--out-file", "w.pt"]  # export's --checkpoint is still its input
