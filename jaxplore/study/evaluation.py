"""The comparison study (paper, section IV-B) and the scalability study (IV-A), host side.

Every technique runs in the same worlds from the same start poses (one key per world), each
episode until exploration is finished or a cap on decisions. Episodes of one technique run as one
vmapped, jitted program (``jaxplore.study.episodes.run_episode``); this module turns the logs into the
paper's numbers and more:

- objective (2) with ``D_h`` = the reference technique's travelled distance in that world;
- the Fig. 6 value: objective / (D_h * the technique's own total gain), i.e. reward (6) at that
  horizon; and the area-normalised objective / (D_h * explorable cells), whose denominator is the
  same for every technique in a world;
- coverage vs distance, distance to 90 / 95 / 99 % coverage, final coverage, decisions;
- victims (``episodes`` module): distance until half and until all are found;
- Friedman, Wilcoxon signed-rank against the reference with Bonferroni correction, bootstrap CIs.

Seeds: training draws worlds from seeds below ``EVAL_SEED_START``; evaluation seeds must be at or
above it (``check_eval_seeds`` raises otherwise).
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import EnvConfig
from jaxplore.sim import metrics
from jaxplore.sim.env import ExplorationEnv
from jaxplore.sim.worlds import World
from jaxplore.study import statistics
from jaxplore.study.baselines import BASELINES, TECHNIQUES
from jaxplore.study.episodes import Chooser, EpisodeLog, driven_route, from_baseline, run_episode

EVAL_SEED_START = 1_000_000
"""Evaluation worlds come from seeds >= this; training uses seeds below it."""

COVERAGE_LEVELS = (0.90, 0.95, 0.99)


DECISION_CAP = 300
"""Decisions per episode at most on worlds up to ``DECISION_CAP_REFERENCE_M`` a side."""
DECISION_CAP_REFERENCE_M = 40.0


def decision_cap(size_m: float) -> int:
    """The cap on decisions per evaluation episode for a ``size_m`` world: 300 up to 40 m, then
    growing with the area (a whole exploration's decisions do: 31 / 104 / 194 / 344 at 20 / 40 / 60 /
    80 m for the shipped policy), so an 80 m exploration is not cut at 300.
    A while-loop rollout stops when its batch is done, so a loose cap costs nothing."""
    if not size_m > 0:
        raise ValueError(f"decision_cap: size_m must be > 0, got {size_m}")
    return int(np.ceil(DECISION_CAP * max(1.0, (size_m / DECISION_CAP_REFERENCE_M) ** 2)))


def check_eval_seeds(seeds: Sequence[int]) -> list[int]:
    """The seeds as ints; ``ValueError`` if any overlaps the training range or repeats."""
    seeds = [int(s) for s in seeds]
    overlap = [s for s in seeds if s < EVAL_SEED_START]
    if overlap:
        raise ValueError(
            f"evaluation seeds {overlap[:5]}{'...' if len(overlap) > 5 else ''} overlap the training seeds "
            f"(training uses seeds below {EVAL_SEED_START}); use seeds >= {EVAL_SEED_START}"
        )
    if len(set(seeds)) != len(seeds):
        raise ValueError("evaluation seeds repeat; each world must be drawn once")
    return seeds


def check_study_sizes(n_worlds: int, *, max_decisions: int, n_victims: int, batch_size: int = 1) -> None:
    """``ValueError`` naming a size a study cannot run with: at least one world, one decision and
    one world per batch; no negative number of victims."""
    for name, value, least in (
        ("worlds", n_worlds, 1),
        ("max_decisions", max_decisions, 1),
        ("n_victims", n_victims, 0),
        ("batch_size", batch_size, 1),
    ):
        if int(value) < least:
            raise ValueError(f"a study needs {name} >= {least}, got {value}")


def default_eval_seeds(n: int, start: int = EVAL_SEED_START) -> list[int]:
    """``n`` evaluation seeds from ``start`` on."""
    return list(range(start, start + n))


@dataclass
class EpisodeResult:
    """One technique's episode in one world, in plain numbers (JSON-ready via ``to_dict``)."""

    technique: str
    world: str
    n_steps: int
    travelled_m: float
    final_coverage: float
    explorable_cells: int
    total_gain: float
    gains: list
    distances: list
    coverage: list  # coverage after each decision, starting with the reset scan's
    cumulative_m: list  # distance at each coverage point, starting with 0
    victims_found: list  # found after each decision, starting with the reset scan's
    n_victims: int
    distance_to: dict  # "90" / "95" / "99" -> metres (inf if never)
    victims_half_m: float
    victims_all_m: float
    wall_s: float
    # Filled by ``score_against_reference``:
    horizon_m: float = float("nan")
    objective: float = float("nan")
    normalised_objective: float = float("nan")
    area_normalised_objective: float = float("nan")
    # Kept for figures only (not written to JSON): final belief int8[H, W], poses float[n + 1, 3]
    # (the start and every stop), goals_rc int[n, 2], victims_rc int[V, 2], and route float[P, 2]:
    # the path the robot drove, (x, y) metres (``episodes.driven_route``; None for a log without it).
    example: Optional[dict] = None

    def to_dict(self) -> dict:
        return {k: _jsonable(v) for k, v in self.__dict__.items() if k != "example"}


