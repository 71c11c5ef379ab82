"""How a batch of environments runs: in chunks on a CPU, ordered so that a chunk's members do alike work.

``jax.vmap`` of an environment step turns every ``while_loop`` of the step (the drive's scans, the
distance field's sweeps, the clustering's iterations) into one loop that runs until the *slowest*
member of the batch is done, every member computing at every iteration. On a CPU, where the
batch's members are computed one vector lane or one loop iteration after another anyway, the
bigger the batch the more of that padding there is: measured on 40 m worlds at 0.2 m, the drive
ran 2.6 times the scans the batch needed at batch 16 and 3.9 times at batch 64, and batch 64 made
fewer decisions per second than batch 16.

``chunked(fn, chunk, order_by)`` returns ``fn`` unchanged for one environment; under ``vmap`` over
a batch bigger than ``chunk`` it

1. orders the batch by ``order_by`` (one float per environment, e.g. the length of the drive it
   is about to make), so that members with similar loops share a chunk;
2. runs ``vmap(fn)`` over consecutive chunks of ``chunk`` environments one after another
   (``lax.map`` with ``batch_size``), each chunk's loops stopping at *its* slowest member;
3. puts the results back in the batch's order.

Each environment is computed exactly as plain ``vmap`` computes it within a batch of its chunk's
shape (tested: equal bit for bit to running the ordered chunks one by one). Plain ``vmap`` itself
is not bit-invariant to the batch size: XLA may vectorise a floating-point reduction differently
for another batch shape (measured: one environment's travelled distance differed in the last bit
between a batch of 20 and batches of 4), so an episode run in another batch arrangement can
differ by such a rounding and, where two candidates tie to that rounding, take another decision
and another course from there (the 50-world comparison, re-run in chunks of 8 instead of batches of
25: 19 of its 450 episodes drove differently, 14 of them the random technique's). Numbers to be
compared are therefore produced by one command, as the studies are.
``chunk=None`` leaves ``vmap`` alone (the choice on a GPU, where a wide batch fills the device);
``default_chunk()`` picks by backend.
"""

from __future__ import annotations

from typing import Callable, Optional

import jax
import jax.numpy as jnp

CPU_CHUNK = 8
"""Environments per chunk on a CPU. Measured at 40 m and 0.2 m (2-core CPU, decisions per CPU
second over 30 decisions from the same resets): batch 64 made 124 with plain ``vmap``, 152 / 149
in sorted chunks of 8 / 16; batch 8 made 152 and batch 16 147, so beyond 8 a bigger chunk only
adds padding."""


def default_chunk() -> Optional[int]:
    """``CPU_CHUNK`` on the CPU backend, ``None`` (one vmapped batch) on accelerators."""
    return CPU_CHUNK if jax.default_backend() == "cpu" else None


def _broadcast(args, in_batched, axis_size):
    return tuple(
        jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)), a, ab)
        for a, ab in zip(args, in_batched)
    )


def chunked(fn: Callable, chunk: Optional[int], order_by: Optional[Callable] = None) -> Callable:
    """``fn`` (one environment's function of array pytrees) that, when ``vmap``-ed over a batch of more
    than ``chunk`` environments, runs in ordered chunks (module docstring).

    Args:
        fn: ``fn(*args) -> pytree`` for one environment.
        chunk: environments per chunk (``None``: plain ``vmap``).
        order_by: ``order_by(*args) -> float32[]`` for one environment, the sort key; ``None`` keeps
            the batch's order.
    """
    if chunk is None:
        return fn
    chunk = int(chunk)
    if chunk < 1:
        raise ValueError(f"chunked: chunk must be >= 1 or None, got {chunk}")

    # ``fn`` and its batch traced once per argument shape: a ``vmap``-ed ``while_loop`` or ``scan``
    # around this function (an episode, a rollout) calls the rule below on every pass of its
    # batching fixed point, and without the cache each pass traced ``fn`` in Python again (four
    # traces of a step per vmapped episode). XLA inlines the nested calls: the same operations
    # (checked on an episode program's optimised HLO). The chunked path keeps the plain ``fn``: a
    # nested call there let XLA reshape a loop's carry, a program that is no longer the same.
    traced, traced_batch = jax.jit(fn), jax.jit(jax.vmap(fn))

    @jax.custom_batching.custom_vmap
    def one(*args):
        return traced(*args)

    @one.def_vmap
    def batched(axis_size, in_batched, *args):
        args = _broadcast(args, in_batched, axis_size)
        if axis_size <= chunk:
            out = traced_batch(*args)
        else:
            if order_by is not None:
                order = jnp.argsort(jax.vmap(order_by)(*args), stable=True)
                args = jax.tree.map(lambda x: x[order], args)
            out = jax.lax.map(lambda xs: fn(*xs), args, batch_size=chunk)
            if order_by is not None:
                inverse = jnp.argsort(order)
                out = jax.tree.map(lambda x: x[inverse], out)
        return out, jax.tree.map(lambda _: True, out)

    return one
