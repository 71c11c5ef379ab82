"""Imitation of the candidate oracle by the candidate scorer: behaviour cloning on per-decision labels.

Why: the w-policy cloned from the w-oracle tied (``train/imitate.py``; docs/results.md), and one
reason given there is that it sees the candidates only as pixels. The scorer sees each candidate's
features (``scorer.candidate_features``: its normalised and raw distance and gain, where it lies,
its cluster's size, ...), and it can choose any candidate, not only those on the filter layer's
trade-off line; the candidate oracle of ``eval/headroom.py`` (every valid candidate tried with a
30 m true-world look-ahead, then Hybrid 0.50/0.50) gains +5.0 % over the best fixed w there.

``train/imitate.py labels --oracle candidate`` writes the labels (the oracle's slot, the base
rule's slot, the windowed score of both, and the scorer's own inputs at every decision) in
training worlds. Here:

``clone``: from the A2C-trained scorer (``PRIOR``: the run the shipped clone started from, its
prior included; ``--init`` another), minimise the cross-entropy of the
oracle's slot, ``-log p(chosen)``, over the informative decisions (two or more valid candidates),
the LSTM unrolled over each episode from a zero state as the evaluation runs it. ``--weighting
gap`` weighs a decision by ``1 + (oracle score - base score) / mean positive difference``: the
decisions where leaving the rule paid most count most, those where the oracle kept the rule
count once. Reported per epoch on held-out worlds: the loss, how often the scorer's mode is the
oracle's slot (``agree``) against how often the base rule's is (``agree_base``, what cloning must
beat), how often the mode is the base rule's slot, the mean entropy.

DAgger (the clone drifts from the states the oracle labelled): label again with the clone driving
(``imitate.py labels --oracle candidate --follow CLONE``), then ``clone --init CLONE --labels
FOLDER...`` continues from it on the new labels (and any earlier ones, folders taken together).

``tune-prior``: the scorer's prior (``PolicyConfig.prior_temperature``: how strongly the filter
layer's own preference counts against the learned logits; lower is closer to the rule) chosen by
episodes in training worlds, never the comparison worlds: each temperature's episodes beside the
shipped w-policy's (D_h) and Hybrid 0.50/0.50's; writes the file with the best mean normalised
objective (the same parameters, only the temperature changed) and ``tune.json``.

``evaluate``: the cloned scorer beside the shipped scorer, the shipped w-policy (``learned``,
whose distance is D_h as in the comparison) and Hybrid 0.50/0.50 in comparison worlds.

    python train/imitate.py labels --oracle candidate --worlds 160 --seed-start 20 \\
        --out runs/imitate_cand/labels
    python train/imitate_scorer.py summarise --labels runs/imitate_cand/labels --out labels.csv
    python train/imitate_scorer.py clone --labels runs/imitate_cand/labels --out runs/imitate_cand/bc_gap \\
        --target oracle --weighting gap --lr 3e-4 --select value --minutes 11
    python train/imitate_scorer.py tune-prior --policy runs/imitate_cand/bc_gap/policy.msgpack --worlds 40 \\
        --temperatures 0.025 0.035 0.05 0.07 0.1 --out runs/imitate_cand/tuned
    python train/imitate_scorer.py evaluate --policy runs/imitate_cand/bc_gap/policy.msgpack --worlds 50

(the runs and their results: docs/results.md#imitating-the-candidate-oracle-with-the-scorer).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxplore import scorer
from jaxplore.study import evaluation, learned

# The scorer trained by A2C (train/configs/scorer40.yaml): the start of the shipped scorer, which is
# its clone (jaxplore/policies/scorer_run/clone/), so cloning again from the shipped file would not
# reproduce it.
PRIOR = learned.POLICY_DIR / "scorer_run" / "policy.msgpack"
WEIGHTINGS = ("uniform", "gap")
TARGETS = ("oracle", "soft")


def load_imitate():
    """``train/imitate.py`` as a module (labels, the dataset, the cloning loop, the CLI helpers)."""
    if "imitate" not in sys.modules:
        spec = importlib.util.spec_from_file_location("imitate", Path(__file__).with_name("imitate.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules["imitate"] = module
        spec.loader.exec_module(module)
    return sys.modules["imitate"]


def unroll(net: scorer.CandidateScorer, params, obs_codes: jax.Array, features: jax.Array):
    """The scorer over whole episodes from a zero LSTM state: obs uint8[B, T, 3, 64, 64] and
    features float32[B, T, K, F] -> ``Categorical`` with [B, T, K] logits."""
    im = load_imitate()
    obs, reset = im.episodes_time_major(obs_codes)
    feats = jnp.swapaxes(features, 0, 1)
    carry = scorer.initial_carry(net.cfg, obs.shape[1])
    _, dist, _ = net.apply({"params": params}, carry, obs, reset, feats, scorer.features_valid(feats))
    return im.batch_major(dist)


_unroll_jit = jax.jit(unroll, static_argnums=0)


def scorer_loss(net, params, obs_codes, features, target, weight) -> jax.Array:
    """Weighted mean cross-entropy ``-sum_k target_k log p_k`` (target float32[B, T, K], a
    distribution over the slots; weight float32[B, T], 0 where a decision does not count)."""
    log_p = unroll(net, params, obs_codes, features).log_probs()
    nll = -jnp.sum(target * log_p, axis=-1)
    return jnp.sum(nll * weight) / jnp.maximum(jnp.sum(weight), 1e-6)


def targets(data, kind: str = "oracle", temperature: float = 0.05) -> np.ndarray:
    """float32[N, T, K]: what the scorer is taught at each decision.

    ``oracle``: all mass on the oracle's slot. ``soft``: a softmax over the options of their
    windowed scores, ``exp((s_k - max s) / (temperature * max s))``: an option within a fraction
    ``temperature`` of the best score keeps a share of the mass, so near-ties between options (which
    the oracle's argmax breaks arbitrarily) do not become confident labels. Decisions without option
    scores (one option, padding) get the oracle's slot.
    """
    if kind not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, got {kind!r}")
    k = data.cands.valid.shape[-1]
    one_hot = np.eye(k, dtype=np.float32)[data.chosen]
    if kind == "oracle":
        return one_hot
    if data.option_score is None:
        raise ValueError(
            "soft targets need option scores: write the labels with this version of train/imitate.py"
        )
    if not temperature > 0:
        raise ValueError(f"the soft targets' temperature must be > 0, got {temperature}")
    s = data.option_score.astype(np.float64)
    scored = np.isfinite(s).any(axis=-1)
    best = np.where(scored, np.where(np.isfinite(s), s, -np.inf).max(axis=-1), 0.0)
    scale = temperature * np.maximum(np.abs(best), 1.0)
    z = np.where(np.isfinite(s), (s - best[..., None]) / scale[..., None], -np.inf)
    q = np.exp(z)
    q = q / np.where(scored, q.sum(axis=-1), 1.0)[..., None]
    return np.where(scored[..., None], q, one_hot).astype(np.float32)


def decision_weights(data, weighting: str = "uniform") -> np.ndarray:
    """float32[N, T]: each decision's weight in the loss (see the module docstring); 0 on padding
    and on decisions with one option."""
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    counts = (data.step & data.informative).astype(np.float32)
    if weighting == "uniform":
        return counts
    gap = np.where(counts > 0, np.maximum(data.gain_over_base, 0.0), 0.0)
    positive = gap[gap > 0]
    scale = positive.mean() if positive.size else 1.0
    return (counts * (1.0 + gap / scale)).astype(np.float32)


def require_features(data, what: str) -> None:
    if data.features is None:
        raise ValueError(
            f"{what}: these label files have no scorer features; write them with "
            "'python train/imitate.py labels --oracle candidate'"
        )


def evaluate_scorer(net, params, data, batch: int = 8) -> dict:
    """On ``data``'s informative decisions: ``loss`` (mean NLL of the oracle's slot), ``agree``
    (the scorer's mode is the oracle's slot), ``agree_base`` (the base rule's slot is: what cloning
    must beat), ``mode_is_base``, ``entropy`` (nats, mean) and ``decisions``. With option scores
    also ``value_gain``: the mean over those decisions of (the windowed score of the scorer's mode
    minus the base rule's) / the best option's, against the oracle's own ``oracle_gain`` (its
    ceiling); a mode that was no option (its score unknown) counts as the base rule's."""
    require_features(data, "evaluate_scorer")
    nll, mode, entropy = [], [], []
    for lo in range(0, len(data.seeds), batch):
        part = data.take(slice(lo, lo + batch))
        # Compiled once per network and batch shape, not once per validation.
        dist = _unroll_jit(net, params, jnp.asarray(part.obs), jnp.asarray(part.features))
        nll.append(np.asarray(-dist.log_prob(jnp.asarray(part.chosen))))
        mode.append(np.asarray(dist.mode()))
        entropy.append(np.asarray(dist.entropy()))
    nll, mode, entropy = np.concatenate(nll), np.concatenate(mode), np.concatenate(entropy)
    m = data.step & data.informative
    report = {
        "decisions": int(m.sum()),
        "loss": float(nll[m].mean()),
        "agree": float((mode == data.chosen)[m].mean()),
        "agree_base": float((data.base == data.chosen)[m].mean()),
        "mode_is_base": float((mode == data.base)[m].mean()),
        "entropy": float(entropy[m].mean()),
    }
    if data.option_score is not None:
        s = data.option_score
        pick = lambda slots: np.take_along_axis(s, slots[..., None], axis=-1)[..., 0]
        base, best, mine = pick(data.base), pick(data.chosen), pick(mode)
        scored = m & np.isfinite(base) & np.isfinite(best)
        mine = np.where(np.isfinite(mine), mine, base)
        denominator = np.maximum(np.abs(best), 1.0)
        report["value_gain"] = float(((mine - base) / denominator)[scored].mean())
        report["oracle_gain"] = float(((best - base) / denominator)[scored].mean())
    return report


