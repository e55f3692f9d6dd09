"""Statistics of the claims: one-sided tests of "method A has lower error than method B", Holm's correction, verdicts.

Each claim row compares two samples of per-episode final state errors (one environment, two methods). The row's
hypothesis is ``A < B`` (A's errors stochastically smaller). Two one-sided p-values are computed per row:
``p_less`` (evidence for the claim) and ``p_greater`` (evidence against it). Each family of p-values is corrected
with Holm-Bonferroni across all rows that were tested, and a row

* **holds** when its corrected ``p_less`` is below ``alpha``,
* **does not hold** when its corrected ``p_greater`` is below ``alpha`` (the opposite ordering is significant),
* is **inconclusive** otherwise, and when a sample is empty (no test is run; the row is left out of the family).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ula.errors import ConfigError

ALPHA = 0.05
TESTS = ("mannwhitney", "wilcoxon")
HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive"

TEST_DESCRIPTIONS = {
    "mannwhitney": "one-sided Mann-Whitney U test (scipy.stats.mannwhitneyu, asymptotic with tie correction when "
                   "there are ties) on per-episode final errors pooled over seeds x episodes, treated as independent "
                   "samples",
    "wilcoxon": "one-sided Wilcoxon signed-rank test (scipy.stats.wilcoxon) on per-episode final errors matched by "
                "(seed, placement, start, goal); unmatched episodes are dropped",
}


def one_sided_p(a: Sequence[float], b: Sequence[float], test: str = "mannwhitney") -> tuple[float, float]:
    """One-sided p-values of ``a < b`` and of ``a > b``.

    Args:
        a: errors of the method claimed better; for ``wilcoxon``, matched element by element with ``b``.
        b: errors of the method claimed worse.
        test: ``mannwhitney`` (independent samples) or ``wilcoxon`` (paired).

    Returns:
        ``(p_less, p_greater)``; both 1.0 when the samples carry no evidence either way (all values tied).
    """
    from scipy import stats

    if test not in TESTS:
        raise ConfigError(f"unknown test '{test}'; use one of {', '.join(TESTS)}")
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) == 0 or len(b) == 0:
        raise ConfigError("a one-sided test needs two non-empty samples")
    if test == "wilcoxon":
        if len(a) != len(b):
            raise ConfigError(f"the paired test needs matched samples, got {len(a)} and {len(b)} values")
        if np.all(a - b == 0):
            return 1.0, 1.0
        p_less = stats.wilcoxon(a, b, alternative="less").pvalue
        p_greater = stats.wilcoxon(a, b, alternative="greater").pvalue
    else:
        if np.all(np.concatenate([a, b]) == a[0]):
            return 1.0, 1.0  # every value tied: U has no variance
        p_less = stats.mannwhitneyu(a, b, alternative="less").pvalue
        p_greater = stats.mannwhitneyu(a, b, alternative="greater").pvalue
    return _finite(p_less), _finite(p_greater)


def _finite(p: float) -> float:
    return 1.0 if p is None or math.isnan(p) else float(min(max(p, 0.0), 1.0))


def holm(pvalues: Sequence[float | None]) -> list[float | None]:
    """Holm-Bonferroni adjusted p-values; ``None`` entries (no test) stay ``None`` and do not count in m.

    With the m tested p-values sorted ascending, ``p_adj(i) = max_{j <= i} min(1, (m - j + 1) p(j))``
    (i, j from 1), returned in the input order.
    """
    tested = [(p, i) for i, p in enumerate(pvalues) if p is not None]
    m = len(tested)
    out: list[float | None] = [None] * len(pvalues)
    running = 0.0
    for rank, (p, i) in enumerate(sorted(tested)):
        running = max(running, min(1.0, (m - rank) * p))
        out[i] = running
    return out


@dataclass(frozen=True)
class Comparison:
    """One claim row: in ``env``, method ``better`` has lower final error than method ``worse``."""

    claim: str
    """Claim id (C1..C4) the row belongs to."""
    env: str
    """Environment name."""
    better: str
    """Method key claimed to have the lower error."""
    worse: str
    """Method key claimed to have the higher error."""


@dataclass
class RowResult:
    """The outcome of one claim row (errors in the environment's unit)."""

    comparison: Comparison
    n_better: int
    n_worse: int
    mean_better: float | None
    mean_worse: float | None
    p_less: float | None = None
    p_greater: float | None = None
    p_less_adj: float | None = None
    p_greater_adj: float | None = None
    verdict: str = INCONCLUSIVE
    note: str = ""


def judge_rows(comparisons: Sequence[Comparison], samples: dict[tuple[str, str], dict[tuple, float]],
              test: str = "mannwhitney", alpha: float = ALPHA) -> list[RowResult]:
    """Test every row, correct across rows (Holm) and give each a verdict.

    Args:
        comparisons: the claim rows.
        samples: ``(env, method) -> {episode id: final error}``; the episode id (seed, episode index) matches
            episodes across methods for the paired test.
        test: ``mannwhitney`` or ``wilcoxon``.
        alpha: family-wise error rate of each of the two families (p_less, p_greater).
    """
    rows = []
    for comp in comparisons:
        a = samples.get((comp.env, comp.better), {})
        b = samples.get((comp.env, comp.worse), {})
        if test == "wilcoxon":
            keys = sorted(set(a) & set(b))
            xa, xb = [a[k] for k in keys], [b[k] for k in keys]
        else:
            xa, xb = list(a.values()), list(b.values())
        row = RowResult(comp, len(xa), len(xb), float(np.mean(xa)) if xa else None,
                        float(np.mean(xb)) if xb else None)
        if not xa or not xb:
            missing = [m for m, x in ((comp.better, xa), (comp.worse, xb)) if not x]
            row.note = "no data for " + ", ".join(missing) if test != "wilcoxon" or not (a and b) else \
                "no matched episodes"
        else:
            row.p_less, row.p_greater = one_sided_p(xa, xb, test)
        rows.append(row)
    for row, adj in zip(rows, holm([r.p_less for r in rows])):
        row.p_less_adj = adj
    for row, adj in zip(rows, holm([r.p_greater for r in rows])):
        row.p_greater_adj = adj
    for row in rows:
        row.verdict = verdict(row.p_less_adj, row.p_greater_adj, alpha)
    return rows


def verdict(p_less_adj: float | None, p_greater_adj: float | None, alpha: float = ALPHA) -> str:
    """``holds`` / ``does not hold`` / ``inconclusive`` from a row's corrected p-values."""
    if p_less_adj is not None and p_less_adj < alpha:
        return HOLDS
    if p_greater_adj is not None and p_greater_adj < alpha:
        return FAILS
    return INCONCLUSIVE


def claim_verdict(verdicts: Sequence[str]) -> str:
    """A claim made of rows: holds if every row holds, does not hold if any row does not, else inconclusive."""
    if not verdicts:
        return INCONCLUSIVE
    if any(v == FAILS for v in verdicts):
        return FAILS
    if all(v == HOLDS for v in verdicts):
        return HOLDS
    return INCONCLUSIVE
