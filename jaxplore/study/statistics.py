"""Significance tests and confidence intervals for comparing exploration techniques (host side).

The paper (section IV-B, Table I) compares 7 techniques on 50 worlds: a Friedman test over all of
them, then a Wilcoxon signed-rank test of its own technique against each other one, Bonferroni-
corrected, reporting z and the two-sided p (computed in SPSS). This module does the same with
scipy, on a ``scores`` array of shape ``[n_envs, n_techniques]`` (one row per world, one column per
technique, e.g. normalised objectives), and adds bootstrap confidence intervals of each mean.

Conventions chosen to match SPSS, which the paper used:

- Wilcoxon: zero differences are dropped (``zero_method="wilcox"``), no continuity correction,
  the normal approximation with the tie correction of the variance (scipy's
  ``method="asymptotic"``, called ``"approx"`` in older scipy); the
  two-sided p comes from that same z (beyond 25 differences; see below). z is reported as ``-|z|`` (the
  smaller of the two rank sums, as SPSS and scipy do), which is why all of Table I's z are
  negative; the direction of the difference is in ``mean_difference``. z is scipy's
  ``zstatistic`` where this scipy provides it, otherwise ``wilcoxon_z`` (the same formula, tested
  equal). With 50 worlds and no ties the largest possible |z| is
  ``(50*51/4) / sqrt(50*51*101/24) = 6.154``, Table I's value for Utility and Policy: A3C won in
  every world against those two.
- Small samples (at most ``EXACT_MAX_N`` = 25 nonzero differences) get the exact p instead: the
  distribution of ``W+`` over all ``2^n`` equally likely sign patterns of the observed ranks
  (average ranks where ``|d|`` ties, zeros dropped), counted exactly (``wilcoxon_exact_p``). Without
  ties this is scipy's ``method="exact"``; with ties it is the exact permutation test scipy's
  ``PermutationMethod`` computes when it enumerates every pattern. z is still the normal
  approximation (reported for comparison with Table I).
- Bonferroni: ``p_adjusted = min(1, p * n_tests)``, ``n_tests`` = the number of comparisons with
  the reference unless given. (The paper's text divides alpha by 50, the number of worlds, which
  looks like a slip; pass ``n_tests=50`` to reproduce it.)

Numpy and scipy only; nothing here is traced by JAX.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
from scipy import stats as sps


class FriedmanResult(NamedTuple):
    chi2: float
    """Friedman statistic, with the correction for ties within a world."""
    p: float
    """p-value from the chi-square distribution with ``dof`` degrees of freedom."""
    dof: int
    """n_techniques - 1."""


class WilcoxonResult(NamedTuple):
    technique: str
    """The technique compared against the reference."""
    statistic: float
    """W = the smaller of the positive and negative rank sums of ``reference - technique``."""
    z: float
    """Normal-approximation z, ``-|z|`` (SPSS / scipy two-sided convention)."""
    p: float
    """Two-sided p from z, uncorrected."""
    p_bonferroni: float
    """``min(1, p * n_tests)``."""
    n_nonzero: int
    """Worlds with a nonzero difference (the test's effective sample size)."""
    mean_difference: float
    """mean(reference - technique): > 0 where the reference scored higher."""


def _as_scores(scores, min_techniques: int = 2) -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2:
        raise ValueError(f"scores must be a 2-D array [n_envs, n_techniques], got shape {scores.shape}")
    n_envs, n_tech = scores.shape
    if n_envs < 2:
        raise ValueError(f"scores needs at least 2 environments (rows), got {n_envs}")
    if n_tech < min_techniques:
        raise ValueError(f"scores needs at least {min_techniques} techniques (columns), got {n_tech}")
    if not np.all(np.isfinite(scores)):
        bad = np.argwhere(~np.isfinite(scores))[0]
        raise ValueError(f"scores must be finite; scores[{bad[0]}, {bad[1]}] = {scores[tuple(bad)]}")
    return scores


def friedman(scores) -> FriedmanResult:
    """Friedman test: do the techniques' scores differ, ranking within each world?

    Args:
        scores: float[n_envs, n_techniques], at least 2 worlds and 3 techniques (with 2, use the
            Wilcoxon test).

    Returns:
        ``FriedmanResult(chi2, p, dof)``; ``(0, 1, dof)`` when every world scores all techniques
        the same (nothing to rank; scipy would return NaN).
    """
    scores = _as_scores(scores, min_techniques=3)
    dof = scores.shape[1] - 1
    if np.all(scores == scores[:, :1]):
        return FriedmanResult(0.0, 1.0, dof)
    res = sps.friedmanchisquare(*scores.T)
    return FriedmanResult(float(res.statistic), float(res.pvalue), dof)


def bonferroni(p_values, n_tests: int | None = None) -> np.ndarray:
    """float[m]: Bonferroni-adjusted p-values ``min(1, p * n_tests)`` (``n_tests`` defaults to m)."""
    p = np.asarray(p_values, dtype=np.float64)
    n = p.size if n_tests is None else int(n_tests)
    if n < 1:
        raise ValueError(f"bonferroni needs n_tests >= 1, got {n}")
    return np.minimum(1.0, p * n)


def wilcoxon_z(x, y) -> float:
    """Normal-approximation z of the Wilcoxon signed-rank test of ``x - y``, as ``-|z|``.

    Zeros dropped, average ranks for tied ``|d|``, variance
    ``n(n+1)(2n+1)/24 - sum(t^3 - t)/48`` over tie groups of size t, no continuity correction.
    0 when no difference is nonzero.
    """
    d = np.asarray(x, np.float64) - np.asarray(y, np.float64)
    d = d[d != 0]
    n = d.size
    if n == 0:
        return 0.0
    ranks = sps.rankdata(np.abs(d))
    w_plus = ranks[d > 0].sum()
    _, tie_sizes = np.unique(np.abs(d), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - np.sum(tie_sizes**3 - tie_sizes) / 48.0
    return -abs((w_plus - n * (n + 1) / 4.0) / math.sqrt(var))


EXACT_MAX_N = 25


def wilcoxon_exact_p(x, y) -> float:
    """Exact two-sided p of the Wilcoxon signed-rank test of ``x - y`` (zeros dropped).

    Under the null every sign pattern of the ``n`` nonzero differences is equally likely, so
    ``W+`` (the sum of the ranks of the positive ones, average ranks for ties) has the distribution
    of a sum of independent ``{0, rank_i}`` terms, each with probability 1/2; it is counted exactly
    on doubled ranks (integers, as average ranks are multiples of 1/2). ``p = min(1, 2 min(P(W+ <=
    w), P(W+ >= w)))``. 1 when no difference is nonzero. ``n`` up to a few hundred is cheap.
    """
    d = np.asarray(x, np.float64) - np.asarray(y, np.float64)
    d = d[d != 0]
    if d.size == 0:
        return 1.0
    doubled = np.rint(2.0 * sps.rankdata(np.abs(d))).astype(np.int64)
    counts = np.zeros(int(doubled.sum()) + 1, np.float64)
    counts[0] = 1.0
    for r in doubled:  # add one rank (r >= 2): its sign is + (shift by r) or - (stay)
        counts[r:] += counts[:-r].copy()
    probability = counts / counts.sum()
    w = int(doubled[d > 0].sum())
    lower, upper = probability[: w + 1].sum(), probability[w:].sum()
    return float(min(1.0, 2.0 * min(lower, upper)))


def _scipy_wilcoxon(x, y):
    """scipy's normal-approximation Wilcoxon; the method is "asymptotic" in newer scipy, "approx" before."""
    try:
        return sps.wilcoxon(x, y, zero_method="wilcox", correction=False, method="asymptotic")
    except ValueError:
        return sps.wilcoxon(x, y, zero_method="wilcox", correction=False, method="approx")


def _resolve(reference, names: Sequence[str]) -> int:
    if isinstance(reference, str):
        if reference not in names:
            raise ValueError(f"reference technique {reference!r} is not one of {list(names)}")
        return list(names).index(reference)
    index = int(reference)
    if not 0 <= index < len(names):
        raise ValueError(f"reference index {index} is outside 0..{len(names) - 1}")
    return index


def _names(names, n_tech: int) -> list[str]:
    if names is None:
        return [f"technique_{i}" for i in range(n_tech)]
    names = [str(n) for n in names]
    if len(names) != n_tech:
        raise ValueError(f"got {len(names)} names for {n_tech} techniques (columns of scores)")
    if len(set(names)) != len(names):
        raise ValueError(f"technique names must be unique, got {names}")
    return names


def wilcoxon_vs_reference(
    scores, reference=0, names=None, n_tests: int | None = None
) -> list[WilcoxonResult]:
    """Wilcoxon signed-rank test of the reference column against each other column (Table I).

    Args:
        scores: float[n_envs, n_techniques], paired by world.
        reference: the reference technique, by column index or by name.
        names: the technique names (default ``technique_<i>``).
        n_tests: the Bonferroni factor (default: the number of comparisons, n_techniques - 1).

    Returns:
        One ``WilcoxonResult`` per non-reference technique, in column order. A technique whose
        scores equal the reference's in every world gets ``z = 0, p = 1``.
    """
    scores = _as_scores(scores)
    names = _names(names, scores.shape[1])
    ref = _resolve(reference, names)
    others = [k for k in range(scores.shape[1]) if k != ref]
    n_tests = len(others) if n_tests is None else n_tests
    raw = []
    for k in others:
        diff = scores[:, ref] - scores[:, k]
        n_nonzero = int(np.count_nonzero(diff))
        if n_nonzero == 0:
            raw.append((names[k], 0.0, 0.0, 1.0, 0, 0.0))
            continue
        res = _scipy_wilcoxon(scores[:, ref], scores[:, k])
        z = getattr(res, "zstatistic", None)
        z = wilcoxon_z(scores[:, ref], scores[:, k]) if z is None else -abs(float(z))
        p = wilcoxon_exact_p(scores[:, ref], scores[:, k]) if n_nonzero <= EXACT_MAX_N else float(res.pvalue)
        raw.append((names[k], float(res.statistic), z, p, n_nonzero, float(diff.mean())))
    adjusted = bonferroni([r[3] for r in raw], n_tests) if raw else []
    return [
        WilcoxonResult(name, stat, z, p, float(p_adj), n_nz, mean_diff)
        for (name, stat, z, p, n_nz, mean_diff), p_adj in zip(raw, adjusted)
    ]


def bootstrap_ci(
    values, n_resamples: int = 10_000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile-bootstrap confidence interval of the mean.

    Resamples ``values`` with replacement ``n_resamples`` times (numpy ``default_rng(seed)``, so the
    same seed gives the same interval) and takes the ``(1 - confidence) / 2`` and
    ``(1 + confidence) / 2`` quantiles of the resampled means. The percentile method, not BCa,
    because it stays defined for constant or two-valued samples.

    Args:
        values: float[n], n >= 1, finite.
        n_resamples: number of bootstrap resamples (>= 1).
        confidence: in (0, 1).
        seed: the resampling seed.

    Returns:
        ``(low, high)``; ``(v, v)`` for a single value or a constant sample.
    """
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    if not np.all(np.isfinite(values)):
        raise ValueError("bootstrap_ci needs finite values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    n = values.size
    rng = np.random.default_rng(seed)
    means = np.empty(n_resamples)
    chunk = max(1, 4_000_000 // n)  # bound memory: at most ~4M indices at a time
    for start in range(0, n_resamples, chunk):
        stop = min(n_resamples, start + chunk)
        means[start:stop] = values[rng.integers(0, n, size=(stop - start, n))].mean(axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    return float(low), float(high)


def mean_ranks(scores, higher_is_better: bool = True) -> np.ndarray:
    """float[n_techniques]: each technique's mean rank over worlds (1 = best; ties averaged)."""
    scores = _as_scores(scores, min_techniques=1)
    keyed = -scores if higher_is_better else scores
    return sps.rankdata(keyed, axis=1).mean(axis=0)


def comparison_table(
    scores,
    names: Sequence[str],
    reference,
    *,
    n_resamples: int = 10_000,
    confidence: float = 0.95,
    seed: int = 0,
    higher_is_better: bool = True,
    n_tests: int | None = None,
) -> list[dict]:
    """One row per technique: summary, bootstrap CI, mean rank, Wilcoxon against the reference.

    Args:
        scores: float[n_envs, n_techniques], paired by world.
        names: technique names, one per column.
        reference: the reference technique (name or column index).
        n_resamples, confidence, seed: the bootstrap (each column gets the same seed).
        higher_is_better: for the mean rank only (the tests are two-sided).
        n_tests: Bonferroni factor (default n_techniques - 1).

    Returns:
        Dicts with keys ``technique, reference (bool), n, mean, std, median, ci_low, ci_high,
        mean_rank, statistic, z, p, p_bonferroni, n_nonzero, mean_difference``; the test fields are
        ``None`` on the reference's own row. Plain Python numbers, ready for JSON.
    """
    scores = _as_scores(scores)
    names = _names(names, scores.shape[1])
    ref = _resolve(reference, names)
    tests = {r.technique: r for r in wilcoxon_vs_reference(scores, ref, names, n_tests)}
    ranks = mean_ranks(scores, higher_is_better)
    rows = []
    for k, name in enumerate(names):
        col = scores[:, k]
        low, high = bootstrap_ci(col, n_resamples, confidence, seed)
        test = tests.get(name)
        rows.append(
            {
                "technique": name,
                "reference": k == ref,
                "n": int(col.size),
                "mean": float(col.mean()),
                "std": float(col.std(ddof=1)),
                "median": float(np.median(col)),
                "ci_low": low,
                "ci_high": high,
                "mean_rank": float(ranks[k]),
                "statistic": None if test is None else test.statistic,
                "z": None if test is None else test.z,
                "p": None if test is None else test.p,
                "p_bonferroni": None if test is None else test.p_bonferroni,
                "n_nonzero": None if test is None else test.n_nonzero,
                "mean_difference": None if test is None else test.mean_difference,
            }
        )
    return rows


def format_p(p: float | None) -> str:
    """A p-value as the paper prints it: ``< 0.0001`` below that, else 4 significant digits."""
    if p is None:
        return ""
    return "< 0.0001" if p < 1e-4 else f"{p:.4g}"


def comparison_markdown(
    rows: list[dict], friedman_result: FriedmanResult | None = None, digits: int = 3
) -> str:
    """A Markdown table of ``comparison_table`` rows (and the Friedman line under it, if given)."""
    f = f"{{:.{digits}f}}"
    lines = [
        "| technique | mean | 95% CI | mean rank | z | p | p (Bonferroni) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        name = f"**{r['technique']}** (reference)" if r["reference"] else r["technique"]
        z = "" if r["z"] is None else f"{r['z']:.3f}"
        lines.append(
            f"| {name} | {f.format(r['mean'])} | [{f.format(r['ci_low'])}, {f.format(r['ci_high'])}] "
            f"| {r['mean_rank']:.2f} | {z} | {format_p(r['p'])} | {format_p(r['p_bonferroni'])} |"
        )
    if friedman_result is not None:
        chi2, p, dof = friedman_result
        n = rows[0]["n"] if rows else 0
        lines.append("")
        lines.append(
            f"Friedman test over {len(rows)} techniques and {n} "
            f"worlds: chi2({dof}) = {chi2:.2f}, p {_p_phrase(p)}."
        )
    return "\n".join(lines) + "\n"


def _p_phrase(p: float) -> str:
    return "< 0.0001" if p < 1e-4 else f"= {p:.4g}"
