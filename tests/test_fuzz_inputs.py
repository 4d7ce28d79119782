"""Scene and study files mutated at random (seeded): every one is read or refused with a typed error, never a
traceback, and a command on one writes nothing outside its --out."""

from __future__ import annotations

import copy
import io
import json
import random
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest

from assistant.cli import main
from assistant.errors import AssistantError
from assistant.scene.scene_file import parse_scene
from assistant.study.study_file import parse_study

DEFAULT_SCENE = json.loads(Path("assistant/scene/scenes/default.json").read_text())
PAPER = json.loads(Path("studies/paper.json").read_text())
SMALL_STUDY = {**PAPER, "participants": [{**PAPER["participants"][0], "trials": PAPER["participants"][0]["trials"][:2]}]}
ODD_VALUES = [None, True, 0, -1, 1e308, -1e308, float("nan"), float("inf"), "", "x" * 500, [], {}, [1, 2, 3],
              [0.5, 0.0], {"a": 1}, 0.5, 3, -0.2, "oblique", "box", [[[]]]]
CLEAN_EXITS = {0, 2, 3, 4, 5, 8}
"""Exits a command may end with on a mutated file: success, or a documented expected failure."""


def _paths(doc, prefix=()):
    """Every (path, value) in a JSON document, containers included."""
    yield prefix, doc
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(doc, list):
        for index, value in enumerate(doc):
            yield from _paths(value, prefix + (index,))


def mutate(doc, rng: random.Random, edits: int = 3):
    """`doc` with a few random edits: a value replaced by an odd one, a key dropped, a number scaled or negated."""
    doc = copy.deepcopy(doc)
    for _ in range(edits):
        paths = [p for p, _ in _paths(doc) if p]
        path = rng.choice(paths)
        parent = doc
        for step in path[:-1]:
            parent = parent[step]
        key = path[-1]
        value = parent[key]
        action = rng.random()
        if action < 0.15 and isinstance(parent, dict):
            del parent[key]
        elif action < 0.45 and isinstance(value, (int, float)) and not isinstance(value, bool):
            parent[key] = rng.choice([-value, value * 10 ** rng.randint(1, 6), value + rng.uniform(-1, 1), 0])
        else:
            parent[key] = copy.deepcopy(rng.choice(ODD_VALUES))
    return doc


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["scene", "study"])
def test_mutated_files_are_read_or_refused_by_name(kind):
    """300 seeded mutations of the default scene (and of a two-trial study): only typed errors, each one line."""
    rng = random.Random(20260 if kind == "scene" else 20261)
    base, parse = (DEFAULT_SCENE, parse_scene) if kind == "scene" else (SMALL_STUDY, parse_study)
    refused = 0
    for case in range(300):
        doc = mutate(base, rng)
        try:
            parse(doc, where=f"case {case}")
        except AssistantError as error:
            refused += 1
            message = str(error)
            assert message and "\n" not in message and len(message) < 1000, (case, message)
        except Exception as error:  # noqa: BLE001 - the point: nothing else may escape
            pytest.fail(f"case {case}: {type(error).__name__}: {error}\n{json.dumps(doc, default=str)[:2000]}")
    assert 50 < refused < 300, "the mutations reach both sides"


@pytest.mark.slow
def test_commands_on_mutated_scenes_exit_cleanly_and_write_only_into_out(tmp_path, monkeypatch):
    """`scene show` and `scene relations` on 12 mutated scenes: a documented exit, no traceback, and every file
    written lies in --out's folder."""
    monkeypatch.chdir(tmp_path)
    rng = random.Random(7)
    for case in range(12):
        work = tmp_path / f"case{case}"
        work.mkdir()
        scene = work / "scene.json"
        scene.write_text(json.dumps(mutate(DEFAULT_SCENE, rng), allow_nan=True))
        out = work / "out"
        before = set(tmp_path.rglob("*"))
        for argv in (["scene", "show", "--scene", str(scene), "--figure", str(out / "s.png"),
                      "--save-scene", str(out / "settled.json")],
                     ["scene", "relations", "--scene", str(scene), "--json"]):
            err = io.StringIO()
            with redirect_stderr(err), redirect_stdout(io.StringIO()):
                code = main(argv)
            assert code in CLEAN_EXITS, (case, argv[1], code, err.getvalue())
            assert "Traceback" not in err.getvalue()
        written = set(tmp_path.rglob("*")) - before
        assert all(out in p.parents or p == out for p in written), (case, sorted(map(str, written)))
