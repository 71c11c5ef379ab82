"""Real maps as worlds: PNG, PGM and ROS ``map_server`` YAML, resampled to the simulator's grid.

Reading a map (``read_map``) gives numpy data at the file's own resolution; ``load_map`` turns it
into a ``World`` for the simulator:

1. **Decode** the image with pillow, whatever its colour type (gray, gray + alpha, RGB, RGBA,
   palette, 1-bit, 16-bit), to 8-bit gray plus an opacity mask. Fully transparent pixels
   (alpha < 128) are unknown.
2. **Classify** each pixel free or not by an *encoding*; ground truth has no "unknown", so every
   pixel that is not free (walls, outside, unknown) is occupied:

   * ``map_server`` (a ``.yaml`` file): the ROS ``map_server`` rules. Gray is the mean of the colour
     channels; ``negate`` inverts it; ``p = (255 - gray) / 255`` is the pixel's occupancy; in
     ``trinary`` and ``scale`` mode a pixel is free iff ``p < free_thresh`` (``p > occupied_thresh``
     is occupied, in between unknown); in ``raw`` mode the gray value is the OccupancyGrid value
     itself and a pixel is free iff ``gray <= 100`` and ``gray / 100 < free_thresh``.
   * ``"dungeon"`` (the DRL_robot_exploration / ARiADNE maps): gray 195 (free) and 203 (the yellow
     start marker) are free, everything else (127: obstacle and outside) occupied; 0.1 m a pixel;
     the start is the centre of the marker pixels.
   * ``"ipa"`` (floor plans such as the Fraunhofer IPA maps, and ``map_saver``'s 254/205/0 PGMs):
     gray >= 250 is free, anything darker occupied; 0.05 m a pixel.
   * ``"auto"`` (default for images): ``"dungeon"`` when every gray value is one of the dungeon
     palette (127, 195, 203) and free 195 occurs, else ``"ipa"``.

   Gray for images is luminance (ITU-R 601-2, pillow's ``"L"``), so the dungeon's RGB colours read
   127, 195 and 203. ``free_thresh`` given to ``read_map`` / ``load_map`` overrides the rule: free
   iff ``(255 - gray) / 255 < free_thresh``.
3. **Flip** the image rows so that row 0 is the map's lowest y (images store the top row first).
4. **Resample** to ``target_resolution_m`` (``resample``: conservative when coarsening, nearest when
   refining).
5. **Pad** to a square with occupied cells, on the high-row and high-column sides, so cell
   ``(0, 0)`` stays the map's corner (the simulator needs square grids).
6. **Start**: the dungeon marker when there is one, else ``start`` if given, else a random cell
   (from ``key``) whose disc of ``robot_radius_m + start_clearance_m`` is free, in the largest
   region a robot can reach; yaw random from ``key``. The explorable area follows from it.

Poses in the returned ``World`` are metres from the grid corner; add ``MapData.origin[:2]`` for the
map frame of a ``map_server`` YAML. The start and explorable area of a loaded map are computed on
the host with scipy (each map has its own shape, and a compile per shape would cost seconds); the
definition is the one of ``jaxplore.sim.worlds.explorable``, with which the tests check it agrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError
from scipy import ndimage

from jaxplore.sim import grid
from jaxplore.sim.worlds.world import World

DEFAULT_TARGET_RESOLUTION_M = 0.1
"""The simulator's default cell size (``EnvConfig.resolution_m``); ``load_map`` resamples to it."""
DEFAULT_ROBOT_RADIUS_M = 0.18
"""Turtlebot 2 (``EnvConfig.robot_radius_m``)."""
DEFAULT_START_CLEARANCE_M = 0.1
"""``WorldConfig.start_clearance_m``."""


@dataclass(frozen=True)
class MapEncoding:
    """How an image's 8-bit gray values mean free space.

    Attributes:
        name: the preset's name.
        free_min: gray values ``>= free_min`` are free (``None``: use ``free_values``).
        free_values: exact gray values that are free.
        start_value: gray value of a start-marker block (free space too), or ``None``.
        resolution_m: pixel size in metres when neither the file nor the caller says.
        palette: when set, ``"auto"`` picks this encoding if every gray value is in it.
    """

    name: str
    free_min: int | None = None
    free_values: tuple[int, ...] = ()
    start_value: int | None = None
    resolution_m: float = 0.05
    palette: tuple[int, ...] | None = None

    def free(self, gray: np.ndarray) -> np.ndarray:
        """bool[H, W]: which pixels of uint8 ``gray`` are free."""
        out = np.isin(gray, np.asarray(self.free_values, np.uint8))
        if self.free_min is not None:
            out |= gray >= self.free_min
        return out