def _jsonable(value):
    if isinstance(value, float) and not np.isfinite(value):
        return None if np.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    return value


def _distance_until(cumulative: np.ndarray, counts: np.ndarray, needed: int) -> float:
    reached = np.nonzero(counts >= needed)[0]
    return float(cumulative[reached[0]]) if reached.size else float("inf")


def summarise(
    log: EpisodeLog, technique: str, world: str, wall_s: float, keep_example: bool = False
) -> EpisodeResult:
    """An ``EpisodeResult`` from one (unbatched, host-side) ``EpisodeLog``."""
    n = int(log.n_steps)
    example = None
    if keep_example:
        poses = np.concatenate([np.asarray(log.start)[None], np.asarray(log.pose[:n])])
        route = None if log.driven_path is None else driven_route(log.driven_path, log.n_driven, n)
        example = {
            "belief": np.asarray(log.belief),
            "poses": poses,
            "goals_rc": np.asarray(log.goal_rc[:n]),
            "victims_rc": np.asarray(log.victims_rc),
            "route": route,
        }
    gains = np.asarray(log.gain[:n], np.float64)
    distances = np.asarray(log.distance[:n], np.float64)
    cumulative = np.concatenate([[0.0], np.asarray(log.travelled_m[:n], np.float64)])
    coverage = np.concatenate([[float(log.initial_coverage)], np.asarray(log.coverage[:n], np.float64)])
    victims = np.concatenate([[int(log.initial_victims)], np.asarray(log.victims_found[:n])])
    n_victims = int(np.asarray(log.victims_rc).shape[0])
    distance_to = {
        f"{round(level * 100)}": float(metrics.distance_to_coverage(cumulative, coverage, level))
        for level in COVERAGE_LEVELS
    }
    return EpisodeResult(
        technique=technique,
        world=world,
        n_steps=n,
        travelled_m=float(cumulative[-1]),
        final_coverage=float(log.final_coverage),
        explorable_cells=int(log.explorable_cells),
        total_gain=float(gains.sum()),
        gains=gains.tolist(),
        distances=distances.tolist(),
        coverage=coverage.tolist(),
        cumulative_m=cumulative.tolist(),
        victims_found=victims.tolist(),
        n_victims=n_victims,
        distance_to=distance_to,
        victims_half_m=_distance_until(cumulative, victims, int(np.ceil(n_victims / 2))),
        victims_all_m=_distance_until(cumulative, victims, n_victims),
        wall_s=wall_s,
        example=example,
    )


