"""`assistant parse | listen | bench asr` as a user runs them: JSON lines, exit codes, no tracebacks."""

from __future__ import annotations

import json

import pytest

from assistant.cli import build_parser, main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, [json.loads(line) for line in out.splitlines() if line.startswith("{")], out, err


def test_parse_json(capsys):
    code, rows, _, _ = run(capsys, "parse", "could you put the duck in the bowl please", "--json")
    assert code == 0
    assert rows == [{"text": "could you put the duck in the bowl please", "subject": "duck",
                     "reference": "bowl", "relation": "inside", "ok": True, "error": None}]


def test_parse_nonsense_is_a_clean_rejection(capsys):
    code, _, out, err = run(capsys, "parse", "make me a sandwich")
    assert code == 5 and err.startswith("assistant: error: no spatial relation")


def test_parse_file_prints_every_line(tmp_path, capsys):
    lines = tmp_path / "lines.txt"
    lines.write_text("put the mug left of the box\nhello\nset the cube onto the tray\n")
    code, rows, _, _ = run(capsys, "parse", "--file", str(lines), "--json")
    assert code == 5
    assert [r["ok"] for r in rows] == [True, False, True]
    assert rows[2]["relation"] == "on_top" and rows[1]["error"]


def test_listen_bad_wav(tmp_path, capsys):
    bad = tmp_path / "bad.wav"
    bad.write_text("not audio")
    code, _, _, err = run(capsys, "listen", "--wav", str(bad))
    assert code == 2 and "cannot read" in err


def test_listen_mic_without_portaudio_or_device(capsys):
    """This machine has no sound card: the message names what to install or which devices exist."""
    code, _, _, err = run(capsys, "listen", "--mic")
    assert code in (5, 6), err
    assert "libportaudio2" in err or "input device" in err or "no speech" in err


def test_vosk_without_model_names_the_option(capsys, monkeypatch):
    monkeypatch.delenv("VOSK_MODEL_PATH", raising=False)
    code, _, _, err = run(capsys, "listen", "--wav", "recordings/pos_001.wav", "--engine", "vosk")
    assert code == 6 and "--vosk-model" in err and "VOSK_MODEL_PATH" in err


def test_bench_group_accepts_more_subcommands():
    """`bench` is a group: other modules add members next to `bench asr` (here `bench plan`)."""
    parser = build_parser()
    args = parser.parse_args(["bench", "asr", "--json"])
    assert args.bench_command == "asr" and args.json
    assert parser.parse_args(["bench", "plan"]).bench_command == "plan"


@pytest.mark.slow
def test_listen_recording_json(capsys):
    code, rows, _, err = run(capsys, "listen", "--wav", "recordings/pos_001.wav", "recordings/neg_176.wav", "--json")
    assert "engine: whisper" in err  # the default engine
    assert [r["ok"] for r in rows] == [True, False] and code == 5
    assert rows[0]["engine"] == "whisper" and 0 <= rows[0]["confidence"] <= 1
    assert rows[0]["transcript"] == "put the plate inside the brick"
