"""PyBullet, imported without its build banner.

The C module prints "pybullet build time: ..." on stderr at import; every command would start
with it. fd 2 is pointed at /dev/null for the import only (an ImportError still surfaces, as a
Python exception).
"""

from __future__ import annotations

import os
import sys


def _import_quietly():
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _import_quietly()
