"""The numpy log-odds mapper of the robot bridge, its export, and its robustness to bad input."""

import math
import os
import warnings

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxplore.bridge import (
    BridgeWarning,
    LaserScan,
    LogOddsConfig,
    LogOddsMap,
    Pose2D,
    read_log,
    save_map_server,
)
from jaxplore.bridge.mapfile import save_png
from jaxplore.sim.grid import FREE, OCCUPIED, UNKNOWN

RES = 0.05


def scan_of(ranges, angle_min=0.0, increment=0.1, range_min=0.02, range_max=5.6, stamp=0.0):
    ranges = np.atleast_1d(np.asarray(ranges, np.float32))
    return LaserScan(
        angle_min=angle_min,
        angle_max=angle_min + (ranges.size - 1) * increment,
        angle_increment=increment,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges,
        stamp=stamp,
    )


def fixed_map(width=2.0, height=1.0, **kw):
    return LogOddsMap(grow=False, size_m=(width, height), origin_xy=(0.0, 0.0), **kw)


def cells(mask):
    return set(map(tuple, np.argwhere(mask).tolist()))


# ----------------------------------------------------------------------------- beam geometry


def test_single_beam_hand_worked():
    m = fixed_map()
    assert m.integrate(scan_of([1.0]), Pose2D(0.025, 0.025, 0.0))
    cfg = m.config
    expected = np.zeros((20, 40), np.float32)
    expected[0, :20] = cfg.l_miss  # cells x in [0, 1.0) along row 0
    expected[0, 20] = cfg.l_hit  # the end point (1.025, 0.025)
    np.testing.assert_array_equal(m.log_odds, expected)
    grid, res, origin = m.to_occupancy_grid()
    assert res == RES and origin == (0.0, 0.0, 0.0)
    assert grid[0, 20] == OCCUPIED and (grid[0, :20] == UNKNOWN).all()  # one miss is not yet "free"
    for _ in range(3):
        m.integrate(scan_of([1.0]), Pose2D(0.025, 0.025, 0.0))
    grid, _, _ = m.to_occupancy_grid()
    assert (grid[0, :20] == FREE).all() and grid[0, 20] == OCCUPIED
    assert (grid[1:] == UNKNOWN).all() and (grid[0, 21:] == UNKNOWN).all()


def supercover(start, end, res, origin):
    """Every cell (row, col) a segment touches, exactly (the independent reference).

    The segment is cut at each crossing of a grid line; the midpoint of every piece names a cell
    it passes through, and each crossing point, nudged by 1e-9 m either way, names the cells that
    meet there (a beam through a corner touches them all).
    """
    (x0, y0), (x1, y1) = np.subtract(start, origin), np.subtract(end, origin)
    ts = [0.0, 1.0]
    for a, b in ((x0, x1), (y0, y1)):
        if b != a:
            lines = np.arange(math.ceil(min(a, b) / res), math.floor(max(a, b) / res) + 1) * res
            ts.extend(((lines - a) / (b - a)).tolist())
    ts = np.unique(np.clip(ts, 0.0, 1.0))
    points = np.concatenate([0.5 * (ts[1:] + ts[:-1]), ts])
    x = x0 + points * (x1 - x0)
    y = y0 + points * (y1 - y0)
    out = set()
    for ex in (-1e-9, 1e-9):
        for ey in (-1e-9, 1e-9):
            rows = np.floor((y + ey) / res).astype(int)
            cols = np.floor((x + ex) / res).astype(int)
            out |= set(zip(rows.tolist(), cols.tolist()))
    return out


