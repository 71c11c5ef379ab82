"""Episode metrics: the paper's objective (2) and reward (6), and coverage-curve helpers.

Notation (paper, section III-B3): an episode visits N frontiers; at step ``i`` the robot drives
``d_i`` metres and gains ``g_i`` newly known cells; ``G_i = sum_{j<=i} g_j`` is the cumulative gain
(inclusive, 1-based: the paper writes ``sum_{j=1}^{i}`` in (2) and ``sum_{j=0}^{i}`` in (6); both
are read as this same inclusive sum, there being no step 0). ``D_h`` is the distance horizon.

    objective (2) = sum_i G_i d_i + (D_h - sum_i d_i) G_N

Read as an area: the cumulative gain plotted against distance, where a step's gain counts from the
start of its drive, integrated up to the horizon ``D_h``. When the robot travels past the horizon
(``sum_i d_i > D_h``) the last term is negative; the formula is kept exactly as written, so such an
episode is penalised for the distance beyond the horizon rather than truncated at it.

This module is the one source of both formulas. Besides the per-step forms (``objective``, ``episode_reward``)
it has the running-sum forms the environment accumulates decision by decision (``objective_from_sums``,
``reward_from_sums`` / ``reward_from_objective``: ``sim.env`` uses them) and the per-decision term of (2)
that the dense training reward pays (``dense_term``: ``training.trajectories.dense_reward``).

Every function here is pure ``jax.numpy``: jit- and vmap-able, and it also accepts numpy arrays and
Python scalars. Fixed-length (padded) episodes pass ``mask`` (True = a real step); a masked-out
step counts as ``g = d = 0``, which is exactly the same as removing it from the arrays.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _masked(gains, distances, mask):
    """float32[N] gains and distances with the masked-out steps set to 0."""
    gains = jnp.asarray(gains, jnp.float32)
    distances = jnp.asarray(distances, jnp.float32)
    if mask is not None:
        mask = jnp.asarray(mask, bool)
        gains = jnp.where(mask, gains, 0.0)
        distances = jnp.where(mask, distances, 0.0)
    return gains, distances


def objective(gains, distances, horizon, mask=None) -> jax.Array:
    """Equation (2) of one episode: ``sum_i G_i d_i + (D_h - sum_i d_i) G_N``.

    Args:
        gains: float[N], information gain g_i of each step (cells).
        distances: float[N], distance d_i driven in each step (metres).
        horizon: scalar D_h (metres).
        mask: bool[N] or None; True = a real step (None = all steps are real).

    Returns:
        float32 scalar, in cell-metres. 0 for an episode without steps. Negative terms appear when
        the robot travelled past the horizon (kept as the paper writes it; see the module doc).
    """
    g, d = _masked(gains, distances, mask)
    cumulative = jnp.cumsum(g, axis=-1)
    weighted_gain = jnp.sum(cumulative * d, axis=-1)
    return objective_from_sums(weighted_gain, jnp.sum(d, axis=-1), jnp.sum(g, axis=-1), horizon)


def objective_from_sums(weighted_gain, travelled, total_gain, horizon) -> jax.Array:
    """Equation (2) from an episode's running sums: ``weighted_gain + (D_h - travelled) * total_gain``.

    The form ``jaxplore.sim.env`` keeps up decision by decision: after each step ``travelled += d_i``,
    ``total_gain += g_i`` and ``weighted_gain += G_i d_i`` (with the updated ``total_gain = G_i``).

    Args:
        weighted_gain: float[...], ``sum_i G_i d_i`` so far (cell-metres).
        travelled: float[...], ``sum_i d_i`` so far (metres).
        total_gain: float[...], ``G_N = sum_i g_i`` so far (cells).
        horizon: scalar D_h (metres).

    Returns:
        float32[...], cell-metres: ``objective`` of the steps summed so far.
    """
    weighted_gain = jnp.asarray(weighted_gain, jnp.float32)
    travelled = jnp.asarray(travelled, jnp.float32)
    total_gain = jnp.asarray(total_gain, jnp.float32)
    horizon = jnp.asarray(horizon, jnp.float32)
    return weighted_gain + (horizon - travelled) * total_gain


def reward_from_objective(objective_value, total_gain, horizon) -> jax.Array:
    """Equation (6) given the objective: ``objective / (D_h * G_N)``, 0 where ``D_h * G_N == 0``.

    Args:
        objective_value: float[...], equation (2) (cell-metres).
        total_gain: float[...], ``G_N`` (cells); horizon: scalar D_h (metres).

    Returns:
        float32[...], dimensionless.
    """
    horizon = jnp.asarray(horizon, jnp.float32)
    denominator = horizon * jnp.asarray(total_gain, jnp.float32)
    return _safe_ratio(jnp.asarray(objective_value, jnp.float32), denominator)


def reward_from_sums(weighted_gain, travelled, total_gain, horizon) -> jax.Array:
    """Equation (6) from an episode's running sums (``objective_from_sums`` over ``D_h * total_gain``).

    Args: as ``objective_from_sums``. Returns: float32[...], dimensionless; 0 without gain.
    """
    value = objective_from_sums(weighted_gain, travelled, total_gain, horizon)
    return reward_from_objective(value, total_gain, horizon)


def dense_term(gain, distance, travelled_after, horizon, explorable_cells) -> jax.Array:
    """float32[...]: one decision's share of objective (2), ``g_i (D_h - D_(i-1)) / (D_h E)``.

    Objective (2) regrouped by step is ``sum_i g_i (D_h - D_(i-1))`` with ``D_(i-1)`` the distance
    travelled before step ``i``'s drive, so these terms sum over an episode to the objective divided
    by ``D_h E``: ``area_normalised_objective`` (tested). ``E`` (at least 1) is fixed per world.

    Args:
        gain: float[...], g_i (cells); distance: float[...], d_i (metres).
        travelled_after: float[...], ``D_i``, the episode's distance after step i (metres).
        horizon: scalar D_h (metres); explorable_cells: int or float[...], the world's E (cells).
    """
    before = travelled_after - distance
    scale = jnp.float32(horizon) * jnp.maximum(jnp.asarray(explorable_cells).astype(jnp.float32), 1.0)
    return (gain * (horizon - before) / scale).astype(jnp.float32)


def _safe_ratio(numerator, denominator):
    """``numerator / denominator``, and 0 (not NaN or inf) where the denominator is 0."""
    nonzero = denominator != 0
    return jnp.where(nonzero, numerator / jnp.where(nonzero, denominator, 1.0), 0.0)


def episode_reward(gains, distances, horizon, mask=None) -> jax.Array:
    """Equation (6), the reward given at the episode's last step: ``objective / (D_h * G_N)``.

    Args: as ``objective``.

    Returns:
        float32 scalar, dimensionless; 1 when all the gain comes at zero distance and the robot
        stays within the horizon. It is defined as 0 when ``D_h * G_N == 0`` (no gain, or a zero
        horizon): an episode that revealed nothing earns nothing, and no NaN reaches the learner.
    """
    g, d = _masked(gains, distances, mask)
    return reward_from_objective(objective(g, d, horizon), jnp.sum(g, axis=-1), horizon)


def normalised_objective(gains, distances, horizon, mask=None, total_gain=None) -> jax.Array:
    """The paper's Fig. 6 value: ``objective / (D_h * total_gain)``.

    In the comparison study ``D_h`` is the reference technique's travelled distance in that world
    (paper: the A3C robot's). ``total_gain`` defaults to this episode's own ``sum_i g_i``, which makes
    this equal to ``episode_reward``; pass one common number per world (e.g. its explorable cells)
    to compare techniques on the same scale. 0 where the denominator is 0.

    Args: as ``objective``, plus ``total_gain``: scalar cells, or None.

    Returns:
        float32 scalar, dimensionless.
    """
    g, d = _masked(gains, distances, mask)
    total = jnp.sum(g, axis=-1) if total_gain is None else total_gain
    return reward_from_objective(objective(g, d, horizon), total, horizon)


def area_normalised_objective(gains, distances, horizon, explorable_cells, mask=None) -> jax.Array:
    """``objective / (D_h * explorable_cells)``: the objective as a fraction of its ideal value.

    The ideal is revealing the whole explorable area at zero distance. Unlike the Fig. 6 value, the
    denominator does not depend on how much the technique explored, so a technique that stops early
    cannot score high. 0 where the denominator is 0.

    Args: as ``objective``, plus ``explorable_cells``: scalar, the world's explorable cell count.

    Returns:
        float32 scalar, dimensionless.
    """
    return normalised_objective(gains, distances, horizon, mask, total_gain=explorable_cells)


def _forward_fill(values, mask):
    """Replace masked-out entries of ``values[N]`` by the last valid one before them.

    Entries before the first valid one take ``values[0]``'s place-holder index 0.
    """
    if mask is None:
        return values
    idx = jnp.arange(values.shape[-1])
    last_valid = jax.lax.cummax(jnp.where(jnp.asarray(mask, bool), idx, 0), axis=values.ndim - 1)
    return jnp.take_along_axis(values, last_valid, axis=-1)


def distance_to_coverage(distances_cum, coverage, level, mask=None) -> jax.Array:
    """Distance travelled until the coverage first reaches ``level``, linearly interpolated.

    Args:
        distances_cum: float[N], cumulative distance at each recorded point (metres, nondecreasing;
            include the start point ``0`` if its coverage should count).
        coverage: float[N], coverage in [0, 1] at those points.
        level: scalar coverage level, e.g. 0.95.
        mask: bool[N] or None; False marks padding (a padded tail repeats the last real point, so
            it can never reach a level the real points did not).

    Returns:
        float32 scalar metres: ``distances_cum[0]`` if the first point already reaches the level;
        otherwise the linear interpolation between the last point below the level and the first
        at or above it; ``inf`` if no point reaches it.
    """
    d = jnp.asarray(distances_cum, jnp.float32)
    c = jnp.asarray(coverage, jnp.float32)
    d, c = _forward_fill(d, mask), _forward_fill(c, mask)
    level = jnp.asarray(level, jnp.float32)
    reached = c >= level
    first = jnp.argmax(reached)
    prev = jnp.maximum(first - 1, 0)
    d0, d1, c0, c1 = d[prev], d[first], c[prev], c[first]
    # c0 < level <= c1 whenever first > 0, so c1 - c0 > 0 there.
    frac = jnp.where(first > 0, (level - c0) / jnp.where(c1 > c0, c1 - c0, 1.0), 0.0)
    frac = jnp.clip(frac, 0.0, 1.0)
    return jnp.where(jnp.any(reached), d0 + frac * (d1 - d0), jnp.inf)


def resample_coverage(distances_cum, coverage, grid, mask=None) -> jax.Array:
    """A coverage-vs-distance curve sampled at common distances, for averaging over episodes.

    Linear interpolation between recorded points; before the first point the curve holds the first
    coverage, after the last point the final coverage (exploration has stopped).

    Args:
        distances_cum: float[N], cumulative distance of each point (metres, nondecreasing).
        coverage: float[N], coverage at those points.
        grid: float[M], the distances to sample at (metres).
        mask: bool[N] or None; False marks padding (filled with the last real point).

    Returns:
        float32[M] coverage at each grid distance.
    """
    d = jnp.asarray(distances_cum, jnp.float32)
    c = jnp.asarray(coverage, jnp.float32)
    d, c = _forward_fill(d, mask), _forward_fill(c, mask)
    return jnp.interp(jnp.asarray(grid, jnp.float32), d, c)


def distance_grid(max_distance: float, n_points: int) -> jax.Array:
    """float32[n_points]: evenly spaced distances from 0 to ``max_distance`` metres, inclusive."""
    if n_points < 2:
        raise ValueError(f"distance_grid needs n_points >= 2, got {n_points}")
    if not max_distance > 0:
        raise ValueError(f"distance_grid needs max_distance > 0, got {max_distance}")
    return jnp.linspace(0.0, max_distance, n_points, dtype=jnp.float32)
