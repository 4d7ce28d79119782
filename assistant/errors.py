"""Typed, user-facing errors. Each says what went wrong and what to do; the CLI maps them to exit codes."""

from __future__ import annotations


class AssistantError(Exception):
    """Base of every expected failure. `exit_code` lets scripts tell failures apart."""

    exit_code = 1


class UsageError(AssistantError):
    """The command line or an input file asks for something that cannot be done."""

    exit_code = 2


class UnknownObjectError(UsageError):
    """An object name that is not in the catalog (the message lists the known names)."""

    def __init__(self, name: str, known: list[str], where: str = "") -> None:
        self.name = name
        self.known = list(known)
        prefix = f"{where}: " if where else ""
        super().__init__(
            f"{prefix}unknown object {name!r}; known objects are: {', '.join(sorted(known))}"
        )


class SceneFileError(UsageError):
    """A scene file that cannot be read or has a malformed field (the message names the field)."""


class DatasetError(AssistantError):
    """A dataset folder that is missing, incomplete, or of another format version."""

    exit_code = 3


class SimulationError(AssistantError):
    """The physics simulation could not build or settle a scene."""

    exit_code = 4


class OutputError(UsageError):
    """An output path that cannot be written: a file where a folder is wanted, /proc, a read-only folder."""


class DisplayUnavailableError(AssistantError):
    """A window was asked for (`--gui`) but no display answers (exit 6, as for a missing device)."""

    exit_code = 6
