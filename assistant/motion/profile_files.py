"""Which robot profiles exist: one `<name>.toml` per robot in `robots/` (read by `assistant.motion.profiles`).

Apart from the profile reader so that a command line can list the robots without NumPy.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

ROBOTS_DIR = Path(__file__).resolve().parents[2] / "robots"
"""The folder of robot profiles (one `<name>.toml` each)."""

DEFAULT_ROBOT = "panda"


def profile_paths(robots_dir: Path = ROBOTS_DIR) -> dict[str, Path]:
    """Robot name -> profile file, for every `*.toml` in the robots folder."""
    return {path.stem: path for path in sorted(robots_dir.glob("*.toml"))}


PROFILES: Mapping[str, Path] = MappingProxyType(profile_paths())
"""Every known robot, by name (built once from the files in `robots/`)."""
