"""statistics.py against hand-computed Friedman / Wilcoxon cases, a rank formula and scipy."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as sps

from jaxplore.study import statistics as S


def two_sided_p(z):
    return math.erfc(abs(z) / math.sqrt(2.0))


# --- Friedman -------------------------------------------------------------------------------------


def test_friedman_hand_computed_no_ties():
    scores = np.array([[0.9, 0.5, 0.1], [0.8, 0.6, 0.7], [0.7, 0.2, 0.3], [0.6, 0.4, 0.5]])
    # Ranks within each world (ascending): [3,2,1], [3,1,2], [3,1,2], [3,1,2] -> R = [12, 5, 7].
    # chi2 = 12 / (n k (k+1)) * sum R^2 - 3 n (k+1) = 12/48 * (144 + 25 + 49) - 48 = 54.5 - 48 = 6.5
    # dof = 2, and the chi-square(2) survival function is exp(-x/2): p = exp(-3.25).
    chi2, p, dof = S.friedman(scores)
    assert chi2 == pytest.approx(6.5)
    assert dof == 2
    assert p == pytest.approx(math.exp(-3.25))


def test_friedman_hand_computed_with_ties():
    scores = np.array([[1.0, 1.0, 0.0], [3.0, 2.0, 1.0], [2.0, 3.0, 1.0]])
    # Ranks: [2.5, 2.5, 1], [3, 2, 1], [2, 3, 1] -> R = [7.5, 7.5, 3], sum R^2 = 121.5.
    # Uncorrected: 12/36 * 121.5 - 36 = 4.5. One tie of size 2: C = 1 - (2^3 - 2) / (n k (k^2 - 1))
    # = 1 - 6/72 = 11/12, so chi2 = 4.5 * 12/11 = 54/11; p = exp(-27/11).
    chi2, p, dof = S.friedman(scores)
    assert chi2 == pytest.approx(54.0 / 11.0)
    assert p == pytest.approx(math.exp(-27.0 / 11.0))


def friedman_from_ranks(scores):
    """The textbook formula with the tie correction, written independently of scipy."""
    n, k = scores.shape
    ranks = np.array([sps.rankdata(row) for row in scores])
    r = ranks.sum(axis=0)
    chi2 = 12.0 / (n * k * (k + 1)) * np.sum(r**2) - 3.0 * n * (k + 1)
    ties = sum(np.sum(c**3 - c) for c in (np.unique(row, return_counts=True)[1] for row in scores))
    return chi2 / (1.0 - ties / (n * k * (k * k - 1)))


@settings(max_examples=20, deadline=None)
@given(st.integers(2, 30), st.integers(3, 8), st.integers(0, 2**31 - 1))
def test_friedman_matches_rank_formula_and_scipy(n, k, seed):
    rng = np.random.default_rng(seed)
    scores = rng.integers(0, 4, (n, k)).astype(float)  # small integers: many ties
    chi2, p, dof = S.friedman(scores)
    if np.all(scores == scores[:, :1]):
        assert (chi2, p) == (0.0, 1.0)
        return
    assert chi2 == pytest.approx(friedman_from_ranks(scores), rel=1e-9)
    assert p == pytest.approx(sps.chi2.sf(chi2, k - 1), rel=1e-9)
    ref = sps.friedmanchisquare(*scores.T)
    assert (chi2, p) == pytest.approx((ref.statistic, ref.pvalue))


def test_friedman_degenerate_and_bad_input():
    assert S.friedman(np.ones((5, 3))) == (0.0, 1.0, 2)
    with pytest.raises(ValueError, match="at least 3 techniques"):
        S.friedman(np.ones((5, 2)))
    with pytest.raises(ValueError, match="2-D"):
        S.friedman(np.ones(5))
    with pytest.raises(ValueError, match="finite"):
        S.friedman([[1.0, np.nan, 2.0], [1.0, 2.0, 3.0]])


# --- Wilcoxon -------------------------------------------------------------------------------------


def test_wilcoxon_hand_computed():
    other = np.zeros(8)
    ref = np.array([1.0, -2.0, 3.0, 4.0, 0.0, 5.0, -6.0, 7.0])  # d = ref - other
    # Zero dropped -> n = 7; |d| ranks 1..7; W+ = 1+3+4+5+7 = 20, W- = 2+6 = 8 -> W = 8.
    # mean = n(n+1)/4 = 14, var = n(n+1)(2n+1)/24 = 35 -> z = -(20 - 14)/sqrt(35).
    (res,) = S.wilcoxon_vs_reference(np.stack([ref, other], 1), 0, ["ref", "other"])
    z = -6.0 / math.sqrt(35.0)
    assert res.technique == "other"
    assert res.statistic == 8.0
    assert res.n_nonzero == 7
    assert res.z == pytest.approx(z)
    # Exact (n = 7 <= 25): 24 of the 2^7 sign patterns of ranks 1..7 have W+ <= 8 (sums 0..8 of
    # subsets of {1..7}: 1, 1, 1, 2, 2, 3, 4, 5, 5), so p = 2 * 24 / 128; the normal approximation
    # would say 0.310.
    assert res.p == pytest.approx(0.375)
    assert two_sided_p(z) == pytest.approx(0.3105, abs=1e-4)
    assert res.p_bonferroni == pytest.approx(res.p)  # one comparison
    assert res.mean_difference == pytest.approx(12.0 / 8.0)
    assert S.wilcoxon_z(ref, other) == pytest.approx(z)


def test_wilcoxon_hand_computed_with_ties():
    d = np.array([1.0, 1.0, -2.0, 3.0, 3.0, 3.0, -0.5])
    # |d| sorted: 0.5 (rank 1), 1, 1 (2.5 each), 2 (4), 3, 3, 3 (6 each).
    # W+ = 2.5 + 2.5 + 6 + 6 + 6 = 23, W- = 4 + 1 = 5; mean 14;
    # var = 35 - [(2^3 - 2) + (3^3 - 3)] / 48 = 35 - 30/48 = 34.375.
    z = -(23.0 - 14.0) / math.sqrt(34.375)
    (res,) = S.wilcoxon_vs_reference(np.stack([d, np.zeros_like(d)], 1))
    assert res.statistic == 5.0
    assert res.z == pytest.approx(z)
    assert res.p == pytest.approx(_brute_force_exact_p(d))
    assert S.wilcoxon_z(d, np.zeros_like(d)) == pytest.approx(z)


@settings(max_examples=20, deadline=None)
@given(st.integers(3, 60), st.integers(0, 2**31 - 1))
def test_wilcoxon_matches_scipy(n, seed):
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 6, n).astype(float)  # ties and zero differences
    b = rng.integers(0, 6, n).astype(float)
    if np.all(a == b):
        b[0] += 1.0
    (res,) = S.wilcoxon_vs_reference(np.stack([a, b], 1))
    ref = S._scipy_wilcoxon(a, b)
    assert ref.pvalue == pytest.approx(two_sided_p(S.wilcoxon_z(a, b)))  # the normal approximation
    assert res.statistic == pytest.approx(ref.statistic)
    if res.n_nonzero > S.EXACT_MAX_N:
        assert res.p == pytest.approx(ref.pvalue)
        assert res.p == pytest.approx(two_sided_p(res.z))
    else:  # small samples: the exact p (checked against every sign pattern above)
        assert res.p == pytest.approx(S.wilcoxon_exact_p(a, b))
    assert S.wilcoxon_z(a, b) == pytest.approx(res.z)
    if hasattr(ref, "zstatistic"):
        assert res.z == pytest.approx(-abs(ref.zstatistic))


def test_wilcoxon_reference_by_name_bonferroni_and_table_i_shape():
    rng = np.random.default_rng(7)
    n = 50
    base = rng.uniform(0.4, 0.6, n)
    worse = base - rng.uniform(0.01, 0.2, n)  # distinct differences, all in the reference's favour
    scores = np.stack([base + 0.1, base + rng.normal(0, 0.2, n), worse, base + 0.1], axis=1)
    names = ["a3c", "noisy", "worse", "same"]
    results = S.wilcoxon_vs_reference(scores, "a3c", names)
    assert [r.technique for r in results] == ["noisy", "worse", "same"]
    worse = results[1]
    # The reference beats "worse" in all 50 worlds without ties: W = 0, z = -(n(n+1)/4) / sqrt(
    # n(n+1)(2n+1)/24) = -637.5 / sqrt(10731.25) = -6.154, the paper's Table I value for Utility and
    # Policy (the largest |z| 50 worlds can give).
    z = -(50 * 51 / 4) / math.sqrt(50 * 51 * 101 / 24)
    assert z == pytest.approx(-6.154, abs=5e-4)
    assert worse.statistic == 0.0 and worse.z == pytest.approx(z) and worse.mean_difference > 0
    assert worse.p_bonferroni == pytest.approx(3 * worse.p)
    same = results[2]
    assert (same.z, same.p, same.p_bonferroni, same.n_nonzero) == (0.0, 1.0, 1.0, 0)
    assert results[0].p_bonferroni == pytest.approx(min(1.0, 3 * results[0].p))
    paper_style = S.wilcoxon_vs_reference(scores, 0, names, n_tests=50)
    assert paper_style[1].p_bonferroni == pytest.approx(min(1.0, 50 * worse.p))


def test_bonferroni_caps_at_one():
    np.testing.assert_allclose(S.bonferroni([0.3, 0.6, 0.01]), [0.9, 1.0, 0.03])
    np.testing.assert_allclose(S.bonferroni([0.3], n_tests=10), [1.0])
    with pytest.raises(ValueError):
        S.bonferroni([0.1], n_tests=0)


def test_bad_names_and_reference():
    scores = np.ones((4, 3))
    with pytest.raises(ValueError, match="not one of"):
        S.wilcoxon_vs_reference(scores, "nope", ["a", "b", "c"])
    with pytest.raises(ValueError, match="outside"):
        S.wilcoxon_vs_reference(scores, 3)
    with pytest.raises(ValueError, match="2 names for 3"):
        S.comparison_table(scores, ["a", "b"], "a")
    with pytest.raises(ValueError, match="unique"):
        S.comparison_table(scores, ["a", "a", "b"], "a")


# --- bootstrap ------------------------------------------------------------------------------------


def test_bootstrap_hand_cases():
    # Resampled means of [0, 1] are 0, 0.5, 1 with probability 1/4, 1/2, 1/4: both 2.5 % tails sit
    # inside the point masses at 0 and 1.
    assert S.bootstrap_ci([0.0, 1.0], 4000, 0.95, seed=1) == (0.0, 1.0)
    assert S.bootstrap_ci([3.5] * 7, 100) == (3.5, 3.5)
    assert S.bootstrap_ci([2.0], 100) == (2.0, 2.0)
    with pytest.raises(ValueError):
        S.bootstrap_ci([], 10)
    with pytest.raises(ValueError):
        S.bootstrap_ci([1.0, np.inf], 10)
    with pytest.raises(ValueError):
        S.bootstrap_ci([1.0, 2.0], 10, confidence=1.0)


def test_bootstrap_deterministic_and_close_to_scipy():
    rng = np.random.default_rng(0)
    x = rng.normal(1.0, 2.0, 30)
    a = S.bootstrap_ci(x, 20_000, 0.95, seed=3)
    assert a == S.bootstrap_ci(x, 20_000, 0.95, seed=3)
    assert a[0] < x.mean() < a[1]
    ref = sps.bootstrap(
        (x,),
        np.mean,
        n_resamples=20_000,
        method="percentile",
        confidence_level=0.95,
        rng=np.random.default_rng(9),
    )
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert a[0] == pytest.approx(ref.confidence_interval.low, abs=0.05 * width)
    assert a[1] == pytest.approx(ref.confidence_interval.high, abs=0.05 * width)
    narrower = S.bootstrap_ci(x, 20_000, 0.5, seed=3)
    assert a[0] < narrower[0] < narrower[1] < a[1]


def test_bootstrap_coverage():
    rng = np.random.default_rng(11)
    hits = 0
    trials = 200
    for t in range(trials):
        low, high = S.bootstrap_ci(rng.normal(0.0, 1.0, 40), 1000, 0.9, seed=t)
        hits += low <= 0.0 <= high
    assert 0.8 <= hits / trials <= 0.97  # nominal 0.9; the percentile bootstrap runs a bit under


# --- the table ------------------------------------------------------------------------------------


def test_comparison_table_and_markdown():
    rng = np.random.default_rng(5)
    n = 20
    scores = np.stack([rng.uniform(0.6, 0.7, n), rng.uniform(0.4, 0.5, n), rng.uniform(0.5, 0.6, n)], 1)
    names = ["learned", "cost", "hybrid"]
    rows = S.comparison_table(scores, names, "learned", n_resamples=2000, seed=4)
    assert [r["technique"] for r in rows] == names
    assert rows[0]["reference"] and rows[0]["z"] is None and rows[0]["p"] is None
    tests = S.wilcoxon_vs_reference(scores, 0, names)
    for row, test in zip(rows[1:], tests):
        assert not row["reference"]
        assert row["z"] == test.z and row["p"] == test.p and row["p_bonferroni"] == test.p_bonferroni
    for k, row in enumerate(rows):
        assert row["mean"] == pytest.approx(scores[:, k].mean())
        assert (row["ci_low"], row["ci_high"]) == S.bootstrap_ci(scores[:, k], 2000, 0.95, 4)
    # "learned" is best in every world -> mean rank 1; "cost" is worst in every world -> 3.
    assert rows[0]["mean_rank"] == 1.0 and rows[1]["mean_rank"] == 3.0
    md = S.comparison_markdown(rows, S.friedman(scores))
    lines = md.strip().splitlines()
    assert lines[0].startswith("| technique |") and len(lines) == 2 + 3 + 2
    assert "**learned** (reference)" in lines[2]
    assert "< 0.0001" in lines[3]  # cost loses in all 20 worlds: p = erfc(3.92 / sqrt 2) ~ 9e-5
    assert lines[-1].startswith("Friedman test over 3 techniques and 20 worlds: chi2(2) = ")


def test_format_p():
    assert S.format_p(None) == ""
    assert S.format_p(5e-5) == "< 0.0001"
    assert S.format_p(0.000164) == "0.000164"
    assert S.format_p(0.31049) == "0.3105"


def _brute_force_exact_p(d):
    """Every sign pattern of the nonzero |d| ranks enumerated (the definition of the exact test)."""
    import itertools

    d = np.asarray(d, float)
    d = d[d != 0]
    ranks = sps.rankdata(np.abs(d))
    w = ranks[d > 0].sum()
    sums = np.array([np.dot(signs, ranks) for signs in itertools.product((0, 1), repeat=d.size)])
    return min(1.0, 2 * min(np.mean(sums <= w + 1e-9), np.mean(sums >= w - 1e-9)))


@pytest.mark.parametrize("seed", range(6))
def test_exact_wilcoxon_equals_every_sign_pattern_enumerated(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 13))
    d = rng.choice(np.array([-3, -2, -1, 0, 1, 2, 3, 4]) * 0.01, size=n)  # ties and zeros
    assert S.wilcoxon_exact_p(d, np.zeros(n)) == pytest.approx(_brute_force_exact_p(d), abs=1e-12)


@pytest.mark.parametrize("n", [5, 12, 25])
def test_exact_wilcoxon_matches_scipy_exact_without_ties(n):
    rng = np.random.default_rng(n)
    a, b = rng.normal(size=n), rng.normal(0.4, 1.0, size=n)
    assert S.wilcoxon_exact_p(a, b) == pytest.approx(sps.wilcoxon(a, b, method="exact").pvalue, rel=1e-9)


def test_small_studies_get_the_exact_p_large_ones_the_normal_approximation():
    rng = np.random.default_rng(3)
    for n, exact in ((10, True), (25, True), (26, False)):
        ref = rng.normal(0.7, 0.05, n)
        other = ref - rng.normal(0.01, 0.02, n)
        (res,) = S.wilcoxon_vs_reference(np.stack([ref, other], 1))
        want = S.wilcoxon_exact_p(ref, other) if exact else two_sided_p(S.wilcoxon_z(ref, other))
        assert res.p == pytest.approx(want, rel=1e-9)
    # 10 worlds, all won: the exact p is 2 / 2^10, the normal approximation's 0.0051 overstates it.
    (res,) = S.wilcoxon_vs_reference(np.stack([np.arange(10) + 1.0, np.zeros(10)], 1))
    assert res.p == pytest.approx(2 / 1024)