IPA = MapEncoding("ipa", free_min=250, resolution_m=0.05)
"""Floor plans (Fraunhofer IPA room-segmentation maps, ``map_saver`` PGMs): gray >= 250 is free."""
DUNGEON = MapEncoding(
    "dungeon", free_values=(195, 203), start_value=203, resolution_m=0.1, palette=(127, 195, 203)
)
"""DRL_robot_exploration / ARiADNE dungeon maps: 195 free, 203 start marker (free), 127 obstacle."""
ENCODINGS = {"ipa": IPA, "dungeon": DUNGEON}
"""The named image encodings (``encoding=`` of ``read_map`` / ``load_map``)."""

_MAP_SERVER_MODES = ("trinary", "scale", "raw")


@dataclass
class MapData:
    """A map as read from its file, at the file's resolution (numpy, host side).

    Attributes:
        occupied: bool[H, W], row 0 = the map's lowest y (the image flipped), True = not free.
        resolution_m: metres per pixel.
        origin: ``(x, y, yaw)`` of the corner of cell ``(0, 0)`` in the map frame (``map_server``
            ``origin``; zeros for plain images).
        start_xy: float[2] start position in metres from the grid corner (the dungeon marker's
            centre), or ``None``.
        encoding: the rule that was used (``"map_server"``, ``"dungeon"``, ``"ipa"`` or custom).
        source: the file read (the image for a YAML map).
    """

    occupied: np.ndarray
    resolution_m: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_xy: np.ndarray | None = None
    encoding: str = "ipa"
    source: Path = field(default_factory=Path)


def _fail(path, problem: str):
    raise ValueError(f"{path}: {problem}")


