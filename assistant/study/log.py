"""The trial log: JSON lines, one `TrialRecord` per line, durable per trial.

    with TrialLog.open(Path("runs/study/trials.jsonl")) as log:
        done = {r.key for r in log.records}
        log.append(record)          # written, flushed and fsynced before it returns

An interrupted writer (SIGKILL, power loss) can leave at most one torn line: the last one, not
ended by a newline or not valid JSON. `read_log` ignores it and reports it; `TrialLog.open`
truncates it away before appending, so earlier lines stay byte-identical and the next record
never lands on a half-written line. A bad line in the middle is a real corruption and an error.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from assistant.study.records import RecordError, TrialRecord


@dataclass(frozen=True)
class LogContents:
    records: tuple[TrialRecord, ...]
    good_bytes: int
    """Length of the intact prefix (every complete, valid line)."""
    torn: bool
    """The file ended with an incomplete or unreadable last line."""


def read_log(path: Path) -> LogContents:
    """Every complete record of the log at `path` (an absent file is an empty log)."""
    if not path.exists():
        return LogContents((), 0, False)
    data = path.read_bytes()
    records: list[TrialRecord] = []
    offset = 0
    lines = data.split(b"\n")
    for number, line in enumerate(lines, start=1):
        is_last = number == len(lines)
        if is_last:  # bytes after the final newline: empty, or a torn write
            return LogContents(tuple(records), offset, bool(line.strip()))
        try:
            record = TrialRecord.from_json(json.loads(line), where=f"{path}:{number}")
        except (json.JSONDecodeError, UnicodeDecodeError, RecordError) as error:
            if number == len(lines) - 1 and not lines[-1]:
                # complete-looking last line that does not parse: treat as torn as well
                return LogContents(tuple(records), offset, True)
            raise RecordError(f"{path}:{number}: corrupt trial record in the middle of the log ({error}); "
                              "fix or remove that line") from None
        records.append(record)
        offset += len(line) + 1
    return LogContents(tuple(records), offset, False)  # pragma: no cover (split always yields a last item)


class TrialLog:
    """An open log for appending; use `TrialLog.open(path)` (it repairs a torn tail first)."""

    def __init__(self, path: Path, contents: LogContents) -> None:
        self.path = path
        self.records = list(contents.records)
        self.repaired = contents.torn
        self._file = open(path, "ab")

    @classmethod
    def open(cls, path: Path) -> "TrialLog":
        path.parent.mkdir(parents=True, exist_ok=True)
        contents = read_log(path)
        if contents.torn:
            with open(path, "r+b") as f:
                f.truncate(contents.good_bytes)
                f.flush()
                os.fsync(f.fileno())
        return cls(path, contents)

    def append(self, record: TrialRecord) -> None:
        line = json.dumps(record.to_json(), sort_keys=False, separators=(",", ":")) + "\n"
        self._file.write(line.encode())
        self._file.flush()
        os.fsync(self._file.fileno())
        self.records.append(record)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "TrialLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
