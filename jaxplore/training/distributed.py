"""Data-parallel A2C over several devices and machines, with JAX's own runtime.

Devices. ``DataParallel`` lays the devices on a 1-D mesh (axis ``"data"``) and compiles the
*single-device* A2C step (``learner.make_grad_step`` / ``make_apply``, the same code) with
shardings: every array of the environment batch (environment state, LSTM state, episode
bookkeeping: leading axis B) is split into ``n_devices`` blocks of ``B / n_devices`` along B;
parameters, optimiser state, the learner key and the metrics are replicated. Each device then runs
the rollout, the network and the loss of its own environments, and the gradient of the loss (a
mean over the whole batch) becomes a per-device partial sum followed by an all-reduce over
``"data"`` inside the compiled step: the data-parallel gradient average. It is the *global*
masked mean (valid decisions summed over every device, then divided by their global count), so
devices whose environments finished at different times are weighted exactly as in one batch,
which a ``pmean`` of per-device means would not do. The optimiser step then runs replicated,
identically on every device.

How, and why it equals one device. The learner's part (network, loss, gradient, the random draws)
is left to XLA's SPMD partitioner (``jit`` with ``NamedSharding``): it is the single-device
program, so a sharded run equals a single-device run with the same config and seed to float
rounding, by construction. JAX's random numbers are partitionable (``jax_threefry_partitionable``,
the default), so the world drawn for environment ``i`` and the ``w`` it samples do not depend on
the device it lives on, and the loss needs no rewrite for global means. Two adaptations keep every
device on its own environments:

- The environments step under ``shard_map`` (``PerDeviceEnv``): each device runs ``vmap`` of the
  environment's functions on its block with no communication. Left to the partitioner, a batched
  ``while_loop`` (the planner's sweeps, the candidate clustering) would wait for every environment
  of every device, an all-reduce per iteration, and the distance field's ``sequential_vmap`` (one
  environment after another) cannot be split at all, so every device would compute all of them.
- The network runs per environment (``PerEnvNet``: ``vmap`` over B). The actor-critic flattens its
  [T, B] inputs time-major to T * B images; with B split, a device's share of T * B is not one
  block and XLA would gather the whole batch and run every convolution on every device (measured:
  1.35x less work per device on 4 devices instead of 3.95x with ``PerEnvNet``).

Both compute the same numbers as the plain step, up to float rounding (tested). 1 device or many
need no change of code or config; ``n_envs`` must divide by the device count, and each device's
batch by ``group_size`` (a group of environments that share a world lives on one device).

One device. ``SingleDevice`` has ``DataParallel``'s methods over the plain compiled functions of
``jaxplore.training.compiled`` (no sharding; placing and gathering return their input), so the
training loop (``jaxplore.training.run``) has one code path; ``backend(parallel, cfg)`` picks it.

Hosts. ``initialize`` calls ``jax.distributed.initialize`` (coordinator address, process count and
process id from arguments or the ``JAXPLORE_COORDINATOR``, ``JAXPLORE_NUM_PROCESSES`` and
``JAXPLORE_PROCESS_ID`` environment variables, or JAX's own cluster detection: SLURM, Open MPI,
Cloud TPU), after choosing gloo for collectives between CPU processes. The mesh then spans every
process's devices. Each process computes only its own devices' blocks: the initial environments
come out of one compiled ``a2c.init`` whose outputs are batch-sharded, so each process resets only
its environments, on the same worlds as the single-process run with the same seed.

Checkpoints. ``to_host`` gathers the batch-sharded arrays of every process (a collective every
process joins), so a checkpoint holds the whole batch and a single-device run resumes it exactly;
only process 0 writes it. A sharded run resumes any checkpoint (single- or multi-device) by
placing each process's blocks from the whole-batch arrays (``put``). Every process reads the run
folder on ``--resume``: on a cluster it must be on a shared file system (or copied to every host).

A3C stays single-host: its threads share parameters in one process's memory.
"""

from __future__ import annotations

import inspect
import os
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxplore import policy
from jaxplore.training import a2c, compiled, learner
from jaxplore.training.compile_options import training_jit
from jaxplore.training.config import TrainConfig
from jaxplore.training.trajectories import Runner

