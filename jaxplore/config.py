"""Configuration of the whole pipeline: frozen, hashable dataclasses.

Every config is a frozen dataclass, so it can be passed to ``jax.jit`` as a static argument and
used as a dictionary key. Every number the paper gives (Niroui et al., RA-L 2019) is a field
whose default is the paper's value; every choice the paper leaves open is a field too, and its
docstring says what was chosen and why.

Each layer of the pipeline owns one config class here; ``EnvConfig`` nests them all.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from jaxplore.validation import is_finite_real, require, require_fields


def _check_length(name: str, value) -> None:
    """A length in metres must be a finite number > 0."""
    require(is_finite_real(value) and value > 0, f"{name} must be a finite length > 0 m, got {value!r}")


def _check_resolution(where: str, resolution) -> None:
    require(
        is_finite_real(resolution) and resolution > 0,
        f"{where}: resolution must be a finite cell size > 0 m, got {resolution!r}",
    )


@dataclass(frozen=True)
class SensorConfig:
    """A planar laser scanner. Defaults: Hokuyo URG-04LX (the paper's real-robot sensor).

    Beam ``i`` (of ``num_beams``) points at ``yaw + angle_offset_rad - fov/2 + i * increment``
    counter-clockwise, where ``increment = decimation * fov / (n_beams - 1)`` for a sector scanner and
    ``fov / n_beams`` for a full circle (so a 360-degree scan does not repeat its first beam).

    Attributes:
        fov_deg: field of view in degrees (URG-04LX: 240).
        n_beams: beams of the real device over the field of view (URG-04LX: 682).
        decimation: simulate every ``decimation``-th beam only, for speed (4 gives 171 beams).
        range_min_m: shortest valid range in metres; shorter readings are invalid (REP 117).
        range_max_m: longest range in metres; nothing hit within it means "no return" (``inf``).
        noise_std_m: standard deviation of Gaussian range noise in metres (0 = noise-free).
        dropout_prob: probability that a beam returns ``NaN`` (an invalid reading).
        range_bias_m: additive range bias in metres (a calibration parameter, 0 for an ideal laser).
        range_scale: multiplicative range scale (a calibration parameter, 1 for an ideal laser).
        angle_offset_rad: angular mounting offset of the scanner in radians.
        mount_x_m: forward mounting offset of the scanner from the robot centre, metres.
        mount_y_m: leftward mounting offset of the scanner from the robot centre, metres.
        step_fraction: ray-march step as a fraction of the grid cell (0.5 = half a cell).
    """

    fov_deg: float = 240.0
    n_beams: int = 682
    decimation: int = 1
    range_min_m: float = 0.02
    range_max_m: float = 5.6
    noise_std_m: float = 0.0
    dropout_prob: float = 0.0
    range_bias_m: float = 0.0
    range_scale: float = 1.0
    angle_offset_rad: float = 0.0
    mount_x_m: float = 0.0
    mount_y_m: float = 0.0
    step_fraction: float = 0.5

    def __post_init__(self):
        require(0.0 < self.fov_deg <= 360.0, f"SensorConfig.fov_deg must be in (0, 360], got {self.fov_deg}")
        require(self.n_beams >= 2, f"SensorConfig.n_beams must be >= 2, got {self.n_beams}")
        require(self.decimation >= 1, f"SensorConfig.decimation must be >= 1, got {self.decimation}")
        require(
            0.0 <= self.range_min_m < self.range_max_m,
            f"SensorConfig needs 0 <= range_min_m < range_max_m, got {self.range_min_m}, {self.range_max_m}",
        )
        require(self.noise_std_m >= 0.0, f"SensorConfig.noise_std_m must be >= 0, got {self.noise_std_m}")
        require(
            0.0 <= self.dropout_prob < 1.0,
            f"SensorConfig.dropout_prob must be in [0, 1), got {self.dropout_prob}",
        )
        require(self.range_scale > 0.0, f"SensorConfig.range_scale must be > 0, got {self.range_scale}")
        require(
            0.0 < self.step_fraction <= 1.0,
            f"SensorConfig.step_fraction must be in (0, 1], got {self.step_fraction}",
        )

    @property
    def full_circle(self) -> bool:
        return self.fov_deg >= 360.0

    @property
    def num_beams(self) -> int:
        """Number of simulated beams after decimation."""
        return (self.n_beams - 1) // self.decimation + 1

    @property
    def angle_increment_rad(self) -> float:
        """Angle between two simulated beams, radians."""
        fov = math.radians(self.fov_deg)
        per_beam = fov / self.n_beams if self.full_circle else fov / (self.n_beams - 1)
        return per_beam * self.decimation

    def beam_angles(self) -> np.ndarray:
        """float32[num_beams]: beam angles in the robot frame, radians, counter-clockwise."""
        start = -math.radians(self.fov_deg) / 2.0 + self.angle_offset_rad
        return (start + np.arange(self.num_beams) * self.angle_increment_rad).astype(np.float32)

    @classmethod
    def hokuyo_urg04lx(cls, decimation: int = 1, **overrides) -> "SensorConfig":
        """The URG-04LX (240 deg, 682 beams, 0.02-5.6 m); ``decimation=4`` gives 171 beams."""
        return cls(decimation=decimation, **overrides)

    @classmethod
    def lidar_360(cls, n_beams: int = 360, range_max_m: float = 5.6, **overrides) -> "SensorConfig":
        """A 360-degree scanner (one beam a degree by default)."""
        return cls(fov_deg=360.0, n_beams=n_beams, range_max_m=range_max_m, **overrides)

    @classmethod
    def preset(cls, name: str, decimation: int = 1) -> "SensorConfig":
        """A named sensor (``SENSOR_PRESETS``), simulating every ``decimation``-th beam.

        ``"hokuyo"``: the URG-04LX of the paper's robot (240 deg, 682 beams, 5.6 m);
        ``"lidar360"``: 360 deg, 720 beams, 8 m, the common setting of learned-exploration papers
        on the dungeon maps (decimation 4 gives 180 beams, one every 2 degrees).
        """
        if name == "hokuyo":
            return cls.hokuyo_urg04lx(decimation=decimation)
        if name == "lidar360":
            return cls.lidar_360(n_beams=720, range_max_m=8.0, decimation=decimation)
        raise ValueError(f"unknown sensor preset {name!r}; known: {list(SENSOR_PRESETS)}")


SENSOR_PRESETS = ("hokuyo", "lidar360")


@dataclass(frozen=True)
class WorldConfig:
    """Random cluttered USAR-like worlds (the paper does not say how its clutter was made).

    Rooms come from a recursive split of the square into rectangles (binary space partition) with
    wall segments between them (some splits carve a corridor) and doorways cut into every wall;
    some walls have collapse gaps; clutter is boxes of varied size and orientation plus rubble blobs
    (unions of discs), placed at random but never in a doorway. See ``jaxplore.sim.worlds.generator``.

    Attributes:
        room_min_m: smallest side of a room the split may make, metres.
        wall_thickness_m: thickness of outer and interior walls, metres.
        door_width_m: width of a doorway, metres.
        max_splits: how many interior walls at most (a static bound: one wall per split).
        clutter_density: fraction of the free area that clutter tries to cover, in [0, 1).
        box_min_m: smallest side of a clutter box, metres.
        box_max_m: largest side of a clutter box, metres.
        rubble_radius_min_m: smallest rubble blob radius, metres.
        rubble_radius_max_m: largest rubble blob radius, metres.
        rubble_fraction: share of clutter that is rubble blobs rather than boxes.
        start_clearance_m: extra free clearance around the start pose beyond the robot radius.
        corridor_width_m: width of a corridor between two parallel walls, metres.
        corridor_prob: chance that a split of a large enough room carves a corridor (two parallel
            walls, each with a doorway) instead of a single wall.
        extra_door_prob: chance that a wall gets a second doorway (makes loops, as real buildings).
        door_clearance_m: clutter-free distance around a doorway (either side and past its edges),
            so clutter never blocks a doorway nor seals the space in front of it.
        breach_prob: chance that an interior wall has a collapse gap besides its doorways.
        breach_min_m: narrowest collapse gap, metres (narrower than the robot: seen, not passable).
        breach_max_m: widest collapse gap, metres.
        clutter_variation: each world's clutter density is ``clutter_density`` times a factor drawn
            uniformly in ``[1 - v, 1 + v]``.
        split_candidates: static number of positions tried per split (the first that blocks no
            existing doorway is used; the split is skipped if none does).
        start_tries: static cap on the start draws (flood fills) made to land in the largest region.
    """

    room_min_m: float = 3.0
    wall_thickness_m: float = 0.2
    door_width_m: float = 1.2
    max_splits: int = 24
    clutter_density: float = 0.06
    box_min_m: float = 0.3
    box_max_m: float = 1.5
    rubble_radius_min_m: float = 0.15
    rubble_radius_max_m: float = 0.6
    rubble_fraction: float = 0.4
    start_clearance_m: float = 0.1
    corridor_width_m: float = 1.6
    corridor_prob: float = 0.3
    extra_door_prob: float = 0.3
    door_clearance_m: float = 0.8
    breach_prob: float = 0.25
    breach_min_m: float = 0.3
    breach_max_m: float = 1.0
    clutter_variation: float = 0.5
    split_candidates: int = 8
    start_tries: int = 4

    def __post_init__(self):
        lengths = ("room_min_m", "wall_thickness_m", "door_width_m", "corridor_width_m")
        require_fields(self, lengths, "> 0", lambda v: v > 0)
        margins = ("start_clearance_m", "door_clearance_m", "max_splits")
        require_fields(self, margins, ">= 0", lambda v: v >= 0)
        require_fields(self, ("split_candidates", "start_tries"), ">= 1", lambda v: v >= 1)
        probabilities = ("corridor_prob", "extra_door_prob", "breach_prob")
        shares = ("clutter_variation", "rubble_fraction")
        require_fields(self, probabilities + shares, "in [0, 1]", lambda v: 0.0 <= v <= 1.0)
        require_fields(self, ("clutter_density",), "in [0, 1)", lambda v: 0.0 <= v < 1.0)
        require(0 < self.box_min_m <= self.box_max_m, "WorldConfig needs 0 < box_min_m <= box_max_m")
        require(
            0 < self.rubble_radius_min_m <= self.rubble_radius_max_m,
            "WorldConfig needs 0 < rubble_radius_min_m <= rubble_radius_max_m",
        )
        require(
            0 < self.breach_min_m <= self.breach_max_m, "WorldConfig needs 0 < breach_min_m <= breach_max_m"
        )


@dataclass(frozen=True)
class FrontierConfig:
    """Frontier detection, clustering into candidate locations, and their information gain.

    Every length is in metres, so one config gives the same candidates at any cell size (up to the
    rounding of a length to whole cells): the counts of cells are derived from the belief
    resolution by ``block_cells``, ``min_boundary_cells`` and ``max_points``.

    Attributes:
        k_max: static number of candidate slots (invalid slots are masked).
        kmeans_iters: Lloyd iterations of the JAX k-means.
        max_frontier_length_m: the frontier length the k-means points may cover, metres: there are
            ``max_points = ceil(max_frontier_length_m / link_m)`` static point slots, one per
            frontier block (an axis-aligned boundary puts about one block per ``link_m`` of its
            length), each weighted by its frontier cells; beyond that a uniform random subset of
            the blocks is used. 204.8 m = 512 blocks of 0.4 m; must give ``max_points >= k_max``.
        gain_radius_m: radius around a candidate in which unknown cells count as its gain g;
            ``None`` = the sensor's ``range_max_m`` (what one scan from there could reveal at most).
        min_cluster_length_m: boundaries shorter than this are dropped as noise, metres (0.3 m =
            3 cells of 0.1 m). A *length*, not an area: a boundary is a curve one cell thick, so its
            frontier cell count times the resolution is its length at any cell size, while its
            area (count times the resolution squared) doubles when the cells double in side and
            a threshold on it would keep at 0.2 m boundaries it drops at 0.1 m.
        link_m: side of the frontier blocks, metres (0.4 m = 4 cells of 0.1 m): the k-means points,
            and the grid on which boundaries are labelled (pieces closer than about one block are
            one boundary). ``block_cells(resolution) = max(1, round(link_m / resolution))``.
        kmeans_inits: k-means starts per decision: one seeded per boundary plus ``kmeans_inits - 1``
            greedy k-means++ restarts with the same k (run on a random subset of at most 256
            points); the start with the lowest within-cluster inertia is refined on all points.
        neighbourhood: 4 = a frontier cell is a free cell with an unknown edge neighbour (default);
            8 = also a corner neighbour (the paper's 3 x 3 dilation). Under 8, wall corners whose
            unknown interior shows diagonally stay frontiers that no scan can ever clear, and the
            end of an episode is spent visiting them (``jaxplore.sim.frontiers.frontier_mask``).
    """

    k_max: int = 32
    kmeans_iters: int = 10
    max_frontier_length_m: float = 204.8
    gain_radius_m: float | None = None
    min_cluster_length_m: float = 0.3
    link_m: float = 0.4
    kmeans_inits: int = 5
    neighbourhood: int = 4

    def __post_init__(self):
        require_fields(self, ("k_max", "kmeans_iters", "kmeans_inits"), ">= 1", lambda v: v >= 1)
        for name in ("link_m", "min_cluster_length_m", "max_frontier_length_m"):
            _check_length(f"FrontierConfig.{name}", getattr(self, name))
        require(
            self.max_points >= self.k_max,
            f"FrontierConfig.max_frontier_length_m = {self.max_frontier_length_m} m gives {self.max_points} "
            f"k-means points of link_m = {self.link_m} m, fewer than k_max = {self.k_max} (needs at least "
            f"{self.k_max * self.link_m:g} m)",
        )
        require(
            self.gain_radius_m is None or self.gain_radius_m > 0,
            "FrontierConfig.gain_radius_m must be > 0 or None",
        )
        require(
            self.neighbourhood in (4, 8),
            f"FrontierConfig.neighbourhood must be 4 or 8, got {self.neighbourhood}",
        )

    @property
    def max_points(self) -> int:
        """Static number of k-means point slots, ``ceil(max_frontier_length_m / link_m)`` (any resolution)."""
        # The small slack keeps a length that is a whole number of blocks in float (204.8 / 0.4
        # = 511.99999999999994 or 512.0000000000001) at that number.
        return max(1, math.ceil(self.max_frontier_length_m / self.link_m * (1.0 - 1e-9)))

    def block_cells(self, resolution: float) -> int:
        """Cells per side of a frontier block at ``resolution`` m: ``max(1, round(link_m / resolution))``."""
        _check_resolution("FrontierConfig.block_cells", resolution)
        return max(1, int(round(self.link_m / float(resolution))))

    def min_boundary_cells(self, resolution: float) -> float:
        """The noise threshold in frontier cells at ``resolution`` m: ``min_cluster_length_m / resolution``.

        A hair below the exact ratio, so a boundary exactly ``min_cluster_length_m`` long is kept
        whatever the float rounding of the division.
        """
        _check_resolution("FrontierConfig.min_boundary_cells", resolution)
        return self.min_cluster_length_m / float(resolution) * (1.0 - 1e-6)


@dataclass(frozen=True)
class PlanningConfig:
    """Path planning on the belief.

    Attributes:
        cell_m: planning-grid cell size in metres (a whole multiple of the belief resolution);
            ``None`` = plan exactly on the belief grid. A coarser grid is conservative: a planning
            cell is passable only if every belief cell it covers is passable, and distances are
            upper bounds (``jaxplore.sim.planning.distance_field_coarse``, ``plan_field``).
        inflation_m: occupied cells are inflated by this radius; ``None`` = the robot radius.
            Unknown cells are impassable but not inflated (``jaxplore.sim.planning.passable``).
        max_sweeps: static cap on the sweeps of the wavefront (it stops earlier when converged).
    """

    cell_m: float | None = None
    inflation_m: float | None = None
    max_sweeps: int = 4096

    def __post_init__(self):
        require(self.cell_m is None or self.cell_m > 0, "PlanningConfig.cell_m must be > 0 or None")
        require(
            self.inflation_m is None or self.inflation_m >= 0,
            "PlanningConfig.inflation_m must be >= 0 or None",
        )
        require(self.max_sweeps >= 1, "PlanningConfig.max_sweeps must be >= 1")


@dataclass(frozen=True)
class ObservationConfig:
    """The 3 x 64 x 64 network input (paper, section III-B1).

    Attributes:
        size: side of the square observation image (64).
        region_m: side of one region of the vote, metres (1.0 m = the paper's 10 cells of 0.1 m),
            so the picture of a map is the same at any cell size; it must be a whole multiple of
            the belief resolution (``cells_per_region``).
        w_open, w_occupied, w_unknown: weights of the region vote (0.08, 0.9, 0.02).
        value_free, value_unknown, value_occupied: how channel 0 encodes each class (the paper does
            not say; unknown sits halfway between free 0 and occupied 1).
    """

    size: int = 64
    region_m: float = 1.0
    w_open: float = 0.08
    w_occupied: float = 0.9
    w_unknown: float = 0.02
    value_free: float = 0.0
    value_unknown: float = 0.5
    value_occupied: float = 1.0

    def __post_init__(self):
        require(self.size >= 1, "ObservationConfig.size must be >= 1")
        _check_length("ObservationConfig.region_m", self.region_m)

    def cells_per_region(self, resolution: float) -> int:
        """Belief cells per region side at ``resolution`` m, ``region_m / resolution``.

        Raises ``ValueError`` unless ``region_m`` is a whole multiple of the resolution (within
        1e-6 relative): a region of a fractional number of cells would change the picture.
        """
        _check_resolution("ObservationConfig.cells_per_region", resolution)
        ratio = self.region_m / float(resolution)
        cells = int(round(ratio))
        require(
            cells >= 1 and abs(ratio - cells) <= 1e-6 * ratio,
            f"ObservationConfig.region_m = {self.region_m} m must be a "
            f"whole multiple of the belief resolution {resolution} m",
        )
        return cells


@dataclass(frozen=True)
class EnvConfig:
    """The decision-level exploration environment, and the world it runs in.

    Attributes:
        size_m: side of the square world in metres (training: 40).
        resolution_m: belief and ground-truth cell size in metres.
        robot_radius_m: robot radius (Turtlebot 2: 0.18 m).
        i_max: decisions per episode at most (paper: 30 for training).
        scan_spacing_m: the robot scans every this many metres of travel, and on arrival.
        max_scans_per_step: static cap on scans during one decision (the drive stops there).
        coverage_done: exploration counts as finished above this coverage.
        horizon_factor: the reward's distance horizon D_h = horizon_factor * size_m (paper: "set by
            the environment size").
        visited_radius_m: frontier cells this close to where the robot stopped and scanned are
            treated as unobservable (see ``jaxplore.sim.env``).
        sensor, world, frontier, planning, observation: the nested configs.
    """

    size_m: float = 40.0
    resolution_m: float = 0.1
    robot_radius_m: float = 0.18
    i_max: int = 30
    scan_spacing_m: float = 0.5
    max_scans_per_step: int = 64
    coverage_done: float = 0.99
    horizon_factor: float = 5.0
    visited_radius_m: float = 0.3
    sensor: SensorConfig = field(default_factory=SensorConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    frontier: FrontierConfig = field(default_factory=FrontierConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)

    def __post_init__(self):
        positive = ("size_m", "resolution_m", "scan_spacing_m", "horizon_factor")
        require_fields(self, positive, "> 0", lambda v: v > 0)
        require_fields(self, ("robot_radius_m", "visited_radius_m"), ">= 0", lambda v: v >= 0)
        require_fields(self, ("i_max", "max_scans_per_step"), ">= 1", lambda v: v >= 1)
        require(
            0.0 < self.coverage_done <= 1.0,
            f"EnvConfig.coverage_done must be in (0, 1], got {self.coverage_done}",
        )
        require(
            self.grid_cells >= 8,
            f"EnvConfig: a {self.size_m} m world at {self.resolution_m} m is under 8 cells a side",
        )

    @property
    def grid_cells(self) -> int:
        """Cells per side of the square grid."""
        return int(round(self.size_m / self.resolution_m))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.grid_cells, self.grid_cells)

    @property
    def horizon_m(self) -> float:
        """The reward's distance horizon D_h in metres."""
        return self.horizon_factor * self.size_m

    def replace(self, **changes) -> "EnvConfig":
        return dataclasses.replace(self, **changes)

    @classmethod
    def paper(cls, **overrides) -> "EnvConfig":
        """The paper's training setting with the 171-beam decimated Hokuyo used for speed."""
        overrides.setdefault("sensor", SensorConfig.hokuyo_urg04lx(decimation=4))
        return cls(**overrides)


# ------------------------------------------------------------------------ old config files
# Fields that were counts of cells before every length became metric: (section, old key, new key).
_CELL_FIELDS = (
    ("frontier", "link_cells", "link_m"),
    ("frontier", "min_cluster_cells", "min_cluster_length_m"),
    ("observation", "region_cells", "region_m"),
)


def _metres(value: float) -> float:
    """A converted length without the float noise of the product (4 * 0.2 -> 0.8, not 0.8000000000000002)."""
    return float(round(float(value), 9))


def _renamed(section: dict, old: str, new: str, value) -> dict:
    """``section`` with key ``old`` replaced by ``new: value``
    in the same place (a YAML dump keeps its order)."""
    return {(new if k == old else k): (value if k == old else v) for k, v in section.items()}


def upgrade_env_dict(env: dict) -> tuple[dict, list[str]]:
    """An ``EnvConfig`` dict written when lengths were counts of cells, in today's metric fields.

    Converts, using the dict's own ``resolution_m`` (the ``EnvConfig`` default when it has none):
    ``frontier.link_cells`` -> ``link_m`` (cells x resolution), ``frontier.min_cluster_cells`` ->
    ``min_cluster_length_m`` (cells x resolution), ``observation.region_cells`` -> ``region_m``
    (cells x resolution) and ``frontier.max_frontier_points`` (a number of blocks) ->
    ``max_frontier_length_m`` = points x the converted dict's ``link_m`` (the current default when
    it has none), so ``FrontierConfig.max_points`` is the old number of points exactly. Only keys
    present are converted; a missing one takes today's (metric) default when the dict is loaded.
    Pure: ``env`` is not modified.

    Returns:
        ``(converted, notes)``: a new dict, and one human-readable line per converted field (empty
        when the dict needed nothing).

    Raises:
        ValueError: ``env`` is not a mapping, a section holds both an old and its new key, or an
            old count or the resolution is not a positive number.
    """
    if not isinstance(env, dict):
        raise ValueError(f"upgrade_env_dict: expected the env config as a dict, got {type(env).__name__}")
    out = copy.deepcopy(env)
    res = out.get("resolution_m", EnvConfig.resolution_m)
    where = f"resolution_m {res} m" + ("" if "resolution_m" in out else " (the default: the dict has none)")
    notes: list[str] = []

    def count(section: str, key: str):
        value = out[section][key]
        require(
            is_finite_real(value) and value >= 1,
            f"upgrade_env_dict: {section}.{key} must be a count of cells >= 1, got {value!r}",
        )
        return value

    def section_with(section: str, key: str) -> bool:
        return isinstance(out.get(section), dict) and key in out[section]

    converted = [(s, old, new) for s, old, new in _CELL_FIELDS if section_with(s, old)]
    if converted or section_with("frontier", "max_frontier_points"):
        _check_resolution("upgrade_env_dict", res)
    for section, old, new in converted:
        require(
            new not in out[section], f"upgrade_env_dict: {section} has both the old {old} and the new {new}"
        )
        cells = count(section, old)
        out[section] = _renamed(out[section], old, new, _metres(cells * res))
        notes.append(
            f"{section}.{old} = {cells} cells at {where} -> {section}.{new} = {out[section][new]:g} m"
        )
    if section_with("frontier", "max_frontier_points"):
        require(
            "max_frontier_length_m" not in out["frontier"],
            "upgrade_env_dict: frontier has both the old "
            "max_frontier_points and the new max_frontier_length_m",
        )
        points = count("frontier", "max_frontier_points")
        link_m = out["frontier"].get("link_m", FrontierConfig.link_m)
        length = _metres(points * link_m)
        out["frontier"] = _renamed(out["frontier"], "max_frontier_points", "max_frontier_length_m", length)
        notes.append(
            f"frontier.max_frontier_points = {points} blocks of {link_m:g} m -> "
            f"frontier.max_frontier_length_m = {length:g} m (still {points} points)"
        )
    return out, notes


def apply_override(sections: dict[str, dict], assignment: str) -> None:
    """Apply one ``SECTION.FIELD[.SUBFIELD...]=VALUE`` to nested config dicts, in place.

    ``sections`` maps section names (e.g. ``"env"``, ``"train"``) to the dicts they edit; VALUE
    is read as YAML (``0.95``, ``true``, ``[1, 2]``, ``lidar``). Unknown fields are left to the
    strict config builder, which names them; a malformed assignment or an unknown section is a
    ValueError here.
    """
    import yaml

    key, eq, raw = assignment.partition("=")
    if not eq or "." not in key:
        raise ValueError(
            f"--set expects SECTION.FIELD=VALUE with SECTION one of {sorted(sections)}, got {assignment!r}"
        )
    section, *path = key.strip().split(".")
    target = sections.get(section)
    if target is None:
        raise ValueError(f"--set section must be one of {sorted(sections)}, got {section!r}")
    for part in path[:-1]:
        target = target.setdefault(part, {})
        if not isinstance(target, dict):
            raise ValueError(f"--set {key}: {part} is not a section")
    target[path[-1]] = yaml.safe_load(raw)
