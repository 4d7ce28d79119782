"""Plain bad command-line input: one message and exit 2 before any work, and JSON output that always parses."""

from __future__ import annotations

import json

import pytest

from assistant.cli import main
from assistant.cli.output import print_json


@pytest.mark.parametrize("argv, option", [
    (["dataset", "generate", "--scenes", "1", "--seed", "-1", "--out", "OUT"], "--seed"),
    (["run", "--text", "put the mug left of the bowl", "--sample-seed", "-1"], "--sample-seed"),
    (["run", "--text", "put the mug left of the bowl", "--seed", "-3"], "--seed"),
    (["eval", "placement", "--first-seed", "-1"], "--first-seed"),
    (["scene", "show", "--seed", "-1", "--out", "OUT/x.png"], "--seed"),
    (["study", "make", "--seed", "-2", "--out", "OUT/study.json"], "--seed"),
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
    """`bench plan --trials 0 --tasks 0 --json` parses as JSON (its medians are null)."""
    assert main(["bench", "plan", "--trials", "0", "--tasks", "0", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["trials"] == 0 and report["plan_ms_median"] is None