try:  # jax >= 0.7
    from jax import shard_map as _shard_map
except ImportError:  # older jax
    from jax.experimental.shard_map import shard_map as _shard_map
# The environment's loops start from constants and carry per-device values, which shard_map's type
# check of replication would reject; the blocks are independent, so the check is switched off
# (``check_vma`` in new jax, ``check_rep`` before).
_NO_CHECK = (
    {"check_vma": False} if "check_vma" in inspect.signature(_shard_map).parameters else {"check_rep": False}
)

AXIS = "data"
"""The mesh axis the environment batch is split along."""

ENV_COORDINATOR = "JAXPLORE_COORDINATOR"
ENV_NUM_PROCESSES = "JAXPLORE_NUM_PROCESSES"
ENV_PROCESS_ID = "JAXPLORE_PROCESS_ID"


# --------------------------------------------------------------------------- several machines


@dataclass(frozen=True)
class ClusterSpec:
    """Where this process sits in a multi-process run; all ``None`` for a single process.

    Attributes:
        coordinator: ``"host:port"`` of process 0's coordination service (every process gives the
            same address; process 0 listens on it).
        num_processes: how many processes take part.
        process_id: this process's rank, in ``[0, num_processes)``.
    """

    coordinator: str | None = None
    num_processes: int | None = None
    process_id: int | None = None

    @property
    def given(self) -> bool:
        return self.coordinator is not None


def _int_or_none(value, name: str) -> int | None:
    if value is None or value == "":
        return None
    try:
        return int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an integer, got {value!r}") from None


def cluster_spec(coordinator=None, num_processes=None, process_id=None, environ=None) -> ClusterSpec:
    """A checked ``ClusterSpec`` from arguments, falling back field by field on the environment
    variables ``JAXPLORE_COORDINATOR``, ``JAXPLORE_NUM_PROCESSES``, ``JAXPLORE_PROCESS_ID``.

    Raises ``ValueError`` naming the problem: a coordinator without ``host:port``, a process count
    or id without a coordinator (or the reverse), a count below 1, an id outside ``[0, count)``.
    """
    environ = os.environ if environ is None else environ
    coordinator = coordinator or environ.get(ENV_COORDINATOR) or None
    n = _int_or_none(
        num_processes if num_processes is not None else environ.get(ENV_NUM_PROCESSES),
        "the number of processes",
    )
    pid = _int_or_none(
        process_id if process_id is not None else environ.get(ENV_PROCESS_ID), "the process id"
    )
    if coordinator is None:
        if n is not None or pid is not None:
            raise ValueError(
                f"a process count or id was given without a coordinator address "
                f"(--coordinator HOST:PORT or {ENV_COORDINATOR})"
            )
        return ClusterSpec()
    host, sep, port = str(coordinator).rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"the coordinator address must look like HOST:PORT, got {coordinator!r}")
    if n is None or pid is None:
        missing = [
            name
            for name, v in (
                ("--num-processes / " + ENV_NUM_PROCESSES, n),
                ("--process-id / " + ENV_PROCESS_ID, pid),
            )
            if v is None
        ]
        raise ValueError(f"a coordinator address needs {' and '.join(missing)}")
    if n < 1:
        raise ValueError(f"the number of processes must be >= 1, got {n}")
    if not 0 <= pid < n:
        raise ValueError(f"the process id must be in [0, {n}), got {pid}")
    return ClusterSpec(coordinator=str(coordinator), num_processes=n, process_id=pid)


def initialize(spec: ClusterSpec | None = None, *, auto: bool = False, timeout_s: int = 300) -> bool:
    """Join a multi-process run with ``jax.distributed.initialize``; call before any JAX computation.

    ``spec`` (see ``cluster_spec``) names the coordinator, process count and id. With no address
    and ``auto=True``, JAX detects the cluster itself (SLURM, Open MPI, Cloud TPU, ...). Otherwise
    nothing happens (a single-process run). ``timeout_s``: how long to wait for every process to
    join. Collectives between CPU processes use gloo (set before initialising, as JAX requires).
    Returns True when this process is part of an initialised multi-process run.
    """
    spec = spec or ClusterSpec()
    if jax.distributed.is_initialized():
        return True
    if not spec.given and not auto:
        return False
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, ValueError):  # a JAX without the option (gloo is then the default)
        pass
    if spec.given:
        jax.distributed.initialize(
            coordinator_address=spec.coordinator,
            num_processes=spec.num_processes,
            process_id=spec.process_id,
            initialization_timeout=int(timeout_s),
        )
    else:
        jax.distributed.initialize(initialization_timeout=int(timeout_s))
    return True


