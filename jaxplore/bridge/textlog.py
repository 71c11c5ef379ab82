"""Line-by-line reading of text logs, plain or gzip, that survives truncated and garbled files."""

from __future__ import annotations

import gzip
import io
import warnings
import zlib
from collections.abc import Iterator
from pathlib import Path

from jaxplore.bridge.messages import BridgeWarning

GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(2) == GZIP_MAGIC


def open_text(path: Path) -> io.TextIOBase:
    """A text stream of ``path``, decompressed if it is gzip (by its magic bytes, not its name).

    Undecodable bytes become U+FFFD so a garbled line fails to parse instead of stopping the file.
    """
    if is_gzip(path):
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def numbered_lines(path: Path) -> Iterator[tuple[int, str]]:
    """``(line_number, line)`` (1-based) of a text log; a truncated gzip ends it with a warning."""
    line_number = 0
    with open_text(path) as stream:
        try:
            for line_number, line in enumerate(stream, start=1):
                yield line_number, line
        except (EOFError, OSError, zlib.error) as err:
            warnings.warn(
                f"{path.name}: file is truncated or damaged after line {line_number} ({err}); "
                "stopped reading there",
                BridgeWarning,
                stacklevel=2,
            )


def warn_line(path: Path, line_number: int, problem: str) -> None:
    warnings.warn(f"{path.name}:{line_number}: {problem}; line skipped", BridgeWarning, stacklevel=3)
