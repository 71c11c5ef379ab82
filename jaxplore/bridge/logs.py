"""``read_log(path)``: one entry point for every supported log format, chosen by the file itself."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from jaxplore.bridge.carmen import LASER_TAGS, read_carmen
from jaxplore.bridge.messages import ScanRecord
from jaxplore.bridge.mines import MinesRig, read_mines
from jaxplore.bridge.rosbag import ROS1_MAGIC, read_rosbag
from jaxplore.bridge.textlog import open_text

FORMATS = ("carmen", "mines", "rosbag")


def _numbers(tokens) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


def detect_format(path) -> str:
    """``"rosbag"``, ``"carmen"`` or ``"mines"`` for ``path``, from its content (the name only breaks ties).

    ROS1 bags by their ``#ROSBAG V2.0`` magic, ROS2 bags as a folder with ``metadata.yaml`` (or a
    ``.db3`` / ``.mcap`` file in one); text logs (plain or gzip) by their first non-comment lines:
    a CARMEN message name, or a Mines line of numbers only.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"log {path} does not exist")
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            return "rosbag"
        raise ValueError(f"{path} is a folder without metadata.yaml: not a ROS2 bag")
    if path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").exists():
        return "rosbag"
    with open(path, "rb") as f:
        if f.read(len(ROS1_MAGIC)) == ROS1_MAGIC:
            return "rosbag"
    try:
        with open_text(path) as stream:
            for _, line in zip(range(200), stream):
                tokens = line.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                if tokens[0] in LASER_TAGS or tokens[0] in ("ODOM", "PARAM", "SYNC", "TRUEPOS", "NEFF"):
                    return "carmen"
                if (
                    len(tokens) > 100
                    and all(t.lstrip("-").isdigit() for t in tokens[:4])
                    and _numbers(tokens)
                ):
                    return "mines"
    except (OSError, EOFError, UnicodeError) as err:
        raise ValueError(f"{path}: unreadable as a log ({err})") from err
    raise ValueError(
        f"{path}: not a recognised log (expected a ROS1/ROS2 bag, a CARMEN log or a Mines .dat file)"
    )


def read_log(path, format: str | None = None, **options) -> Iterator[ScanRecord]:
    """Stream ``ScanRecord``s (scan, robot pose or None, laser offset, stamp) from any supported log.

    Args:
        path: a CARMEN log (``.log``, ``.clf``, gzip or plain), a Mines ``.dat`` file, a ROS1
            ``.bag`` file or a ROS2 bag folder.
        format: force ``"carmen"``, ``"mines"`` or ``"rosbag"`` instead of detecting it.
        **options: passed to the format's reader (``read_carmen``, ``read_mines`` (``rig=``),
            ``read_rosbag``).

    Raises:
        ValueError: the file is missing or not a supported log. Bad lines or messages inside a
            log are skipped with a ``BridgeWarning`` instead.
    """
    kind = format or detect_format(path)
    if kind == "carmen":
        return read_carmen(path, **options)
    if kind == "mines":
        return read_mines(path, **options) if options else read_mines(path, MinesRig())
    if kind == "rosbag":
        return read_rosbag(path, **options)
    raise ValueError(f"unknown log format {format!r}; expected one of {FORMATS}")
