"""Path planning on the belief: passable cells, the exact geodesic distance field, path extraction.

The paper measures the distance d to every frontier location with A*. One single-source distance
field from the robot gives d for all candidates at once, and the path to the chosen one follows by
descending that field. The move set everywhere in jaxplore (here, in ``grid.flood_fill`` and in the
tests' scipy reference) is the 8-connected grid: a straight step costs 1 cell, a diagonal step
sqrt(2) cells, and a diagonal step is allowed only when both orthogonal cells it passes between are
passable (no corner cutting).

**How the field is computed (exactly, in XLA, without a priority queue).** Dijkstra's queue does
not map to static-shape array programs, and plain Jacobi relaxation needs as many iterations as the
longest path has cells (over a thousand in a 40 m building). Instead the field is the fixed point of
*directional Gauss-Seidel sweeps*: a "down" sweep visits the rows in order and relaxes every cell of
row ``i`` from row ``i - 1`` (the straight step and both diagonals, a 90-degree cone of directions)
using the already-updated row ``i - 1``, so a whole path segment inside that cone is resolved in one
sweep. Four sweeps (down, up, and left/right on the transposed grid) form a cycle; cycles repeat in
a ``lax.while_loop`` until a cycle changes nothing. Every relaxation is a Bellman update of a
shortest-path problem with positive costs, so the fixed point is the exact distance (not an
approximation); the number of cycles grows with how often the shortest paths turn between cones
(6 to 11 cycles on 40 m generated worlds), not with their length. Each sweep is a ``fori_loop`` over
rows that updates the field in place, visiting only the rows (for the transposed sweeps, the
columns) that hold passable cells, so a sweep costs about one pass over the known region.

Faster and conservative: ``distance_field_coarse`` (``PlanningConfig.cell_m``, ``plan_field``) solves
the same problem exactly on a grid of ``factor x factor`` blocks (a block is passable only if all
its cells are), maps the result back to the belief grid as upper bounds (lengths of real paths) and
finishes with one sweep cycle on the belief grid; about 2x faster at ``factor=2`` on 40 m worlds,
typically 1 % longer distances, but a passage narrower than a block is closed.

Batching: ``distance_field`` is a ``jax.custom_batching.sequential_vmap`` function: under
``jax.vmap`` the batch runs field by field in a ``lax.map``. That is faster on a CPU than a
batched sweep, because one 400 x 400 field stays in cache and each field stops after its own number
of cycles instead of the batch's worst (see ``eval/bench_planning.py`` for the measurements).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.sim import grid

SQRT2 = math.sqrt(2.0)
_INF = np.float32(np.inf)

# Bits of the per-cell move codes used by a sweep (see ``_sweep_codes``).
_PASSABLE, _DIAG_LOW, _DIAG_HIGH = 1, 2, 4


# ------------------------------------------------------------------------------------- passable
def passable(belief: jax.Array, inflation_cells: float) -> jax.Array:
    """bool[H, W]: where the robot centre may be: known free cells its body keeps clear of known obstacles.

    A cell is passable when it is FREE in the belief and a disc of ``inflation_cells`` (normally
    the robot radius in cells) centred on it touches no OCCUPIED cell, each cell counted as its
    whole square (``grid.footprint_offsets``: conservative, so the body never overlaps an obstacle
    at any resolution, including radii under one cell). A gap of ``n`` free cells between
    obstacle cells passes when ``max_j min(j + 1/2, n - j - 1/2) > inflation_cells``: every gap at
    least the robot's diameter plus one cell wide passes, none narrower than the diameter does.
    Unknown cells are impassable (the robot never enters a cell it has not seen) but they are
    *not* inflated: frontier cells border unknown space by definition, so inflating unknown cells
    would make every frontier unreachable and end exploration at once. The robot only ever drives
    to a free frontier cell and senses again before it goes further (``jaxplore.sim.env`` stops it
    before an obstacle it had not seen).

    Args:
        belief: int8[H, W] with the codes of ``jaxplore.sim.grid``.
        inflation_cells: obstacle inflation radius in cells (a Python number, static; 0 = the
            obstacle cells alone).
    """
    inflation_cells = float(inflation_cells)
    if not np.isfinite(inflation_cells) or inflation_cells < 0:
        raise ValueError(f"passable: inflation_cells must be a finite number >= 0, got {inflation_cells}")
    blocked = grid.dilate_footprint(belief == grid.OCCUPIED, inflation_cells)
    return (belief == grid.FREE) & ~blocked


# ------------------------------------------------------------------------------- distance field
def _shift_cells(x: jax.Array, d: int, fill, axis: int) -> jax.Array:
    """``out[..., c, ...] = x[..., c - d, ...]`` along ``axis`` (``fill`` where that falls outside)."""
    config = [(0, 0, 0)] * x.ndim
    config[axis] = (d, -d, 0)
    return jax.lax.pad(x, jnp.array(fill, x.dtype), config)


def _sweep_codes(p: jax.Array, reverse: bool) -> jax.Array:
    """uint8[L, N]: for a sweep over lines (axis 0) from line ``i -/+ 1`` into line ``i``.

    Bit 0: cell passable. Bit 1: the diagonal step from ``(prev, c - 1)`` is allowed (needs the
    orthogonal cells ``(prev, c)`` and ``(i, c - 1)``). Bit 2: the same from ``(prev, c + 1)``. The
    source cell's own passability is carried by the field, which is ``inf`` on impassable cells.
    """
    prev = _shift_cells(p, -1 if reverse else 1, False, 0)
    low = prev & _shift_cells(p, 1, False, 1) & p
    high = prev & _shift_cells(p, -1, False, 1) & p
    u8 = lambda m: m.astype(jnp.uint8)
    return u8(p) | (u8(low) << 1) | (u8(high) << 2)


def _relax_line(line: jax.Array, prev: jax.Array, code: jax.Array) -> jax.Array:
    """float32[N]: ``line`` improved by one step from the neighbouring line ``prev``."""
    low = jnp.where((code & _DIAG_LOW) > 0, _shift_cells(prev, 1, _INF, 0), _INF)
    high = jnp.where((code & _DIAG_HIGH) > 0, _shift_cells(prev, -1, _INF, 0), _INF)
    best = jnp.minimum(jnp.minimum(line, prev + 1.0), jnp.minimum(low, high) + np.float32(SQRT2))
    return jnp.where((code & _PASSABLE) > 0, best, _INF)


def _sweep(field: jax.Array, codes: jax.Array, reverse: bool, span: tuple[jax.Array, jax.Array]) -> jax.Array:
    """One Gauss-Seidel sweep over the rows of ``field`` (in place: one dynamic row update a step).

    ``span = (first, last)``: the rows that hold passable cells (``_line_span``). Rows outside
    it are impassable, hence ``inf`` and unchanged by a sweep, and the first row of a sweep gains
    nothing from the impassable row before it, so the sweep visits only the span's other rows: the
    same updates in the same order, bit for bit, at the cost of the known region instead of the
    whole grid (half the grid, measured, halfway through a 40 m exploration).
    """
    first, last = span
    row = lambda a, i: jax.lax.dynamic_index_in_dim(a, i, 0, keepdims=False)

    def body(k, f):
        i = last - 1 - k if reverse else first + 1 + k
        src = i + 1 if reverse else i - 1
        return jax.lax.dynamic_update_index_in_dim(
            f, _relax_line(row(f, i), row(f, src), row(codes, i)), i, 0
        )

    return jax.lax.fori_loop(0, jnp.maximum(last - first, 0), body, field)


def _line_span(p: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(int32 first, int32 last) row of ``bool[H, W]`` with a set cell (``(0, 0)`` if none)."""
    any_set = jnp.any(p, axis=1)
    n = any_set.shape[0]
    first = jnp.argmax(any_set).astype(jnp.int32)
    last = jnp.where(jnp.any(any_set), n - 1 - jnp.argmax(any_set[::-1]), 0).astype(jnp.int32)
    return first, last