def _loss_criterion(report: dict) -> float:
    return report["loss"]


def _value_criterion(report: dict) -> float:
    if "value_gain" not in report:
        raise ValueError("--select value needs option scores in the label files (labels of this version)")
    return -report["value_gain"]


def scorer_cloning(
    net: scorer.CandidateScorer,
    weighting: str = "uniform",
    target: str = "oracle",
    temperature: float = 0.05,
    select: str = "loss",
):
    """The ``imitate.Cloning`` of the scorer: ``scorer_loss`` on ``targets`` with ``decision_weights``;
    the best epoch is the one with the lowest validation ``loss`` or (``select="value"``) the
    highest ``value_gain``."""
    if select not in ("loss", "value"):
        raise ValueError(f"select must be 'loss' or 'value', got {select!r}")
    im = load_imitate()

    def inputs(part):
        require_features(part, "clone")
        q = targets(part, target, temperature)
        return tuple(map(jnp.asarray, (part.obs, part.features, q, decision_weights(part, weighting))))

    return im.Cloning(
        update=lambda optimiser: im.make_update(
            lambda p, obs, feats, q, weight: scorer_loss(net, p, obs, feats, q, weight), optimiser
        ),
        inputs=inputs,
        evaluate=lambda params, data: evaluate_scorer(net, params, data),
        criterion=_loss_criterion if select == "loss" else _value_criterion,
    )