# --------------------------------------------------------------------------- several devices


@struct.dataclass
class WholeBatchBeta(policy.Beta):
    """A ``Beta`` over a device-split batch whose ``sample`` draws the whole batch's ``w`` on every
    device and keeps each device's block (``shard_map``): the numbers one device draws. The batch
    is tiny next to an environment step (two floats per environment gathered per decision), while
    a sampler split across devices would all-reduce at every iteration of its rejection loops."""

    mesh: Any = struct.field(pytree_node=False, default=None)

    def sample(self, key: jax.Array) -> jax.Array:
        n = 1 if self.mesh is None else self.mesh.size
        if n == 1 or self.alpha.ndim != 1 or self.alpha.shape[0] % n:
            return super().sample(key)
        block = self.alpha.shape[0] // n

        def whole(key, ab):  # ab: float32[2, B], the whole batch (one all-gather)
            w = policy.Beta(alpha=ab[0], beta=ab[1]).sample(key)
            return jax.lax.dynamic_slice_in_dim(w, jax.lax.axis_index(AXIS) * block, block)

        P = PartitionSpec
        ab = jnp.stack([self.alpha, self.beta])
        return _shard_map(whole, mesh=self.mesh, in_specs=(P(), P()), out_specs=P(AXIS), **_NO_CHECK)(key, ab)


class PerEnvNet:
    """``ActorCritic`` applied environment by environment (``vmap`` over B): same parameters, same
    ``apply(variables, carry, obs, reset)`` contract, same results up to float rounding.

    Inputs and outputs are as ``ActorCritic.__call__``: carry (c, h) float32[B, F], obs
    float32[T, B, 3, 64, 64], reset bool[T, B] -> (carry, Beta[T, B], value float32[T, B]).
    See the module docstring for why the sharded step needs it (a one-line change in
    ``ActorCritic``, flattening [T, B] batch-major, would make it unnecessary). With ``dp``, the
    distribution is a ``WholeBatchBeta`` on its devices.
    """

    def __init__(self, net: policy.ActorCritic, dp: "DataParallel | None" = None):
        self.net = net
        self.cfg = net.cfg
        self.dp = dp

    def apply(self, variables, carry, obs, reset):
        def one(c, o, r):  # c: (float32[F], float32[F]); o: float32[T, 3, 64, 64]; r: bool[T]
            c, dist, value = self.net.apply(
                variables, jax.tree.map(lambda x: x[None], c), o[:, None], r[:, None]
            )
            return jax.tree.map(lambda x: x[0], c), jax.tree.map(lambda x: x[:, 0], dist), value[:, 0]

        carry, dist, value = jax.vmap(one, in_axes=(0, 1, 1), out_axes=(0, 1, 1))(carry, obs, reset)
        if self.dp is not None:
            dist = WholeBatchBeta(alpha=dist.alpha, beta=dist.beta, mesh=self.dp.mesh)
        return carry, dist, value


def per_device(fn, mesh: Mesh):
    """``fn`` (one environment's function) that, when ``vmap``-ed over a batch divisible by the
    device count, runs ``vmap(fn)`` on each device's block (``shard_map``) instead of leaving the
    batched program to the SPMD partitioner."""
    n = mesh.size

    @jax.custom_batching.custom_vmap
    def per_env(*args):
        return fn(*args)

    @per_env.def_vmap
    def batched(axis_size, in_batched, *args):
        args = tuple(
            jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)), a, ab)
            for a, ab in zip(args, in_batched)
        )
        if axis_size % n:  # e.g. the one-environment example that initialises the network
            out = jax.vmap(fn)(*args)
        else:
            spec = (PartitionSpec(AXIS),) * len(args)
            out = _shard_map(
                jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=PartitionSpec(AXIS), **_NO_CHECK
            )(*args)
        return out, jax.tree.map(lambda _: True, out)

    return per_env


