"""Chunked batches (jaxplore.sim.batching) and the environment's use of them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplore.config import EnvConfig
from jaxplore.sim import batching, worlds
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import baselines
from tiny_configs import SMALL


def _collatz(n, scale):
    """A per-member while loop (trip counts differ between members) and a float output: int and
    float parts that plain vmap computes member by member."""

    def body(c):
        m, steps = c
        return jnp.where(m % 2 == 0, m // 2, 3 * m + 1), steps + 1

    _, steps = jax.lax.while_loop(lambda c: c[0] > 1, body, (n, jnp.int32(0)))
    return {"steps": steps, "scaled": steps.astype(jnp.float32) * scale, "n": n}


def _order_by_n(n, scale):
    return n.astype(jnp.float32)


@pytest.mark.parametrize("batch", [1, 3, 7, 12])
@pytest.mark.parametrize("order", [None, _order_by_n])
def test_chunked_equals_vmap_for_member_independent_work(batch, order):
    n = jnp.asarray(np.random.default_rng(batch).integers(1, 60, batch), jnp.int32)
    scale = jnp.float32(0.5)  # not batched: broadcast inside the rule
    want = jax.vmap(_collatz, in_axes=(0, None))(n, scale)
    got = jax.jit(jax.vmap(batching.chunked(_collatz, 3, order), in_axes=(0, None)))(n, scale)
    for k in want:
        np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(want[k]))
    # The outputs come back in the batch's order, not the sorted one.
    np.testing.assert_array_equal(np.asarray(got["n"]), np.asarray(n))


def test_chunked_inside_scan_and_unbatched_is_fn():
    f = batching.chunked(_collatz, 2, _order_by_n)
    one = f(jnp.int32(27), jnp.float32(1.0))
    assert int(one["steps"]) == 111  # the known Collatz count of 27
    ns = jnp.arange(1, 10, dtype=jnp.int32)

    def body(c, _):
        return c, jax.vmap(f, in_axes=(0, None))(ns + c, jnp.float32(1.0))["steps"]

    _, out = jax.lax.scan(body, jnp.int32(0), None, length=2)
    want = jax.vmap(_collatz, in_axes=(0, None))(ns, jnp.float32(1.0))["steps"]
    np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(want))


def test_fn_is_traced_once_per_shape_inside_a_vmapped_loop():
    """A vmapped ``while_loop`` around ``chunked(fn)`` calls the batching rule on every pass of its
    fixed point (here a carry that starts unbatched); ``fn`` itself is traced once unbatched and
    once batched, however many passes there are, and the loop still equals plain ``vmap``."""
    calls = []

    def fn(n, scale):
        calls.append(1)
        return _collatz(n, scale)

    f = batching.chunked(fn, 4)

    def episode(n):
        def body(c):
            i, total = c
            return i + 1, total + f(n + i, jnp.float32(1.0))["steps"]

        return jax.lax.while_loop(lambda c: c[0] < 3, body, (jnp.int32(0), jnp.int32(0)))[1]

    ns = jnp.asarray([5, 9, 27], jnp.int32)
    got = jax.jit(jax.vmap(episode))(ns)
    assert len(calls) == 2, f"fn traced {len(calls)} times"
    want = [sum(int(_collatz(n + i, 1.0)["steps"]) for i in range(3)) for n in (5, 9, 27)]
    np.testing.assert_array_equal(np.asarray(got), want)


def test_bad_chunk_and_defaults():
    with pytest.raises(ValueError, match="chunk must be >= 1"):
        batching.chunked(_collatz, 0)
    assert batching.chunked(_collatz, None) is _collatz
    assert batching.default_chunk() == (batching.CPU_CHUNK if jax.default_backend() == "cpu" else None)


def test_env_chunk_is_part_of_its_identity():
    cfg = EnvConfig.paper(size_m=12.0, resolution_m=0.2)
    assert ExplorationEnv(cfg, chunk=2) != ExplorationEnv(cfg, chunk=None)
    assert ExplorationEnv(cfg, chunk=2) == ExplorationEnv(cfg, chunk=2)
    assert hash(ExplorationEnv(cfg, chunk=2)) == hash(ExplorationEnv(cfg, chunk=2))
    assert ExplorationEnv(cfg).chunk == batching.default_chunk()


def _leaves(tree):
    return [
        np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x)
        for x in jax.tree.leaves(tree)
    ]


def test_env_step_in_chunks_is_the_ordered_chunks_run_one_by_one():
    """4 environments in chunks of 2, ordered by the drive they are about to make, against the same
    chunks stepped by hand with plain vmap: equal bit for bit, and back in the batch's order."""
    env, plain = ExplorationEnv(SMALL, chunk=2), ExplorationEnv(SMALL, chunk=None)
    keys = jax.random.split(jax.random.key(2), 4)
    state = jax.jit(jax.vmap(plain.reset))(keys, worlds.generate_batch(keys, SMALL))
    action = jax.vmap(baselines.hybrid(0.3))(state)

    got = jax.jit(jax.vmap(env.step))(state, action)
    order = np.argsort(np.asarray(jax.vmap(env._drive_order)(state, action)), kind="stable")
    assert not np.array_equal(order, np.arange(4))  # the ordering is exercised
    step = jax.jit(jax.vmap(plain.step))
    pieces = [step(jax.tree.map(lambda x: x[idx], state), action[idx]) for idx in (order[:2], order[2:])]
    by_hand = jax.tree.map(lambda *xs: jnp.concatenate(xs)[np.argsort(order)], *pieces)
    for a, b in zip(_leaves(got), _leaves(by_hand)):
        np.testing.assert_array_equal(a, b)