@settings(max_examples=25, deadline=None)
@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
    st.floats(0.03, 5.5),
    st.booleans(),
)
def test_beam_cells_against_dense_sampling(x, y, theta, angle, r, no_return):
    m = LogOddsMap(growth_margin_m=0.5)
    scan = scan_of([np.inf if no_return else r], angle_min=angle)
    assert m.integrate(scan, Pose2D(x, y, theta))
    length = 5.6 if no_return else float(np.float32(r))  # ranges are float32, range_max a float
    end = (x + length * math.cos(theta + angle), y + length * math.sin(theta + angle))
    ox, oy = m.origin
    grid_rc = lambda mask: {(r_ + round(oy / RES), c + round(ox / RES)) for r_, c in cells(mask)}
    free = grid_rc(m.log_odds < 0)
    hit = grid_rc(m.log_odds > 0)
    touched = supercover((x, y), end, RES, (0.0, 0.0))
    if no_return:
        assert hit == set()
    else:
        assert len(hit) == 1 and hit <= supercover(end, end, RES, (0.0, 0.0))  # the end point's cell
    assert free <= touched - hit  # only cells the beam really crosses
    # an 8-connected line: at least one cell per step along its major axis
    major = max(abs(end[0] - x), abs(end[1] - y)) / RES
    assert len(free) + len(hit) >= math.floor(major)


def test_rep117_beams_in_the_mapper():
    m = fixed_map(4.0, 4.0, no_return_clear_m=None)
    pose = Pose2D(2.025, 2.025, 0.0)
    # invalid beams (NaN, -inf, below range_min, negative) change nothing at all
    assert m.integrate(scan_of([np.nan, -np.inf, 0.01, -1.0], increment=0.5), pose)
    assert not m.log_odds.any()
    # a no-return beam clears up to range_max (1.0 here) and marks nothing
    assert m.integrate(scan_of([np.inf, 7.0], angle_min=0.0, increment=math.pi, range_max=1.0), pose)
    assert (m.log_odds <= 0).all()
    free = m.log_odds < 0
    assert free[40, 40:61].all() and not free[40, 62:].any()  # +x beam to x = 3.025
    assert free[40, 20:41].all() and not free[40, :19].any()  # 7.0 > range_max: also a no-return


def test_no_return_clearing_is_capped():
    m = fixed_map(20.0, 1.0)  # default no_return_clear_m = 10 m
    m.integrate(scan_of([np.inf], range_max=81.83), Pose2D(0.025, 0.025, 0.0))
    free_cols = np.flatnonzero(m.log_odds[0] < 0)
    assert free_cols.max() == 200  # x = 10.025 m
    m2 = fixed_map(20.0, 1.0, max_range_m=3.0)
    m2.integrate(scan_of([8.0], range_max=81.83), Pose2D(0.025, 0.025, 0.0))
    assert np.flatnonzero(m2.log_odds[0] < 0).max() == 60  # cleared to x = 3.025 m only
    assert not (m2.log_odds > 0).any()  # a hit beyond max_range_m marks nothing


def test_one_update_per_cell_per_scan_and_hits_win():
    m = fixed_map(4.0, 4.0)
    pose = Pose2D(0.025, 2.025, 0.0)
    # 21 beams fanned over 2 degrees: all cross the sensor's neighbourhood
    assert m.integrate(scan_of(np.full(21, 3.0), angle_min=-0.0175, increment=0.00175), pose)
    cfg = m.config
    assert set(np.unique(m.log_odds)) <= {0.0, np.float32(cfg.l_miss), np.float32(cfg.l_hit)}
    # beam 0 ends in a cell that beam 1 passes through: the hit wins
    m = fixed_map(4.0, 4.0)
    assert m.integrate(scan_of([1.0, 2.0], angle_min=0.0, increment=1e-4), Pose2D(0.025, 0.025, 0.0))
    assert m.log_odds[0, 20] == np.float32(cfg.l_hit)


def test_clamping():
    m = fixed_map()
    for i in range(30):
        m.integrate(scan_of([1.0], stamp=i), Pose2D(0.025, 0.025, 0.0))
    cfg = m.config
    assert m.log_odds[0, 20] == np.float32(cfg.l_max)
    assert m.log_odds[0, 5] == np.float32(cfg.l_min)


# ----------------------------------------------------------------------------- extent