def _initial_field(p: jax.Array, start_rc: jax.Array) -> jax.Array:
    # Built by comparison rather than scatter, so an out-of-range start (negative indices would wrap
    # in a scatter) gives an all-inf field, like a start on an impassable cell.
    h, w = p.shape
    rows = jax.lax.broadcasted_iota(jnp.int32, (h, w), 0)
    cols = jax.lax.broadcasted_iota(jnp.int32, (h, w), 1)
    at_start = (rows == start_rc[0]) & (cols == start_rc[1]) & p
    return jnp.where(at_start, jnp.float32(0.0), _INF)


def _solve(p: jax.Array, init: jax.Array, max_cycles: int) -> tuple[jax.Array, jax.Array]:
    """Sweep cycles from the field ``init`` (sources hold their value, the rest ``inf``) until a
    cycle changes nothing: (float32[H, W] field, int32 cycles run). Multi-source Bellman-Ford."""
    p = p.astype(bool)
    pt = p.T
    down, up = _sweep_codes(p, False), _sweep_codes(p, True)
    right, left = _sweep_codes(pt, False), _sweep_codes(pt, True)

    rows, cols = _line_span(p), _line_span(pt)

    def cycle(f):
        f = _sweep(_sweep(f, down, False, rows), up, True, rows)
        return _sweep(_sweep(f.T, right, False, cols), left, True, cols).T

    return grid.fixed_point(cycle, jnp.where(p, init.astype(jnp.float32), _INF), max_cycles)