def label_summary(paths) -> str:
    """CSV, a row per label file: seed, decisions, informative decisions, how often the oracle kept
    the base rule's slot there, and the mean relative windowed gain of its choice over the base
    rule's ((best - base) / best, over the informative decisions)."""
    rows = ["seed,decisions,informative,oracle_is_base,oracle_gain"]
    for path in paths:
        f = np.load(path)
        looked = f["n_options"] > 1
        gain = (f["score"] - f["base_score"])[looked] / np.maximum(np.abs(f["score"][looked]), 1.0)
        same = (f["chosen"] == f["base"])[looked].astype(float)
        mean = lambda a: a.mean() if a.size else float("nan")
        rows.append(
            f"{int(f['seed'])},{int(f['n_steps'])},{int(looked.sum())},{mean(same):.4f},{mean(gain):.4f}"
        )
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------- the prior's temperature
def with_prior_temperature(loaded, temperature: float):
    """``(train_cfg, apply_fn)`` of the scorer ``loaded`` (``load_policy``'s result) with its prior's
    temperature replaced by ``temperature`` (> 0); the parameters are unchanged. ``ValueError`` for
    a w-policy or a scorer without a prior (``policy.prior_w`` None)."""
    from jaxplore.training.checkpoint import apply_of

    if getattr(loaded.apply_fn, "kind", "weight") != "scorer":
        raise ValueError(f"{loaded.file.path} holds a w-policy, not a candidate scorer")
    policy = loaded.file.train_cfg.policy
    if policy.prior_w is None:
        raise ValueError(
            f"{loaded.file.path} has no hybrid-rule prior (policy.prior_w is None): no temperature to tune"
        )
    train_cfg = loaded.file.train_cfg.replace(
        policy=dataclasses.replace(policy, prior_temperature=float(temperature))
    )
    return train_cfg, apply_of(train_cfg)


