"""Pairwise tests between methods over seeds (``docs/search.md`` Sec. 8.3).

Runs of two methods on the same scenario and budget are compared by the two-sided
Mann-Whitney U test (Wilcoxon rank-sum; scipy's exact distribution when both samples have
fewer than 8 runs and no ties, its normal approximation with continuity correction
otherwise) on the runs' values, with the
Holm-Bonferroni correction over every pair of one family (one scenario and one measure), and
the Vargha-Delaney effect size ``A12``, the probability that a run of the first method is
better (lower) than a run of the second, ties counting one half (Vargha and Delaney, J. Educ.
Behav. Stat. 25(2), 2000). Two measures are tested: the lowest mean 3D CRLB a run found for
one HAPS count, and the run's elite under the lexicographic rule of paper eqs. (1)-(2), whose
order is a total order (meets ``tau`` first, then fewer HAPS, then lower ``f1``), so it can be
ranked like a number (:func:`elite_rank_keys`).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["PairwiseTest", "elite_rank_keys", "holm", "pairwise_tests", "vargha_delaney_a12"]


@dataclass(frozen=True)
class PairwiseTest:
    """One two-sided Mann-Whitney U test between two methods' runs.

    Attributes
    ----------
    measure : str
        What was compared (``"elite"`` or ``"count_<n>"``).
    method_a, method_b : str
    n_a, n_b : int
        Runs of each method.
    median_a, median_b : float
        Medians of the compared values (for ``"elite"``: of the runs' elite ``f1`` [m]).
    u : float
        Mann-Whitney ``U`` of ``method_a``'s sample.
    p_value : float
        Two-sided p-value (NaN when a sample has fewer than 2 runs or all values are equal).
    p_holm : float
        Holm-Bonferroni adjusted p-value over the family.
    a12 : float
        Probability that a run of ``method_a`` is better (lower) than one of ``method_b``.
    """

    measure: str
    method_a: str
    method_b: str
    n_a: int
    n_b: int
    median_a: float
    median_b: float
    u: float
    p_value: float
    p_holm: float
    a12: float

    @property
    def better(self) -> str | None:
        """The method with the better values, or None when ``A12 = 0.5``."""
        if self.a12 > 0.5:
            return self.method_a
        if self.a12 < 0.5:
            return self.method_b
        return None


def vargha_delaney_a12(a: Sequence[float], b: Sequence[float]) -> float:
    """``P(a < b) + P(a = b) / 2`` over all pairs (lower is better) [-]."""
    x = np.asarray(a, dtype=float)[:, None]
    y = np.asarray(b, dtype=float)[None, :]
    return float(np.mean((x < y) + 0.5 * (x == y)))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (NaN entries stay NaN and are not counted).

    Holm, Scand. J. Stat. 6(2), 1979: the ``k``-th smallest of ``m`` p-values is multiplied by
    ``m - k + 1``, made monotone and capped at 1.
    """
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, np.nan)
    valid = np.flatnonzero(np.isfinite(p))
    m = valid.size
    order = valid[np.argsort(p[valid], kind="stable")]
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        out[i] = running
    return out.tolist()


def elite_rank_keys(
    feasible: Sequence[bool], count: Sequence[int], f1_m: Sequence[float]
) -> list[float]:
    """Numbers whose order is the elite order of eqs. (1)-(2), for pooled ranking.

    The runs are sorted by (misses ``tau``, HAPS count, ``f1``) and each gets its position in
    that order (equal triples share the mean position), so lower is better.
    """
    keys = list(zip((not f for f in feasible), count, f1_m, strict=True))
    ordered = sorted(set(keys))
    position = {k: float(i) for i, k in enumerate(ordered)}
    return [position[k] for k in keys]


def pairwise_tests(
    values: Mapping[str, Sequence[float]],
    measure: str,
    *,
    medians: Mapping[str, float] | None = None,
) -> list[PairwiseTest]:
    """Every pair of methods (in the mapping's order) tested on one measure, Holm-corrected.

    Parameters
    ----------
    values : mapping of method -> sequence of float
        One value per run (lower is better); methods with no value are skipped.
    measure : str
        Name of the measure (kept in the results).
    medians : mapping, optional
        The medians to report instead of the values' (e.g. of ``f1`` when ``values`` are
        elite ranks).

    Returns
    -------
    list of PairwiseTest
    """
    from scipy.stats import mannwhitneyu

    methods = [m for m, v in values.items() if len(v) > 0]
    raw = []
    for a, b in itertools.combinations(methods, 2):
        x = np.asarray(values[a], dtype=float)
        y = np.asarray(values[b], dtype=float)
        if x.size < 2 or y.size < 2 or np.ptp(np.concatenate([x, y])) == 0.0:
            u, p = float("nan"), float("nan")
        else:
            res = mannwhitneyu(x, y, alternative="two-sided")
            u, p = float(res.statistic), float(res.pvalue)
        raw.append((a, b, x, y, u, p))
    adjusted = holm([r[5] for r in raw])
    out = []
    for (a, b, x, y, u, p), p_adj in zip(raw, adjusted, strict=True):
        med = medians or {}
        out.append(
            PairwiseTest(
                measure=measure,
                method_a=a,
                method_b=b,
                n_a=int(x.size),
                n_b=int(y.size),
                median_a=float(med.get(a, np.median(x))),
                median_b=float(med.get(b, np.median(y))),
                u=u,
                p_value=p,
                p_holm=float(p_adj),
                a12=vargha_delaney_a12(x, y),
            )
        )
    return out