def _single_field(p: jax.Array, start_rc: jax.Array, max_cycles: int) -> tuple[jax.Array, jax.Array]:
    """The sweeping solver for one grid: (float32[H, W] field, int32 number of cycles run)."""
    p = p.astype(bool)
    return _solve(p, _initial_field(p, jnp.asarray(start_rc, jnp.int32)), max_cycles)


@functools.lru_cache(maxsize=None)
def _field_fn(max_cycles: int):
    # ``sequential_vmap``: under vmap the batch runs one field after another (module docstring).
    return jax.custom_batching.sequential_vmap(functools.partial(_single_field, max_cycles=max_cycles))


def _check_field_inputs(passable_grid, start_rc, max_sweeps) -> None:
    if np.ndim(passable_grid) != 2:
        raise ValueError(f"distance_field: passable must be 2-D [H, W], got shape {np.shape(passable_grid)}")
    if 0 in np.shape(passable_grid):
        raise ValueError(f"distance_field: passable is empty (shape {np.shape(passable_grid)})")
    if np.shape(start_rc) != (2,):
        raise ValueError(
            f"distance_field: start_rc must be (row, col) of shape (2,), got shape {np.shape(start_rc)}"
        )
    if int(max_sweeps) < 1:
        raise ValueError(f"distance_field: max_sweeps must be >= 1, got {max_sweeps}")


