"""Sphinx-III acoustic-model files: PocketSphinx's compressed `sendump`, and float arrays.

Why this exists: SphinxTrain's `bw` and `map_adapt` read mixture weights as a float array
(`mixture_weights`), but the model in the pocketsphinx wheel ships them only in PocketSphinx's
8-bit `sendump` form. SphinxTrain's own converter (sendump.py) is Python 2; this is the same
decoding: each byte b is a quantised negative log weight, p = 1.0001 ** -(b << mixw_shift).

Layout of a `sendump` (as PocketSphinx's ptm_mgau.c reads it): length-prefixed strings (title,
then header lines such as "feature_count 3", ended by an empty one), then uint32 rows (codewords)
and columns (senones), then rows x columns bytes per feature stream.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from assistant.errors import UsageError

BYTE_ORDER_MARK = 0x11223344
LOG_BASE = 1.0001
"""PocketSphinx's log base for quantised mixture weights."""


class AcousticModelFileError(UsageError):
    """An acoustic-model file that is not in the format it should be (exit 2)."""


def read_sendump(path: Path) -> np.ndarray:
    """Mixture weights of a PocketSphinx `sendump`, as float64 (senone, feature, codeword)."""
    data = Path(path).read_bytes()
    offset = 0

    def uint32() -> int:
        nonlocal offset
        if offset + 4 > len(data):
            raise AcousticModelFileError(f"{path}: truncated sendump header")
        (value,) = struct.unpack_from("<I", data, offset)
        offset += 4
        return value

    def string() -> str | None:
        nonlocal offset
        n = uint32()
        if n == 0:
            return None
        if n > 65536:
            raise AcousticModelFileError(f"{path}: not a little-endian PocketSphinx sendump")
        text = data[offset : offset + n - 1].decode("ascii", errors="replace")
        offset += n
        return text

    if string() is None:
        raise AcousticModelFileError(f"{path}: sendump has no title")
    header: dict[str, str] = {}
    while (line := string()) is not None:
        key, _, value = line.partition(" ")
        header[key] = value.strip()
    try:
        shift = int(header.get("mixw_shift", "10"))
        n_feature = int(header["feature_count"])
        clustered = int(header.get("cluster_count", "0"))
    except (KeyError, ValueError) as error:
        raise AcousticModelFileError(f"{path}: sendump header lacks {error}") from None
    if clustered:
        raise AcousticModelFileError(f"{path}: clustered sendump files are not supported")
    n_codeword, n_senone = uint32(), uint32()
    size = n_feature * n_codeword * n_senone
    if len(data) - offset < size:
        raise AcousticModelFileError(f"{path}: sendump holds fewer weights than its header says")
    quantised = np.frombuffer(data, np.uint8, size, offset).reshape(n_feature, n_codeword, n_senone)
    weights = np.power(LOG_BASE, -(quantised.astype(np.float64) * (1 << shift)))
    return weights.transpose(2, 0, 1).copy()


def write_s3_array(path: Path, array: np.ndarray) -> None:
    """A 3-D float array in the Sphinx-III binary format SphinxTrain reads (no checksum).

    No "chksum0" header line at all: SphinxTrain expects a checksum whenever that key is present,
    whatever its value.
    """
    if array.ndim != 3:
        raise ValueError(f"expected a 3-D array, got shape {array.shape}")
    header = b"s3\nversion 1.0\n"
    pad = (-(len(header) + len(b"endhdr\n"))) % 4  # the data starts on a 4-byte boundary
    with open(path, "wb") as out:
        out.write(header + b" " * pad + b"endhdr\n")
        out.write(struct.pack("<i", BYTE_ORDER_MARK))
        out.write(struct.pack("<IIII", *array.shape, array.size))
        out.write(np.ascontiguousarray(array, dtype="<f4").tobytes())


def read_s3_array(path: Path) -> np.ndarray:
    """A 3-D float array written by `write_s3_array` or SphinxTrain (mixture weights, tmats)."""
    data = Path(path).read_bytes()
    end = data.find(b"endhdr\n")
    if not data.startswith(b"s3\n") or end < 0:
        raise AcousticModelFileError(f"{path}: not a Sphinx-III binary file")
    offset = end + len(b"endhdr\n")
    (mark,) = struct.unpack_from("<i", data, offset)
    order = "<" if mark == BYTE_ORDER_MARK else ">"
    d1, d2, d3, n = struct.unpack_from(order + "IIII", data, offset + 4)
    if n != d1 * d2 * d3:
        raise AcousticModelFileError(f"{path}: {n} values for a {d1}x{d2}x{d3} array")
    values = np.frombuffer(data, order + "f4", n, offset + 20)
    return values.reshape(d1, d2, d3).astype(np.float64)
