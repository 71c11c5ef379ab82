"""Log-odds occupancy mapping of real laser scans, in numpy, for the robot's CPU.

Each scan updates every cell a beam touches at most once (the OctoMap convention: within one
scan a cell is either hit or passed, and a hit wins), so cells near the sensor, which many beams
cross, are not over-weighted. Hit cells add ``l_hit``, passed cells add ``l_miss`` (< 0); values
are clamped to ``[l_min, l_max]``, which keeps the map able to change its mind.

Beams follow REP 117 (see ``LaserScan``): hits clear the cells before the end point and mark the
end point's cell; no-return beams clear up to the range limit and mark nothing; invalid beams are
ignored. Hits beyond ``max_range_m`` are treated as no-return (they clear up to ``max_range_m``):
far returns of a long-range scanner are the least accurate, and it bounds the work per beam.

Beam cells: the segment from the sensor to the end point sampled a little under once per cell along its major
axis (a DDA / Bresenham-like 8-connected line that cannot skip a cell), all beams at once with ragged numpy
index arithmetic; no Python loop over beams or cells.

Extent: the grid lives on a fixed lattice anchored at ``origin_xy`` (default (0, 0)); in ``grow``
mode it is reallocated with ``growth_margin_m`` spare on the sides that grew, keeping its content;
otherwise it is a fixed window and cells outside it are not updated.

Bad input never raises inside ``integrate`` unless ``on_bad_input="raise"``: an invalid scan
(``LaserScan.validate``), a non-finite or absurd pose, a timestamp going backwards, a pose jumping
more than ``max_jump_m`` from the last accepted one, or a growth past ``max_cells`` drops the scan
with a ``BridgeWarning`` saying why, and the map is left exactly as it was.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from dataclasses import dataclass

import numpy as np

from jaxplore.bridge.messages import BridgeWarning, LaserScan, Pose2D, ScanRecord
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN
from jaxplore.validation import is_finite_real, require, require_fields


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True)
class LogOddsConfig:
    """Settings of ``LogOddsMap``.

    Attributes:
        resolution_m: cell size, metres.
        l_hit: log-odds added to a cell a beam ends in (0.85: p = 0.7 for one hit).
        l_miss: log-odds added to a cell a beam passes through (-0.4: p = 0.4).
        l_min, l_max: clamping of the log-odds (p = 0.12 and 0.97).
        occupied_thresh: probability at or above which a cell exports as occupied (map_server's 0.65).
        free_thresh: probability at or below which a cell exports as free (map_server's 0.196).
        grow: grow the grid as the robot moves (True) or keep a fixed window (False).
        origin_xy: lower-left corner of the initial (grow) or fixed window, metres; it also anchors
            the cell lattice. ``None``: lattice at (0, 0), window centred on the first sensor pose.
        size_m: (width, height) of the initial or fixed window, metres; ``None`` in grow mode
            starts from the first scan's extent. Required when ``grow`` is False.
        growth_margin_m: spare space added on each side that grows, metres (amortises reallocation).
        max_cells: largest grid allowed; a scan that would grow it further is dropped.
        max_range_m: hits beyond this count as no-return and clearing stops here, metres.
        no_return_clear_m: how far no-return beams clear, metres (None: up to the range limit).
            REP 117 has them clear up to ``range_max``; that holds for every short-range laser
            (the URG-04LX's 5.6 m), while a long-range scanner's no-returns (a SICK's 81.83 m,
            mostly glass and open doors) would paint free rays far outside the building, so
            they stop at 10 m (cf. Cartographer's ``missing_data_ray_length``).
        max_jump_m: largest move from the last accepted pose; a larger jump is dropped, unless
            ``jump_accept_after`` consecutive poses agree on the new place (a real relocalisation).
            ``None`` disables the check.
        jump_accept_after: consistent poses needed to accept a jump.
        max_abs_coord_m: poses further than this from the origin are rejected as nonsense.
        on_bad_input: ``"warn"`` (drop with a BridgeWarning) or ``"raise"`` (ValueError).
    """

    resolution_m: float = 0.05
    l_hit: float = 0.85
    l_miss: float = -0.4
    l_min: float = -2.0
    l_max: float = 3.5
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    grow: bool = True
    origin_xy: tuple[float, float] | None = None
    size_m: tuple[float, float] | None = None
    growth_margin_m: float = 5.0
    max_cells: int = 25_000_000
    max_range_m: float = 60.0
    no_return_clear_m: float | None = 10.0
    max_jump_m: float | None = 5.0
    jump_accept_after: int = 3
    max_abs_coord_m: float = 1.0e6
    on_bad_input: str = "warn"

    def __post_init__(self):
        positive = ("resolution_m", "l_hit", "l_max", "max_range_m", "max_abs_coord_m")
        require_fields(self, positive, "a finite number > 0", lambda v: is_finite_real(v) and v > 0)
        require_fields(
            self, ("l_miss", "l_min"), "a finite number < 0", lambda v: is_finite_real(v) and v < 0
        )
        require(
            0 < self.free_thresh < 0.5 < self.occupied_thresh < 1,
            f"LogOddsConfig needs 0 < free_thresh < 0.5 < occupied_thresh < 1, "
            f"got {self.free_thresh}, {self.occupied_thresh}",
        )
        require(
            logit(self.occupied_thresh) <= self.l_max,
            "LogOddsConfig.occupied_thresh is above what l_max can reach",
        )
        require(
            logit(self.free_thresh) >= self.l_min, "LogOddsConfig.free_thresh is below what l_min can reach"
        )
        self._check_window()
        require_fields(
            self, ("growth_margin_m",), "a finite number >= 0", lambda v: is_finite_real(v) and v >= 0
        )
        require_fields(self, ("max_cells", "jump_accept_after"), ">= 1", lambda v: v >= 1)
        require_fields(
            self,
            ("no_return_clear_m",),
            "None or a finite number >= 0",
            lambda v: v is None or (is_finite_real(v) and v >= 0),
        )
        require_fields(
            self,
            ("max_jump_m",),
            "None or a finite number > 0",
            lambda v: v is None or (is_finite_real(v) and v > 0),
        )
        require(
            self.on_bad_input in ("warn", "raise"),
            f"LogOddsConfig.on_bad_input must be 'warn' or 'raise', got {self.on_bad_input!r}",
        )

    def _check_window(self) -> None:
        """A fixed window needs its size; a given size and origin must be pairs of finite numbers."""
        require(
            self.grow or self.size_m is not None, "LogOddsConfig: a fixed window (grow=False) needs size_m"
        )
        if self.size_m is not None:
            require(
                len(self.size_m) == 2 and all(is_finite_real(s) and s > 0 for s in self.size_m),
                f"LogOddsConfig.size_m must be two positive numbers, got {self.size_m}",
            )
        if self.origin_xy is not None:
            require(
                len(self.origin_xy) == 2 and all(is_finite_real(v) for v in self.origin_xy),
                f"LogOddsConfig.origin_xy must be two finite numbers, got {self.origin_xy}",
            )


class LogOddsMap:
    """A growing (or fixed-window) float32 log-odds occupancy grid, ``grid[row, col]``, row 0 = lowest y.

    Attributes:
        log_odds: float32[H, W], 0 = never observed.
        resolution: metres per cell.
        origin: ``(x, y)`` metres of the lower-left corner of cell (0, 0).
        integrated: number of scans integrated.
        dropped: ``Counter`` of dropped scans by reason.
    """

    def __init__(self, config: LogOddsConfig | None = None, **overrides):
        if config is None:
            config = LogOddsConfig(**overrides)
        elif overrides:
            raise ValueError("give either a LogOddsConfig or keyword overrides, not both")
        self.config = config
        self.resolution = float(config.resolution_m)
        self._anchor = tuple(float(v) for v in (config.origin_xy or (0.0, 0.0)))
        self.log_odds = np.zeros((0, 0), np.float32)
        self._row0 = 0  # lattice row / col of array cell (0, 0)
        self._col0 = 0
        self._l_occ = logit(config.occupied_thresh)
        self._l_free = logit(config.free_thresh)
        self.integrated = 0
        self.dropped: Counter[str] = Counter()
        self.last_stamp: float | None = None
        self.last_pose: Pose2D | None = None
        self._jump_candidate: Pose2D | None = None
        self._jump_count = 0

    # ------------------------------------------------------------------ geometry

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape

    @property
    def origin(self) -> tuple[float, float]:
        return (
            self._anchor[0] + self._col0 * self.resolution,
            self._anchor[1] + self._row0 * self.resolution,
        )

    def world_to_cell(self, xy) -> np.ndarray:
        """int64[..., 2] ``(row, col)`` of metric ``(..., 2)`` positions ``(x, y)`` (may be out of bounds)."""
        xy = np.asarray(xy, np.float64)
        ox, oy = self.origin
        return np.stack(
            [np.floor((xy[..., 1] - oy) / self.resolution), np.floor((xy[..., 0] - ox) / self.resolution)],
            axis=-1,
        ).astype(np.int64)

    def _allocate(self, rows: tuple[int, int], cols: tuple[int, int]) -> bool:
        """Make the grid cover lattice rows/cols ``[lo, hi]`` (inclusive); False if too large."""
        h, w = self.log_odds.shape
        if (
            h
            and w
            and rows[0] >= self._row0
            and rows[1] < self._row0 + h
            and cols[0] >= self._col0
            and cols[1] < self._col0 + w
        ):
            return True
        margin = int(math.ceil(self.config.growth_margin_m / self.resolution))
        if h and w:
            r_lo = min(rows[0] - margin, self._row0) if rows[0] < self._row0 else self._row0
            r_hi = (
                max(rows[1] + margin, self._row0 + h - 1) if rows[1] >= self._row0 + h else self._row0 + h - 1
            )
            c_lo = min(cols[0] - margin, self._col0) if cols[0] < self._col0 else self._col0
            c_hi = (
                max(cols[1] + margin, self._col0 + w - 1) if cols[1] >= self._col0 + w else self._col0 + w - 1
            )
        else:
            r_lo, r_hi, c_lo, c_hi = rows[0] - margin, rows[1] + margin, cols[0] - margin, cols[1] + margin
        new_h, new_w = r_hi - r_lo + 1, c_hi - c_lo + 1
        if new_h * new_w > self.config.max_cells:
            return False
        grown = np.zeros((new_h, new_w), np.float32)
        if h and w:
            grown[self._row0 - r_lo : self._row0 - r_lo + h, self._col0 - c_lo : self._col0 - c_lo + w] = (
                self.log_odds
            )
        self.log_odds, self._row0, self._col0 = grown, r_lo, c_lo
        return True

    def _initial_window(self, sensor: Pose2D) -> None:
        cfg = self.config
        if cfg.size_m is None:
            return
        w = int(math.ceil(cfg.size_m[0] / self.resolution))
        h = int(math.ceil(cfg.size_m[1] / self.resolution))
        if cfg.origin_xy is not None:
            r0 = c0 = 0
        else:
            c0 = int(math.floor((sensor.x - self._anchor[0]) / self.resolution)) - w // 2
            r0 = int(math.floor((sensor.y - self._anchor[1]) / self.resolution)) - h // 2
        if h * w > cfg.max_cells:
            raise ValueError(
                f"LogOddsConfig.size_m {cfg.size_m} needs {h * w} cells, more than max_cells {cfg.max_cells}"
            )
        self.log_odds = np.zeros((h, w), np.float32)
        self._row0, self._col0 = r0, c0

    # ------------------------------------------------------------------ input checks

    def _reject(self, reason: str, detail: str) -> bool:
        self.dropped[reason] += 1
        message = f"LogOddsMap: scan dropped: {detail}"
        if self.config.on_bad_input == "raise":
            raise ValueError(message)
        warnings.warn(message, BridgeWarning, stacklevel=3)
        return False

    def _check_jump(self, pose: Pose2D) -> str | None:
        """None if ``pose`` is acceptable, else why not (updates the relocalisation tracker)."""
        limit = self.config.max_jump_m
        if limit is None or self.last_pose is None:
            return None
        jump = pose.distance_to(self.last_pose)
        if jump <= limit:
            self._jump_candidate, self._jump_count = None, 0
            return None
        if self._jump_candidate is not None and pose.distance_to(self._jump_candidate) <= limit:
            self._jump_count += 1
        else:
            self._jump_count = 1
        self._jump_candidate = pose
        if self._jump_count >= self.config.jump_accept_after:
            warnings.warn(
                f"LogOddsMap: accepting a pose jump of {jump:.3g} m after "
                f"{self._jump_count} consistent poses (relocalised)",
                BridgeWarning,
                stacklevel=3,
            )
            self._jump_candidate, self._jump_count = None, 0
            return None
        return f"pose jumped {jump:.3g} m from the last accepted pose (max_jump_m = {limit})"

    # ------------------------------------------------------------------ integration

    def integrate_record(self, record: ScanRecord) -> bool:
        """``integrate`` a log record (dropped with a warning when it has no pose)."""
        if record.pose is None:
            return self._reject("no pose", f"record {record.source or '?'} has no pose")
        return self.integrate(record.scan, record.pose, record.laser_offset, stamp=record.stamp)

    def integrate(self, scan: LaserScan, pose, laser_offset=Pose2D(), stamp: float | None = None) -> bool:
        """Integrate one scan taken with the robot at ``pose`` (map frame) and the laser at ``laser_offset``.

        Args:
            scan: the scan (REP 117 ranges).
            pose: robot base pose, ``Pose2D`` or ``(x, y, theta)``.
            laser_offset: sensor pose in the robot frame.
            stamp: time of the scan in seconds (default ``scan.stamp``); scans older than the last
                integrated one are dropped.

        Returns:
            True if the scan was integrated, False if it was dropped (with a ``BridgeWarning``).

        Raises:
            TypeError: ``scan`` is not a ``LaserScan``.
            ValueError: only with ``on_bad_input="raise"``, for the reasons a scan is dropped.
        """
        if not isinstance(scan, LaserScan):
            raise TypeError(f"LogOddsMap.integrate needs a LaserScan, got {type(scan).__name__}")
        try:
            scan.validate()
        except ValueError as err:
            return self._reject("invalid scan", str(err))
        try:
            pose = Pose2D.coerce(pose)
            laser_offset = Pose2D.coerce(laser_offset)
        except ValueError as err:
            return self._reject("bad pose", str(err))
        if not pose.is_finite():
            return self._reject("bad pose", f"pose is not finite: {pose}")
        if not laser_offset.is_finite() or math.hypot(laser_offset.x, laser_offset.y) > 100.0:
            return self._reject("bad pose", f"laser offset is not a plausible mounting: {laser_offset}")
        limit = self.config.max_abs_coord_m
        if abs(pose.x - self._anchor[0]) > limit or abs(pose.y - self._anchor[1]) > limit:
            return self._reject(
                "bad pose", f"pose {pose} is more than max_abs_coord_m = {limit:g} m from the origin"
            )
        stamp = scan.stamp if stamp is None else stamp
        try:
            stamp = float(stamp)
        except (TypeError, ValueError):
            return self._reject("bad stamp", f"timestamp {stamp!r} is not a number")
        if not math.isfinite(stamp):
            return self._reject("bad stamp", f"timestamp is {stamp}")
        if self.last_stamp is not None and stamp < self.last_stamp:
            return self._reject(
                "time backwards",
                f"timestamp {stamp:.6f} s is before the last integrated {self.last_stamp:.6f} s",
            )
        why = self._check_jump(pose)
        if why is not None:
            return self._reject("pose jump", why)

        sensor = pose.compose(laser_offset)
        if self.log_odds.size == 0:
            self._initial_window(sensor)
        if not self._apply(scan, sensor):
            return False
        self.integrated += 1
        self.last_stamp, self.last_pose = stamp, pose
        return True

    def _beams(self, scan: LaserScan, sensor: Pose2D):
        """Start (lattice cell units) and end points of the beams to trace, and which end in a hit."""
        cfg = self.config
        hit, no_return = scan.classify()
        r = scan.ranges.astype(np.float64)
        limit = min(float(scan.range_max), cfg.max_range_m)
        clear = limit if cfg.no_return_clear_m is None else min(limit, cfg.no_return_clear_m)
        ends_in_hit = hit & (r <= limit)
        clears = no_return | (hit & (r > limit))
        used = ends_in_hit | (clears & (clear > 0))
        length = np.where(ends_in_hit, r, clear)[used]
        angle = sensor.theta + scan.beam_angles()[used]
        sx = (sensor.x - self._anchor[0]) / self.resolution
        sy = (sensor.y - self._anchor[1]) / self.resolution
        ex = sx + length * np.cos(angle) / self.resolution
        ey = sy + length * np.sin(angle) / self.resolution
        return sx, sy, ex, ey, ends_in_hit[used]

    def _apply(self, scan: LaserScan, sensor: Pose2D) -> bool:
        cfg = self.config
        sx, sy, ex, ey, is_hit = self._beams(scan, sensor)
        if ex.size == 0:
            return True  # nothing valid to learn from; not an error (e.g. every beam invalid)
        col_lo = int(math.floor(min(sx, ex.min())))
        col_hi = int(math.floor(max(sx, ex.max())))
        row_lo = int(math.floor(min(sy, ey.min())))
        row_hi = int(math.floor(max(sy, ey.max())))
        if cfg.grow:
            if not self._allocate((row_lo, row_hi), (col_lo, col_hi)):
                h = row_hi - row_lo + 1
                w = col_hi - col_lo + 1
                return self._reject(
                    "map too large",
                    f"growing the map to cover this scan would exceed max_cells = {cfg.max_cells} "
                    f"(scan window {h} x {w} cells, map {self.shape[0]} x {self.shape[1]})",
                )
        h, w = self.log_odds.shape
        # Clip the scan's window to the grid (a fixed window may see only part of it).
        win_r0, win_c0 = max(row_lo, self._row0), max(col_lo, self._col0)
        win_r1, win_c1 = min(row_hi, self._row0 + h - 1), min(col_hi, self._col0 + w - 1)
        if win_r0 > win_r1 or win_c0 > win_c1:
            return self._reject("outside window", "scan lies entirely outside the fixed map window")
        clipped = (win_r0, win_c0, win_r1, win_c1) != (row_lo, col_lo, row_hi, col_hi)
        wh, ww = win_r1 - win_r0 + 1, win_c1 - win_c0 + 1

        # Ragged samples: beam b gets m_b + 1 points at t = k / m_b, spaced at most 1 - 1e-6 / m_b cells
        # apart along its major axis, a margin far above float rounding, so no cell can be skipped.
        dx, dy = ex - sx, ey - sy
        m = (np.floor(np.maximum(np.abs(dx), np.abs(dy)) + 1e-6) + 1.0).astype(np.int64)
        counts = m + 1
        beam = np.repeat(np.arange(m.size), counts)
        first = np.cumsum(counts) - counts
        t = (np.arange(beam.size) - first[beam]) / m[beam]
        rows = np.floor(sy + t * dy[beam]).astype(np.int64) - win_r0
        cols = np.floor(sx + t * dx[beam]).astype(np.int64) - win_c0
        hit_rows = np.floor(ey[is_hit]).astype(np.int64) - win_r0
        hit_cols = np.floor(ex[is_hit]).astype(np.int64) - win_c0
        # A hit beam's last sample is its hit cell; it is not free space.
        last = first + m
        keep = np.ones(beam.size, bool)
        keep[last[is_hit]] = False
        rows, cols = rows[keep], cols[keep]
        if clipped:
            inside = (rows >= 0) & (rows < wh) & (cols >= 0) & (cols < ww)
            rows, cols = rows[inside], cols[inside]
            inside = (hit_rows >= 0) & (hit_rows < wh) & (hit_cols >= 0) & (hit_cols < ww)
            hit_rows, hit_cols = hit_rows[inside], hit_cols[inside]

        free = np.zeros((wh, ww), bool)
        free[rows, cols] = True
        occupied = np.zeros((wh, ww), bool)
        occupied[hit_rows, hit_cols] = True
        free &= ~occupied
        window = self.log_odds[
            win_r0 - self._row0 : win_r1 - self._row0 + 1, win_c0 - self._col0 : win_c1 - self._col0 + 1
        ]
        window[free] = np.maximum(window[free] + np.float32(cfg.l_miss), np.float32(cfg.l_min))
        window[occupied] = np.minimum(window[occupied] + np.float32(cfg.l_hit), np.float32(cfg.l_max))
        return True

    # ------------------------------------------------------------------ export

    def probabilities(self) -> np.ndarray:
        """float32[H, W]: occupancy probability of every cell (0.5 = never observed)."""
        return (1.0 / (1.0 + np.exp(-self.log_odds))).astype(np.float32)

    def classify(self, log_odds: np.ndarray | None = None) -> np.ndarray:
        """int8[H, W] belief codes (UNKNOWN -1, FREE 0, OCCUPIED 100) of ``log_odds`` (default the map)."""
        lo = self.log_odds if log_odds is None else log_odds
        grid = np.full(lo.shape, UNKNOWN, np.int8)
        grid[lo <= self._l_free] = FREE
        grid[lo >= self._l_occ] = OCCUPIED
        return grid

    def to_occupancy_grid(self) -> tuple[np.ndarray, float, tuple[float, float, float]]:
        """``(int8[H, W] grid of -1/0/100, resolution m, origin (x, y, yaw))``, as nav_msgs/OccupancyGrid.

        Row 0 is the lowest y; the origin is the lower-left corner of cell (0, 0) with yaw 0.
        """
        ox, oy = self.origin
        return self.classify(), self.resolution, (ox, oy, 0.0)

    def window(self, origin_xy, shape: tuple[int, int]) -> tuple[np.ndarray, tuple[float, float]]:
        """A fixed-shape int8 crop (UNKNOWN outside the map)
        whose corner is ``origin_xy`` snapped to the lattice.

        Returns ``(int8[shape] grid, (x, y) of its lower-left corner)``: e.g. a square window
        around the robot for code that needs a static grid shape.
        """
        rows, cols = int(shape[0]), int(shape[1])
        if rows <= 0 or cols <= 0:
            raise ValueError(f"window shape must be positive, got {shape}")
        # a corner given on the lattice must not fall one cell short by rounding
        c0 = int(math.floor((float(origin_xy[0]) - self._anchor[0]) / self.resolution + 1e-6))
        r0 = int(math.floor((float(origin_xy[1]) - self._anchor[1]) / self.resolution + 1e-6))
        out = np.full((rows, cols), UNKNOWN, np.int8)
        h, w = self.log_odds.shape
        a_r0, a_c0 = max(r0, self._row0), max(c0, self._col0)
        a_r1, a_c1 = min(r0 + rows, self._row0 + h), min(c0 + cols, self._col0 + w)
        if a_r0 < a_r1 and a_c0 < a_c1:
            out[a_r0 - r0 : a_r1 - r0, a_c0 - c0 : a_c1 - c0] = self.classify(
                self.log_odds[a_r0 - self._row0 : a_r1 - self._row0, a_c0 - self._col0 : a_c1 - self._col0]
            )
        return out, (self._anchor[0] + c0 * self.resolution, self._anchor[1] + r0 * self.resolution)

    def save_map_server(self, path_yaml) -> tuple:
        """Write the map as a ROS ``map_server`` YAML + PGM pair (atomically); returns their paths."""
        from jaxplore.bridge.mapfile import save_map_server

        grid, resolution, origin = self.to_occupancy_grid()
        return save_map_server(path_yaml, grid, resolution, origin)
