"""An exclusive lock on an output folder, so two runs never write into one folder at once.

    with folder_lock(out, "study replay"):
        ...  # append to out/trials.jsonl

Two replays (or dataset generations) into the same folder would both resume from the same
state and write every item twice. The lock is `flock` on `out/.lock`: the kernel drops it when
the holding process ends, however it ends, so a killed run never leaves a stale lock. The file
names its holder (pid, command, start), and a second run is refused with that, exit 2.
"""

from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from assistant.errors import UsageError

LOCK_NAME = ".lock"
"""The lock file in a locked folder; readers of the folder ignore it."""


class FolderBusyError(UsageError):
    """Another process holds the folder's lock (the message names it)."""


@contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[None]:
    """Hold the exclusive lock of `folder` (created if need be) while the block runs; FolderBusyError if taken."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    handle = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusyError(f"{folder} is in use by another {_holder(path)}; wait for it to finish, "
                                  "or use another folder") from None
        holder = {"what": what, "pid": os.getpid(), "command": " ".join(["assistant", *sys.argv[1:]]),
                  "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(handle, 0)
        os.pwrite(handle, (json.dumps(holder) + "\n").encode(), 0)
        yield
    finally:
        os.close(handle)  # releases the lock


def _holder(path: Path) -> str:
    try:
        holder = json.loads(path.read_text())
        return f"{holder['what']} (pid {holder['pid']}, started {holder['started']}: {holder['command']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "run (it has not said which yet)"