def score_against_reference(results: dict[str, list[EpisodeResult]], reference: str) -> None:
    """Fill in the objectives of every episode with D_h = the reference's distance in that world."""
    if reference not in results:
        raise ValueError(
            f"reference technique {reference!r} is not among the evaluated ones: {sorted(results)}"
        )
    for i, ref in enumerate(results[reference]):
        horizon = ref.travelled_m
        for episodes in results.values():
            ep = episodes[i]
            if ep.world != ref.world:
                raise ValueError("episodes of different techniques are not aligned by world")
            ep.horizon_m = horizon
            ep.objective = float(metrics.objective(ep.gains, ep.distances, horizon)) if ep.gains else 0.0
            ep.normalised_objective = (
                float(metrics.normalised_objective(ep.gains, ep.distances, horizon)) if ep.gains else 0.0
            )
            ep.area_normalised_objective = (
                float(metrics.area_normalised_objective(ep.gains, ep.distances, horizon, ep.explorable_cells))
                if ep.gains
                else 0.0
            )


def make_episode_runner(env: ExplorationEnv, choosers: Sequence[Chooser], max_decisions: int, n_victims: int):
    """A jitted ``runner(keys[B], worlds, index) -> EpisodeLog[B]`` for a group of techniques.

    ``index`` (a traced int) picks the technique inside one compiled program through
    ``lax.switch``, so every technique of the group shares one compile (they must carry the same
    recurrent-state structure: the built-in baselines carry nothing).
    """
    choosers = list(choosers)

    def switch_choose(state, carry, key):
        index, inner = carry
        branches = [lambda s, c, k, ch=ch: ch.choose(s, c, k) for ch in choosers]
        slot, inner, w = jax.lax.switch(index, branches, state, inner, key)
        return slot, (index, inner), jnp.asarray(w, jnp.float32)

    def one(key, world, index):
        chooser = Chooser(init=lambda k: (index, choosers[0].init(k)), choose=switch_choose)
        return run_episode(env, chooser, key, world, max_decisions=max_decisions, n_victims=n_victims)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, None)))


def _same_carry(a: Chooser, b: Chooser) -> bool:
    key = jax.random.PRNGKey(0)
    sa, sb = jax.eval_shape(a.init, key), jax.eval_shape(b.init, key)
    return jax.tree.structure(sa) == jax.tree.structure(sb) and all(
        x.shape == y.shape and x.dtype == y.dtype for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb))
    )


def group_techniques(techniques: dict[str, Chooser]) -> list[list[str]]:
    """Technique names grouped so that each group's choosers share a carry (one compile a group)."""
    groups: list[list[str]] = []
    for name, chooser in techniques.items():
        for group in groups:
            if _same_carry(techniques[group[0]], chooser):
                group.append(name)
                break
        else:
            groups.append([name])
    return groups


def _stack_worlds(worlds: Sequence[World]) -> World:
    return jax.tree.map(lambda *xs: jnp.stack(xs), *worlds)


def run_technique(
    env: ExplorationEnv,
    runner,
    index: int,
    name: str,
    keys: jax.Array,
    world_names: Sequence[str],
    worlds: Optional[World] = None,
    *,
    max_decisions: int = 300,
    n_victims: int = 10,
    batch_size: int = 16,
    progress: Optional[Callable[[int], None]] = None,
    keep_examples: int = 0,
) -> list[EpisodeResult]:
    """Run technique ``index`` of ``runner`` (``make_episode_runner``) in every world, batched
    ``batch_size`` at a time, and summarise each episode.

    ``worlds`` (a batched ``World``) gives fixed worlds; ``None`` generates one per key.
    Wall time per episode = batch wall time / batch size (the first batch includes the compile).
    """
    n = keys.shape[0]
    results: list[EpisodeResult] = []
    for lo in range(0, n, batch_size):
        hi = min(lo + batch_size, n)
        batch_keys = keys[lo:hi]
        if worlds is None:
            # Every technique gets the same world for the same episode key.
            batch_worlds = env.make_worlds(jax.vmap(lambda k: jax.random.split(k, 4)[0])(batch_keys))
        else:
            batch_worlds = jax.tree.map(lambda x: x[lo:hi], worlds)
        pad = batch_size - (hi - lo)
        if pad and n > batch_size:
            # Keep one compiled batch shape: pad the last batch by repeating its first entry.
            batch_keys = jnp.concatenate([batch_keys, jnp.repeat(batch_keys[:1], pad, axis=0)])
            batch_worlds = jax.tree.map(
                lambda x: jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)]), batch_worlds
            )
        t0 = time.perf_counter()
        logs = jax.block_until_ready(runner(batch_keys, batch_worlds, jnp.int32(index)))
        wall = (time.perf_counter() - t0) / max(hi - lo, 1)
        logs = jax.device_get(logs)
        for j in range(hi - lo):
            log = jax.tree.map(lambda x: x[j], logs)
            results.append(
                summarise(log, name, world_names[lo + j], wall, keep_example=lo + j < keep_examples)
            )
        if progress is not None:
            progress(hi - lo)
    return results


