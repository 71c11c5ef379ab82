"""Map loading: hand-made PNG / PGM / YAML files with known answers, resampling against a brute-force
reference, every shared map, and every kind of bad input."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from jaxplore import EnvConfig
from jaxplore.sim.worlds import DUNGEON, IPA, MapEncoding, explorable_mask, load_map, read_map, resample
from jaxplore.sim.worlds.maps import pad_to_square

DUNGEON_OBSTACLE = (127, 127, 127)
DUNGEON_FREE = (195, 195, 194)
DUNGEON_MARKER = (255, 216, 0)


def write_gray(path: Path, gray: np.ndarray) -> Path:
    Image.fromarray(np.asarray(gray, np.uint8), "L").save(path)
    return path


def write_pgm(path: Path, gray: np.ndarray, ascii_format: bool = False, maxval: int = 255) -> Path:
    h, w = gray.shape
    if ascii_format:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in gray)
        path.write_text(f"P2\n# made by the test\n{w} {h}\n{maxval}\n{body}\n")
    else:
        dtype = ">u2" if maxval > 255 else np.uint8
        path.write_bytes(f"P5\n{w} {h}\n{maxval}\n".encode() + np.asarray(gray, dtype).tobytes())
    return path


def write_yaml(path: Path, image: str, **fields) -> Path:
    lines = [f"image: {image}"] + [f"{k}: {v}" for k, v in fields.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------- orientation and colour types

# A 3 x 4 image: row 0 (the top) = [wall, free, free, free]; the rest free except the bottom-right.
IMAGE = np.array(
    [
        [0, 255, 255, 255],
        [255, 252, 255, 255],
        [255, 255, 255, 240],
    ],
    np.uint8,
)
# Expected ground truth, row 0 = lowest y = the image's bottom row. 240 < 250 is occupied (IPA rule).
EXPECTED = np.array(
    [
        [False, False, False, True],
        [False, False, False, False],
        [True, False, False, False],
    ]
)


def test_png_top_pixel_lands_on_highest_row(tmp_path):
    data = read_map(write_gray(tmp_path / "m.png", IMAGE))
    np.testing.assert_array_equal(data.occupied, EXPECTED)
    assert data.occupied[2, 0] and not data.occupied[0, 0]
    assert data.encoding == "ipa" and data.resolution_m == pytest.approx(0.05)


def _colour_variants(tmp_path: Path) -> dict[str, Path]:
    g = IMAGE
    out = {}
    Image.fromarray(g, "L").save(out.setdefault("L", tmp_path / "l.png"))
    Image.fromarray(np.stack([g, np.full_like(g, 255)], -1), "LA").save(
        out.setdefault("LA", tmp_path / "la.png")
    )
    Image.fromarray(np.stack([g] * 3, -1), "RGB").save(out.setdefault("RGB", tmp_path / "rgb.png"))
    rgba = np.concatenate([np.stack([g] * 3, -1), np.full(g.shape + (1,), 255, np.uint8)], -1)
    Image.fromarray(rgba, "RGBA").save(out.setdefault("RGBA", tmp_path / "rgba.png"))
    Image.fromarray(g.astype(np.uint16) * 257).save(out.setdefault("I;16", tmp_path / "g16.png"))
    values = np.unique(g)
    pal = Image.fromarray(np.searchsorted(values, g).astype(np.uint8), "P")
    pal.putpalette([int(v) for v in values for _ in range(3)])
    pal.save(out.setdefault("P", tmp_path / "pal.png"))
    write_pgm(out.setdefault("PGM-P5", tmp_path / "m.pgm"), g)
    write_pgm(out.setdefault("PGM-P2", tmp_path / "ascii.pgm"), g, ascii_format=True)
    write_pgm(out.setdefault("PGM-16", tmp_path / "m16.pgm"), g.astype(np.uint32) * 257, maxval=65535)
    return out


def test_every_colour_type_reads_the_same(tmp_path):
    for name, path in _colour_variants(tmp_path).items():
        data = read_map(path)
        np.testing.assert_array_equal(data.occupied, EXPECTED, err_msg=name)


def test_bilevel_png(tmp_path):
    g = np.where(IMAGE >= 250, 255, 0).astype(np.uint8)
    path = tmp_path / "bw.png"
    Image.fromarray(g, "L").convert("1", dither=Image.Dither.NONE).save(path)
    assert Image.open(path).mode == "1"
    np.testing.assert_array_equal(read_map(path).occupied, EXPECTED)


def test_transparent_pixels_are_occupied(tmp_path):
    alpha = np.full(IMAGE.shape, 255, np.uint8)
    alpha[1, 2] = 0  # image row 1 -> grid row 1
    Image.fromarray(np.stack([np.full_like(IMAGE, 255), alpha], -1), "LA").save(tmp_path / "a.png")
    occ = read_map(tmp_path / "a.png").occupied
    assert occ[1, 2] and occ.sum() == 1


def test_explicit_resolution_and_free_thresh(tmp_path):
    path = write_gray(tmp_path / "m.png", IMAGE)
    assert read_map(path, 0.2).resolution_m == pytest.approx(0.2)
    # map_server-style override: free iff (255 - gray) / 255 < 0.1, so 240 (p = 0.059) is free too.
    occ = read_map(path, free_thresh=0.1).occupied
    assert occ.sum() == 1 and occ[2, 0]
    custom = MapEncoding("strict", free_values=(255,), resolution_m=0.5)
    data = read_map(path, encoding=custom)
    assert data.resolution_m == 0.5 and data.occupied[1, 1] and data.encoding == "strict"


# ---------------------------------------------------------------- encodings: dungeon and ipa


def make_dungeon(path: Path, h=48, w=64, marker_rc=(10, 30)) -> tuple[Path, np.ndarray]:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[...] = DUNGEON_OBSTACLE
    rgb[4:40, 6:58] = DUNGEON_FREE
    r, c = marker_rc
    rgb[r : r + 16, c : c + 16] = DUNGEON_MARKER
    rgba = np.concatenate([rgb, np.full((h, w, 1), 255, np.uint8)], -1)
    Image.fromarray(rgba, "RGBA").save(path)
    # Marker centre in the map frame: x from the columns, y from the flipped rows, 0.1 m a pixel.
    centre = np.array([(c + 8) * 0.1, (h - (r + 8)) * 0.1])
    return path, centre


def test_dungeon_detected_with_marker_start(tmp_path):
    path, centre = make_dungeon(tmp_path / "d.png")
    data = read_map(path)
    assert data.encoding == "dungeon" and data.resolution_m == pytest.approx(0.1)
    np.testing.assert_allclose(data.start_xy, centre, atol=1e-9)
    # Free and marker pixels are free, obstacle pixels occupied; the image is flipped.
    assert not data.occupied[48 - 1 - 4, 6] and data.occupied[48 - 1 - 3, 6]
    assert (~data.occupied).sum() == 36 * 52
    world = load_map(path)
    np.testing.assert_allclose(np.asarray(world.start[:2]), centre, atol=1e-5)
    assert world.occupied.shape == (64, 64)


def test_dungeon_detection_is_by_palette_not_file_name(tmp_path):
    path = write_gray(tmp_path / "img_1.png", IMAGE)  # a dungeon-like name, a floor-plan palette
    assert read_map(path).encoding == "ipa"
    dpath, _ = make_dungeon(tmp_path / "plan.png")
    assert read_map(dpath).encoding == "dungeon"
    # Forcing the floor-plan rule on a dungeon map makes 195 occupied: nothing free.
    assert read_map(dpath, encoding="ipa").occupied.all()


def test_presets_are_documented_values():
    assert IPA.free_min == 250 and IPA.resolution_m == 0.05
    assert (
        set(DUNGEON.free_values) == {195, 203} and DUNGEON.start_value == 203 and DUNGEON.resolution_m == 0.1
    )


# ---------------------------------------------------------------- map_server YAML


MS_IMAGE = np.array([[0, 254, 205], [254, 254, 100]], np.uint8)  # occupied, free, unknown; ... p=0.61


def test_yaml_trinary(tmp_path):
    write_pgm(tmp_path / "map.pgm", MS_IMAGE)
    y = write_yaml(
        tmp_path / "map.yaml",
        "map.pgm",
        resolution=0.05,
        origin="[-1.5, 2.0, 0.0]",
        negate=0,
        occupied_thresh=0.65,
        free_thresh=0.196,
    )
    data = read_map(y)
    # Flipped: grid row 0 = image row 1.
    np.testing.assert_array_equal(data.occupied, [[False, False, True], [True, False, True]])
    assert data.resolution_m == 0.05 and data.origin == (-1.5, 2.0, 0.0) and data.encoding == "map_server"


def test_yaml_negate_raw_scale_and_defaults(tmp_path):
    write_pgm(tmp_path / "map.pgm", MS_IMAGE)
    neg = read_map(write_yaml(tmp_path / "n.yaml", "map.pgm", resolution=0.1, negate=1))
    # Negated: p = gray / 255, so 0 is free and 254 occupied; 100 (p = 0.39) unknown.
    np.testing.assert_array_equal(neg.occupied, [[True, True, True], [False, True, True]])
    raw = read_map(write_yaml(tmp_path / "r.yaml", "map.pgm", resolution=0.1, mode="raw"))
    # Raw: gray is the OccupancyGrid value: 0 free, 100 occupied, > 100 unknown.
    np.testing.assert_array_equal(raw.occupied, [[True, True, True], [False, True, True]])
    scale = read_map(write_yaml(tmp_path / "s.yaml", "map.pgm", resolution=0.1, mode="scale"))
    plain = read_map(write_yaml(tmp_path / "t.yaml", "map.pgm", resolution=0.1))
    np.testing.assert_array_equal(scale.occupied, plain.occupied)
    assert plain.origin == (0.0, 0.0, 0.0)


def test_yaml_colour_image_uses_channel_mean(tmp_path):
    # Yellow (255, 255, 0): channel mean 170 -> p = 0.33 (unknown, occupied); luminance would be 226.
    rgb = np.zeros((1, 2, 3), np.uint8)
    rgb[0, 0] = (255, 255, 0)
    rgb[0, 1] = (254, 254, 254)
    Image.fromarray(rgb, "RGB").save(tmp_path / "c.png")
    data = read_map(write_yaml(tmp_path / "c.yaml", "c.png", resolution=0.1))
    np.testing.assert_array_equal(data.occupied, [[True, False]])


def test_yaml_absolute_image_path_and_target_resolution(tmp_path):
    img = write_pgm(tmp_path / "abs.pgm", np.full((6, 10), 254, np.uint8))
    sub = tmp_path / "elsewhere"
    sub.mkdir()
    y = write_yaml(sub / "m.yaml", str(img), resolution=0.05)
    world = load_map(y, target_resolution_m=0.05, robot_radius_m=0.0, start_clearance_m=0.0)
    # 6 x 10 at 0.05 m, padded to 10 x 10 with occupied rows on top.
    occ = np.asarray(world.occupied)
    assert occ.shape == (10, 10) and not occ[:6].any() and occ[6:].all()


# ---------------------------------------------------------------- resampling


def brute_resample(occ: np.ndarray, f: float, t: float) -> np.ndarray:
    """Per output cell, by geometry: any overlapped input cell occupied (coarsening), or the input
    cell under its centre (refining); outside the input = occupied."""
    h, w = occ.shape
    oh, ow = int(np.ceil(h * f / t - 1e-6)), int(np.ceil(w * f / t - 1e-6))
    out = np.zeros((oh, ow), bool)
    for i in range(oh):
        for j in range(ow):
            if t < f:
                r, c = int((i + 0.5) * t // f), int((j + 0.5) * t // f)
                out[i, j] = occ[r, c] if r < h and c < w else True
                continue
            y0, y1, x0, x1 = i * t, (i + 1) * t, j * t, (j + 1) * t
            if y1 > h * f + 1e-9 or x1 > w * f + 1e-9:
                out[i, j] = True
                continue
            for r in range(h):
                for c in range(w):
                    overlap_y = min(y1, (r + 1) * f) - max(y0, r * f)
                    overlap_x = min(x1, (c + 1) * f) - max(x0, c * f)
                    if overlap_y > 1e-9 and overlap_x > 1e-9 and occ[r, c]:
                        out[i, j] = True
    return out


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    ratio=st.sampled_from(
        [(0.05, 0.1), (0.1, 0.25), (0.05, 0.15), (0.1, 0.3), (0.1, 0.05), (0.25, 0.1), (0.05, 0.05)]
    ),
    h=st.integers(1, 13),
    w=st.integers(1, 13),
)
def test_resample_matches_brute_force(seed, ratio, h, w):
    occ = np.random.default_rng(seed).random((h, w)) < 0.15
    np.testing.assert_array_equal(resample(occ, *ratio), brute_resample(occ, *ratio))


def test_resample_hand_cases():
    occ = np.zeros((4, 4), bool)
    occ[1, 2] = True
    np.testing.assert_array_equal(resample(occ, 0.05, 0.1), [[False, True], [False, False]])
    np.testing.assert_array_equal(resample(occ, 0.1, 0.05), np.kron(occ, np.ones((2, 2), bool)))
    # Coarsening never opens a one-pixel gap in a wall, nor loses a one-pixel obstacle.
    wall = np.zeros((10, 10), bool)
    wall[:, 5] = True
    assert resample(wall, 0.05, 0.15).any(axis=1).all()
    with pytest.raises(ValueError):
        resample(occ, 0.0, 0.1)
    with pytest.raises(ValueError):
        resample(occ, 0.1, -1.0)


def test_pad_to_square():
    occ = np.zeros((3, 5), bool)
    out = pad_to_square(occ)
    assert out.shape == (5, 5) and not out[:3].any() and out[3:].all()
    assert pad_to_square(occ, 8).shape == (8, 8)
    with pytest.raises(ValueError):
        pad_to_square(occ, 4)


# ---------------------------------------------------------------- start pose and explorable area


def two_rooms(path: Path) -> Path:
    """40 x 40 px at 0.1 m: a big room (left) and a small sealed one (right), walls 0."""
    g = np.zeros((40, 40), np.uint8)
    g[2:38, 2:26] = 255
    g[10:20, 30:38] = 255
    return write_gray(path, g)


def test_random_start_in_largest_region_with_clearance(tmp_path):
    path = two_rooms(tmp_path / "rooms.png")
    starts = set()
    for seed in range(6):
        world = load_map(path, 0.1, key=jax.random.PRNGKey(seed))
        x, y, yaw = np.asarray(world.start)
        r, c = int(y / 0.1), int(x / 0.1)
        # The big room (cells 2..25 x 2..37); a 0.28 m clearance keeps 2 cells from its walls.
        assert 4 <= c <= 23 and 4 <= r <= 35
        assert -np.pi <= yaw < np.pi
        starts.add((r, c))
    assert len(starts) > 1
    again = load_map(path, 0.1, key=jax.random.PRNGKey(0))
    first = load_map(path, 0.1, key=jax.random.PRNGKey(0))
    np.testing.assert_array_equal(np.asarray(again.start), np.asarray(first.start))


def test_loaded_explorable_equals_jax_explorable_mask(tmp_path):
    path = two_rooms(tmp_path / "rooms.png")
    for start in (None, (3.35, 2.45, 0.5)):
        world = load_map(path, 0.1, start=start)
        jax_mask = explorable_mask(world.occupied, world.start, resolution=0.1, robot_radius_m=0.18)
        np.testing.assert_array_equal(np.asarray(world.explorable), np.asarray(jax_mask))
    small_room = load_map(path, 0.1, start=(3.35, 2.45, 0.5))
    ex = np.asarray(small_room.explorable) & ~np.asarray(small_room.occupied)
    assert ex[:, 30:38].any() and not ex[:, :26].any()


def test_start_given_and_marker_with_cfg(tmp_path):
    path = two_rooms(tmp_path / "rooms.png")
    world = load_map(path, 0.1, start=(1.0, 1.0, 0.25))
    np.testing.assert_allclose(np.asarray(world.start), [1.0, 1.0, 0.25])
    cfg = EnvConfig(size_m=10.0, resolution_m=0.2, robot_radius_m=0.1)
    coarse = load_map(path, 0.1, cfg=cfg)
    assert coarse.occupied.shape == (20, 20)


def test_load_map_pads_non_square_and_to_size(tmp_path):
    g = np.full((30, 50), 255, np.uint8)
    g[0, :] = 0  # the top image row is a wall: it must land on row 29
    path = write_gray(tmp_path / "wide.png", g)
    world = load_map(path, 0.1)
    occ = np.asarray(world.occupied)
    assert occ.shape == (50, 50)
    assert occ[29].all() and not occ[:29].any() and occ[30:].all()
    assert load_map(path, 0.1, size_cells=64).occupied.shape == (64, 64)
    with pytest.raises(ValueError, match="wide.png"):
        load_map(path, 0.1, size_cells=40)


# ---------------------------------------------------------------- bad input


def test_bad_inputs_raise_clear_errors(tmp_path):
    good = write_gray(tmp_path / "good.png", np.full((20, 20), 255, np.uint8))
    cases = []
    cases.append((tmp_path / "missing.png", {}, "no such file"))
    (tmp_path / "garbage.png").write_bytes(b"this is not an image")
    cases.append((tmp_path / "garbage.png", {}, "not a readable image"))
    blob = good.read_bytes()
    (tmp_path / "truncated.png").write_bytes(blob[: len(blob) // 2])
    cases.append((tmp_path / "truncated.png", {}, "not a readable image"))
    cases.append((good, {"resolution_m": 0.0}, "resolution_m must be > 0"))
    cases.append((good, {"resolution_m": -0.05}, "resolution_m must be > 0"))
    cases.append((good, {"target_resolution_m": 0}, "target_resolution_m must be > 0"))
    cases.append((good, {"encoding": "nope"}, "unknown encoding"))
    cases.append((good, {"start": (50.0, 1.0, 0.0)}, "outside"))
    cases.append((write_gray(tmp_path / "walls.png", np.zeros((20, 20), np.uint8)), {}, "no free space"))
    slit = np.zeros((20, 20), np.uint8)
    slit[5:15, 10] = 255  # one pixel wide: free, but no room for the robot
    cases.append(
        (write_gray(tmp_path / "slit.png", slit), {"resolution_m": 0.05}, "no free space where a robot")
    )
    cases.append(
        (good, {"start": (0.025, 0.025, 0.0), "resolution_m": 0.05, "target_resolution_m": 0.05}, "not free")
    )
    write_pgm(tmp_path / "ok.pgm", np.full((4, 4), 254, np.uint8))
    yamls = {
        "noimage.yaml": "resolution: 0.05\n",
        "noresolution.yaml": "image: ok.pgm\n",
        "zero.yaml": "image: ok.pgm\nresolution: 0\n",
        "negative.yaml": "image: ok.pgm\nresolution: -0.1\n",
        "text.yaml": "image: ok.pgm\nresolution: fine\n",
        "lost.yaml": "image: lost.pgm\nresolution: 0.05\n",
        "list.yaml": "- image\n- resolution\n",
        "broken.yaml": "image: [ok.pgm\nresolution: 0.05\n",
        "mode.yaml": "image: ok.pgm\nresolution: 0.05\nmode: fancy\n",
        "negate.yaml": "image: ok.pgm\nresolution: 0.05\nnegate: 2\n",
        "thresh.yaml": "image: ok.pgm\nresolution: 0.05\nfree_thresh: 0.9\noccupied_thresh: 0.1\n",
        "origin.yaml": "image: ok.pgm\nresolution: 0.05\norigin: [1, 2]\n",
    }
    messages = {
        "noimage.yaml": "missing 'image'",
        "noresolution.yaml": "missing 'resolution'",
        "zero.yaml": "resolution must be > 0",
        "negative.yaml": "resolution must be > 0",
        "text.yaml": "resolution must be a number",
        "lost.yaml": "does not exist",
        "list.yaml": "must be a mapping",
        "broken.yaml": "not a readable map_server YAML",
        "mode.yaml": "mode must be one of",
        "negate.yaml": "negate must be 0 or 1",
        "thresh.yaml": "free_thresh <= occupied_thresh",
        "origin.yaml": "origin must be three",
    }
    for name, text in yamls.items():
        (tmp_path / name).write_text(text)
        cases.append((tmp_path / name, {}, messages[name]))
    cases.append((tmp_path / "absent.yaml", {}, "no such file"))
    for path, kwargs, message in cases:
        with pytest.raises(ValueError) as info:
            load_map(path, **kwargs)
        text = str(info.value)
        assert Path(path).name in text, text
        assert message in text, (path, text)


# ---------------------------------------------------------------- every shared map


@pytest.mark.data
def test_every_shared_map_loads(data_dir):
    paths = sorted((data_dir / "maps").rglob("*.png")) + sorted((data_dir / "maps").rglob("*.pgm"))
    paths += sorted((data_dir / "maps").rglob("*.yaml"))
    assert len(paths) >= 70
    for path in paths:
        world = load_map(path, target_resolution_m=0.1)
        data = read_map(path)
        occ, ex = np.asarray(world.occupied), np.asarray(world.explorable)
        n = occ.shape[0]
        assert occ.shape == (n, n)
        h, w = data.occupied.shape
        assert n == int(np.ceil(max(h, w) * data.resolution_m / 0.1 - 1e-6)), path
        free = ~occ
        assert free.mean() > 0.05, path
        # Most of the free space is one reachable building (a few furniture pockets aside). The
        # Intel map is built by SLAM: its scan-smeared corner is free space speckled with one-cell
        # obstacles that a 0.36 m body cannot pass (77 % reachable at 0.1 m).
        assert (ex & free).sum() > (0.75 if path.name == "intel_map.png" else 0.8) * free.sum(), path
        x, y, _ = np.asarray(world.start)
        r, c = int(np.floor(y / 0.1)), int(np.floor(x / 0.1))
        d = np.arange(-2, 3)
        disc = d[:, None] ** 2 + d[None, :] ** 2 <= 2.8**2  # 0.28 m clearance at 0.1 m
        assert not (occ[r - 2 : r + 3, c - 2 : c + 3] & disc).any() and ex[r, c], path
        if path.parent.name == "dungeon":
            assert data.encoding == "dungeon" and data.resolution_m == pytest.approx(0.1)
            # The marker, found here from the RGB colours, flipped into the map frame.
            rgb = np.asarray(Image.open(path).convert("RGB"))
            rows, cols = np.nonzero((rgb == DUNGEON_MARKER).all(-1))
            assert rows.size == 256, path
            centre = [(cols.mean() + 0.5) * 0.1, (rgb.shape[0] - rows.mean() - 0.5) * 0.1]
            np.testing.assert_allclose([x, y], centre, atol=1e-4, err_msg=str(path))
            # Free pixels of the image are free cells of the world (same resolution, flipped).
            image_free = ((rgb == DUNGEON_FREE).all(-1) | (rgb == DUNGEON_MARKER).all(-1))[::-1]
            np.testing.assert_array_equal(free[: rgb.shape[0], : rgb.shape[1]], image_free)
        elif path.parent.name == "ipa":
            assert data.encoding == "ipa" and data.resolution_m == pytest.approx(0.05)
            gray = np.asarray(Image.open(path).convert("L"))
            np.testing.assert_array_equal(~data.occupied, (gray >= 250)[::-1])


# ---------------------------------------------------------------- map folders for studies


def test_find_maps_and_load_map_for(tmp_path):
    from jaxplore.sim.worlds import find_maps, load_map_for

    folder = tmp_path / "maps"
    (folder / "sub").mkdir(parents=True)
    two_rooms(folder / "a.png")
    write_pgm(folder / "sub" / "m.pgm", np.full((30, 20), 254, np.uint8))
    write_yaml(folder / "sub" / "m.yaml", "m.pgm", resolution=0.1)
    (folder / "notes.txt").write_text("not a map")
    found = find_maps(folder)
    # The PGM is read through its YAML, so it is not listed on its own.
    assert [p.name for p in found] == ["a.png", "m.yaml"]
    assert find_maps([folder / "a.png", folder]) == found
    cfg = EnvConfig(size_m=6.0, resolution_m=0.1)
    world, name = load_map_for(found[1], cfg)
    assert name == "sub/m" and world.occupied.shape == cfg.shape
    occ = np.asarray(world.occupied)
    assert not occ[:30, :20].any() and occ[30:].all() and occ[:, 20:].all()
    # a.png at its default 0.05 m is 2 m across; at 0.1 m it is 20 cells padded to 60.
    world, name = load_map_for(found[0], cfg, resolution_m=0.05)
    assert name == "maps/a" and world.occupied.shape == (60, 60)
    with pytest.raises(ValueError, match="larger than the 2.0 m world"):
        load_map_for(found[1], EnvConfig(size_m=2.0, resolution_m=0.1))
    with pytest.raises(ValueError, match="no map files"):
        find_maps(_empty(tmp_path))
    with pytest.raises(ValueError, match="no such map file or folder"):
        find_maps(tmp_path / "nowhere")


def _empty(tmp_path: Path) -> Path:
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.md").write_text("no maps here")
    return empty