def _positive(path, value, what: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        _fail(path, f"{what} must be a number, got {value!r}")
    if not math.isfinite(out) or out <= 0:
        _fail(path, f"{what} must be > 0, got {value!r}")
    return out


def decode_image(path, average: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Read an image file as uint8 gray [H, W] and bool opaque [H, W], image row 0 at the top.

    Args:
        path: a PNG, PGM or any image pillow reads.
        average: gray = mean of the colour channels (``map_server``) instead of luminance.

    Raises:
        ValueError naming the file when it is missing, unreadable or empty.
    """
    path = Path(path)
    if not path.is_file():
        _fail(path, "no such file")
    try:
        with Image.open(path) as im:
            im.load()
            image = im.copy()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as err:
        _fail(path, f"not a readable image ({err})")
    if image.width == 0 or image.height == 0:
        _fail(path, "the image is empty")
    mode = image.mode
    if mode in ("P", "PA"):
        image = image.convert("RGBA")
        mode = "RGBA"
    if mode in ("I", "I;16", "I;16B", "I;16L", "I;16N", "F"):
        # 16-bit (or 32-bit) gray: scale the full range onto 8 bits.
        raw = np.asarray(image, dtype=np.float64)
        top = 65535.0 if mode != "F" or raw.max() > 255 else 255.0
        gray = np.clip(np.round(raw * (255.0 / top)), 0, 255).astype(np.uint8)
        return gray, np.ones(gray.shape, bool)
    opaque = np.ones((image.height, image.width), bool)
    if mode in ("LA", "RGBA", "La", "RGBa"):
        opaque = np.asarray(image.getchannel("A")) >= 128
    if average:
        rgb = np.asarray(image.convert("RGB"), dtype=np.float64)
        gray = np.round(rgb.mean(axis=-1)).astype(np.uint8)
    else:
        gray = np.asarray(image.convert("L"), dtype=np.uint8)
    return gray, opaque


def detect_encoding(gray: np.ndarray) -> MapEncoding:
    """The image encoding ``"auto"`` picks for uint8 ``gray`` (module docstring)."""
    values = np.unique(gray)
    for enc in ENCODINGS.values():
        if (
            enc.palette is not None
            and np.isin(values, enc.palette).all()
            and np.isin(enc.free_values[:1], values).all()
        ):
            return enc
    return IPA


def _marker_centre(marker: np.ndarray, resolution: float) -> np.ndarray | None:
    """float[2] (x, y) centre of the marker pixels of a flipped bool mask, or ``None``."""
    rows, cols = np.nonzero(marker)
    if rows.size == 0:
        return None
    return np.array([(cols.mean() + 0.5) * resolution, (rows.mean() + 0.5) * resolution])


def _read_yaml(path: Path, free_thresh: float | None) -> MapData:
    try:
        meta = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        _fail(path, f"not a readable map_server YAML file ({err})")
    if not isinstance(meta, dict):
        _fail(path, "a map_server YAML file must be a mapping with 'image' and 'resolution'")
    if "image" not in meta or not isinstance(meta["image"], str) or not meta["image"]:
        _fail(path, "missing 'image' (the map's image file)")
    if "resolution" not in meta:
        _fail(path, "missing 'resolution' (metres per pixel)")
    resolution = _positive(path, meta["resolution"], "resolution")
    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    if not image_path.is_file():
        _fail(path, f"its image {image_path} does not exist")
    origin = meta.get("origin", [0.0, 0.0, 0.0])
    try:
        origin = tuple(float(v) for v in origin)
    except (TypeError, ValueError):
        _fail(path, f"origin must be [x, y, yaw], got {origin!r}")
    if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
        _fail(path, f"origin must be three finite numbers [x, y, yaw], got {meta.get('origin')!r}")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        _fail(path, f"negate must be 0 or 1, got {negate!r}")
    mode = str(meta.get("mode", "trinary")).lower()
    if mode not in _MAP_SERVER_MODES:
        _fail(path, f"mode must be one of {_MAP_SERVER_MODES}, got {meta.get('mode')!r}")
    try:
        occ_t = float(meta.get("occupied_thresh", 0.65))
        free_t = float(meta.get("free_thresh", 0.196)) if free_thresh is None else float(free_thresh)
    except (TypeError, ValueError):
        _fail(path, "occupied_thresh and free_thresh must be numbers")
    if not (0.0 <= free_t <= occ_t <= 1.0):
        _fail(path, f"needs 0 <= free_thresh <= occupied_thresh <= 1, got {free_t} and {occ_t}")
    gray, opaque = decode_image(image_path, average=True)
    value = gray.astype(np.float64)
    if negate:
        value = 255.0 - value
    if mode == "raw":
        free = (value <= 100) & (value / 100.0 < free_t)
    else:
        free = (255.0 - value) / 255.0 < free_t
    free &= opaque
    return MapData(~free[::-1].copy(), resolution, origin, None, "map_server", image_path)


def read_map(
    path, resolution_m: float | None = None, *, encoding="auto", free_thresh: float | None = None
) -> MapData:
    """Read a PNG / PGM / ``map_server`` YAML map at its own resolution (module docstring).

    Args:
        path: the image or ``.yaml`` / ``.yml`` file.
        resolution_m: metres per pixel for an image without a stated resolution (default: the
            encoding's, 0.05 for ``"ipa"``, 0.1 for ``"dungeon"``). A YAML file's own
            ``resolution`` wins.
        encoding: ``"auto"``, a name in ``ENCODINGS`` or a ``MapEncoding`` (images only).
        free_thresh: override: a pixel is free iff ``(255 - gray) / 255 < free_thresh`` (for YAML,
            replaces the file's ``free_thresh``).

    Raises:
        ValueError naming the file and the problem (missing or unreadable file, missing YAML
        field or image, resolution <= 0, unknown encoding).
    """
    path = Path(path)
    if resolution_m is not None:
        _positive(path, resolution_m, "resolution_m")
    if free_thresh is not None and not (0.0 <= float(free_thresh) <= 1.0):
        _fail(path, f"free_thresh must be in [0, 1], got {free_thresh!r}")
    if path.suffix.lower() in (".yaml", ".yml"):
        if not path.is_file():
            _fail(path, "no such file")
        return _read_yaml(path, free_thresh)
    gray, opaque = decode_image(path)
    if isinstance(encoding, str):
        if encoding == "auto":
            enc = detect_encoding(gray)
        elif encoding in ENCODINGS:
            enc = ENCODINGS[encoding]
        else:
            _fail(
                path,
                f"unknown encoding {encoding!r}; use 'auto', one of {sorted(ENCODINGS)} or a MapEncoding",
            )
    elif isinstance(encoding, MapEncoding):
        enc = encoding
    else:
        _fail(path, f"encoding must be a name or a MapEncoding, got {encoding!r}")
    resolution = float(resolution_m) if resolution_m is not None else enc.resolution_m
    free = (255.0 - gray) / 255.0 < float(free_thresh) if free_thresh is not None else enc.free(gray)
    free = (free & opaque)[::-1]
    start = None
    if enc.start_value is not None:
        start = _marker_centre((gray == enc.start_value)[::-1] & opaque[::-1], resolution)
    return MapData(~free.copy(), resolution, (0.0, 0.0, 0.0), start, enc.name, path)


def _coarse_ranges(
    n_in: int, from_res: float, to_res: float, n_out: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per output cell: first and one-past-last input cell it overlaps, and whether it leaves the map."""
    eps = 1e-6
    j = np.arange(n_out, dtype=np.float64)
    lo = np.floor(j * to_res / from_res + eps).astype(np.int64)
    hi = np.ceil((j + 1) * to_res / from_res - eps).astype(np.int64)
    outside = hi > n_in
    return np.clip(lo, 0, n_in), np.clip(hi, 0, n_in), outside


def resample(occupied: np.ndarray, from_res: float, to_res: float) -> np.ndarray:
    """bool[H', W']: an occupancy grid at another cell size, both with cell ``(0, 0)`` at the corner.

    Coarsening (``to_res > from_res``) is conservative: an output cell is occupied if any input
    cell it overlaps is occupied, so no wall or gap narrower than a cell opens up. Refining
    (``to_res < from_res``) takes the input cell under each output cell's centre (nearest).
    ``H' = ceil(H * from_res / to_res)`` (likewise ``W'``); an output cell that reaches past the
    input's edge counts as occupied.

    Args:
        occupied: bool[H, W], True = occupied.
        from_res, to_res: cell sizes in metres (> 0).
    """
    occupied = np.asarray(occupied, bool)
    if occupied.ndim != 2:
        raise ValueError(f"resample needs a 2-D grid, got shape {occupied.shape}")
    grid.require_positive_resolution(from_res)
    grid.require_positive_resolution(to_res)
    from_res, to_res = float(from_res), float(to_res)
    if math.isclose(from_res, to_res, rel_tol=1e-9):
        return occupied.copy()
    h, w = occupied.shape
    out_h = max(1, int(math.ceil(h * from_res / to_res - 1e-6)))
    out_w = max(1, int(math.ceil(w * from_res / to_res - 1e-6)))
    if to_res < from_res:
        rows = np.floor((np.arange(out_h) + 0.5) * to_res / from_res).astype(np.int64)
        cols = np.floor((np.arange(out_w) + 0.5) * to_res / from_res).astype(np.int64)
        out = np.ones((out_h, out_w), bool)
        keep_r, keep_c = rows < h, cols < w
        out[np.ix_(keep_r, keep_c)] = occupied[np.ix_(rows[keep_r], cols[keep_c])]
        return out
    table = np.zeros((h + 1, w + 1), np.int64)
    table[1:, 1:] = np.cumsum(np.cumsum(occupied, axis=0), axis=1)
    r_lo, r_hi, r_out = _coarse_ranges(h, from_res, to_res, out_h)
    c_lo, c_hi, c_out = _coarse_ranges(w, from_res, to_res, out_w)
    count = (
        table[r_hi[:, None], c_hi[None, :]]
        - table[r_lo[:, None], c_hi[None, :]]
        - table[r_hi[:, None], c_lo[None, :]]
        + table[r_lo[:, None], c_lo[None, :]]
    )
    return (count > 0) | r_out[:, None] | c_out[None, :]


def pad_to_square(occupied: np.ndarray, size: int | None = None) -> np.ndarray:
    """bool[S, S]: ``occupied`` padded with occupied cells on the high-row / high-column sides.

    ``S = max(H, W)``, or ``size`` when given (it must be at least that).
    """
    h, w = occupied.shape
    s = max(h, w) if size is None else int(size)
    if s < max(h, w):
        raise ValueError(f"cannot pad a {h} x {w} map to {s} x {s}: it is larger")
    out = np.ones((s, s), bool)
    out[:h, :w] = occupied
    return out


def _footprint(radius: float) -> np.ndarray:
    """The robot's body as a structuring element (``grid.footprint_offsets``)."""
    return grid.offsets_structure(grid.footprint_offsets(radius))


def _clear(free: np.ndarray, radius: float) -> np.ndarray:
    """Cells whose disc of ``radius`` cells touches no occupied cell (outside the grid = occupied)."""
    return ndimage.binary_erosion(free, structure=_footprint(radius), border_value=0)


def explorable_numpy(occupied: np.ndarray, reach: np.ndarray, radius: float) -> np.ndarray:
    """Host version of ``explorable.explorable_from_reach`` (scipy, same definition)."""
    free = ~occupied
    swept = ndimage.binary_dilation(reach, structure=_footprint(radius)) & free
    return swept | (occupied & ndimage.binary_dilation(swept, structure=np.ones((3, 3), bool)))


def _place_start(path, occupied, resolution, radius_m, clearance_m, start, marker_xy, key):
    """(start float32[3], reach bool[H, W]) on the host, as ``explorable.sample_start`` defines."""
    free = ~occupied
    radius = radius_m / resolution
    centres = _clear(free, radius)
    valid = centres & _clear(free, (radius_m + clearance_m) / resolution)
    if not valid.any():
        _fail(
            path,
            f"no free space where a robot of radius {radius_m} m (+{clearance_m} m clearance) fits "
            f"({int(free.sum())} free cells at {resolution} m)",
        )
    # 4-connected components equal the planner's 8-connected moves without corner cutting.
    labels, _ = ndimage.label(centres)
    k_cell, k_yaw = jax.random.split(key)
    yaw = float(jax.random.uniform(k_yaw, (), jnp.float32, -np.pi, np.pi))

    def cell_of(xy):
        rc = np.floor(np.asarray(xy[::-1], np.float64) / resolution).astype(int)
        return rc if (0 <= rc[0] < occupied.shape[0] and 0 <= rc[1] < occupied.shape[1]) else None

    if start is not None:
        start = np.asarray(start, np.float64).reshape(-1)
        if start.shape != (3,) or not np.isfinite(start).all():
            _fail(path, f"start must be a finite (x, y, yaw), got {start!r}")
        rc = cell_of(start[:2])
        if rc is None:
            _fail(path, f"start {tuple(start[:2])} m lies outside the {occupied.shape} grid")
        if not centres[rc[0], rc[1]]:
            _fail(
                path, f"start {tuple(start[:2])} m is not free with the robot radius {radius_m} m around it"
            )
        return start.astype(np.float32), labels == labels[rc[0], rc[1]]
    if marker_xy is not None:
        rc = cell_of(marker_xy)
        if rc is not None and valid[rc[0], rc[1]]:
            pose = np.array([marker_xy[0], marker_xy[1], yaw], np.float32)
            return pose, labels == labels[rc[0], rc[1]]
    # The largest component that holds a cell with the start clearance.
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    has_valid = np.zeros_like(sizes, bool)
    has_valid[np.unique(labels[valid])] = True
    best = int(np.argmax(np.where(has_valid, sizes, -1)))
    rows, cols = np.nonzero(valid & (labels == best))
    i = int(jax.random.randint(k_cell, (), 0, rows.size))
    xy = (np.array([cols[i], rows[i]]) + 0.5) * resolution
    return np.array([xy[0], xy[1], yaw], np.float32), labels == best


def load_map(
    path,
    resolution_m: float | None = None,
    *,
    target_resolution_m: float | None = None,
    encoding="auto",
    free_thresh: float | None = None,
    start=None,
    key: jax.Array | None = None,
    robot_radius_m: float | None = None,
    start_clearance_m: float | None = None,
    size_cells: int | None = None,
    cfg=None,
) -> World:
    """A ``World`` from a PNG / PGM / ``map_server`` YAML map (module docstring for every rule).

    Args:
        path: the map file.
        resolution_m: the file's metres per pixel where the file does not say (images); default the
            encoding's (0.05 m ``"ipa"``, 0.1 m ``"dungeon"``).
        target_resolution_m: the simulator's cell size to resample to; default ``cfg.resolution_m``
            or 0.1 m. The returned grid is at this resolution.
        encoding: ``"auto"``, ``"ipa"``, ``"dungeon"`` or a ``MapEncoding`` (images only).
        free_thresh: override of the free rule (``read_map``).
        start: ``(x, y, yaw)`` in metres from the grid corner; must be free with the robot radius.
            Default: the dungeon marker, else random (``key``).
        key: ``jax.random`` key for the random start and yaw (default ``PRNGKey(0)``).
        robot_radius_m, start_clearance_m: default ``cfg``'s, else 0.18 m and 0.1 m.
        size_cells: pad to this square size instead of ``max(H, W)`` (to batch maps of different
            sizes); must not be smaller.
        cfg: an ``EnvConfig`` supplying the defaults above.

    Returns:
        ``World`` with ``occupied: bool[S, S]``, ``start: float32[3]``, ``explorable: bool[S, S]``.

    Raises:
        ValueError naming the file and the problem: unreadable or mis-encoded file, missing YAML
        image or field, a resolution <= 0, a map with no free space where the robot fits, a start
        outside the map or in an obstacle.
    """
    path = Path(path)
    if target_resolution_m is None:
        target_resolution_m = cfg.resolution_m if cfg is not None else DEFAULT_TARGET_RESOLUTION_M
    target = _positive(path, target_resolution_m, "target_resolution_m")
    if robot_radius_m is None:
        robot_radius_m = cfg.robot_radius_m if cfg is not None else DEFAULT_ROBOT_RADIUS_M
    if start_clearance_m is None:
        start_clearance_m = cfg.world.start_clearance_m if cfg is not None else DEFAULT_START_CLEARANCE_M
    if float(robot_radius_m) < 0 or float(start_clearance_m) < 0:
        _fail(path, "robot_radius_m and start_clearance_m must be >= 0")
    data = read_map(path, resolution_m, encoding=encoding, free_thresh=free_thresh)
    occupied = resample(data.occupied, data.resolution_m, target)
    try:
        occupied = pad_to_square(occupied, size_cells)
    except ValueError as err:
        _fail(path, str(err))
    if key is None:
        key = jax.random.PRNGKey(0)
    pose, reach = _place_start(
        path, occupied, target, float(robot_radius_m), float(start_clearance_m), start, data.start_xy, key
    )
    explorable = explorable_numpy(occupied, reach, float(robot_radius_m) / target)
    return World(
        occupied=jnp.asarray(occupied),
        start=jnp.asarray(pose, jnp.float32),
        explorable=jnp.asarray(explorable),
    )


MAP_SUFFIXES = (".png", ".pgm", ".yaml", ".yml")
"""File types ``find_maps`` collects."""


def find_maps(paths) -> list[Path]:
    """The map files named by ``paths``: files as given, folders searched recursively.

    A folder contributes its ``.png``, ``.pgm``, ``.yaml`` and ``.yml`` files, except images that a
    YAML file beside them refers to (those are read through their YAML). Sorted, without repeats.

    Args:
        paths: a path or a list of paths (files or folders).

    Raises:
        ValueError when a path does not exist or no map file is found.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    found: list[Path] = []
    for entry in paths:
        entry = Path(entry)
        if entry.is_file():
            found.append(entry)
        elif entry.is_dir():
            files = sorted(p for p in entry.rglob("*") if p.is_file() and p.suffix.lower() in MAP_SUFFIXES)
            referenced = set()
            for p in files:
                if p.suffix.lower() in (".yaml", ".yml"):
                    try:
                        meta = yaml.safe_load(p.read_text())
                    except (OSError, UnicodeDecodeError, yaml.YAMLError):
                        continue
                    if isinstance(meta, dict) and isinstance(meta.get("image"), str):
                        image = Path(meta["image"])
                        referenced.add((image if image.is_absolute() else p.parent / image).resolve())
            found.extend(p for p in files if p.resolve() not in referenced)
        else:
            raise ValueError(f"{entry}: no such map file or folder")
    unique = sorted(dict.fromkeys(found))
    if not unique:
        raise ValueError(
            f"no map files ({', '.join(MAP_SUFFIXES)}) in {', '.join(str(p) for p in paths) or 'nothing'}"
        )
    return unique


def load_map_for(path, cfg, key: jax.Array | None = None, **kwargs) -> tuple[World, str]:
    """A map as a world of exactly ``cfg.shape`` at ``cfg.resolution_m``, and a short name.

    The map is resampled to ``cfg.resolution_m`` and padded (occupied) to ``cfg.grid_cells`` a
    side, so maps of different sizes batch with each other and with generated worlds of that
    config. The name is ``"<folder>/<file stem>"``. Other keyword arguments go to ``load_map``.

    Raises:
        ValueError (naming the file) when the map is larger than ``cfg.size_m``, or as ``load_map``.
    """
    path = Path(path)
    data = read_map(
        path,
        kwargs.pop("resolution_m", None),
        encoding=kwargs.get("encoding", "auto"),
        free_thresh=kwargs.get("free_thresh"),
    )
    h, w = data.occupied.shape
    need = max(h, w) * data.resolution_m
    n = int(math.ceil(max(h, w) * data.resolution_m / cfg.resolution_m - 1e-6))
    if n > cfg.grid_cells:
        _fail(path, f"the map is {need:.1f} m across, larger than the {cfg.size_m} m world it must fit in")
    world = load_map(path, data.resolution_m, cfg=cfg, key=key, size_cells=cfg.grid_cells, **kwargs)
    return world, f"{path.parent.name}/{path.stem}"
