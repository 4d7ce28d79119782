"""The session log: one JSON line per event, flushed and fsynced as it is written.

    log = SessionLog.create(out / "session.jsonl", header)
    log.begin(3, "put the can on the plate")     # before the step does anything
    log.end(3, record)                           # the step's record, once it is over
    log.close("end of input")

A step is `begin` then `end`; a session killed in between (power cut, SIGKILL) leaves a `begin`
without its `end`, and `read_log` names that step as cut. SIGTERM and Ctrl-C are caught by the
session, which writes a `cut` line saying so before it exits. Every line is one `json.dumps`
written with one `write` call, then fsynced, so a killed session loses at most the line being
written, which `read_log` skips with a note.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from assistant.errors import OutputError, UsageError

LOG_FORMAT = "assistant-session/1"
LOG_NAME = "session.jsonl"


class SessionLog:
    """An open session log (append-only)."""

    def __init__(self, path: Path, handle) -> None:
        self.path = path
        self._handle = handle

    @classmethod
    def create(cls, path: Path, header: dict) -> "SessionLog":
        """A new log at `path` (an existing one is kept: the new session's lines follow it)."""
        try:
            handle = open(path, "a", encoding="utf-8")
        except OSError as error:
            raise OutputError(f"cannot write the session log {path} ({error.strerror}); choose another --out") from None
        log = cls(Path(path), handle)
        log.write({"event": "start", "format": LOG_FORMAT, **header})
        return log

    def write(self, record: dict) -> None:
        line = json.dumps(record, separators=(",", ":"), default=_plain) + "\n"
        self._handle.write(line)
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def begin(self, step: int, utterance: str) -> None:
        self.write({"event": "begin", "step": step, "utterance": utterance})

    def end(self, step: int, record: dict) -> None:
        self.write({"event": "end", "step": step, **record})

    def cut(self, step: int | None, reason: str) -> None:
        """The session is stopped from outside (a signal) while `step` runs (None: between steps)."""
        self.write({"event": "cut", "step": step, "reason": reason})

    def close(self, reason: str) -> None:
        if self._handle.closed:
            return
        self.write({"event": "stop", "reason": reason})
        self._handle.close()


def _plain(value):
    """numpy scalars and arrays in records become plain JSON numbers and lists."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON: {type(value).__name__}")


@dataclass(frozen=True)
class LogReport:
    """What a session log says: its finished steps, and the step that was cut (if one was)."""

    steps: list[dict]
    cut: dict | None = None
    """The `begin` line of a step that never ended (its `step`, `utterance`), with the `reason` when known."""
    notes: list[str] = field(default_factory=list)
    finished: bool = False
    """The last session in the log stopped normally (a `stop` line)."""

    def describe_cut(self) -> str | None:
        if self.cut is None:
            return None
        reason = self.cut.get("reason") or "the session stopped before it ended (killed?)"
        return (f"step {self.cut['step']} ({self.cut.get('utterance', '')!r}) was cut: {reason}; "
                "the objects may stand anywhere between where the step before left them and its goal")


def read_log(path: Path) -> LogReport:
    """Read a session log, tolerating a torn last line; the last session in the file is reported."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise UsageError(f"cannot read the session log {path} ({error.strerror})") from None
    steps: list[dict] = []
    open_step: dict | None = None
    cut: dict | None = None
    notes: list[str] = []
    finished = False
    for number, line in enumerate(lines, start=1):
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            notes.append(f"line {number} is torn (the session was killed while writing it); skipped")
            continue
        kind = event.get("event")
        if kind == "start":
            steps, open_step, cut, finished = [], None, None, False
        elif kind == "begin":
            open_step = event
        elif kind == "end":
            steps.append(event)
            open_step = None
        elif kind == "cut":
            if event.get("step") is not None and open_step is not None:
                cut = {**open_step, "reason": event.get("reason")}
                open_step = None
        elif kind == "stop":
            finished = True
    if open_step is not None:
        cut = {**open_step, "reason": None}
    return LogReport(steps, cut, notes, finished)