class PerDeviceEnv:
    """``env`` whose methods, ``vmap``-ed over the batch as the rollout does, step each device's own
    environments on that device with no communication (``shard_map``); see the module docstring.
    Same methods (``reset``, ``step``, ``step_autoreset``, ``observe``, ``select``), same results;
    other attributes are the wrapped environment's."""

    METHODS = ("reset", "step", "step_autoreset", "observe", "select")

    def __init__(self, env, mesh: Mesh):
        self.env = env
        self.cfg = env.cfg
        for name in self.METHODS:
            if hasattr(env, name):
                setattr(self, name, per_device(getattr(env, name), mesh))

    def __getattr__(self, name):  # anything else: the wrapped environment's
        return getattr(self.env, name)


class DataParallel:
    """Data-parallel A2C on ``devices`` (default: every device of every process).

    ``init(env, cfg)``, ``init_runner(env, cfg)``, ``grad_step(env, cfg)`` and ``apply(cfg)`` are
    the sharded counterparts of ``jaxplore.training.compiled``'s functions (same signatures),
    compiled once per environment, config and device set. ``put_state`` / ``put_runner`` place
    host or single-device arrays on the mesh; ``to_host`` brings them back as numpy. ``SingleDevice``
    has the same methods for one device.
    """

    def __init__(self, devices=None):
        self.devices = tuple(jax.devices() if devices is None else devices)
        if not self.devices:
            raise ValueError("DataParallel needs at least one device")
        self.mesh = Mesh(np.array(self.devices, dtype=object), (AXIS,))
        self.batch = NamedSharding(self.mesh, PartitionSpec(AXIS))
        self.replicated = NamedSharding(self.mesh, PartitionSpec())

    @property
    def n_devices(self) -> int:
        return len(self.devices)

    @property
    def process_count(self) -> int:
        return len({d.process_index for d in self.devices})

    @property
    def is_main(self) -> bool:
        """True on process 0 (the one that logs and writes checkpoints)."""
        return jax.process_index() == 0

    def __repr__(self) -> str:
        return f"DataParallel({self.n_devices} devices, {self.process_count} processes)"

    def check(self, cfg: TrainConfig) -> None:
        """ValueError unless ``cfg`` can train data-parallel on these devices."""
        if cfg.policy.kind != "weight":
            raise ValueError(
                f"data-parallel training serves the w-policy only (policy.kind 'weight'), got "
                f"{cfg.policy.kind!r}: its device-exact pieces, the per-environment network (PerEnvNet) "
                "and the whole-batch sampler (WholeBatchBeta), exist for the Beta over w, not yet for "
                "the scorer's Categorical over candidate slots; train the scorer on one device "
                "(parallel=None, or a single process with one device)"
            )
        if cfg.mode != "a2c":
            raise ValueError(
                f"data-parallel training is synchronous A2C only (mode 'a2c'), got mode {cfg.mode!r}; "
                "A3C's threads share parameters in one process: run it as a single process"
            )
        if cfg.n_envs % self.n_devices:
            lo = max(self.n_devices, cfg.n_envs // self.n_devices * self.n_devices)
            raise ValueError(
                f"n_envs ({cfg.n_envs}) must be divisible by the {self.n_devices} devices of the run "
                f"({self.process_count} process(es)): each device runs n_envs / devices environments; "
                f"e.g. n_envs={lo} or {lo + self.n_devices}"
            )
        per_device = cfg.n_envs // self.n_devices
        if per_device % cfg.group_size:
            raise ValueError(
                f"group_size ({cfg.group_size}) must divide each device's batch (n_envs / devices = "
                f"{cfg.n_envs} / {self.n_devices} = {per_device}), so that a group's worlds and its "
                f"baseline stay on one device"
            )

    # ----------------------------------------------------------- shardings and compiled functions

    def runner_shardings(self, runner: Runner) -> Runner:
        """Shardings of a ``Runner`` (arrays or shapes): batch-split, except the replicated key."""
        batch = lambda tree: jax.tree.map(lambda _: self.batch, tree)
        return Runner(
            env_state=batch(runner.env_state),
            carry=batch(runner.carry),
            reset=self.batch,
            ep_distance=self.batch,
            key=self.replicated,
        )

    def state_shardings(self, tree):
        """Replicated shardings for any pytree (parameters, optimiser state, a ``TrainState``)."""
        return jax.tree.map(lambda _: self.replicated, tree)

    def init(self, env, cfg: TrainConfig):
        """``key -> (TrainState, Runner)``: replicated state, batch-sharded fresh environments."""
        self.check(cfg)
        fn = _init(env, compiled.compute_config(cfg), self.devices)
        return lambda key: fn(self.replicate(key))

    def init_runner(self, env, cfg: TrainConfig):
        """``key -> Runner`` of fresh batch-sharded environments (reuses the compiled ``init``)."""
        init = self.init(env, cfg)
        return lambda key: init(key)[1]

    def grad_step(self, env, cfg: TrainConfig):
        """``(params, runner) -> (grads, runner, metrics)``: the rollout of every device's
        environments and the gradient of the whole batch's loss (all-reduced), replicated."""
        self.check(cfg)
        return _grad_step(env, compiled.compute_config(cfg), self.devices)

    def apply(self, cfg: TrainConfig):
        """``(params, opt_state, grads) -> (params, opt_state, finite)``, replicated."""
        return _apply(compiled.compute_config(cfg), self.devices)

    # ----------------------------------------------------------- moving arrays

    def put(self, tree, shardings):
        """Place ``tree`` (numpy, single-device or global arrays) with ``shardings`` (a matching
        tree). Every process passes the whole arrays; each keeps only its devices' blocks."""

        def one(x, s):
            if isinstance(x, jax.Array) and x.sharding == s:
                return x
            if isinstance(x, jax.Array) and not x.is_fully_addressable:
                return jax.jit(lambda y: y, out_shardings=s)(x)  # a collective reshard
            host = np.asarray(x)
            return jax.make_array_from_callback(host.shape, s, lambda index: host[index])

        return jax.tree.map(one, tree, shardings)

    def replicate(self, tree):
        return self.put(tree, self.state_shardings(tree))

    def put_state(self, tree):
        """Replicate a ``TrainState`` (or parameters / optimiser state) on every device."""
        return self.replicate(tree)

    def put_runner(self, runner: Runner) -> Runner:
        """Split a whole-batch ``Runner`` (e.g. from a checkpoint) across the devices."""
        return self.put(runner, self.runner_shardings(runner))

    def to_host(self, tree):
        """Numpy copies of every leaf: replicated leaves from this process's own copy, batch-split
        leaves gathered from every process. Collective when some leaf is split across processes
        (every process must call it then, in the same order)."""
        leaves, treedef = jax.tree.flatten(tree)
        out = [None] * len(leaves)
        spread = []
        for i, x in enumerate(leaves):
            if not isinstance(x, jax.Array) or x.is_fully_addressable:
                out[i] = np.asarray(x)
            elif x.is_fully_replicated:
                out[i] = np.asarray(x.addressable_data(0))
            else:
                spread.append(i)
        if spread:
            gathered = multihost_utils.process_allgather([leaves[i] for i in spread], tiled=True)
            for i, g in zip(spread, gathered):
                out[i] = np.asarray(g)
        return jax.tree.unflatten(treedef, out)

    def local(self, tree):
        """This process's copy of a replicated tree (e.g. the parameters) as single-device arrays,
        for functions compiled for one device (the test agent) and for the caller."""
        return jax.tree.map(jnp.asarray, self.to_host(tree))

    def agree(self, flag: bool) -> bool:
        """Process 0's ``flag`` on every process (a collective when there are several): decisions
        such as "the wall-time budget is spent" must be the same everywhere, or the processes would
        wait for each other forever."""
        if jax.process_count() == 1:
            return bool(flag)
        return bool(multihost_utils.broadcast_one_to_all(np.int32(bool(flag))))

    def checkpoint_info(self) -> dict:
        """What a checkpoint records about the set-up: ``devices`` and ``processes``."""
        return {"devices": self.n_devices, "processes": self.process_count}


class SingleDevice:
    """One device, the default set-up: ``DataParallel``'s methods over the plain compiled
    functions of ``jaxplore.training.compiled`` (nothing to shard, place or gather), so the
    training loop has one code path for both. A3C runs here too (its threads call ``compiled``).

    ``init``, ``init_runner``, ``grad_step`` and ``apply`` are ``compiled``'s; ``put_state``,
    ``put_runner`` and ``local`` return their argument; ``to_host`` is ``jax.device_get``;
    ``agree`` returns its flag; a checkpoint records nothing about the set-up (``checkpoint_info``).
    """

    n_devices = 1
    process_count = 1
    is_main = True

    def __repr__(self) -> str:
        return "SingleDevice()"

    def check(self, cfg: TrainConfig) -> None:
        """Every valid ``TrainConfig`` runs on one device."""

    def init(self, env, cfg: TrainConfig):
        return compiled.init_a2c(env, cfg)

    def init_runner(self, env, cfg: TrainConfig):
        return compiled.init_runner(env, cfg)

    def grad_step(self, env, cfg: TrainConfig):
        return compiled.grad_step(env, cfg)

    def apply(self, cfg: TrainConfig):
        return compiled.apply(cfg)

    def put_state(self, tree):
        return tree

    def put_runner(self, runner: Runner) -> Runner:
        return runner

    def to_host(self, tree):
        return jax.device_get(tree)

    def local(self, tree):
        return tree

    def agree(self, flag: bool) -> bool:
        return bool(flag)

    def checkpoint_info(self) -> dict:
        return {}


def backend(parallel, cfg: TrainConfig) -> DataParallel | SingleDevice:
    """The set-up a run trains on: ``resolve(parallel, cfg)``, or ``SingleDevice()`` where that
    is ``None``. Same arguments and errors as ``resolve``."""
    dp = resolve(parallel, cfg)
    return SingleDevice() if dp is None else dp


def resolve(parallel, cfg: TrainConfig) -> DataParallel | None:
    """The data-parallel set-up a run uses: ``parallel`` is ``"auto"`` (data-parallel A2C when this
    run sees more than one device or process, else the plain single-device path), ``None`` (the
    single-device path) or a ``DataParallel``. Raises ValueError for an impossible combination
    (A3C or no sharding in a multi-process run, ``n_envs`` not divisible by the device count)."""
    multi = jax.process_count() > 1
    if parallel is None:
        if multi:
            raise ValueError("a multi-process run trains data-parallel; parallel=None is single-process only")
        return None
    if isinstance(parallel, DataParallel):
        parallel.check(cfg)
        return parallel
    if parallel != "auto":
        raise ValueError(f"parallel must be 'auto', None or a DataParallel, got {parallel!r}")
    if not multi and (cfg.mode != "a2c" or jax.device_count() == 1):
        return None  # one device, or A3C on one host (it runs on the default device)
    dp = DataParallel()
    dp.check(cfg)
    return dp


# --------------------------------------------------------------------------- compiled, cached


def _shardings(dp: DataParallel, env, cfg: TrainConfig):
    ts, runner = jax.eval_shape(lambda key: a2c.init(env, cfg, key), jax.random.PRNGKey(0))
    return dp.state_shardings(ts), dp.runner_shardings(runner)


@compiled._cached
def _init(env, cfg, devices):
    dp = DataParallel(devices)
    ts_sh, runner_sh = _shardings(dp, env, cfg)
    local_env = PerDeviceEnv(env, dp.mesh)
    return training_jit(
        lambda key: a2c.init(local_env, cfg, key),
        in_shardings=dp.replicated,
        out_shardings=(ts_sh, runner_sh),
    )


@compiled._cached
def _grad_step(env, cfg, devices):
    dp = DataParallel(devices)
    ts_sh, runner_sh = _shardings(dp, env, cfg)
    step = learner.make_grad_step(
        PerDeviceEnv(env, dp.mesh), PerEnvNet(policy.ActorCritic(cfg.network), dp), cfg
    )
    return training_jit(
        step, in_shardings=(ts_sh.params, runner_sh), out_shardings=(ts_sh.params, runner_sh, dp.replicated)
    )


@compiled._cached
def _apply(cfg, devices):
    dp = DataParallel(devices)
    return training_jit(learner.make_apply(learner.make_optimizer(cfg)), out_shardings=dp.replicated)