def tuning_seeds(n: int, start: int) -> list[int]:
    """``n`` training-world seeds from ``start``; ``ValueError`` unless all lie in the training range
    (the comparison worlds, seeds >= ``evaluation.EVAL_SEED_START``, are kept for the final check)."""
    if n < 2:
        raise ValueError(f"--worlds must be >= 2 to compare temperatures, got {n}")
    seeds = list(range(int(start), int(start) + int(n)))
    if seeds[0] < 0 or seeds[-1] >= evaluation.EVAL_SEED_START:
        raise ValueError(
            f"tuning worlds must be training worlds, seeds 0 to {evaluation.EVAL_SEED_START - 1} (the "
            f"comparison worlds are for the final evaluation only); got seeds {seeds[0]} to {seeds[-1]}"
        )
    return seeds


def temperature_name(t: float) -> str:
    return f"T={t:g}"


def tune_prior_temperature(
    loaded, temperatures, env, seeds, references: dict, max_decisions=300, batch=10, workers=2
):
    """Episodes of the scorer ``loaded`` at each prior temperature beside the ``references``
    (``{name: Chooser}``; the first one's distance is D_h: the CLI passes the shipped w-policy, as
    the comparison, and Hybrid 0.50/0.50) in the training worlds of ``seeds`` (drawn from their keys
    as ``evaluation.compare`` draws its worlds).

    Returns ``(per_world, best)``: ``{technique: [normalised objective per world]}`` and the
    temperature of the highest mean (the first of the best, in the order given)."""
    temperatures = [float(t) for t in temperatures]
    if not temperatures or min(temperatures) <= 0 or len(set(temperatures)) != len(temperatures):
        raise ValueError(f"temperatures must be distinct numbers > 0, got {temperatures}")
    if not references:
        raise ValueError("tune_prior_temperature needs a reference technique (its distance is D_h)")
    params = jax.tree.map(jnp.asarray, loaded.params)
    techniques = dict(references)
    for t in temperatures:
        techniques[temperature_name(t)] = learned.chooser_from_apply(
            with_prior_temperature(loaded, t)[1], params, env
        )
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    results = evaluation.run_techniques(
        env,
        techniques,
        keys,
        [f"seed_{s}" for s in seeds],
        None,
        workers=workers,
        max_decisions=max_decisions,
        n_victims=10,
        batch_size=min(batch, len(seeds)),
        keep_examples=0,
    )
    evaluation.score_against_reference(results, next(iter(references)))
    per_world = {n: [float(ep.normalised_objective) for ep in eps] for n, eps in results.items()}
    best = max(temperatures, key=lambda t: np.mean(per_world[temperature_name(t)]))
    return per_world, best


