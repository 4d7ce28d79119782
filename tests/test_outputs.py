"""Output paths are checked before any work starts: one clear message and exit 2, never a traceback or lost work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistant.cli import main
from assistant.errors import OutputError
from assistant.outputs import check_output_file, check_output_folder, write_image
from assistant.study.log import TrialLog
from assistant.study.records import TrialRecord


def _bad_folders(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """Folders that cannot be written, each with the words its message must hold."""
    a_file = tmp_path / "a_file"
    a_file.write_text("keep me\n")
    return {"an existing file": (a_file, "is a file, not a folder"),
            "below a file": (a_file / "sub", "is a file, so nothing can be written below it"),
            "in /proc": (Path("/proc/x"), "cannot write in /proc")}


def _one_error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("assistant: error:")]
    assert len(errors) == 1, err
    return errors[0]


@pytest.mark.parametrize("case", ["an existing file", "below a file", "in /proc"])
def test_run_refuses_an_unwritable_out_before_the_arm_moves(case, tmp_path, capsys):
    """`run --out` into a file, below a file or into /proc: exit 2 naming --out, nothing run, the file kept."""
    out, words = _bad_folders(tmp_path)[case]
    code = main(["run", "--text", "put the mug left of the bowl", "--heatmaps", "oracle", "--out", str(out), "--json"])
    error = _one_error(capsys)
    assert code == 2 and f"--out {out}" in error and words in error
    assert (tmp_path / "a_file").read_text() == "keep me\n"


@pytest.mark.parametrize("case", ["an existing file", "in /proc"])
def test_study_replay_and_dataset_generate_refuse_an_unwritable_out(case, tmp_path, capsys):
    """`study replay --out` and `dataset generate --out` give the same message, before any trial or scene."""
    out, words = _bad_folders(tmp_path)[case]
    assert main(["study", "replay", "studies/paper.json", "--out", str(out), "--heatmaps", "oracle"]) == 2
    assert words in _one_error(capsys)
    assert main(["dataset", "generate", "--scenes", "1", "--views", "1", "--out", str(out), "--workers", "1"]) == 2
    assert words in _one_error(capsys)


def test_scene_show_checks_both_outputs_first(tmp_path, capsys):
    """`scene show` refuses an unwritable --save-scene before rendering, so no PNG is left half of the job."""
    png = tmp_path / "scene.png"
    assert main(["scene", "show", "--scene-seed", "1", "--figure", str(png), "--save-scene", "/proc/x.json"]) == 2
    assert "--save-scene /proc/x.json" in _one_error(capsys)
    assert not png.exists()
    assert main(["scene", "show", "--scene-seed", "1", "--figure", str(tmp_path)]) == 2
    assert "must end in .png" in _one_error(capsys)


def test_study_report_refuses_an_unwritable_figure(tmp_path, capsys):
    """`study report --figure` into /proc or a folder is refused by name before the report is made."""
    record = TrialRecord(participant="P01", trial=0, text="place the duck left of the box", relation="left",
                         subject="duck", reference="box", scene={}, speech_mode="text", robot="panda",
                         heatmaps="oracle", heatmap_model=None, success=True, likert=9, rater="simulated",
                         failure_stage=None, seconds=1.0)
    with TrialLog.open(tmp_path / "trials.jsonl") as log:
        log.append(record)
    assert main(["study", "report", str(tmp_path), "--figure", "/proc/figure.png"]) == 2
    assert "--figure /proc/figure.png: cannot write in /proc" in _one_error(capsys)
    assert main(["study", "report", str(tmp_path), "--figure", str(tmp_path)]) == 2
    assert "must end in .png or .pdf or .svg" in _one_error(capsys)


def test_the_checks_leave_nothing_behind(tmp_path):
    """A writable new folder is accepted without being made; an existing file may be overwritten; no probe stays."""
    assert check_output_folder(tmp_path / "new" / "deeper", "--out") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()
    existing = tmp_path / "figure.png"
    existing.write_bytes(b"old")
    check_output_file(existing, "--figure", (".png",))
    assert existing.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"]


def test_a_failed_image_write_is_an_error(tmp_path):
    """cv2.imwrite only returns False; write_image turns that into an OutputError naming the file."""
    with pytest.raises(OutputError, match="could not write the image .*missing/x.png"):
        write_image(tmp_path / "missing" / "x.png", np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(OutputError, match="could not write the image"):
        write_image(tmp_path / "x.unknown", np.zeros((4, 4, 3), np.uint8))
