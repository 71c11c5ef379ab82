"""viz: images land where the metric frame says (origin lower, extents in metres), colours follow the
cell codes, figures save as PNGs, and bad shapes are refused."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from jaxplore.sim import grid
from jaxplore.sim.worlds import World
from jaxplore.study import viz


def small_world() -> World:
    occ = np.zeros((6, 10), bool)
    occ[0, :] = True  # the lowest row (y in [0, 0.5)) is a wall
    occ[5, 9] = True  # the top-right cell
    explorable = np.zeros_like(occ)
    explorable[1:4, 1:5] = True
    return World(occupied=occ, start=np.array([1.25, 1.25, 0.5], np.float32), explorable=explorable)


def test_world_image_colours():
    w = small_world()
    rgb = viz.world_image(w.occupied, w.explorable)
    assert rgb.shape == (6, 10, 3)
    np.testing.assert_allclose(rgb[0, 3], viz._OCCUPIED)
    np.testing.assert_allclose(rgb[2, 2], viz._EXPLORABLE)
    np.testing.assert_allclose(rgb[4, 7], viz._FREE)


def test_belief_image_codes():
    belief = np.array([[grid.UNKNOWN, grid.FREE, grid.OCCUPIED]], np.int8)
    rgb = viz.belief_image(belief)
    np.testing.assert_allclose(rgb[0], [viz._UNKNOWN, viz._FREE, viz._OCCUPIED])


def test_plot_world_uses_metric_extent_and_lower_origin():
    fig = Figure()
    ax = fig.subplots()
    viz.plot_world(ax, small_world(), 0.5, title="gt")
    image = ax.images[0]
    assert image.origin == "lower"
    np.testing.assert_allclose(image.get_extent(), [0.0, 5.0, 0.0, 3.0])
    # Row 0 of the array is y = 0: the wall row is drawn at the bottom.
    np.testing.assert_allclose(np.asarray(image.get_array())[0, 0], viz._OCCUPIED)
    # The start pose is drawn where its metres say.
    xs, ys = ax.lines[0].get_data()
    assert (xs[0], ys[0]) == (1.25, 1.25)
    assert ax.get_title() == "gt"


def test_saved_picture_has_the_wall_at_the_bottom(tmp_path):
    # A figure filling the canvas: the lowest grid row must be the bottom of the saved PNG.
    occ = np.zeros((20, 20), bool)
    occ[:4, :] = True
    fig = Figure(figsize=(2, 2), dpi=50)
    ax = fig.add_axes((0, 0, 1, 1))
    viz.plot_world(ax, occ, 0.1)
    ax.set_axis_off()
    path = viz.save_figure(fig, tmp_path / "deep" / "w.png")
    pixels = np.asarray(Image.open(path).convert("L"))
    assert pixels[-3:].mean() < 60 and pixels[:3].mean() > 200


def test_plot_belief_with_pose_path_candidates_and_frontier():
    belief = np.full((8, 8), grid.UNKNOWN, np.int8)
    belief[2:6, 2:6] = grid.FREE
    frontier = np.zeros((8, 8), bool)
    frontier[2, 2:6] = True
    fig = Figure()
    ax = fig.subplots()
    viz.plot_belief(
        ax,
        belief,
        0.25,
        pose=(1.0, 1.0, np.pi / 2),
        path=np.array([[0.6, 0.6], [1.0, 1.0]]),
        candidates=np.array([[0.6, 1.4], [1.4, 0.6]]),
        valid=np.array([True, False]),
        frontier=frontier,
    )
    np.testing.assert_allclose(ax.images[0].get_extent(), [0.0, 2.0, 0.0, 2.0])
    array = np.asarray(ax.images[0].get_array())
    np.testing.assert_allclose(array[2, 3], viz._FRONTIER)
    np.testing.assert_allclose(array[4, 4], viz._FREE)
    np.testing.assert_allclose(array[0, 0], viz._UNKNOWN)
    assert len(ax.collections) == 2  # valid and invalid candidates
    np.testing.assert_allclose(ax.collections[0].get_offsets(), [[0.6, 1.4]])


def test_compare_figure_and_save(tmp_path):
    w = small_world()
    belief = np.where(w.occupied, grid.OCCUPIED, grid.FREE).astype(np.int8)
    belief[3:, :] = grid.UNKNOWN
    fig = viz.compare_figure(w, belief, 0.5, pose=w.start, path=[[1.0, 1.0], [2.0, 1.5]], coverage=0.5)
    assert len(fig.axes) == 2
    assert "50.0 %" in fig.axes[1].get_title()
    path = viz.save_figure(fig, tmp_path / "cmp.png")
    with Image.open(path) as im:
        assert im.format == "PNG" and im.width > 100


def test_bad_shapes_raise():
    fig = Figure()
    ax = fig.subplots()
    with pytest.raises(ValueError, match="bool\\[H, W\\]"):
        viz.plot_world(ax, np.zeros((2, 3, 4), bool), 0.1)
    with pytest.raises(ValueError, match="int8\\[H, W\\]"):
        viz.plot_belief(ax, np.zeros(5, np.int8), 0.1)
    with pytest.raises(ValueError, match="path"):
        viz.plot_path(ax, np.zeros(3))
    with pytest.raises(ValueError, match="candidates"):
        viz.plot_candidates(ax, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="resolution"):
        viz.plot_world(ax, np.zeros((4, 4), bool), 0.0)
