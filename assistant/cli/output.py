"""Printing results: one JSON object per line for machines, short text for people.

Under `--json` an error is a JSON object too: `{"ok": false, "message": ..., "exit_code": N}` on
stdout (`error_json`), beside the usual one-line message on stderr.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any


def print_json(obj: Any) -> None:
    """Print one JSON document on one line (pipeable, one result per line).

    NaN and infinities (a mean over no trials) are not JSON: they are printed as null, so every
    reader can parse the line.
    """
    sys.stdout.write(json.dumps(json_safe(obj), sort_keys=False, allow_nan=False) + "\n")
    sys.stdout.flush()


def json_safe(obj: Any) -> Any:
    """`obj` with every non-finite float (NaN, inf) replaced by None, recursively through dicts, lists and tuples."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {key: json_safe(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(value) for value in obj]
    return obj


def error_json(message: str, exit_code: int) -> dict:
    """The JSON object an error is under `--json`."""
    return {"ok": False, "message": message, "exit_code": exit_code}


def reported(error: BaseException) -> BaseException:
    """Mark `error` as already printed as JSON by its command (with its record), so it is not printed twice."""
    error.reported_as_json = True  # type: ignore[attr-defined]
    return error