# ------------------------------------------------------------------------------------ CLI
def cmd_tune_prior(args) -> int:
    from jaxplore.sim.env import ExplorationEnv
    from jaxplore.study import baselines
    from jaxplore.study.episodes import from_baseline
    from jaxplore.training.checkpoint import load_policy, policy_file_path, save_policy

    im = load_imitate()
    seeds = tuning_seeds(args.worlds, args.seed_start)
    out = Path(args.out)
    if (out / "policy.msgpack").resolve() == policy_file_path(args.policy).resolve():
        raise ValueError(f"--out {out} would overwrite the policy being tuned, {args.policy}: choose another")
    loaded = load_policy(args.policy)
    with_prior_temperature(loaded, loaded.file.train_cfg.policy.prior_temperature)  # refuses early
    cfg = im.comparison_env_config()
    env = ExplorationEnv(cfg.replace(i_max=max(cfg.i_max, args.max_decisions)))
    t0 = time.perf_counter()
    references = {
        "learned": learned.load_chooser(learned.default_policy_path(), env=env),
        "hybrid_50_50": from_baseline(baselines.hybrid(0.5)),
    }
    per_world, best = tune_prior_temperature(
        loaded, args.temperatures, env, seeds, references, args.max_decisions, args.batch, args.workers
    )
    wall = time.perf_counter() - t0
    print(f"{len(seeds)} training worlds (seeds {seeds[0]}-{seeds[-1]}), {wall:.0f} s")
    base = np.asarray(per_world["hybrid_50_50"])
    for name, values in per_world.items():
        v = np.asarray(values)
        print(f"{name:<14} {v.mean():.4f}   minus hybrid_50_50 {np.mean(v - base):+.4f}")
    trained_with = loaded.file.train_cfg.policy.prior_temperature
    print(f"best prior temperature: {best:g} (trained with {trained_with:g})")
    train_cfg, _ = with_prior_temperature(loaded, best)
    provenance = dict(loaded.file.provenance) | {
        "prior_temperature": {
            "command": " ".join(["python train/imitate_scorer.py"] + sys.argv[1:]),
            "from": str(loaded.file.path),
            "trained_with": trained_with,
            "chosen": best,
            "tuning_seeds": seeds,
        }
    }
    save_policy(
        out / "policy.msgpack",
        loaded.params,
        train_cfg,
        loaded.file.env_config,
        loaded.file.env_factory,
        update=loaded.file.update,
        provenance=provenance,
    )
    im.write_json(
        out / "tune.json",
        {
            "policy": str(args.policy),
            "seeds": seeds,
            "temperatures": [float(t) for t in args.temperatures],
            "best": best,
            "per_world": per_world,
            "wall_s": wall,
            "load_average": list(os.getloadavg()),
        },
    )
    print(f"wrote {out / 'policy.msgpack'} and {out / 'tune.json'}")
    return 0


def cmd_summarise(args) -> int:
    from jaxplore.study.report import atomic_write_text

    paths = load_imitate().label_paths([args.labels])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, label_summary(paths))
    print(f"wrote {out} ({len(paths)} worlds)")
    return 0


