"""Output paths, checked before any work starts, and image writes that fail loudly.

A command that writes results (`run --out`, `study replay --out`, `dataset generate --out`,
`scene show --out/--save-scene`, `study report --figure`) checks its paths first, so a path
that cannot be written costs one message and exit 2, not a finished run's results:

    check_output_folder(args.out, "--out")      # before the arm moves
    write_image(out / "after.png", rgb)         # cv2.imwrite's False becomes an OutputError

The check writes nothing that stays: a folder that does not exist yet is not created (a command
refused for another reason leaves no trace); its nearest existing parent must take a file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from assistant.errors import OutputError


def check_output_folder(path: Path, option: str) -> Path:
    """`path` as a folder this process can create or write into, or an OutputError naming `option`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{option} {path} is a file, not a folder; give a new folder (or an existing one to add to)")
    _check_writable_below(path if path.is_dir() else path.parent, option, path)
    return path


def check_output_file(path: Path, option: str, suffixes: tuple[str, ...] = ()) -> Path:
    """`path` as a file this process can create or overwrite, or an OutputError naming `option`."""
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputError(f"{option} {path} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise OutputError(f"{option} {path} is a folder; give a file name such as {path / ('out' + (suffixes or ('',))[0])}")
    _check_writable_below(path.parent, option, path)
    if path.exists():
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        except OSError as error:
            raise OutputError(f"{option} {path} cannot be overwritten ({error.strerror}); choose another path") from None
    return path


def make_folder(path: Path, option: str = "output") -> Path:
    """Create folder `path` (and its parents); an OSError becomes an OutputError naming `option`."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{option} {path}: cannot create the folder ({error.strerror}); choose another path") from None
    return path


def make_parent_folder(path: Path, option: str = "output") -> Path:
    """Create the folder `path` is to be written into; see `make_folder`."""
    make_folder(Path(path).parent, option)
    return Path(path)


def write_text(path: Path, text: str, option: str = "output") -> None:
    """Write a text file; an OSError becomes an OutputError naming `option` and the file."""
    try:
        Path(path).write_text(text)
    except OSError as error:
        raise OutputError(f"{option}: could not write {path} ({error.strerror}); choose a folder you can write to "
                          "with room on its disk") from None


def write_image(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB image (format by its suffix); an OutputError when OpenCV cannot (it returns False, or raises
    for a suffix it has no writer for)."""
    import cv2

    try:
        written = cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    except cv2.error:  # no writer for the suffix
        written = False
    if not written:
        raise OutputError(f"could not write the image {path}; check that its folder exists and is writable, "
                          "that the disk has room, and that the name ends in .png")


def _check_writable_below(folder: Path, option: str, path: Path) -> None:
    """The nearest existing folder at or above `folder` must take a new file (probed, then removed)."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{option} {path}: {existing} is a file, so nothing can be written below it; "
                          "choose another path")
    try:
        handle, probe = tempfile.mkstemp(prefix=".assistant-write-probe-", dir=existing)
    except OSError as error:
        raise OutputError(f"{option} {path}: cannot write in {existing} ({error.strerror}); "
                          "choose a folder you can write to") from None
    os.close(handle)
    os.unlink(probe)


NPZ_DATE = (1980, 1, 1, 0, 0, 0)
"""The date every member of a `write_npz_atomic` file carries (zip's earliest), so its bytes are its content."""


def write_npz_atomic(path: Path, compressed: bool = False, **arrays: np.ndarray) -> None:
    """`np.savez(path, **arrays)` (or `savez_compressed`), readable by `np.load`, but reproducible and atomic.

    `np.savez` stamps each member with the time of writing, so two runs that compute the same arrays
    write different bytes; here the stamp is fixed. The file is written under a name of this process's
    own and renamed into place, so a reader, a resumed run or a retried worker never sees half of it.
    """
    import zipfile

    path = Path(path)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    method = zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED
    try:
        with zipfile.ZipFile(tmp, "w", compression=method, allowZip64=True) as archive:
            for name, value in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=NPZ_DATE)
                info.compress_type = method
                info.external_attr = 0o644 << 16
                with archive.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
