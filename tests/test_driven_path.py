"""The driven path: what ``ExplorationEnv.step`` reports of the route, the rollout's log of it, and the
route the study figures draw (issue 17): it never crosses a true obstacle cell, and each decision's
part ends at its stop."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from matplotlib.figure import Figure

from jaxplore.config import FrontierConfig
from jaxplore.sim.env import ExplorationEnv, driven_path
from jaxplore.study import evaluation, report
from jaxplore.study.episodes import driven_route
from tiny_configs import SMALL

# Small worlds with a short scan cap (6 scans of 0.5 m = 3 m a decision), so that long trips are cut
# mid-path and the driven part differs from the planned one.
CFG = SMALL.replace(
    i_max=40, max_scans_per_step=6, frontier=FrontierConfig(k_max=6, max_frontier_length_m=102.4)
)
T = 40
SEEDS = evaluation.default_eval_seeds(4, start=1_000_300)
TECHNIQUES = ("utility", "cost")


@pytest.fixture(scope="module")
def episodes():
    """Host-side logs and summaries of every technique in every world (one compile)."""
    env = ExplorationEnv(CFG)
    choosers = evaluation.resolve_techniques(TECHNIQUES, CFG.resolution_m)
    runner = evaluation.make_episode_runner(env, [choosers[n] for n in TECHNIQUES], T, 2)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in SEEDS])
    # The worlds as ``evaluation.run_technique`` draws them.
    worlds = env.make_worlds(jax.vmap(lambda k: jax.random.split(k, 4)[0])(keys))
    occupied = np.asarray(worlds.occupied)
    out = []
    for index, name in enumerate(TECHNIQUES):
        logs = jax.device_get(runner(keys, worlds, jnp.int32(index)))
        for j in range(len(SEEDS)):
            log = jax.tree.map(lambda x: x[j], logs)
            ep = evaluation.summarise(log, name, f"seed_{SEEDS[j]}", 0.0, keep_example=True)
            out.append((name, occupied[j], log, ep))
    return env, out


def crossed_cells(points: np.ndarray, occupied: np.ndarray, resolution: float) -> np.ndarray:
    """int[M, 2]: the occupied (row, col) cells that the polyline ``points`` float[P, 2] passes through.

    Independent of the simulator: each segment sampled every 1/32 cell, each sample floored to its cell.
    """
    hits = []
    for a, b in zip(points[:-1], points[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / resolution * 32)) + 1)
        xy = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        rc = np.floor(xy[:, ::-1] / resolution).astype(int)
        inside = (rc >= 0).all(1) & (rc[:, 0] < occupied.shape[0]) & (rc[:, 1] < occupied.shape[1])
        assert inside.all(), "the route leaves the map"
        hits.append(rc[occupied[rc[:, 0], rc[:, 1]]])
    return np.unique(np.concatenate(hits), axis=0) if hits else np.zeros((0, 2), int)


def test_driven_path_by_hand():
    """A 3 m polyline, cut at 1.5 m, at 0 m and driven whole (padding past the goal as the planner pads)."""
    centres = jnp.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [2.0, 1.0]], jnp.float32)
    arc = jnp.array([0.0, 1.0, 2.0, 3.0, 3.0], jnp.float32)
    points, n = driven_path(centres, arc, jnp.float32(1.5), jnp.array([1.5, 0.0]))
    assert int(n) == 3
    np.testing.assert_allclose(points[:3], [[0, 0], [1, 0], [1.5, 0]])
    np.testing.assert_allclose(points[3:], [[1.5, 0], [1.5, 0]])  # padded with the stop
    points, n = driven_path(centres, arc, jnp.float32(0.0), jnp.array([0.0, 0.0]))
    assert int(n) == 1 and np.all(np.asarray(points) == 0.0)
    points, n = driven_path(centres, arc, jnp.float32(3.0), jnp.array([2.0, 1.0]))
    assert int(n) == 4
    np.testing.assert_allclose(points[:4], centres[:4])


def test_driven_route_joins_decisions_by_hand():
    paths = np.array(
        [[[0, 0], [1, 0], [1, 0]], [[1, 0], [1, 1], [2, 1]], [[2, 1], [2, 1], [2, 1]]], np.float32
    )
    route = driven_route(paths, np.array([2, 3, 1]), 3)
    np.testing.assert_allclose(route, [[0, 0], [1, 0], [1, 1], [2, 1]])
    assert driven_route(paths, np.array([2, 3, 1]), 0).shape == (0, 2)
    with pytest.raises(ValueError, match="n_steps 4"):
        driven_route(paths, np.array([2, 3, 1]), 4)


def test_each_decision_drives_from_its_start_to_its_stop(episodes):
    """Per decision: the path starts at the previous stop, ends at this one, is as long as the
    distance reported, moves cell to cell, and is padded with the stop."""
    env, eps = episodes
    res, cut = CFG.resolution_m, 0
    for name, _, log, _ in eps:
        n = int(log.n_steps)
        assert n > 2, f"{name}: a too short episode tests nothing"
        starts = np.concatenate([np.asarray(log.start)[None, :2], log.pose[: n - 1, :2]])
        for i in range(n):
            k = int(log.n_driven[i])
            assert 1 <= k <= env.max_path_cells
            points = log.driven_path[i]
            np.testing.assert_allclose(points[0], starts[i], atol=1e-5)
            np.testing.assert_allclose(points[k - 1], log.pose[i, :2], atol=1e-5)
            np.testing.assert_allclose(
                points[k:], np.broadcast_to(log.pose[i, :2], points[k:].shape), atol=1e-5
            )
            steps = np.linalg.norm(np.diff(points[:k], axis=0), axis=1)
            assert steps.sum() == pytest.approx(float(log.distance[i]), rel=1e-4, abs=1e-4)
            # Neighbouring cells (the first step leaves the exact pose inside its cell).
            assert np.all(steps <= 1.5 * np.sqrt(2.0) * res + 1e-5)
            goal_xy = (log.goal_rc[i, ::-1] + 0.5) * res
            cut += int(np.linalg.norm(log.pose[i, :2] - goal_xy) > res)
        assert np.all(log.n_driven[n:] == 0)
    # Some trips were cut short (scan cap or safe stop): the driven part is then not the plan.
    assert cut > 0


def test_drawn_route_never_crosses_an_obstacle(episodes):
    """What the study figure draws (``report._draw_episode``'s line) is the kept route, and no
    segment of it crosses a true obstacle cell; the stop-to-stop lines drawn before did."""
    _, eps = episodes
    res = CFG.resolution_m
    straight_crossings = 0
    for name, occupied, log, ep in eps:
        fig = Figure()
        ax = fig.subplots()
        report._draw_episode(ax, ep, CFG.size_m, res, name)
        drawn = ax.lines[0].get_xydata()
        np.testing.assert_allclose(drawn, ep.example["route"])
        np.testing.assert_allclose(drawn[0], log.start[:2], atol=1e-5)
        np.testing.assert_allclose(drawn[-1], log.pose[int(log.n_steps) - 1, :2], atol=1e-5)
        hits = crossed_cells(drawn, occupied, res)
        assert hits.size == 0, f"{name}: the drawn route crosses obstacle cells {hits.tolist()}"
        straight_crossings += len(crossed_cells(ep.example["poses"][:, :2], occupied, res))
    assert straight_crossings > 0


def test_examples_only_carry_the_route(episodes):
    """The route is kept with the example, never in the per-episode JSON."""
    _, eps = episodes
    _, _, log, ep = eps[0]
    assert "route" not in ep.to_dict() and "example" not in ep.to_dict()
    bare = evaluation.summarise(log, "x", "w", 0.0, keep_example=False)
    assert bare.example is None and bare.to_dict() == {**ep.to_dict(), "technique": "x", "world": "w"}