def cmd_clone(args) -> int:
    from jaxplore.training.checkpoint import load_policy

    im = load_imitate()
    shipped = load_policy(args.init or PRIOR)
    if getattr(shipped.apply_fn, "kind", "weight") != "scorer":
        raise ValueError(f"--init {args.init} holds a w-policy, not a candidate scorer")
    paths = im.label_paths(args.labels)
    data = im.load_dataset(paths)
    require_features(data, "clone")
    train_idx, val_idx = im.split_worlds(len(paths), args.val_fraction, args.split_seed)
    train, val = data.take(train_idx), data.take(val_idx)
    count = lambda d: int((d.step & d.informative).sum())
    print(
        f"clone (scorer, {args.target} targets, {args.weighting} weights): {len(train_idx)} training worlds "
        f"({count(train)} informative decisions), {len(val_idx)} validation worlds ({count(val)})",
        flush=True,
    )
    net = scorer.CandidateScorer(shipped.apply_fn.cfg)
    best, history = im.clone_with_args(
        scorer_cloning(net, args.weighting, args.target, args.temperature, args.select),
        jax.tree.map(jnp.asarray, shipped.params),
        train,
        val,
        args,
    )
    final = evaluate_scorer(net, best, val)
    im.write_clone(
        args, "python train/imitate_scorer.py", shipped, best, data, (train_idx, val_idx), history, final
    )
    return 0


def cmd_evaluate(args) -> int:
    from jaxplore.study import baselines
    from jaxplore.study.episodes import from_baseline

    return load_imitate().evaluate_in_comparison_worlds(
        args,
        lambda env: {
            "learned": learned.load_chooser(learned.default_policy_path(), env=env),
            "learned_scorer": learned.load_technique("learned_scorer", env=env).chooser,
            "imitation": learned.load_technique("learned_scorer", args.policy, env=env).chooser,
            "hybrid_50_50": from_baseline(baselines.hybrid(0.5)),
        },
    )


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    im = load_imitate()
    cl = sub.add_parser("clone", help="behaviour cloning of a candidate scorer on candidate-oracle labels")
    im.add_clone_arguments(cl, "runs/imitate_cand", minutes=15.0)
    cl.add_argument(
        "--weighting", choices=WEIGHTINGS, default="uniform", help="decision weights (default uniform)"
    )
    cl.add_argument("--target", choices=TARGETS, default="oracle", help="what is taught (default oracle)")
    cl.add_argument(
        "--temperature",
        type=float,
        default=0.05,
        help="soft targets: fraction of the best score (default 0.05)",
    )
    cl.add_argument(
        "--select", choices=("loss", "value"), default="loss", help="which epoch is kept (default loss)"
    )
    cl.add_argument(
        "--init",
        default=None,
        metavar="POLICY",
        help="the scorer file cloning starts from (default: the A2C-trained scorer the shipped clone "
        "started from, jaxplore/policies/scorer_run/policy.msgpack), e.g. an earlier clone",
    )
    cl.set_defaults(fn=cmd_clone)
    su = sub.add_parser("summarise", help="a CSV row per label file (the oracle's choices, its gain)")
    su.add_argument("--labels", default="runs/imitate_cand/labels")
    su.add_argument("--out", default="runs/imitate_cand/labels.csv")
    su.set_defaults(fn=cmd_summarise)
    tu = sub.add_parser("tune-prior", help="the prior's temperature chosen by episodes in training worlds")
    tu.add_argument("--policy", required=True, help="a candidate scorer file with a prior (e.g. a clone)")
    tu.add_argument(
        "--temperatures", type=float, nargs="+", default=[0.03, 0.05, 0.08], help="(default 0.03 0.05 0.08)"
    )
    tu.add_argument("--worlds", type=int, default=20, help="training worlds (default 20)")
    tu.add_argument("--seed-start", type=int, default=900_000, help="first training seed (default 900000)")
    tu.add_argument("--max-decisions", type=int, default=300, help="as evaluate (default 300)")
    tu.add_argument("--batch", type=int, default=10, help="worlds run together (default 10)")
    tu.add_argument("--workers", type=int, default=2, help="techniques run at once (default 2)")
    tu.add_argument("--out", default="runs/imitate_cand/tuned")
    tu.set_defaults(fn=cmd_tune_prior)
    ev = sub.add_parser("evaluate", help="the cloned scorer against the shipped policies and H50")
    im.add_evaluate_arguments(ev, "runs/imitate_cand", batch=10)
    ev.set_defaults(fn=cmd_evaluate)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    return load_imitate().eval_module("harness").run_command(args.fn, args)


if __name__ == "__main__":
    sys.exit(main())