@dataclass
class StudyResult:
    """The outcome of a comparison: per-episode results, the scores matrix and the statistics."""

    techniques: list
    reference: str
    worlds: list
    results: dict  # technique -> list[EpisodeResult]
    table: list = field(default_factory=list)
    area_table: list = field(default_factory=list)
    friedman: Optional[statistics.FriedmanResult] = None
    config: dict = field(default_factory=dict)

    def scores(self, key: str = "normalised_objective") -> np.ndarray:
        """float[n_worlds, n_techniques] of one per-episode number."""
        return np.array([[getattr(ep, key) for ep in self.results[t]] for t in self.techniques], np.float64).T

    def to_dict(self) -> dict:
        return {
            "techniques": self.techniques,
            "reference": self.reference,
            "worlds": self.worlds,
            "config": self.config,
            "friedman": None
            if self.friedman is None
            else dict(zip(("chi2", "p", "dof"), map(float, self.friedman))),
            "table": self.table,
            "area_table": self.area_table,
            "episodes": {t: [ep.to_dict() for ep in eps] for t, eps in self.results.items()},
        }


def analyse(study: StudyResult, n_resamples: int = 10_000) -> StudyResult:
    """Objectives against the reference, then the statistics tables (in place; returns ``study``)."""
    score_against_reference(study.results, study.reference)
    names = study.techniques
    scores = study.scores("normalised_objective")
    if scores.shape[0] < 2 or len(names) < 2:
        # One world (``jaxplore run``) or one technique (``jaxplore scale``): per-episode
        # numbers only, nothing to test.
        return study
    study.table = statistics.comparison_table(scores, names, study.reference, n_resamples=n_resamples)
    study.area_table = statistics.comparison_table(
        study.scores("area_normalised_objective"), names, study.reference, n_resamples=n_resamples
    )
    if len(names) >= 3 and scores.shape[0] >= 2:
        study.friedman = statistics.friedman(scores)
    return study


def resolve_techniques(
    names: Sequence[str], resolution: float, extra: Optional[dict] = None
) -> dict[str, Chooser]:
    """Choosers for technique names: ``extra`` name -> Chooser first (e.g. the learned policy, built
    from its policy file by ``jaxplore.study.learned.load_chooser``), then the registry's built-ins
    (``baselines.TECHNIQUES``). ``ValueError`` for an unknown name, and for a registered one whose
    chooser needs a policy file when ``extra`` does not hold it."""
    extra = extra or {}
    out = {}
    for name in names:
        spec = TECHNIQUES.get(name)
        if name in extra:
            out[name] = extra[name]
        elif spec is not None and not spec.needs_policy:
            out[name] = from_baseline(spec.build(resolution))
        elif spec is not None:
            raise ValueError(
                f"technique {name!r} needs a policy file: pass its chooser in extra "
                f"(jaxplore.study.learned.load_chooser)"
            )
        else:
            known = list(BASELINES) + sorted(extra)
            raise ValueError(f"unknown technique {name!r}; choose from: {', '.join(known)}")
    return out


def _study_worlds(seeds, worlds, world_names):
    """``(seeds, stacked, names)`` of ``compare``: its seeds (one per fixed world by default), the
    fixed worlds stacked into one batch (``None`` for random worlds) and a name per world."""
    if worlds is not None:
        seeds = list(range(EVAL_SEED_START, EVAL_SEED_START + len(worlds))) if seeds is None else seeds
        if len(seeds) != len(worlds):
            raise ValueError(f"{len(seeds)} seeds for {len(worlds)} worlds")
        names = list(world_names) if world_names is not None else [f"world_{i}" for i in range(len(worlds))]
        return seeds, _stack_worlds(worlds), names
    if seeds is None:
        raise ValueError("compare needs seeds or worlds")
    return seeds, None, [f"seed_{s}" for s in seeds]