def distance_field_with_cycles(
    passable: jax.Array, start_rc: jax.Array, max_sweeps: int = 4096
) -> tuple[jax.Array, jax.Array]:
    """``distance_field`` and the int32 number of sweep cycles it ran (4 sweeps a cycle)."""
    _check_field_inputs(passable, start_rc, max_sweeps)
    return _field_fn(max(1, -(-int(max_sweeps) // 4)))(passable, start_rc)


def distance_field(passable: jax.Array, start_rc: jax.Array, max_sweeps: int = 4096) -> jax.Array:
    """float32[H, W]: exact geodesic distance, in cells, from ``start_rc`` to every cell.

    8-connected moves: 1 for a straight step, sqrt(2) for a diagonal one, which needs both orthogonal
    neighbours passable (no corner cutting). ``inf`` where a cell cannot be reached, on every
    impassable cell, and everywhere when the start itself is impassable or outside the grid (the
    robot cannot plan from a cell it may not occupy; ``jaxplore.sim.env`` keeps the robot's own cell
    passable for that reason). Equal to Dijkstra on the same graph up to float32 rounding.

    Args:
        passable: bool[H, W] (see ``passable``).
        start_rc: int32[2], the start cell ``(row, col)``.
        max_sweeps: static cap on directional sweeps (rounded up to whole cycles of 4). The solver
            stops earlier when a cycle changes nothing, which is what normally happens; a cap too
            low for the map leaves values that are still valid path lengths (upper bounds) but not
            yet the shortest, and some reachable cells still ``inf``.

    jit- and vmap-able; under ``vmap`` the fields are solved one after another (module docstring).
    """
    return distance_field_with_cycles(passable, start_rc, max_sweeps)[0]


# ------------------------------------------------------------------------ coarse planning grid
def coarsen_passable(passable: jax.Array, factor: int) -> jax.Array:
    """bool[ceil(H / f), ceil(W / f)]: a planning cell is passable only if every belief cell it covers
    is (cells beyond the grid's edge count as impassable). Conservative: see ``distance_field_coarse``."""
    factor = int(factor)
    if factor < 1:
        raise ValueError(f"coarsen_passable: factor must be >= 1, got {factor}")
    h, w = passable.shape
    blocked = jnp.pad(~passable.astype(bool), ((0, -h % factor), (0, -w % factor)), constant_values=True)
    any_blocked = jax.lax.reduce_window(
        blocked.astype(jnp.int8), jnp.int8(0), jax.lax.max, (factor, factor), (factor, factor), "VALID"
    )
    return any_blocked == 0


def planning_factor(cell_m: float | None, resolution: float) -> int:
    """Belief cells per planning cell for ``PlanningConfig.cell_m`` (1 = plan on the belief grid)."""
    if cell_m is None:
        return 1
    factor = int(round(float(cell_m) / float(resolution)))
    if factor < 1 or abs(factor * float(resolution) - float(cell_m)) > 1e-6 * max(float(cell_m), 1.0):
        raise ValueError(
            f"PlanningConfig.cell_m = {cell_m} m must be a whole "
            f"multiple of the belief resolution {resolution} m"
        )
    return factor


def _octile(dr, dc):
    dr, dc = np.abs(dr), np.abs(dc)
    return np.maximum(dr, dc) + (SQRT2 - 1.0) * np.minimum(dr, dc)


def _coarse_fine_field(
    p: jax.Array, start_rc: jax.Array, factor: int, max_cycles: int, refine_cycles: int
) -> jax.Array:
    f = factor
    h, w = p.shape
    p = p.astype(bool)
    start_rc = jnp.asarray(start_rc, jnp.int32)
    # 1. Exact distances near the start, in a window of 2f cells around it (on the belief grid), so
    #    that a robot standing next to an obstacle (its own planning cell blocked) can still plan.
    half = 2 * f
    pad = half + f
    pp = jnp.pad(p, pad, constant_values=False)
    corner = start_rc + pad - half
    window = jax.lax.dynamic_slice(pp, (corner[0], corner[1]), (2 * half + 1, 2 * half + 1))
    local, _ = _solve(window, _initial_field(window, jnp.array([half, half], jnp.int32)), 8 * half)
    inside = grid.in_bounds(start_rc, (h, w))
    local = jnp.where(inside, local, _INF)
    near = jax.lax.dynamic_update_slice(jnp.full(pp.shape, _INF), local, (corner[0], corner[1]))[
        pad : pad + h, pad : pad + w
    ]
    # 2. Exact distances on the planning grid, in belief cells, from every planning cell whose
    #    reference (top-left) belief cell got a distance in step 1.
    coarse = coarsen_passable(p, f)
    hc, wc = coarse.shape
    near_padded = jnp.pad(near, ((0, hc * f - h), (0, wc * f - w)), constant_values=_INF)
    seeds = near_padded[::f, ::f] / f
    d_coarse, _ = _solve(coarse, seeds, max_cycles)
    # 3. Back on the belief grid: reference cell + the octile distance inside the planning cell,
    #    which is all passable. Every finite value is the length of a real path (module docstring).
    offsets = np.mgrid[:f, :f]
    inner = jnp.asarray(_octile(offsets[0], offsets[1]), jnp.float32)
    up = jnp.repeat(jnp.repeat(d_coarse * f, f, axis=0), f, axis=1) + jnp.tile(inner, (hc, wc))
    field = jnp.minimum(up[:h, :w], near)
    # 4. Sweep cycles on the belief grid: reach the cells of blocked planning cells (frontier cells
    #    next to unknown space, cells near obstacles) and make the field consistent for descent.
    field, _ = _solve(p, field, refine_cycles)
    return field


@functools.lru_cache(maxsize=None)
def _coarse_fn(factor: int, max_cycles: int, refine_cycles: int):
    return jax.custom_batching.sequential_vmap(
        functools.partial(
            _coarse_fine_field, factor=factor, max_cycles=max_cycles, refine_cycles=refine_cycles
        )
    )


def distance_field_coarse(
    passable: jax.Array, start_rc: jax.Array, factor: int, max_sweeps: int = 4096, refine_cycles: int = 1
) -> jax.Array:
    """float32[H, W]: distances in belief cells from ``start_rc``, planned on a coarser grid.

    A faster, conservative stand-in for ``distance_field`` (``PlanningConfig.cell_m``; ``factor``
    belief cells per planning cell a side). The planning grid is ``coarsen_passable(passable,
    factor)``; on it the distance is exact (the same sweeps), seeded from exact belief-grid
    distances in a small window around the start. Each belief cell inside a passable planning cell
    then gets the distance of its planning cell's reference (top-left) cell plus the octile distance
    to it, and ``refine_cycles`` sweep cycles on the belief grid carry the distances into the
    remaining passable belief cells nearby (frontier cells border unknown space, so their planning
    cells are blocked) and make the field consistent for ``extract_path``.

    Guarantees: every finite value is the length of a real path on the belief grid, so it is
    never below ``distance_field`` (an upper bound, usually within a few cells); a cell is finite
    only if it is reachable on the belief grid; ``extract_path`` on it returns valid belief-grid
    paths whose ``path_length`` is at most the field at the goal. Not guaranteed: a passage
    narrower than one planning cell (in the passable belief cells) is closed, so cells beyond it can
    be ``inf`` (unreachable) although ``distance_field`` reaches them.

    Args:
        passable: bool[H, W] on the belief grid.
        start_rc: int32[2] belief cell.
        factor: static int >= 1 (1 gives ``distance_field`` with one extra refinement cycle).
        max_sweeps: static cap on the sweeps on the planning grid (as in ``distance_field``).
        refine_cycles: static number of belief-grid sweep cycles after upsampling.
    """
    _check_field_inputs(passable, start_rc, max_sweeps)
    if int(factor) < 1:
        raise ValueError(f"distance_field_coarse: factor must be >= 1, got {factor}")
    if int(refine_cycles) < 1:
        raise ValueError(f"distance_field_coarse: refine_cycles must be >= 1, got {refine_cycles}")
    return _coarse_fn(int(factor), max(1, -(-int(max_sweeps) // 4)), int(refine_cycles))(passable, start_rc)


def plan_field(passable: jax.Array, start_rc: jax.Array, cfg, resolution: float) -> jax.Array:
    """The robot's distance field as ``PlanningConfig`` ``cfg`` asks: exact ``distance_field`` on the
    belief grid when ``cfg.cell_m`` is None, else ``distance_field_coarse``. In belief cells."""
    factor = planning_factor(cfg.cell_m, resolution)
    if factor == 1:
        return distance_field(passable, start_rc, cfg.max_sweeps)
    return distance_field_coarse(passable, start_rc, factor, cfg.max_sweeps)


# --------------------------------------------------------------------------------------- paths
_MOVES = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))


def extract_path(
    field: jax.Array, passable: jax.Array, goal_rc: jax.Array, max_len: int
) -> tuple[jax.Array, jax.Array]:
    """The shortest path from the field's start to ``goal_rc``, by descending the field.

    From the goal, each step goes to the neighbour with the smallest ``field + step cost`` (the same
    move rules as ``distance_field``), until the start (field value 0). The descent runs to the end
    in a ``lax.while_loop`` and keeps the last ``max_len`` cells it visited in a ring buffer: those
    nearest the start. So:

    - path no longer than ``max_len`` cells: ``path_rc[:n]`` runs from the start to the goal and the
      rest repeats the goal;
    - longer path: ``path_rc`` holds its first ``max_len`` cells from the start (it ends short of the
      goal, ``n == max_len`` and ``path_rc[-1] != goal_rc``); a robot that follows it and re-plans
      loses nothing;
    - unreachable goal (``inf``), impassable or out-of-range goal: ``n == 0``, every row is the goal.

    Args:
        field: float32[H, W] from ``distance_field`` (or any field whose finite values each come from
            a neighbour's value plus the step cost).
        passable: bool[H, W], the grid the field was computed on.
        goal_rc: int32[2] ``(row, col)``.
        max_len: static length of the returned path.

    Returns:
        ``(path_rc int32[max_len, 2], n int32)``.
    """
    if int(max_len) < 1:
        raise ValueError(f"extract_path: max_len must be >= 1, got {max_len}")
    if np.ndim(field) != 2 or np.shape(field) != np.shape(passable):
        raise ValueError(
            f"extract_path: field {np.shape(field)} and passable "
            f"{np.shape(passable)} must be the same 2-D shape"
        )
    max_len = int(max_len)
    field, passable = jnp.asarray(field, jnp.float32), jnp.asarray(passable, bool)
    h, w = field.shape
    goal = jnp.asarray(goal_rc, jnp.int32)
    p = jnp.pad(passable.astype(bool), 1, constant_values=False)
    f = jnp.pad(field.astype(jnp.float32), 1, constant_values=_INF)
    moves = jnp.asarray(_MOVES, jnp.int32)
    costs = jnp.asarray([SQRT2 if dr and dc else 1.0 for dr, dc in _MOVES], jnp.float32)

    inside = grid.in_bounds(goal, (h, w))
    safe_goal = jnp.clip(goal, 0, jnp.array([h - 1, w - 1]))
    reachable = (
        inside & jnp.isfinite(field[safe_goal[0], safe_goal[1]]) & passable[safe_goal[0], safe_goal[1]]
    )

    def step(cur):
        # ``cur`` in padded coordinates; the one-cell border is impassable and inf.
        nb = cur[None, :] + moves
        ok = p[nb[:, 0], nb[:, 1]]
        diagonal = (moves[:, 0] != 0) & (moves[:, 1] != 0)
        ok &= ~diagonal | (p[cur[0] + moves[:, 0], cur[1]] & p[cur[0], cur[1] + moves[:, 1]])
        value = jnp.where(ok, f[nb[:, 0], nb[:, 1]] + costs, _INF)
        return nb[jnp.argmin(value)]

    def cond(carry):
        cur, count, _ = carry
        return (f[cur[0], cur[1]] > 0) & (count < h * w)

    def body(carry):
        cur, count, buf = carry
        nxt = step(cur)
        return nxt, count + 1, buf.at[count % max_len].set(nxt - 1)

    buf0 = jnp.broadcast_to(safe_goal, (max_len, 2)).astype(jnp.int32)
    _, count, buf = jax.lax.while_loop(
        lambda c: reachable & cond(c), body, (safe_goal + 1, jnp.int32(1), buf0)
    )
    # ``count`` cells were visited, goal first; the buffer holds the last ``max_len`` of them.
    total = jnp.where(reachable, count, 0)
    n = jnp.minimum(total, max_len)
    i = jnp.arange(max_len)
    path = buf[(total - 1 - i) % max_len]
    path = jnp.where((i < n)[:, None], path, goal[None, :])
    return path.astype(jnp.int32), n.astype(jnp.int32)


def path_length(path_rc: jax.Array, n: jax.Array) -> jax.Array:
    """float32: length in cells of the first ``n`` cells of ``path_rc`` (1 straight, sqrt(2) diagonal)."""
    steps = jnp.diff(path_rc.astype(jnp.float32), axis=0)
    lengths = jnp.sqrt(jnp.sum(steps**2, axis=-1))
    return jnp.sum(jnp.where(jnp.arange(lengths.shape[0]) < n - 1, lengths, 0.0))
