"""What did the candidate scorer learn? Its choices at three moments of one exploration, beside the rules'.

Runs a scorer policy file (``policy.kind = "scorer"``; default the shipped
``jaxplore/policies/scorer.msgpack``) in one world of the comparison (evaluation seed 1,000,000 by
default; the policy's own env config, ``i_max`` raised to ``--max-decisions`` as
``evaluation.compare`` does), choosing the mode of its Categorical at every decision until the
exploration is finished. At three decisions (by default those at 15 %, 45 % and 75 % of its episode)
one panel draws the belief, the route driven so far, the robot, every valid candidate coloured by
the scorer's probability (the chosen one ringed) and where each filter-layer rule would have gone
from that same state: ``env.select(candidates, w)`` for the hybrids' weights, cost (w = 1) and
utility (w = 0). Over the whole episode it counts how often the scorer's choice is each rule's: a
scorer that agrees with one rule nearly always has learned that rule; one that agrees with none
learned something the filter layer cannot express.

Writes ``scorer_choices.png`` and ``scorer_choices.json`` (per drawn moment: the decision, the
coverage, the valid slots with their probabilities, distances and gains, the chosen slot, each
rule's slot; over the episode: the agreement fractions) into ``--out``.

    python eval/scorer_choices.py [--policy PATH] [--seed 1000000] [--out results/scorer_choices]
        [--max-decisions 300] [--at 0.15 0.45 0.75]
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore.config import EnvConfig
from jaxplore.sim.env import ExplorationEnv
from jaxplore.study import evaluation, learned, report
from jaxplore.study.baselines import TECHNIQUES
from jaxplore.study.episodes import driven_route, episode_keys
from jaxplore.training.checkpoint import load_policy
from jaxplore.training.config import world_key

# eval/harness.py, the set-up every eval script shares, loaded from beside this file (its docstring: why).
_spec = importlib.util.spec_from_file_location("harness", Path(__file__).with_name("harness.py"))
harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(harness)

DEFAULT_POLICY = learned.default_policy_path("learned_scorer")
"""The shipped scorer (40 m worlds at 0.2 m): ``train/configs/scorer40.yaml``'s A2C run, then cloned
from the candidate oracle (docs/training.md#the-candidate-scorer)."""
DEFAULT_AT = (0.15, 0.45, 0.75)
"""Where in the scorer's episode the panels are drawn, as fractions of its decisions."""
RULE_STYLE = {
    "cost": ("s", "tab:red"),
    "utility": ("^", "tab:orange"),
    "hybrid_75_25": ("D", "tab:cyan"),
    "hybrid_50_50": ("p", "magenta"),
    "hybrid_25_75": ("h", "yellow"),
}
"""Marker and colour of each rule's choice (hollow, growing in size so that coinciding ones nest)."""


def rule_weights() -> dict[str, float]:
    """``{name: w}`` of every registered technique that is the filter layer with a fixed weight
    (cost 1, utility 0 and the hybrids), in the registry's order."""
    return {name: float(spec.weight) for name, spec in TECHNIQUES.items() if spec.weight is not None}


def load_scorer(path):
    """``(apply_fn, params, env_cfg, update)`` of the scorer policy file at ``path``; ``ValueError``
    for a missing file, a w-policy file or a policy of another environment than the simulator."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"no policy file at {path} (train one, or pass --policy PATH)")
    loaded = load_policy(path)
    apply_fn, params, env_cfg = loaded
    if getattr(apply_fn, "kind", "weight") != "scorer":
        raise ValueError(
            f"{path} is a w-policy file (policy.kind {getattr(apply_fn, 'kind', 'weight')!r}); this figure "
            "explains the candidate scorer's choices: pass a file trained with policy.kind = 'scorer'"
        )
    if not isinstance(env_cfg, EnvConfig):
        raise ValueError(
            f"{path} was trained in a custom environment ({type(env_cfg).__name__}), not the simulator"
        )
    return apply_fn, jax.tree.map(jnp.asarray, params), env_cfg, int(loaded.file.update)


def comparison_start(env: ExplorationEnv, seed: int):
    """The first state of world ``seed`` exactly as the comparison study starts it: episode key
    ``world_key(seed)``, the world generated from its reset key (``evaluation.run_technique``) and
    the reset with that key (``episodes.run_episode``)."""
    key_reset = episode_keys(world_key(seed))[0]
    world = jax.tree.map(lambda x: x[0], env.make_worlds(key_reset[None]))
    return jax.jit(env.reset)(key_reset, world)


def make_decide(env: ExplorationEnv, apply_fn, params, weights):
    """A jitted ``decide(carry, state) -> (carry, probs float32[K], slot int32[], entropy float32[]
    nats, rule slots int32[R])``: the scorer's own decision on one state (``learned.scorer_decide``,
    the very computation ``learned_scorer``'s chooser runs; its mode is the slot), and
    ``env.select`` for each of ``weights`` on the same state. ``carry`` is unbatched, as a
    ``Chooser``'s."""
    scorer_step = learned.scorer_decide(apply_fn, params, env)

    def decide(carry, state):
        slot, carry, probs, entropy = scorer_step(state, carry)
        rules = jnp.stack([env.select(state, jnp.float32(w)) for w in weights])
        return carry, probs, slot, entropy, rules

    return jax.jit(decide)


@dataclass
class Episode:
    """The scorer's episode on the host: T decisions, K candidate slots, R rules, L path points."""

    rules: list  # the R rule names, in the order of ``rule_slots``' columns
    beliefs: np.ndarray  # int8[T, H, W]: the belief each decision was made on
    poses: np.ndarray  # float32[T, 3]: (x m, y m, yaw rad) at each decision
    coverage: np.ndarray  # float32[T]: coverage at each decision, in [0, 1]
    rc: np.ndarray  # int32[T, K, 2]: candidate cells (row, col)
    valid: np.ndarray  # bool[T, K]
    distance: np.ndarray  # float32[T, K]: path distance, metres (inf where invalid)
    gain: np.ndarray  # float32[T, K]: information gain, cells
    probs: np.ndarray  # float32[T, K]: the scorer's probabilities (0 where invalid)
    chosen: np.ndarray  # int32[T]: the scorer's slot (its mode)
    entropy: np.ndarray  # float32[T]: nats
    rule_slots: np.ndarray  # int32[T, R]: each rule's slot from the same state
    driven_path: np.ndarray  # float32[T, L, 2]: the route each decision drove, (x, y) metres
    n_driven: np.ndarray  # int32[T]: points of driven_path in use
    final_coverage: float

    @property
    def n_decisions(self) -> int:
        return int(self.chosen.shape[0])


def run_scorer_episode(env, apply_fn, params, seed: int, max_decisions: int, weights: dict) -> Episode:
    """The scorer's own episode (mode choices) in world ``seed``, decision by decision on the host,
    until it is done or ``max_decisions`` decisions were taken (as ``episodes.run_episode`` stops)."""
    decide, step = make_decide(env, apply_fn, params, list(weights.values())), jax.jit(env.step)
    state = comparison_start(env, seed)
    carry = jax.tree.map(lambda x: x[0], apply_fn.initial_carry(1))
    keep = {n: [] for n in ("beliefs", "poses", "coverage", "rc", "valid", "distance", "gain")}
    keep.update({n: [] for n in ("probs", "chosen", "entropy", "rule_slots", "driven_path", "n_driven")})
    for _ in range(max_decisions):
        if bool(state.done):
            break
        carry, probs, slot, entropy, rules = decide(carry, state)
        here = jax.device_get((state, probs, slot, entropy, rules))
        s, c = here[0], here[0].candidates
        for name, value in zip(keep, (s.belief, s.pose, s.coverage, c.rc, c.valid, c.distance, c.gain)):
            keep[name].append(np.asarray(value))
        for name, value in zip(("probs", "chosen", "entropy", "rule_slots"), here[1:]):
            keep[name].append(np.asarray(value))
        state, info = step(state, slot)
        keep["driven_path"].append(np.asarray(info.driven_path))
        keep["n_driven"].append(np.asarray(info.n_driven))
    if not keep["chosen"]:
        raise ValueError(f"the episode in world {seed} ended before its first decision")
    arrays = {name: np.stack(values) for name, values in keep.items()}
    return Episode(rules=list(weights), final_coverage=float(state.coverage), **arrays)


def moment_indices(n_decisions: int, fractions) -> list[int]:
    """The decisions at ``fractions`` (each in [0, 1]) of an episode of ``n_decisions``: decision
    ``floor(f n)``, at most the last; sorted, without repeats (a short episode may give fewer)."""
    bad = [f for f in fractions if not 0.0 <= f <= 1.0]
    if bad:
        raise ValueError(f"moments must be fractions of the episode in [0, 1], got {bad}")
    return sorted({min(n_decisions - 1, int(f * n_decisions)) for f in fractions})


def agreement(ep: Episode) -> dict:
    """Over the whole episode: the fraction of decisions at which the scorer's slot is each rule's
    (``all``), also counted only over decisions with at least two valid candidates
    (``contested``: one candidate leaves nothing to choose), and where it is some rule's (``any``)."""
    same = ep.chosen[:, None] == ep.rule_slots  # bool[T, R]
    contested = ep.valid.sum(axis=1) >= 2
    out = {"decisions": ep.n_decisions, "contested_decisions": int(contested.sum())}
    for label, rows in (("all", slice(None)), ("contested", contested)):
        part = same[rows]
        fractions = {name: float(part[:, r].mean()) if len(part) else None for r, name in enumerate(ep.rules)}
        out[label] = {**fractions, "any": float(part.any(axis=1).mean()) if len(part) else None}
    return out


def moment_record(ep: Episode, i: int) -> dict:
    """Decision ``i`` as JSON: its coverage, the valid slots with the scorer's probability, the
    distance (m) and gain (cells) of each, the chosen slot and every rule's slot."""
    slots = np.flatnonzero(ep.valid[i])
    chosen = int(ep.chosen[i])
    return {
        "decision": int(i),
        "coverage": float(ep.coverage[i]),
        "valid_slots": slots.tolist(),
        "probabilities": [float(p) for p in ep.probs[i, slots]],
        "distance_m": [float(d) for d in ep.distance[i, slots]],
        "gain_cells": [float(g) for g in ep.gain[i, slots]],
        "chosen_slot": chosen,
        "chosen_probability": float(ep.probs[i, chosen]),
        "entropy_nats": max(0.0, float(ep.entropy[i])),  # no -0.0 for one candidate
        "rule_slots": {name: int(ep.rule_slots[i, r]) for r, name in enumerate(ep.rules)},
    }


def _candidate_xy(rc: np.ndarray, resolution_m: float) -> np.ndarray:
    """float[..., 2]: (x, y) metres of the centres of cells int[..., 2] (row, col), as
    ``grid.cell_to_world`` places them."""
    return (np.asarray(rc)[..., ::-1] + 0.5) * resolution_m


def draw_moment(ax, ep: Episode, i: int, cfg: EnvConfig, norm, cmap: str = "viridis"):
    """Decision ``i`` on ``ax``: the belief, the route driven before it with its stops, the robot
    and its heading, the valid candidates coloured by the scorer's probability (``norm``), the
    scorer's choice ringed and each rule's choice as a hollow marker. Returns the candidates' artist."""
    from matplotlib import patheffects

    from jaxplore.study import viz

    res = cfg.resolution_m
    report.show_belief_codes(ax, report.belief_codes(ep.beliefs[i]), cfg.size_m)
    route = viz.plot_route(ax, driven_route(ep.driven_path, ep.n_driven, i), ep.poses[1 : i + 1])
    route.set_alpha(0.6)  # a long route would hide the candidates behind it
    x, y, yaw = ep.poses[i]
    ax.plot(x, y, "o", color="red", mec="white", ms=7, zorder=9, label="robot")
    ax.annotate(
        "",
        (x + 1.5 * np.cos(yaw), y + 1.5 * np.sin(yaw)),
        (x, y),
        zorder=9,
        arrowprops=dict(arrowstyle="->", color="red", lw=1.5),
    )
    slots = np.flatnonzero(ep.valid[i])
    xy = _candidate_xy(ep.rc[i], res)
    dots = ax.scatter(
        *xy[slots].T,
        c=ep.probs[i, slots],
        cmap=cmap,
        norm=norm,
        s=36,
        edgecolors="white",
        linewidths=0.6,
        zorder=6,
        label="candidate (colour: probability)",
    )
    chosen = int(ep.chosen[i])
    ax.scatter(
        *xy[chosen],
        s=240,
        facecolors="none",
        edgecolors="white",
        linewidths=2.0,
        zorder=7,
        label="scorer's choice",
        # A dark rim keeps the white ring visible on free cells and in the legend alike.
        path_effects=[patheffects.withStroke(linewidth=3.5, foreground="k")],
    )
    for r, name in enumerate(ep.rules):
        marker, colour = RULE_STYLE.get(name, ("o", "tab:gray"))
        ax.scatter(
            *xy[ep.rule_slots[i, r]],
            marker=marker,
            s=70 + 45 * r,
            facecolors="none",
            edgecolors=colour,
            linewidths=1.4,
            zorder=8,
            label=name,
        )
    ax.set_title(
        f"decision {i}: coverage {100 * ep.coverage[i]:.0f} %\n"
        f"p(chosen) {ep.probs[i, chosen]:.2f}, entropy {max(0.0, ep.entropy[i]):.2f} nats "
        f"({len(slots)} candidate{'s' if len(slots) != 1 else ''})",
        fontsize=9,
    )
    ax.set_xlim(0.0, cfg.size_m)
    ax.set_ylim(0.0, cfg.size_m)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return dots


def draw_figure(ep: Episode, moments, cfg: EnvConfig, path: Path, title: str) -> Path:
    """One panel per decision of ``moments`` (``draw_moment``), one legend and one colour bar for
    them all, logarithmic from the smallest valid probability drawn (at least 1e-3) to the largest:
    with tens of candidates most have a few per cent, and a log scale still ranks them."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0 * len(moments) + 1.2, 6.4), layout="constrained")
    axes = fig.subplots(1, len(moments), squeeze=False)[0]
    drawn = np.concatenate([ep.probs[i][ep.valid[i]] for i in moments])
    top = float(drawn.max())
    norm = LogNorm(min(max(float(drawn.min()), 1e-3), 0.5 * top), top)
    for ax, i in zip(axes, moments):
        dots = draw_moment(ax, ep, i, cfg, norm)
    fig.colorbar(dots, ax=list(axes), label="scorer's probability", shrink=0.8)
    # The last panel has every entry (the first may have no stops yet).
    handles, labels = axes[-1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=8)
    fig.suptitle(title, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def main(argv=None) -> int:
    p = harness.parser(__doc__)
    p.add_argument(
        "--policy", type=Path, default=None, help=f"scorer policy file (default: {DEFAULT_POLICY})"
    )
    p.add_argument("--seed", type=int, default=evaluation.EVAL_SEED_START, help="evaluation world seed")
    p.add_argument("--max-decisions", type=int, default=None, help="default: evaluation.decision_cap")
    p.add_argument("--at", type=float, nargs="+", default=list(DEFAULT_AT), help="fractions of the episode")
    harness.add_out_argument(p, "scorer_choices", "folder of scorer_choices.png and scorer_choices.json")
    args = p.parse_args(argv)
    evaluation.check_eval_seeds([args.seed])
    policy = Path(args.policy or DEFAULT_POLICY)
    apply_fn, params, cfg, update = load_scorer(policy)
    if args.max_decisions is None:
        args.max_decisions = evaluation.decision_cap(cfg.size_m)
    if args.max_decisions < 1:
        raise ValueError(f"--max-decisions must be >= 1, got {args.max_decisions}")
    cfg = cfg.replace(i_max=max(cfg.i_max, args.max_decisions))
    clock = harness.Clock()
    weights = rule_weights()
    ep = run_scorer_episode(ExplorationEnv(cfg), apply_fn, params, args.seed, args.max_decisions, weights)
    moments = moment_indices(ep.n_decisions, args.at)
    agree = agreement(ep)
    title = (
        f"{policy.parent.name}/{policy.name} (update {update}), world {args.seed}: "
        f"{ep.n_decisions} decisions, coverage {100 * ep.final_coverage:.0f} %; agrees with "
        + ", ".join(f"{n} {100 * agree['all'][n]:.0f} %" for n in ep.rules)
    )
    png = draw_figure(ep, moments, cfg, args.out / "scorer_choices.png", title)
    summary = {
        **harness.args_dict(args),
        "policy": str(policy.relative_to(Path.cwd()) if policy.is_relative_to(Path.cwd()) else policy),
        "policy_update": update,
        "rule_weights": weights,
        "final_coverage": ep.final_coverage,
        "agreement": agree,
        "moments": [moment_record(ep, i) for i in moments],
        "wall_s": clock.wall,
    }
    js = harness.write_json(args.out / "scorer_choices.json", summary, indent=1)
    print(title)
    print(f"wrote {png} and {js}")
    return 0


if __name__ == "__main__":
    raise SystemExit(harness.run_command(main))