def run_techniques(
    env, techniques, keys, names, stacked, *, workers: int, max_decisions: int, n_victims: int, **options
):
    """``{name: [EpisodeResult per world]}`` in the order of ``techniques``: every technique's
    episodes (``run_technique`` with the caps and ``options``), ``workers`` techniques at once.

    ``compare``'s episodes without its seed check and analysis: ``keys`` int32[N, 2] (one per world),
    ``stacked`` a batched ``World`` or ``None`` (worlds drawn from the keys, as ``run_technique``).
    For runs in training worlds (e.g. tuning a technique's knob before it meets the comparison)."""
    check_study_sizes(
        len(names), max_decisions=max_decisions, n_victims=n_victims, batch_size=options.get("batch_size", 1)
    )
    tasks = []
    for group in group_techniques(techniques):
        runner = make_episode_runner(env, [techniques[n] for n in group], max_decisions, n_victims)
        tasks += [(runner, index, name) for index, name in enumerate(group)]

    def run(task):
        runner, index, name = task
        caps = dict(max_decisions=max_decisions, n_victims=n_victims)
        return name, run_technique(env, runner, index, name, keys, names, stacked, **caps, **options)

    # Techniques run in parallel threads: a compiled episode batch releases the GIL, and one batch
    # alone keeps the cores only partly busy (parts of a decision run one environment after
    # another). Measured on 2 cores: the 50-world study took 803 s with 1 worker, 553 s with 2.
    with ThreadPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
        done = dict(pool.map(run, tasks))
    return {name: done[name] for name in techniques}


def compare(
    cfg: EnvConfig,
    techniques: dict[str, Chooser],
    reference: str,
    seeds: Optional[Sequence[int]] = None,
    worlds: Optional[Sequence[World]] = None,
    world_names: Optional[Sequence[str]] = None,
    *,
    max_decisions: int = 300,
    n_victims: int = 10,
    batch_size: int = 16,
    n_resamples: int = 10_000,
    progress: Optional[Callable[[int], None]] = None,
    keep_examples: int = 1,
    workers: int = 2,
) -> StudyResult:
    """Run every technique in the same worlds and analyse the results.

    ``workers`` techniques run at once, each in its own thread (the results do not depend on it;
    an episode's wall time is then measured while others run beside it).

    Give either ``seeds`` (random worlds, checked against the training range) or ``worlds`` (fixed
    worlds on ``cfg``'s grid, e.g. loaded maps; then the seeds default to one per world and only
    draw start noise and victims). ``i_max`` is raised to ``max_decisions`` so that episodes run
    until exploration is finished.
    """
    if reference not in techniques:
        raise ValueError(
            f"reference technique {reference!r} is not among the techniques {sorted(techniques)}"
        )
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    seeds, stacked, names = _study_worlds(seeds, worlds, world_names)
    seeds = check_eval_seeds(seeds)
    check_study_sizes(len(seeds), max_decisions=max_decisions, n_victims=n_victims, batch_size=batch_size)
    env = ExplorationEnv(cfg.replace(i_max=max(cfg.i_max, max_decisions)))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    results = run_techniques(
        env,
        techniques,
        keys,
        names,
        stacked,
        workers=workers,
        max_decisions=max_decisions,
        n_victims=n_victims,
        batch_size=min(batch_size, len(seeds)),
        progress=progress,
        keep_examples=keep_examples,
    )
    study = StudyResult(
        techniques=list(techniques),
        reference=reference,
        worlds=names,
        results=results,
        config={
            "size_m": cfg.size_m,
            "resolution_m": cfg.resolution_m,
            "max_decisions": max_decisions,
            "n_victims": n_victims,
            "seeds": list(seeds),
            "env": dataclasses.asdict(cfg),
        },
    )
    return analyse(study, n_resamples=n_resamples)
