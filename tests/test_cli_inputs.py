"""Plain bad command-line input: one message and exit 2 before any work, and JSON output that always parses."""

from __future__ import annotations

import json

import pytest

from assistant.cli import main
from assistant.cli.output import print_json


@pytest.mark.parametrize("argv, option", [
    (["dataset", "generate", "--scenes", "1", "--seed", "-1", "--out", "OUT"], "--seed"),
    (["run", "--text", "put the mug left of the bowl", "--seed", "-1"], "--seed"),
    (["run", "--text", "put the mug left of the bowl", "--scene-seed", "-3"], "--scene-seed"),
    (["eval", "placement", "--first-scene", "-1"], "--first-scene"),
    (["scene", "show", "--scene-seed", "-1", "--figure", "OUT/x.png"], "--scene-seed"),
    (["study", "make", "--seed", "-2", "--out-file", "OUT/study.json"], "--seed"),
])
def test_a_negative_seed_is_refused_by_every_command(argv, option, tmp_path, capsys):
    """NumPy refuses negative seeds deep inside the work; every command refuses them first, naming the option."""
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{option} is -" in err and "zero or positive" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_json_output_never_holds_nan(capsys):
    """A median over no trials is NaN, which is not JSON: --json prints null instead, nested values too."""
    print_json({"median": float("nan"), "rows": [{"best": float("inf")}, (1.5, float("-inf"))], "n": 0})
    assert json.loads(capsys.readouterr().out) == {"median": None, "rows": [{"best": None}, [1.5, None]], "n": 0}


@pytest.mark.slow
def test_bench_plan_with_no_trials_prints_valid_json(capsys):
    """`bench plan --repeats 0 --scenes 0 --json` parses as JSON (its medians are null)."""
    assert main(["bench", "plan", "--repeats", "0", "--scenes", "0", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["trials"] == 0 and report["plan_ms_median"] is None


@pytest.mark.parametrize("argv, option", [
    (["eval", "sampling", "--sharpness", "nan", "--scenes", "1"], "--sharpness is nan"),
    (["eval", "sampling", "--near-scale", "inf", "--scenes", "1"], "--near-scale is inf"),
    (["dataset", "generate", "--scenes", "1", "--size-jitter", "nan", "--out", "OUT"], "--size-jitter is nan"),
    (["study", "make", "--gripper-width", "inf", "--out-file", "OUT/s.json"], "--gripper-width is inf"),
])
def test_a_number_option_must_be_finite(argv, option, tmp_path, capsys):
    """argparse reads "nan" and "inf" as floats; every command refuses them before any work, naming the option."""
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert option in err and "finite" in err and "Traceback" not in err


@pytest.mark.parametrize("size", [["--width", "0"], ["--width", "-5"], ["--height", "100000"]])
def test_a_dataset_image_size_out_of_range_is_refused(size, tmp_path, capsys):
    """Width 0 was an OpenCV traceback and -5 killed the process (bad_alloc): now one message naming both sizes."""
    assert main(["dataset", "generate", "--scenes", "1", "--workers", "1", "--out", str(tmp_path / "d"), *size]) == 2
    assert "each must lie in 32..2048 pixels" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["cache", "teacher", "--data", "DATA", "--out", "OUT", "--limit", "0"],
    ["train", "spatial", "--data", "DATA", "--cache", "DATA", "--out", "OUT", "--limit", "0"],
    ["train", "relnet", "--data", "DATA", "--out", "OUT", "--limit", "-1"],
    ["eval", "spatial", "--data", "DATA", "--limit", "0"],
])
def test_a_limit_below_one_is_refused_alike_by_every_command(argv, tmp_path, capsys):
    """`--limit N` keeps the first N items everywhere; 0 or less is refused (not read as "all" or "none")."""
    argv = [a.replace("DATA", str(tmp_path)).replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--limit is " in err and "1 or more" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_eval_spatial_refuses_two_weights_files_under_one_label(tmp_path, capsys):
    """Two checkpoints of one run folder would both be labelled by the folder and pooled into one row."""
    assert main(["eval", "spatial", "--data", str(tmp_path), "--spatial-weights", "runs/a/last.pt",
                 "--spatial-weights", "runs/a/step_000500.pt"]) == 2
    err = capsys.readouterr().err
    assert "the label a names more than one file" in err and "Traceback" not in err
