"""Map export: ROS ``map_server`` YAML + PGM pairs and PNG pictures, written atomically.

Every file is written to a temporary file in the target folder, flushed to disk and moved over
the target with ``os.replace``, so a crash leaves either the old file or the new one, never a
half-written map. The PGM is replaced before the YAML that names it.

PGM encoding (what ``map_saver`` writes, read back by ``map_server`` with ``negate: 0``,
``occupied_thresh: 0.65``, ``free_thresh: 0.196``, ``mode: trinary``): occupied -> 0, free -> 254,
unknown -> 205; image row 0 is the map's highest y (the grid is flipped).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxplore.files import write_atomic
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN

PGM_OCCUPIED = 0
PGM_FREE = 254
PGM_UNKNOWN = 205


atomic_write_bytes = write_atomic
"""``jaxplore.files.write_atomic`` under the bridge's name (its public API since the first version)."""


def _check_grid(grid) -> np.ndarray:
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.size == 0:
        raise ValueError(f"occupancy grid must be a non-empty 2-D array, got shape {grid.shape}")
    bad = ~np.isin(grid, (UNKNOWN, FREE, OCCUPIED))
    if bad.any():
        raise ValueError(
            f"occupancy grid may only hold -1, 0 and 100; found {np.unique(grid[bad])[:5].tolist()}"
        )
    return grid


def grid_to_image(grid) -> np.ndarray:
    """uint8[H, W] map_saver image of an int8 -1/0/100 grid (row 0 of the image = highest y)."""
    grid = _check_grid(grid)
    image = np.full(grid.shape, PGM_UNKNOWN, np.uint8)
    image[grid == FREE] = PGM_FREE
    image[grid == OCCUPIED] = PGM_OCCUPIED
    return image[::-1]


def pgm_bytes(image: np.ndarray) -> bytes:
    """Binary (P5) PGM of a uint8 image."""
    image = np.ascontiguousarray(image, np.uint8)
    h, w = image.shape
    return f"P5\n{w} {h}\n255\n".encode("ascii") + image.tobytes()


def save_map_server(path_yaml, grid, resolution: float, origin=(0.0, 0.0, 0.0)) -> tuple[Path, Path]:
    """Write ``grid`` (int8 -1/0/100, row 0 = lowest y) as ``<stem>.pgm`` + ``path_yaml``.

    Args:
        path_yaml: the YAML file to write; the image goes beside it with the same stem.
        grid: int8[H, W] OccupancyGrid codes.
        resolution: metres per cell (> 0).
        origin: ``(x, y, yaw)`` of the lower-left corner of cell (0, 0).

    Returns:
        ``(yaml_path, pgm_path)``.
    """
    resolution = float(resolution)
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be > 0, got {resolution}")
    origin = tuple(float(v) for v in origin)
    if len(origin) != 3 or not all(np.isfinite(origin)):
        raise ValueError(f"origin must be three finite numbers (x, y, yaw), got {origin}")
    path_yaml = Path(path_yaml)
    if path_yaml.suffix not in (".yaml", ".yml"):
        raise ValueError(f"map_server file must end in .yaml, got {path_yaml.name}")
    path_pgm = path_yaml.with_suffix(".pgm")
    atomic_write_bytes(path_pgm, pgm_bytes(grid_to_image(grid)))
    text = (
        f"image: {path_pgm.name}\n"
        f"resolution: {resolution!r}\n"
        f"origin: [{origin[0]!r}, {origin[1]!r}, {origin[2]!r}]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "mode: trinary\n"
    )
    atomic_write_bytes(path_yaml, text.encode("utf-8"))
    return path_yaml, path_pgm


def save_png(path, grid) -> Path:
    """Write an int8 -1/0/100 grid as a gray PNG (black occupied, white free, gray unknown; north up)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(grid_to_image(grid)).save(buffer, format="PNG")
    return atomic_write_bytes(path, buffer.getvalue())