def trajectory_scans(n=25, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        pose = Pose2D(0.4 * i, 0.2 * math.sin(i / 3), 0.3 * i)
        ranges = rng.uniform(0.3, 6.0, size=90).astype(np.float32)
        ranges[rng.random(90) < 0.1] = np.inf
        out.append((scan_of(ranges, angle_min=-math.pi / 2, increment=math.pi / 89, stamp=float(i)), pose))
    return out


def test_growing_map_equals_a_big_fixed_map():
    # same lattice anchor: cell boundaries then come from the very same float arithmetic
    grow = LogOddsMap(growth_margin_m=1.0, origin_xy=(-20.0, -20.0))
    big = LogOddsMap(grow=False, origin_xy=(-20.0, -20.0), size_m=(50.0, 40.0))
    shapes = set()
    for scan, pose in trajectory_scans():
        assert grow.integrate(scan, pose) and big.integrate(scan, pose)
        shapes.add(grow.shape)
    assert len(shapes) > 1  # it did grow
    assert big.shape == (800, 1000)
    ox, oy = grow.origin
    r0, c0 = round((oy + 20.0) / RES), round((ox + 20.0) / RES)
    assert (ox / RES) == pytest.approx(round(ox / RES))  # the lattice is kept
    h, w = grow.shape
    np.testing.assert_array_equal(grow.log_odds, big.log_odds[r0 : r0 + h, c0 : c0 + w])
    assert np.count_nonzero(big.log_odds) == np.count_nonzero(grow.log_odds)


def test_fixed_window_clips_and_keeps_its_shape():
    small = LogOddsMap(grow=False, origin_xy=(-1.0, -1.0), size_m=(4.0, 3.0))
    big = LogOddsMap(origin_xy=(-1.0, -1.0))
    for scan, pose in trajectory_scans(10):
        small.integrate(scan, pose)
        big.integrate(scan, pose)
    assert small.shape == (60, 80)
    r0, c0 = round((-1.0 - big.origin[1]) / RES), round((-1.0 - big.origin[0]) / RES)
    np.testing.assert_array_equal(small.log_odds, big.log_odds[r0 : r0 + 60, c0 : c0 + 80])
    with pytest.warns(BridgeWarning, match="outside the fixed map window"):
        assert not small.integrate(scan_of([1.0], stamp=99.0), Pose2D(3.5, 3.5, 0.0))


def test_window_crop():
    m = LogOddsMap()
    for scan, pose in trajectory_scans(5):
        m.integrate(scan, pose)
    grid, res, (ox, oy, _) = m.to_occupancy_grid()
    crop, corner = m.window((ox - 1.0, oy + 0.5), (40, 60))
    assert corner == pytest.approx((ox - 1.0, oy + 0.5))
    assert crop.shape == (40, 60)
    assert (crop[:, :20] == UNKNOWN).all()
    np.testing.assert_array_equal(crop[:, 20:], grid[10:50, :40])


# ----------------------------------------------------------------------------- export


def read_map_server(path_yaml):
    """Independent reader: map_server semantics (trinary, negate 0) -> int8 grid, row 0 = lowest y."""
    meta = yaml.safe_load(path_yaml.read_text())
    data = (path_yaml.parent / meta["image"]).read_bytes()
    header = data.split(maxsplit=4)
    assert header[0] == b"P5"
    w, h, maxval = int(header[1]), int(header[2]), int(header[3])
    image = np.frombuffer(header[4][: w * h], np.uint8).reshape(h, w)
    p = (maxval - image.astype(float)) / maxval
    grid = np.full((h, w), -1, np.int8)
    grid[p > meta["occupied_thresh"]] = 100
    grid[p < meta["free_thresh"]] = 0
    return grid[::-1], meta


def test_map_server_round_trip(tmp_path):
    m = LogOddsMap()
    for lap in range(4):
        for scan, pose in trajectory_scans(8):
            assert m.integrate(scan, pose, stamp=lap * 10.0 + scan.stamp)
    grid, res, origin = m.to_occupancy_grid()
    assert {FREE, OCCUPIED, UNKNOWN} == set(np.unique(grid).tolist())
    path_yaml, path_pgm = m.save_map_server(tmp_path / "maps" / "floor.yaml")
    assert path_pgm == tmp_path / "maps" / "floor.pgm"
    back, meta = read_map_server(path_yaml)
    np.testing.assert_array_equal(back, grid)
    assert meta["resolution"] == res and meta["origin"] == list(origin)
    assert meta["negate"] == 0 and meta["mode"] == "trinary"
    assert sorted(p.name for p in (tmp_path / "maps").iterdir()) == ["floor.pgm", "floor.yaml"]


def test_image_row_zero_is_north(tmp_path):
    m = fixed_map(2.0, 2.0)
    m.integrate(scan_of([0.5], angle_min=math.pi / 2), Pose2D(1.025, 0.525, 0.0))  # hit at y = 1.025
    grid, _, _ = m.to_occupancy_grid()
    assert grid[20, 20] == OCCUPIED  # OccupancyGrid: row = floor(y / res)
    save_map_server(tmp_path / "m.yaml", grid, RES)
    data = (tmp_path / "m.pgm").read_bytes()
    image = np.frombuffer(data[-40 * 40 :], np.uint8).reshape(40, 40)
    assert image[40 - 1 - 20, 20] == 0  # flipped: image row 0 is the highest y
    save_png(tmp_path / "m.png", grid)
    from PIL import Image

    np.testing.assert_array_equal(np.array(Image.open(tmp_path / "m.png")), image)


def room_scans(width=6.0, height=4.0, n_beams=360):
    """Scans of a closed width x height m room (walls at x = 0, width and y = 0, height) from inside."""
    out = []
    angles = np.linspace(-math.pi, math.pi, n_beams, endpoint=False)
    for i, (x, y) in enumerate([(1.0, 1.0), (3.0, 2.0), (5.0, 3.0), (4.5, 1.0), (1.5, 3.0)]):
        c, s = np.cos(angles), np.sin(angles)
        with np.errstate(divide="ignore"):
            tx = np.where(c > 0, (width - x) / c, np.where(c < 0, -x / c, np.inf))
            ty = np.where(s > 0, (height - y) / s, np.where(s < 0, -y / s, np.inf))
        ranges = np.minimum(tx, ty)
        scan = LaserScan(
            angle_min=-math.pi,
            angle_max=angles[-1],
            angle_increment=2 * math.pi / n_beams,
            range_min=0.02,
            range_max=10.0,
            ranges=ranges.astype(np.float32),
            stamp=float(i),
        )
        out.append((scan, Pose2D(x, y, 0.0)))
    return out


def test_world_loader_reads_the_export(tmp_path):
    """Our map_server export read back by the project's own world loader (jaxplore.sim.worlds)."""
    maps = pytest.importorskip("jaxplore.sim.worlds.maps")
    m = LogOddsMap()
    for _ in range(4):  # enough misses to make the room free
        for scan, pose in room_scans():
            m.integrate(scan, pose, stamp=m.integrated)
    grid, res, origin = m.to_occupancy_grid()
    assert (grid == FREE).sum() > 0.8 * (6.0 * 4.0) / RES**2
    path_yaml, _ = m.save_map_server(tmp_path / "room.yaml")
    data = maps.read_map(path_yaml)
    assert data.resolution_m == res and tuple(data.origin) == pytest.approx(origin)
    np.testing.assert_array_equal(data.occupied, grid != FREE)  # ground truth: not free = occupied
    world = maps.load_map(path_yaml, target_resolution_m=RES)
    occupied = np.asarray(world.occupied)
    h, w = grid.shape
    assert occupied.shape == (max(h, w),) * 2
    np.testing.assert_array_equal(occupied[:h, :w], grid != FREE)
    start = np.asarray(world.start)  # metres from the grid corner
    assert 0.0 < start[0] + origin[0] < 6.0 and 0.0 < start[1] + origin[1] < 4.0


def test_atomic_write_keeps_the_old_map_on_a_crash(tmp_path, monkeypatch):
    m = fixed_map()
    m.integrate(scan_of([1.0]), Pose2D(0.025, 0.025, 0.0))
    path_yaml, path_pgm = m.save_map_server(tmp_path / "m.yaml")
    before = path_yaml.read_bytes(), path_pgm.read_bytes()
    m.integrate(scan_of([1.5], stamp=1.0), Pose2D(0.025, 0.525, 0.0))

    def crash(src, dst):
        raise OSError("disk pulled")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="disk pulled"):
        m.save_map_server(tmp_path / "m.yaml")
    monkeypatch.undo()
    assert (path_yaml.read_bytes(), path_pgm.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pgm", "m.yaml"]


def test_export_rejects_bad_grids(tmp_path):
    with pytest.raises(ValueError, match="only hold -1, 0 and 100"):
        save_map_server(tmp_path / "x.yaml", np.array([[5]], np.int8), RES)
    with pytest.raises(ValueError, match="resolution"):
        save_map_server(tmp_path / "x.yaml", np.zeros((2, 2), np.int8), 0.0)
    with pytest.raises(ValueError, match=".yaml"):
        save_map_server(tmp_path / "x.pgm", np.zeros((2, 2), np.int8), RES)


# ----------------------------------------------------------------------------- robustness


def good_scan(stamp=0.0):
    return scan_of(np.full(10, 2.0), angle_min=-0.5, increment=0.1, stamp=stamp)


def broken(kind):
    s = good_scan(5.0)
    if kind == "length":
        s.ranges = np.ones(25, np.float32)
    elif kind == "zero increment":
        s.angle_increment = 0.0
    elif kind == "negative increment":
        s.angle_increment = -0.1
    elif kind == "empty":
        s.ranges = np.zeros(0, np.float32)
    elif kind == "nan range_max":
        s.range_max = float("nan")
    return s


BAD_INPUTS = {
    "nan pose": (lambda: (good_scan(5.0), Pose2D(float("nan"), 0.0, 0.0), {}), "not finite"),
    "inf pose": (lambda: (good_scan(5.0), Pose2D(0.0, 0.0, float("inf")), {}), "not finite"),
    "far pose": (lambda: (good_scan(5.0), Pose2D(3e6, 0.0, 0.0), {}), "max_abs_coord_m"),
    "length": (lambda: (broken("length"), Pose2D(), {}), "25 ranges"),
    "zero increment": (lambda: (broken("zero increment"), Pose2D(), {}), "angle_increment must be > 0"),
    "negative increment": (
        lambda: (broken("negative increment"), Pose2D(), {}),
        "angle_increment must be > 0",
    ),
    "empty": (lambda: (broken("empty"), Pose2D(), {}), "empty"),
    "nan range_max": (lambda: (broken("nan range_max"), Pose2D(), {}), "range_max"),
    "time backwards": (lambda: (good_scan(0.5), Pose2D(), {}), "before the last integrated"),
    "pose jump": (lambda: (good_scan(5.0), Pose2D(2000.0, 0.0, 0.0), {}), "jumped"),
    "bad offset": (
        lambda: (good_scan(5.0), Pose2D(), {"laser_offset": Pose2D(np.nan, 0, 0)}),
        "laser offset",
    ),
    "bad stamp": (lambda: (good_scan(5.0), Pose2D(), {"stamp": float("nan")}), "timestamp"),
    "pose shape": (lambda: (good_scan(5.0), (1.0, 2.0), {}), "pose must be"),
}


@pytest.mark.parametrize("kind", sorted(BAD_INPUTS))
def test_bad_input_is_dropped_with_a_warning_and_changes_nothing(kind):
    make, message = BAD_INPUTS[kind]
    m = LogOddsMap()
    assert m.integrate(good_scan(1.0), Pose2D())
    before = m.log_odds.copy(), m.origin, m.integrated
    scan, pose, kw = make()
    with pytest.warns(BridgeWarning, match=message):
        assert m.integrate(scan, pose, **kw) is False
    np.testing.assert_array_equal(m.log_odds, before[0])
    assert (m.origin, m.integrated) == before[1:]
    assert sum(m.dropped.values()) == 1
    # and with on_bad_input="raise" it is a ValueError naming the same problem
    strict = LogOddsMap(on_bad_input="raise")
    strict.integrate(good_scan(1.0), Pose2D())
    scan, pose, kw = make()
    with pytest.raises(ValueError, match=message):
        strict.integrate(scan, pose, **kw)


def test_wrong_types_are_a_type_error():
    with pytest.raises(TypeError, match="needs a LaserScan"):
        LogOddsMap().integrate(np.ones(10), Pose2D())


def test_jump_is_accepted_after_consistent_poses():
    m = LogOddsMap(jump_accept_after=3)
    m.integrate(good_scan(0.0), Pose2D())
    far = Pose2D(20.0, 0.0, 0.0)
    with pytest.warns(BridgeWarning, match="jumped"):
        assert not m.integrate(good_scan(1.0), far)
        assert not m.integrate(good_scan(2.0), far)
    with pytest.warns(BridgeWarning, match="relocalised"):
        assert m.integrate(good_scan(3.0), far)
    assert m.integrate(good_scan(4.0), Pose2D(20.1, 0.0, 0.0))


def test_growth_beyond_max_cells_is_dropped():
    m = LogOddsMap(max_cells=200_000, max_jump_m=None)
    assert m.integrate(good_scan(0.0), Pose2D())
    before = m.log_odds.copy()
    with pytest.warns(BridgeWarning, match="max_cells"):
        assert not m.integrate(good_scan(1.0), Pose2D(500.0, 500.0, 0.0))
    np.testing.assert_array_equal(m.log_odds, before)


def test_records_without_pose_are_dropped():
    from jaxplore.bridge import ScanRecord

    with pytest.warns(BridgeWarning, match="has no pose"):
        assert not LogOddsMap().integrate_record(ScanRecord(good_scan(), None, source="x.bag:/scan#3"))


def test_config_errors():
    with pytest.raises(ValueError, match="resolution_m"):
        LogOddsConfig(resolution_m=0.0)
    with pytest.raises(ValueError, match="needs size_m"):
        LogOddsConfig(grow=False)
    with pytest.raises(ValueError, match="l_miss"):
        LogOddsConfig(l_miss=0.3)
    with pytest.raises(ValueError, match="on_bad_input"):
        LogOddsConfig(on_bad_input="ignore")


SPECIAL = np.array(
    [0.0, -0.0, 0.01, 5.6, 5.61, 81.83, 1e9, 3.4e38, -1.0, np.inf, -np.inf, np.nan], np.float32
)
GEOMETRIES = [
    "good",
    "good",
    "good",
    "good",
    "length",
    "zero increment",
    "negative increment",
    "empty",
    "nan range_max",
    "inf angle",
    "huge range_max",
    "more than a turn",
    "nan range_min",
]


def random_scan(seed: int, geometry: str) -> LaserScan:
    """A scan with wild readings (a mix of normal, boundary and non-finite values) and the given geometry."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 120))
    ranges = rng.uniform(0.0, 8.0, n).astype(np.float32)
    special = rng.random(n) < rng.uniform(0, 1)
    ranges[special] = rng.choice(SPECIAL, special.sum())
    inc = float(rng.uniform(1e-3, 0.05))
    a0 = float(rng.uniform(-4, 4))
    kw = dict(
        angle_min=a0,
        angle_max=a0 + (n - 1) * inc,
        angle_increment=inc,
        range_min=0.02,
        range_max=float(rng.choice([5.6, 30.0, 0.05, 81.83])),
        ranges=ranges,
        stamp=0.0,
    )
    if geometry == "length":
        kw["ranges"] = ranges[: max(0, n - 3)] if n > 4 else np.append(ranges, [1, 2, 3])
    elif geometry == "zero increment":
        kw["angle_increment"] = 0.0
    elif geometry == "negative increment":
        kw["angle_increment"] = -inc
    elif geometry == "empty":
        kw["ranges"] = np.zeros(0, np.float32)
    elif geometry == "nan range_max":
        kw["range_max"] = float("nan")
    elif geometry == "inf angle":
        kw["angle_max"] = float("inf")
    elif geometry == "huge range_max":
        kw["range_max"] = 1e30
    elif geometry == "more than a turn":
        kw["angle_increment"] = 7.0 / max(n - 1, 1)
        kw["angle_max"] = a0 + 7.0
    elif geometry == "nan range_min":
        kw["range_min"] = float("nan")
    return LaserScan(**kw)


WILD = np.array([np.nan, np.inf, -np.inf, 1e12, -1e-300])


def random_pose(rng) -> Pose2D:
    xyz = rng.uniform([-8, -8, -7], [8, 8, 7])
    if rng.random() < 0.2:
        bad = rng.random(3) < 0.5
        xyz[bad] = rng.choice(WILD, bad.sum())
    return Pose2D(*map(float, xyz))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**63 - 1))
def test_fuzz_scan_path(seed):
    """2000 random scans (100 examples x 20, generated from the drawn seed with numpy for speed):
    only documented outcomes, a dropped scan changes nothing, codes always -1/0/100."""
    rng = np.random.default_rng(seed)
    m = LogOddsMap(max_cells=4_000_000, max_jump_m=50.0)
    cfg = m.config
    accepted = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # anything but a BridgeWarning (e.g. a numpy RuntimeWarning) fails
        warnings.simplefilter("ignore", BridgeWarning)
        for _ in range(20):
            scan = random_scan(int(rng.integers(2**32)), str(rng.choice(GEOMETRIES)))
            stamp = float(rng.choice([0.0, 0.0, 0.0, -1.0]))
            before = m.log_odds.copy()
            if m.integrate(scan, random_pose(rng), stamp=stamp):
                accepted += 1
            else:
                assert np.array_equal(m.log_odds, before)
    assert accepted + sum(m.dropped.values()) == 20
    assert np.isfinite(m.log_odds).all()
    assert m.log_odds.min(initial=0) >= cfg.l_min - 1e-6 and m.log_odds.max(initial=0) <= cfg.l_max + 1e-6
    grid, _, _ = m.to_occupancy_grid()
    assert grid.dtype == np.int8 and set(np.unique(grid).tolist()) <= {UNKNOWN, FREE, OCCUPIED}


# ----------------------------------------------------------------------------- real logs are sharp


def endpoint_reference(records, shape, res, origin):
    """Independent reference: endpoint hit counts per cell (np.histogram2d), and the endpoints' cells."""
    xs, ys = [], []
    for r in records:
        angles, ranges = r.scan.valid_returns()
        s = r.sensor_pose()
        xs.append(s.x + ranges * np.cos(s.theta + angles))
        ys.append(s.y + ranges * np.sin(s.theta + angles))
    x, y = np.concatenate(xs), np.concatenate(ys)
    h, w = shape
    counts, _, _ = np.histogram2d(
        y, x, bins=[h, w], range=[[origin[1], origin[1] + h * res], [origin[0], origin[0] + w * res]]
    )
    rows = np.floor((y - origin[1]) / res).astype(int)
    cols = np.floor((x - origin[0]) / res).astype(int)
    return counts, rows, cols


def sharpness(records):
    from scipy import ndimage

    m = LogOddsMap()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BridgeWarning)  # the Intel log has 4 stamps out of order
        for r in records:
            m.integrate_record(r)
    grid, res, origin = m.to_occupancy_grid()
    counts, rows, cols = endpoint_reference([r for r in records], grid.shape, res, origin)
    occupied = grid == OCCUPIED
    near_walls = ndimage.binary_dilation(counts >= 2, np.ones((3, 3), bool))
    return grid, dict(
        explained=occupied[rows, cols].mean(),  # endpoints falling on cells the map calls occupied
        recall=occupied[counts >= 3].mean(),  # cells with many endpoint hits that are occupied
        thin=occupied[near_walls].sum() / occupied.sum(),  # occupied cells hugging the reference walls
        area=occupied.sum() / (counts >= 2).sum(),  # occupied area vs the reference walls' area
    )


@pytest.mark.data
@pytest.mark.parametrize("name", ["intel", "aces"])
def test_corrected_log_maps_are_sharp(data_dir, tmp_path, name):
    records = list(read_log(data_dir / "lidar" / f"{name}-corrected.log.gz"))[::2]
    grid, q = sharpness(records)
    save_png(tmp_path / f"{name}.png", grid)
    assert q["explained"] > 0.55, q
    assert q["recall"] > 0.7, q
    assert q["thin"] > 0.75, q
    assert q["area"] < 1.5, q
    # control: 5 cm / 0.6 degree pose noise visibly blurs the map, and the measures see it
    rng = np.random.default_rng(0)
    for r in records:
        r.pose = Pose2D(
            r.pose.x + rng.normal(0, 0.05), r.pose.y + rng.normal(0, 0.05), r.pose.theta + rng.normal(0, 0.01)
        )
    _, blurred = sharpness(records)
    assert blurred["explained"] < q["explained"] - 0.1, (q, blurred)
    assert blurred["recall"] < q["recall"] - 0.1, (q, blurred)
