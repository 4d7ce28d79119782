"""`assistant scene ...` as a user runs it: real output on good input, one clear line on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from assistant.scene.catalog import CATALOG


def test_objects_json_lists_the_catalog_with_properties(cli):
    """`scene objects --json` prints one JSON object per catalog entry, and nothing else on stdout."""
    result = cli("scene", "objects", "--json")
    assert result.returncode == 0
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert [r["name"] for r in rows] == list(CATALOG)
    assert {"container", "support", "graspable", "size", "held_out"} <= set(rows[0])
    assert result.stderr == "", "no warnings"


@pytest.mark.slow
def test_show_and_relations_on_a_hand_written_scene(tmp_path: Path, cli):
    """A hand-written scene renders to a PNG with boxes, and its relations come back as JSON with scores."""
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"objects": [
        {"name": "book", "position": [0.5, 0.0]},
        {"name": "duck", "position": [0.5, 0.0]},
        {"name": "bowl", "position": [0.5, 0.2]},
    ]}))
    png = tmp_path / "scene.png"
    shown = cli("scene", "show", "--scene", str(scene), "--figure", str(png))
    assert shown.returncode == 0, shown.stderr
    image = cv2.imread(str(png))
    assert image is not None and image.shape == (480, 640, 3)
    listed = cli("scene", "relations", "--scene", str(scene), "--json")
    assert listed.returncode == 0, listed.stderr
    verdicts = {(v["subject"], v["reference"]): v for v in map(json.loads, listed.stdout.splitlines())}
    assert verdicts[("duck", "book")]["relations"] == ["on_top"]
    # the bowl is at +y, which is the viewer's left when looking along +x
    assert verdicts[("bowl", "book")]["relations"] == ["left"]
    assert verdicts[("book", "bowl")]["relations"] == ["right"]
    assert 0.5 < verdicts[("duck", "book")]["scores"]["on_top"] <= 1.0


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ('{"objects": [{"name": "spoon", "position": [0.5, 0.0]}]}', "unknown object 'spoon'; known objects are: apple"),
        ('{"objects": [{"name": "mug", "position": [0.5]}]}', "objects[0].position must be [x, y]"),
        ('{"objects": [{"name": "mug", "position": [0.5, 0.0]},', "not valid JSON (line 1"),
        ('{"objects": []}', "field 'objects' must be a non-empty list"),
        ('{"objects": [{"name": "mug", "position": [0.5, 0.0]}], "viewpoint": "side"}', "named viewpoints: oblique"),
    ],
)
def test_bad_scene_files_get_one_clear_line_and_exit_2(tmp_path: Path, content: str, expected: str, cli):
    """Malformed scene files: exit code 2, the problem and the field named, no traceback."""
    scene = tmp_path / "bad.json"
    scene.write_text(content)
    result = cli("scene", "relations", "--scene", str(scene))
    assert result.returncode == 2
    assert expected in result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1


def test_missing_scene_file_and_bad_output_name(tmp_path: Path, cli):
    """A missing scene file and a non-PNG output are refused with the reason."""
    missing = cli("scene", "show", "--scene", str(tmp_path / "nope.json"), "--figure", str(tmp_path / "a.png"))
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    not_png = cli("scene", "show", "--scene-seed", "1", "--figure", str(tmp_path / "a.jpg"))
    assert not_png.returncode == 2 and "must end in .png" in not_png.stderr


def test_save_scene_writes_the_settled_scene(tmp_path: Path, capsys):
    """A cube dropped from z 2.0 is saved where it came to rest (bottom on the table), not at 2.0; the saved file
    loads again and shows the same scene."""
    from assistant.cli import main
    from assistant.scene.scene_file import load_scene
    from assistant.scene.world import TABLE_HEIGHT

    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"objects": [{"name": "cube", "position": [0.5, 0.1], "z": 1.6},
                                             {"name": "book", "position": [0.45, -0.15]}]}))
    saved = tmp_path / "settled.json"
    assert main(["scene", "show", "--scene", str(scene), "--figure", str(tmp_path / "s.png"),
                 "--save-scene", str(saved)]) == 0
    capsys.readouterr()
    cube, book = load_scene(saved).objects
    assert cube.z is not None and abs(cube.z - TABLE_HEIGHT) < 0.01
    assert abs(cube.position[0] - 0.5) < 0.05 and abs(cube.position[1] - 0.1) < 0.05
    assert book.z is None and abs(book.position[0] - 0.45) < 0.01
