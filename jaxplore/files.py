"""Writing a file so that a crash never leaves half of it: one way for the whole package.

The lowest layer of ``jaxplore`` beside ``validation`` (the standard library only), so every module
may use it: checkpoints and policy files (``training``), maps and replay summaries (``bridge``),
calibration results (``soft``), label settings (``train/imitate.py``).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path, data: bytes) -> Path:
    """Write ``data`` to ``path``: a temporary file in the same folder (made if missing), flushed to
    disk, then moved over ``path`` with ``os.replace``, so ``path`` is always either the old or the
    new whole file. The temporary file is removed if the write fails. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path
