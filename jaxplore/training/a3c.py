"""Asynchronous advantage actor-critic (A3C), as in the paper (section III-D) and Mnih et al. 2016.

``n_threads`` actor-learner threads share one set of parameters (the "central network") and one
optimiser state. Each thread has its own batch of ``n_envs`` auto-resetting environments (with
``group_size`` G: ``n_envs / G`` groups sharing worlds, so G must divide each thread's batch) and its
own key. Before every rollout it takes a local copy of the shared parameters (a reference: JAX
arrays are immutable, so the copy cannot change under it), collects ``n_steps`` decisions, computes
the gradient of the same losses as A2C, and applies it to the *current* shared parameters under a
lock that is held only for the optimiser step, never while another thread computes: a thread does
not wait for the others' rollouts, and its gradient may be a few updates stale, as in A3C.

A test agent thread evaluates the current parameters deterministically (mean w) on fixed worlds
(``config.TEST_AGENT_SEEDS``) every ``eval_every`` updates and reports reward and distance per
episode (the paper's Fig. 4).

The jitted rollout-and-gradient and optimiser functions are compiled once and shared by all
threads; JAX releases the GIL while XLA computes, so threads overlap their rollouts.
"""

from __future__ import annotations

import queue
import threading
import time

import jax
import numpy as np

from jaxplore.training import compiled
from jaxplore.training.config import TrainConfig
from jaxplore.training.learner import NonFiniteError


class A3C:
    """The shared parameters, the actor-learner threads and the test agent.

    Use: ``a3c.start()``, then poll ``a3c.metrics`` / ``a3c.evals`` (queues), ``a3c.snapshot()`` to
    checkpoint, ``a3c.stop()`` for an early stop, ``a3c.join()`` (re-raises a thread's error).
    """

    def __init__(self, env, cfg: TrainConfig, params, opt_state, update: int, key, target_updates: int):
        self.env = env
        self.cfg = cfg
        self.params = params
        self.opt_state = opt_state
        self.update = int(update)
        self.target = int(target_updates)
        self.key = key
        self.n_threads = cfg.threads
        self.thread_updates = [0] * self.n_threads
        self.metrics: queue.Queue = queue.Queue()
        self.evals: queue.Queue = queue.Queue()
        self.error: BaseException | None = None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._learners_done = 0
        self._warm = threading.Event()  # thread 0 compiles first; the others then reuse its compile
        self._grad_step = compiled.grad_step(env, cfg)
        self._apply = compiled.apply(cfg)
        self._init_runner = compiled.init_runner(env, cfg)
        self._evaluate = compiled.evaluate(env, cfg) if cfg.eval_every else None
        self._threads: list[threading.Thread] = []

    def start(self) -> None:
        for i in range(self.n_threads):
            t = threading.Thread(target=self._learner, args=(i,), name=f"a3c-learner-{i}", daemon=True)
            self._threads.append(t)
        if self._evaluate is not None:
            self._threads.append(
                threading.Thread(target=self._test_agent, name="a3c-test-agent", daemon=True)
            )
        for t in self._threads:
            t.start()

    def snapshot(self):
        """``(params, opt_state, update)`` of the shared network, consistent with each other."""
        with self._lock:
            return self.params, self.opt_state, self.update

    def stop(self) -> None:
        self._stop.set()
        with self._changed:
            self._changed.notify_all()

    def alive(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    def join(self, timeout: float | None = None) -> None:
        for t in self._threads:
            t.join(timeout)
        if self.error is not None:
            raise self.error

    def _fail(self, err: BaseException) -> None:
        with self._lock:
            if self.error is None:
                self.error = err
        self.stop()

    def _learner(self, i: int) -> None:
        try:
            if i > 0:
                self._warm.wait()
            runner = self._init_runner(jax.random.fold_in(self.key, i))
            while not self._stop.is_set():
                with self._lock:
                    if self.update >= self.target:
                        break
                    local = self.params
                grads, runner, m = self._grad_step(local, runner)
                m = jax.device_get(m)
                self._warm.set()
                if not bool(m["finite"]):
                    raise NonFiniteError(
                        f"non-finite loss or gradient in A3C thread {i} (loss={float(m['loss'])})"
                    )
                with self._changed:
                    if self.update >= self.target or self._stop.is_set():
                        break
                    params, opt_state, ok = self._apply(self.params, self.opt_state, grads)
                    if not bool(ok):
                        raise NonFiniteError(f"non-finite parameters after an update from A3C thread {i}")
                    self.params, self.opt_state = params, opt_state
                    self.update += 1
                    self.thread_updates[i] += 1
                    u = self.update
                    self._changed.notify_all()
                self.metrics.put((u, i, m, time.perf_counter()))
        except BaseException as e:  # surfaced by join()
            self._fail(e)
        finally:
            self._warm.set()
            with self._changed:
                self._learners_done += 1
                self._changed.notify_all()

    def _test_agent(self) -> None:
        every = self.cfg.eval_every
        keys = compiled.monitor_keys(self.cfg.n_eval_worlds)
        try:
            with self._lock:
                next_eval = (self.update // every + 1) * every
            while True:
                with self._changed:
                    while not (
                        self.update >= next_eval
                        or self._stop.is_set()
                        or self._learners_done == self.n_threads
                    ):
                        self._changed.wait(0.5)
                    if self.update < next_eval:
                        return
                    params, u = self.params, self.update
                result = jax.device_get(self._evaluate(params, keys))
                self.evals.put((u, result))
                next_eval = (u // every + 1) * every
        except BaseException as e:
            self._fail(e)


def per_thread_counts(a3c: A3C) -> np.ndarray:
    """int[n_threads]: updates each thread has applied so far in this session."""
    with a3c._lock:
        return np.asarray(a3c.thread_updates)
