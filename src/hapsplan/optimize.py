"""Modified ASDNSGA-II for the joint optimisation of HAPS count and 3D placement.

Implements Algorithm 1 of the paper [HAPS]_ (Sec. III) as specified, with its ambiguities
resolved, in ``research/algorithm.md`` (cited below as "alg. Sec. x"):

* encoding (alg. Sec. 2.2): an individual is a count ``N`` and ``N`` ENU positions; a population
  is ``counts (P,)`` and ``positions (P, N_max, 3)`` with the first ``count`` slots used and the
  rest zero;
* variation (alg. Sec. 1.5, 2.3): bounded SBX, BLX-alpha and bounded polynomial mutation on the
  count (as a real on ``[N_min - 0.5, N_max + 0.5]``, rounded by ``floor(x + 0.5)``) and on the
  positions, after a Hungarian alignment of the two parents' HAPS; every position is projected
  onto the feasible set after crossover and after mutation (:meth:`HapsRegion.project`);
* fast non-dominated sorting on ``(f1, N)`` (alg. Sec. 1.2), decision-space crowding from the
  aggregated nearest-neighbour distance (ANND, alg. Sec. 2.4), Yue's objective-space crowding
  and the special crowding distance (SCD, alg. Sec. 1.3), all per front;
* improved binary tournament selection (IBTS, alg. Sec. 1.4), the heuristic crossover-type
  assignment (alg. Sec. 2.5), environmental selection (alg. Sec. 2.8) and the lexicographic
  elite selection of eqs. (1)-(2) (alg. Sec. 2.7).

The genetic operators act on the raw ENU genes with the operator box
(:attr:`HapsRegion.box_enu_m`) as variable bounds. SBX, BLX-alpha and polynomial mutation are
equivariant under per-axis affine maps, so this is the same as running them on genes normalised
to the box (alg. Sec. 3), but leaves unchanged genes bit-identical. Distances (Hungarian
alignment, ANND, duplicate tests) use box-normalised coordinates.

The objective is generic (:data:`Objective`) and always called once per generation on the whole
offspring batch; survivors keep their cached objective values (pitfall P11). The engine
:class:`ASDNSGA2` is step-wise and its whole state (:class:`OptimizerState`) is explicit and
JSON-serialisable, so a run can be checkpointed and resumed bit-identically.

References
----------
.. [HAPS] H. Zheng, M. Atia, H. Yanikomeroglu, "Optimized Deployment of HAPS Systems for GNSS
   Localization Enhancement in Urban Environments", arXiv 2602.07876v1, Sec. III, Alg. 1.
.. [YUE] C. Yue, B. Qu, J. Liang, "A multiobjective particle swarm optimizer using ring topology
   for solving multimodal multiobjective problems", IEEE TEVC 22(5), 2018 (SCD, eqs. 6-7).
.. [DEB] K. Deb, R. B. Agrawal, "Simulated binary crossover for continuous search space",
   Complex Systems 9, 1995; K. Deb et al., "A fast and elitist multiobjective genetic
   algorithm: NSGA-II", IEEE TEVC 6(2), 2002.
.. [BLX] L. J. Eshelman, J. D. Schaffer, "Real-coded genetic algorithms and interval-schemata",
   FOGA 2, 1993.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from hapsplan.region import HapsRegion

__all__ = [
    "Objective",
    "OptimizerSettings",
    "GenerationRecord",
    "OptimizerState",
    "OptimizationResult",
    "ASDNSGA2",
    "sbx_crossover",
    "blx_alpha_crossover",
    "polynomial_mutation",
    "round_count",
    "align_positions",
    "assemble_child",
    "crossover_pairs",
    "mutate_population",
    "fast_non_dominated_sort",
    "annd_matrix",
    "decision_crowding",
    "objective_crowding",
    "special_crowding_distance",
    "population_crowding",
    "ibts",
    "crossover_assignment",
    "environmental_selection",
    "duplicate_mask",
    "elite_index",
]

#: ``objective(haps_enu_m (C, N_max, 3), active (C, N_max) bool) -> (C,) f1 [m]`` (may be inf).
Objective = Callable[[NDArray[np.float64], NDArray[np.bool_]], NDArray[np.float64]]

_STATE_FORMAT = "hapsplan.optimizer_state/1"


# =====================================================================================
# Settings
# =====================================================================================
@dataclass(frozen=True)
class OptimizerSettings:
    """Parameters of the modified ASDNSGA-II (paper Table II) and switches for its ambiguities.

    The defaults are the paper-literal reading (``OptimizerSettings.preset("paper")``).

    Attributes
    ----------
    crossover_probability, mutation_probability : float
        ``p_c`` per parent pair and ``p_m`` (Table II: 0.9, 0.01). What ``p_m`` gates is set by
        ``mutation`` (pitfall P1).
    eta_crossover, eta_mutation : float
        Distribution indices ``eta_c``, ``eta_m`` of SBX and polynomial mutation (Table II: 20).
    population, generations : int
        ``N_pop`` and ``N_g`` (Table II: 50, 100).
    count_min, count_max : int
        Bounds ``N_min``, ``N_max`` of the HAPS count (Table II: 1, 8).
    threshold_m : float
        CRLB threshold ``tau`` [m] of eq. (1b), used only by elite selection (Table II: 20 m).
    d_dec_threshold, d_obj_threshold : float
        Thresholds of the heuristic crossover-type assignment (Table II: 0.5, 0.5; strict ``>``).
    blx_alpha : float
        BLX-alpha extension (not reported by the paper; alg. Sec. 1.5 recommends 0.5).
    sbx_prob_var, sbx_prob_swap : float
        SBX per-variable crossover and child-exchange probabilities (Deb/pymoo: 0.5, 0.5).
    sbx_bounded : bool
        Deb's bounded SBX (True) or the unbounded spread factor followed by clipping
        (PlatEMO's flavour).
    mutation : {"per_pair", "per_gene"}
        ``"per_pair"``: Alg. 1 literally, one Bernoulli(``p_m``) per pair mutates both
        children, each gene then with probability ``mutation_gene_prob`` (default
        ``1/(1 + 3 N)``, Deb's convention) and at least one gene (alg. Sec. 2.3 step 4).
        ``"per_gene"``: no pair gate; every gene of every child mutates independently with
        probability ``mutation_gene_prob`` (default ``p_m``: the "p_m is per variable"
        reading of pitfall P1).
    mutation_gene_prob : float or None
        Per-gene mutation probability; ``None`` selects the mode's default (above).
    count_step_prob : float
        Probability per child of an extra +-1 step of the count (uniform direction, inward at
        the bounds), added HAPS drawn uniformly in ``S``, removed HAPS chosen at random. A
        documented deviation against pitfall P3 (BLX-alpha and SBX cannot create counts
        outside their parents' range when the counts are equal or adjacent). 0 = off.
    alignment : {"hungarian", "index"}
        Pairing of the parents' HAPS before crossover (alg. Sec. 2.3 step 1): minimum-cost
        matching in box-normalised coordinates, or the literal index-wise pairing.
    crossover : {"heuristic", "sbx", "blx", "random"}
        Crossover-type assignment: the paper's heuristic (Sec. III-C) or ablations (always
        SBX, always BLX-alpha, fair coin per parent).
    pair_semantics : {"per_parent", "both", "either"}
        How the two parents' assignments combine (alg. Sec. 2.5): each child slot uses its own
        parent's operator; or SBX iff both / either parent qualifies.
    annd_aggregation : {"mean", "sum"}
        One-sided Chamfer aggregation in ANND (alg. Sec. 2.4; mean recommended, sum literal).
    d_dec_rule : {"two_nearest", "nearest"}
        Per-individual decision crowding from the ANND matrix of a front (alg. Sec. 2.4):
        ``(d_(1) + d_(2)) / D_max`` or ``d_(1) / D_max``.
    cd_aggregation : {"mean", "sum"}
        Aggregation over objectives of Yue's objective-space crowding (code: mean; paper
        figure: sum; pitfall P4).
    normalize_distances : bool
        Measure decision-space distances in box-normalised coordinates (alg. Sec. 3) or in
        metres.
    eliminate_duplicates : bool
        Replace offspring that duplicate a parent or an earlier offspring (same count, same
        position set within ``duplicate_tol`` in normalised coordinates) by new matings, up to
        ``duplicate_retries`` rounds (pitfall P6; pymoo does this by default).
    duplicate_tol : float
        Duplicate tolerance in box-normalised coordinates.
    duplicate_retries : int
        Maximum number of re-mating rounds for duplicates; remaining duplicates are kept.
    init_counts : {"stratified", "uniform"}
        Initial counts: ``~N_pop / (N_max - N_min + 1)`` per count, or i.i.d. uniform.
    keep_elite : bool
        If the elite of the merged pool would be truncated away (only possible when more than
        ``N_pop`` individuals, necessarily clones or ties, share front 1), it replaces the
        lowest-SCD survivor of that front. Makes the monotone elite claimed by the paper
        (Fig. 3) a guarantee; never triggers otherwise.
    """

    crossover_probability: float = 0.9
    mutation_probability: float = 0.01
    eta_crossover: float = 20.0
    eta_mutation: float = 20.0
    population: int = 50
    generations: int = 100
    count_min: int = 1
    count_max: int = 8
    threshold_m: float = 20.0
    d_dec_threshold: float = 0.5
    d_obj_threshold: float = 0.5
    blx_alpha: float = 0.5
    sbx_prob_var: float = 0.5
    sbx_prob_swap: float = 0.5
    sbx_bounded: bool = True
    mutation: Literal["per_pair", "per_gene"] = "per_pair"
    mutation_gene_prob: float | None = None
    count_step_prob: float = 0.0
    alignment: Literal["hungarian", "index"] = "hungarian"
    crossover: Literal["heuristic", "sbx", "blx", "random"] = "heuristic"
    pair_semantics: Literal["per_parent", "both", "either"] = "per_parent"
    annd_aggregation: Literal["mean", "sum"] = "mean"
    d_dec_rule: Literal["two_nearest", "nearest"] = "two_nearest"
    cd_aggregation: Literal["mean", "sum"] = "mean"
    normalize_distances: bool = True
    eliminate_duplicates: bool = False
    duplicate_tol: float = 1e-9
    duplicate_retries: int = 10
    init_counts: Literal["stratified", "uniform"] = "stratified"
    keep_elite: bool = True

    _CHOICES = {
        "mutation": ("per_pair", "per_gene"),
        "alignment": ("hungarian", "index"),
        "crossover": ("heuristic", "sbx", "blx", "random"),
        "pair_semantics": ("per_parent", "both", "either"),
        "annd_aggregation": ("mean", "sum"),
        "d_dec_rule": ("two_nearest", "nearest"),
        "cd_aggregation": ("mean", "sum"),
        "init_counts": ("stratified", "uniform"),
    }

    def __post_init__(self) -> None:
        for name, options in self._CHOICES.items():
            if getattr(self, name) not in options:
                raise ValueError(f"{name} must be one of {options}, got {getattr(self, name)!r}")
        for name in (
            "crossover_probability",
            "mutation_probability",
            "sbx_prob_var",
            "sbx_prob_swap",
            "count_step_prob",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1]")
        if self.mutation_gene_prob is not None and not 0.0 <= self.mutation_gene_prob <= 1.0:
            raise ValueError("mutation_gene_prob must lie in [0, 1] or be None")
        if not 1 <= self.count_min <= self.count_max:
            raise ValueError("need 1 <= count_min <= count_max")
        if self.population < 2:
            raise ValueError("population must be at least 2")
        if self.generations < 0 or self.duplicate_retries < 0:
            raise ValueError("generations and duplicate_retries must be non-negative")
        if self.eta_crossover < 0 or self.eta_mutation < 0 or self.blx_alpha < 0:
            raise ValueError("eta_crossover, eta_mutation and blx_alpha must be non-negative")

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> OptimizerSettings:
        """Named settings, optionally with field overrides.

        Parameters
        ----------
        name : {"paper", "robust"}
            ``"paper"``: Algorithm 1 and Table II literally (per-pair mutation gate, no
            duplicate elimination, no count step). ``"robust"``: the paper plus three named
            fixes: ``mutation="per_gene"`` with ``mutation_gene_prob=None`` (every gene of
            every child with probability ``p_m``; pitfall P1), ``eliminate_duplicates=True``
            (pitfall P6) and ``count_step_prob=0.05`` (pitfall P3).
        **overrides
            Field values replacing the preset's.
        """
        if name == "paper":
            base = cls()
        elif name == "robust":
            base = cls(mutation="per_gene", eliminate_duplicates=True, count_step_prob=0.05)
        else:
            raise ValueError(f"unknown preset {name!r} (use 'paper' or 'robust')")
        return dataclasses.replace(base, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """Field values as a JSON-friendly dict (all are scalars, so a shallow copy)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OptimizerSettings:
        """Inverse of :meth:`to_dict`."""
        return cls(**data)

    @property
    def count_bounds(self) -> tuple[float, float]:
        """Real-valued operator bounds of the count gene, ``[N_min - 0.5, N_max + 0.5]``."""
        return self.count_min - 0.5, self.count_max + 0.5


# =====================================================================================
# Variation operators (pure functions)
# =====================================================================================
def _broadcast_genes(
    y1: ArrayLike, y2: ArrayLike, lower: ArrayLike, upper: ArrayLike
) -> tuple[NDArray[np.float64], ...]:
    a, b, lo, hi = np.broadcast_arrays(
        np.asarray(y1, dtype=float),
        np.asarray(y2, dtype=float),
        np.asarray(lower, dtype=float),
        np.asarray(upper, dtype=float),
    )
    return a, b, lo, hi


def sbx_crossover(
    y1: ArrayLike,
    y2: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    eta: float,
    rng: np.random.Generator,
    prob_var: float = 0.5,
    prob_swap: float = 0.5,
    bounded: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Simulated binary crossover of parent gene arrays (alg. Sec. 1.5; Deb & Agrawal).

    Each variable is crossed with probability ``prob_var`` (skipped when the parents are equal
    to within ``1e-14`` of the variable range, or the range is empty). With ``y_lo < y_hi`` and
    one ``u ~ U(0, 1)`` per variable the children are
    ``c_lo = (y_lo + y_hi - beta_q(beta_L) (y_hi - y_lo)) / 2`` and
    ``c_hi = (y_lo + y_hi + beta_q(beta_U) (y_hi - y_lo)) / 2``, where
    ``beta_L = 1 + 2 (y_lo - lower) / (y_hi - y_lo)``, ``beta_U = 1 + 2 (upper - y_hi) /
    (y_hi - y_lo)``, ``alpha = 2 - beta^-(eta + 1)`` and ``beta_q = (u alpha)^(1/(eta+1))`` if
    ``u <= 1/alpha`` else ``(1 / (2 - u alpha))^(1/(eta+1))``. Children are returned in the
    parents' order, exchanged with probability ``prob_swap``, and clipped to the bounds.

    With ``bounded=False`` (or infinite bounds) both children share ``beta_q``, so
    ``c1 + c2 = y1 + y2`` exactly before clipping; the bounded form shrinks the spread towards
    a nearby bound and preserves the sum only when the parents are far from the bounds.

    Parameters
    ----------
    y1, y2 : (..., n) float
        Parent genes.
    lower, upper : array_like
        Variable bounds, broadcast against the genes.
    eta : float
        Distribution index ``eta_c``.
    rng : numpy.random.Generator
        Randomness (three uniform draws per variable).
    prob_var, prob_swap : float
        Per-variable crossover and child-exchange probabilities.
    bounded : bool
        Deb's bounded spread factors (True) or the unbounded ones.

    Returns
    -------
    c1, c2 : (..., n) float
        Children.
    """
    a, b, lo, hi = _broadcast_genes(y1, y2, lower, upper)
    shape = a.shape
    cross = rng.random(shape) < prob_var
    u = rng.random(shape)
    swap = rng.random(shape) < prob_swap
    width = hi - lo
    y_lo = np.minimum(a, b)
    y_hi = np.maximum(a, b)
    gap = y_hi - y_lo
    with np.errstate(invalid="ignore"):
        tol = 1e-14 * np.where(np.isfinite(width), width, 1.0)
    cross &= (gap > tol) & (width > 0.0)
    safe_gap = np.where(cross, gap, 1.0)
    expo = 1.0 / (eta + 1.0)

    def beta_q(beta: NDArray[np.float64]) -> NDArray[np.float64]:
        alpha = 2.0 - beta ** (-(eta + 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            left = (u * alpha) ** expo
            right = (1.0 / (2.0 - u * alpha)) ** expo
        return np.where(u <= 1.0 / alpha, left, right)

    if bounded:
        with np.errstate(invalid="ignore"):
            beta_l = 1.0 + 2.0 * (y_lo - lo) / safe_gap
            beta_u = 1.0 + 2.0 * (hi - y_hi) / safe_gap
        bq_l = beta_q(np.where(cross, beta_l, np.inf))
        bq_u = beta_q(np.where(cross, beta_u, np.inf))
    else:
        bq_l = bq_u = beta_q(np.full(shape, np.inf))
    mid = y_lo + y_hi
    c_lo = 0.5 * (mid - bq_l * safe_gap)
    c_hi = 0.5 * (mid + bq_u * safe_gap)
    first_low = a <= b
    c1 = np.where(first_low, c_lo, c_hi)
    c2 = np.where(first_low, c_hi, c_lo)
    c1, c2 = np.where(swap, c2, c1), np.where(swap, c1, c2)
    c1 = np.clip(np.where(cross, c1, a), lo, hi)
    c2 = np.clip(np.where(cross, c2, b), lo, hi)
    return c1, c2


def blx_alpha_crossover(
    y1: ArrayLike,
    y2: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    alpha: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Blend crossover BLX-alpha (alg. Sec. 1.5; Eshelman & Schaffer, jMetal convention).

    Every variable of each child is drawn independently and uniformly from
    ``[min(y1, y2) - alpha d, max(y1, y2) + alpha d]`` with ``d = |y1 - y2|``, then clipped to
    the bounds. The children's expected value is the parents' mean (before clipping).

    Parameters
    ----------
    y1, y2 : (..., n) float
        Parent genes.
    lower, upper : array_like
        Variable bounds, broadcast against the genes.
    alpha : float
        Interval extension (0.5 recommended).
    rng : numpy.random.Generator
        Randomness (two uniform draws per variable).

    Returns
    -------
    c1, c2 : (..., n) float
        Children.
    """
    a, b, lo, hi = _broadcast_genes(y1, y2, lower, upper)
    y_lo = np.minimum(a, b)
    d = np.maximum(a, b) - y_lo
    start = y_lo - alpha * d
    span = (1.0 + 2.0 * alpha) * d
    c1 = start + rng.random(a.shape) * span
    c2 = start + rng.random(a.shape) * span
    return np.clip(c1, lo, hi), np.clip(c2, lo, hi)


def polynomial_mutation(
    y: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    eta: float,
    rng: np.random.Generator,
    mask: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Bounded polynomial mutation (alg. Sec. 1.5; Deb).

    With ``delta_1 = (y - lower) / (upper - lower)``, ``delta_2 = (upper - y) / (upper -
    lower)``, ``u ~ U(0, 1)`` and ``mu = 1 / (eta + 1)``:
    ``delta_q = [2u + (1 - 2u)(1 - delta_1)^(eta+1)]^mu - 1`` for ``u <= 0.5`` and
    ``delta_q = 1 - [2(1 - u) + 2(u - 0.5)(1 - delta_2)^(eta+1)]^mu`` otherwise;
    ``y' = clip(y + delta_q (upper - lower))``.

    Parameters
    ----------
    y : (..., n) float
        Genes.
    lower, upper : array_like
        Bounds, broadcast against ``y``.
    eta : float
        Distribution index ``eta_m``.
    rng : numpy.random.Generator
        Randomness (one uniform draw per gene, drawn for every gene).
    mask : (..., n) bool, optional
        Genes to mutate (default: all); the others are returned unchanged.

    Returns
    -------
    (..., n) float
        Mutated genes.
    """
    yy, lo, hi = np.broadcast_arrays(
        np.asarray(y, dtype=float), np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    )
    u = rng.random(yy.shape)
    width = hi - lo
    ok = width > 0.0
    safe_w = np.where(ok, width, 1.0)
    d1 = np.clip((yy - lo) / safe_w, 0.0, 1.0)
    d2 = np.clip((hi - yy) / safe_w, 0.0, 1.0)
    mu = 1.0 / (eta + 1.0)
    low = u <= 0.5
    val_low = 2.0 * u + (1.0 - 2.0 * u) * (1.0 - d1) ** (eta + 1.0)
    val_high = 2.0 * (1.0 - u) + 2.0 * (u - 0.5) * (1.0 - d2) ** (eta + 1.0)
    dq = np.where(low, val_low**mu - 1.0, 1.0 - val_high**mu)
    out = np.clip(yy + dq * width, lo, hi)
    sel = ok if mask is None else ok & np.broadcast_to(np.asarray(mask, dtype=bool), yy.shape)
    return np.where(sel, out, yy)


def round_count(x: ArrayLike, n_min: int, n_max: int) -> NDArray[np.int64]:
    """Round real count genes with ``floor(x + 0.5)`` and clip to ``[n_min, n_max]``.

    Half-up rounding (not numpy's half-to-even) gives every count, including the two bounds, an
    interval of width 1 in ``[n_min - 0.5, n_max + 0.5]`` (alg. Sec. 3).
    """
    return np.clip(np.floor(np.asarray(x, dtype=float) + 0.5), n_min, n_max).astype(np.int64)


def align_positions(
    a_norm: ArrayLike,
    b_norm: ArrayLike,
    method: str = "hungarian",
    rng: np.random.Generator | None = None,
) -> NDArray[np.int64]:
    """Order of ``b``'s HAPS that pairs them with ``a``'s (alg. Sec. 2.3 step 1, pitfall P14).

    Parameters
    ----------
    a_norm : (n_a, 3) float
        Positions of the parent with fewer (or equally many) HAPS, box-normalised.
    b_norm : (n_b, 3) float
        Positions of the other parent, ``n_b >= n_a``.
    method : {"hungarian", "index"}
        Minimum total Euclidean distance one-to-one matching
        (:func:`scipy.optimize.linear_sum_assignment`), or index-wise pairing.
    rng : numpy.random.Generator, optional
        Shuffles ``b``'s unmatched HAPS (Hungarian only); required when ``n_b > n_a``.

    Returns
    -------
    (n_b,) int
        Permutation of ``b``'s indices: entry ``k < n_a`` is ``a[k]``'s partner, then ``b``'s
        unmatched HAPS (random order for Hungarian, index order for "index").
    """
    a = np.asarray(a_norm, dtype=float).reshape(-1, 3)
    b = np.asarray(b_norm, dtype=float).reshape(-1, 3)
    n_a, n_b = len(a), len(b)
    if n_a > n_b:
        raise ValueError("a must not have more HAPS than b")
    if method == "index" or n_a == 0:
        order = np.arange(n_b)
        if method != "index" and n_b > 0 and rng is not None:
            order = rng.permutation(n_b)
        return order.astype(np.int64)
    if method != "hungarian":
        raise ValueError(f"unknown alignment {method!r}")
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    matched = cols[np.argsort(rows)]
    unmatched = np.ones(n_b, dtype=bool)
    unmatched[matched] = False
    rest = np.flatnonzero(unmatched)
    if rest.size > 1:
        if rng is None:
            raise ValueError("rng is required to shuffle the unmatched HAPS")
        rest = rng.permutation(rest)
    return np.concatenate([matched, rest]).astype(np.int64)


def assemble_child(
    crossed: ArrayLike,
    unmatched: ArrayLike,
    n_child: int,
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Positions of a child whose count differs from its parents' (alg. Sec. 2.3 step 3).

    The child's pool is its ``n_A`` crossed positions followed by the larger parent's unmatched
    HAPS (``n_B - n_A`` of them):

    * ``n_child < n_A``: a uniformly random subset of its crossed positions;
    * ``n_A <= n_child <= n_B``: all crossed positions and the first ``n_child - n_A``
      unmatched ones;
    * ``n_child > n_B``: the whole pool and ``n_child - n_B`` fresh positions.

    Parameters
    ----------
    crossed : (n_A, 3) float
        The child's crossed positions.
    unmatched : (n_B - n_A, 3) float
        The larger parent's unmatched positions (already in random order).
    n_child : int
        The child's (rounded) count.
    rng : numpy.random.Generator
        Randomness for the subset.
    fresh : callable
        ``fresh(k) -> (k, 3)`` positions drawn uniformly in the feasible set.

    Returns
    -------
    (n_child, 3) float
    """
    crossed = np.asarray(crossed, dtype=float).reshape(-1, 3)
    unmatched = np.asarray(unmatched, dtype=float).reshape(-1, 3)
    n_a = len(crossed)
    n_b = n_a + len(unmatched)
    if n_child < n_a:
        keep = np.sort(rng.permutation(n_a)[:n_child])
        return crossed[keep]
    if n_child <= n_b:
        return np.concatenate([crossed, unmatched[: n_child - n_a]], axis=0)
    return np.concatenate([crossed, unmatched, fresh(n_child - n_b)], axis=0)


def _normalise(x: NDArray[np.float64], box: NDArray[np.float64]) -> NDArray[np.float64]:
    return (x - box[0]) / (box[1] - box[0])


def _gene_bounds(
    settings: OptimizerSettings, box: NDArray[np.float64], n_max: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    c_lo, c_hi = settings.count_bounds
    lower = np.concatenate([[c_lo], np.tile(box[0], n_max)])
    upper = np.concatenate([[c_hi], np.tile(box[1], n_max)])
    return lower, upper


def crossover_pairs(
    counts_a: ArrayLike,
    pos_a: ArrayLike,
    counts_b: ArrayLike,
    pos_b: ArrayLike,
    sbx_a: ArrayLike,
    sbx_b: ArrayLike,
    settings: OptimizerSettings,
    box: ArrayLike,
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Cross ``K`` parent pairs with aligned HAPS and count genes (alg. Sec. 2.3, 2.5).

    For each pair the parent with fewer HAPS (``A``) is matched to the other (``B``, see
    :func:`align_positions`); the gene vectors ``(N, p_1, ..., p_Nmax)`` are crossed with SBX
    and/or BLX-alpha (the count on ``[N_min - 0.5, N_max + 0.5]``, positions within the
    operator box); the child in each parent's slot is taken from the output of that slot's
    operator (``sbx_a``/``sbx_b``; "per-parent child slots", alg. Sec. 2.5); its count is rounded
    (:func:`round_count`) and its positions assembled by :func:`assemble_child`. Positions are
    *not* projected here.

    Parameters
    ----------
    counts_a, counts_b : (K,) int
        Parent counts.
    pos_a, pos_b : (K, N_max, 3) float
        Parent ENU positions [m] (first ``count`` slots used).
    sbx_a, sbx_b : (K,) bool
        Operator of each child slot: SBX (True) or BLX-alpha (False).
    settings : OptimizerSettings
        Operator parameters (``eta_crossover``, ``blx_alpha``, ``sbx_*``, ``alignment``, bounds).
    box : (2, 3) float
        Operator box [m] (lower and upper corner).
    rng : numpy.random.Generator
        Randomness.
    fresh : callable
        ``fresh(k) -> (k, 3)`` feasible ENU positions drawn uniformly.

    Returns
    -------
    counts_1, pos_1, counts_2, pos_2
        Children in slot ``a`` and slot ``b`` (positions zero beyond the count).
    """
    box = np.asarray(box, dtype=float)
    ca = np.asarray(counts_a, dtype=np.int64)
    cb = np.asarray(counts_b, dtype=np.int64)
    xa = np.asarray(pos_a, dtype=float)
    xb = np.asarray(pos_b, dtype=float)
    k_pairs, n_max = xa.shape[0], xa.shape[1]
    swap = ca > cb
    c_s, c_l = np.where(swap, cb, ca), np.where(swap, ca, cb)
    x_s = np.where(swap[:, None, None], xb, xa)
    x_l = np.where(swap[:, None, None], xa, xb)
    sa, sb = np.asarray(sbx_a, dtype=bool), np.asarray(sbx_b, dtype=bool)
    op_s, op_l = np.where(swap, sb, sa), np.where(swap, sa, sb)

    x_l_al = np.zeros_like(x_l)
    # Distance coordinates of all pairs at once (elementwise, so the same values per pair).
    z_s, z_l = x_s, x_l
    if settings.normalize_distances:
        z_s, z_l = _normalise(x_s, box), _normalise(x_l, box)
    for k in range(k_pairs):
        order = align_positions(z_s[k, : c_s[k]], z_l[k, : c_l[k]], settings.alignment, rng)
        x_l_al[k, : c_l[k]] = x_l[k, order]

    # Unused slots are crossed too (fixed-shape arrays, their children are discarded); give
    # them the box centre so that every gene lies within its bounds.
    centre = 0.5 * (box[0] + box[1])
    slots = np.arange(n_max)[None, :]
    x_s = np.where((slots < c_s[:, None])[..., None], x_s, centre)
    x_l_al = np.where((slots < c_l[:, None])[..., None], x_l_al, centre)
    g_s = np.concatenate([c_s[:, None].astype(float), x_s.reshape(k_pairs, -1)], axis=1)
    g_l = np.concatenate([c_l[:, None].astype(float), x_l_al.reshape(k_pairs, -1)], axis=1)
    lower, upper = _gene_bounds(settings, box, n_max)
    child_s = np.empty_like(g_s)
    child_l = np.empty_like(g_l)
    use_sbx = op_s | op_l
    if np.any(use_sbx):
        s1, s2 = sbx_crossover(
            g_s[use_sbx],
            g_l[use_sbx],
            lower,
            upper,
            settings.eta_crossover,
            rng,
            settings.sbx_prob_var,
            settings.sbx_prob_swap,
            settings.sbx_bounded,
        )
        sbx_s, sbx_l = np.zeros_like(g_s), np.zeros_like(g_l)
        sbx_s[use_sbx], sbx_l[use_sbx] = s1, s2
        child_s[op_s] = sbx_s[op_s]
        child_l[op_l] = sbx_l[op_l]
    use_blx = ~op_s | ~op_l
    if np.any(use_blx):
        b1, b2 = blx_alpha_crossover(
            g_s[use_blx], g_l[use_blx], lower, upper, settings.blx_alpha, rng
        )
        blx_s, blx_l = np.zeros_like(g_s), np.zeros_like(g_l)
        blx_s[use_blx], blx_l[use_blx] = b1, b2
        child_s[~op_s] = blx_s[~op_s]
        child_l[~op_l] = blx_l[~op_l]

    n_s = round_count(child_s[:, 0], settings.count_min, settings.count_max)
    n_l = round_count(child_l[:, 0], settings.count_min, settings.count_max)
    p_s = child_s[:, 1:].reshape(k_pairs, n_max, 3)
    p_l = child_l[:, 1:].reshape(k_pairs, n_max, 3)
    out_s = np.zeros_like(xa)
    out_l = np.zeros_like(xa)
    for k in range(k_pairs):
        unmatched = x_l_al[k, c_s[k] : c_l[k]]
        out_s[k, : n_s[k]] = assemble_child(p_s[k, : c_s[k]], unmatched, n_s[k], rng, fresh)
        out_l[k, : n_l[k]] = assemble_child(p_l[k, : c_s[k]], unmatched, n_l[k], rng, fresh)
    counts_1 = np.where(swap, n_l, n_s)
    counts_2 = np.where(swap, n_s, n_l)
    pos_1 = np.where(swap[:, None, None], out_l, out_s)
    pos_2 = np.where(swap[:, None, None], out_s, out_l)
    return counts_1, pos_1, counts_2, pos_2


def _resize(
    counts_old: NDArray[np.int64],
    counts_new: NDArray[np.int64],
    pos: NDArray[np.float64],
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Apply count changes: delete random HAPS or append fresh ones (alg. Sec. 2.3 step 4)."""
    out = pos.copy()
    for i in np.flatnonzero(counts_new != counts_old):
        old, new = int(counts_old[i]), int(counts_new[i])
        if new < old:
            keep = np.sort(rng.permutation(old)[:new])
            kept = pos[i, keep]
            out[i] = 0.0
            out[i, :new] = kept
        else:
            out[i, old:new] = fresh(new - old)
    return out


def mutate_population(
    counts: ArrayLike,
    pos: ArrayLike,
    eligible: ArrayLike,
    settings: OptimizerSettings,
    box: ArrayLike,
    rng: np.random.Generator,
    fresh: Callable[[int], NDArray[np.float64]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Polynomial mutation of count and position genes (alg. Sec. 2.3 step 4, pitfalls P1, P3).

    Genes of eligible children are selected with the per-gene probability of
    ``settings.mutation`` / ``settings.mutation_gene_prob`` (in ``"per_pair"`` mode at least one
    gene per eligible child). The count gene mutates as a real on ``[N_min - 0.5, N_max + 0.5]``
    and is rounded; an increase appends fresh uniform HAPS, a decrease deletes random HAPS.
    Then, independently, each child takes a +-1 count step with ``settings.count_step_prob``.
    Positions are *not* projected here.

    Parameters
    ----------
    counts : (C,) int
        Children's counts.
    pos : (C, N_max, 3) float
        Children's ENU positions [m].
    eligible : (C,) bool
        Children that may mutate (the pair gate in "per_pair" mode; all in "per_gene").
    settings, box, rng, fresh
        As in :func:`crossover_pairs`.

    Returns
    -------
    counts, pos, mutated
        Mutated population and which children changed genes or count.
    """
    box = np.asarray(box, dtype=float)
    counts = np.asarray(counts, dtype=np.int64)
    pos = np.asarray(pos, dtype=float)
    eligible = np.asarray(eligible, dtype=bool)
    n_children, n_max = pos.shape[0], pos.shape[1]
    n_genes = 1 + 3 * counts
    if settings.mutation_gene_prob is not None:
        prob = np.full(n_children, settings.mutation_gene_prob)
    elif settings.mutation == "per_pair":
        prob = 1.0 / n_genes
    else:
        prob = np.full(n_children, settings.mutation_probability)
    gene_index = np.arange(1 + 3 * n_max)
    active = gene_index[None, :] < n_genes[:, None]
    sel = (rng.random((n_children, 1 + 3 * n_max)) < prob[:, None]) & active & eligible[:, None]
    if settings.mutation == "per_pair":
        forced = rng.integers(0, n_genes)
        none = eligible & ~sel.any(axis=1)
        sel[none, forced[none]] = True
    lower, upper = _gene_bounds(settings, box, n_max)
    genes = np.concatenate([counts[:, None].astype(float), pos.reshape(n_children, -1)], axis=1)
    mutated_genes = polynomial_mutation(genes, lower, upper, settings.eta_mutation, rng, mask=sel)
    new_counts = np.where(
        sel[:, 0], round_count(mutated_genes[:, 0], settings.count_min, settings.count_max), counts
    )
    new_pos = mutated_genes[:, 1:].reshape(pos.shape)
    stepped = np.zeros(n_children, dtype=bool)
    if settings.count_step_prob > 0.0:
        stepped = rng.random(n_children) < settings.count_step_prob
        direction = np.where(rng.random(n_children) < 0.5, -1, 1)
        direction = np.where(new_counts <= settings.count_min, 1, direction)
        direction = np.where(new_counts >= settings.count_max, -1, direction)
        stepped &= settings.count_max > settings.count_min
        new_counts = np.where(stepped, new_counts + direction, new_counts)
    new_pos = _resize(counts, new_counts, new_pos, rng, fresh)
    mutated = sel.any(axis=1) | stepped
    return new_counts.astype(np.int64), new_pos, mutated


# =====================================================================================
# Sorting, crowding and selection (pure functions)
# =====================================================================================
def _sanitize(f: ArrayLike) -> NDArray[np.float64]:
    arr = np.array(f, dtype=float)
    arr[np.isnan(arr)] = np.inf
    return arr


def fast_non_dominated_sort(objectives: ArrayLike) -> NDArray[np.int64]:
    """Pareto ranks of a population under minimisation (alg. Sec. 1.2; Deb et al. 2002).

    ``a`` dominates ``b`` iff ``a <= b`` in every objective and ``a < b`` in at least one;
    equal vectors are mutually non-dominated. NaN is treated as ``+inf``.

    Parameters
    ----------
    objectives : (P, M) float
        Objective vectors, here ``(f1, N)``.

    Returns
    -------
    (P,) int
        1-based front index (1 = non-dominated), as used by the paper's "SBX only when r = 1".
    """
    f = _sanitize(objectives)
    if f.ndim != 2:
        raise ValueError("objectives must be (P, M)")
    n = f.shape[0]
    # One (P, P) comparison per objective (the same booleans as np.all / np.any over a
    # length-M axis, without numpy's slow short reductions).
    le = np.ones((n, n), dtype=bool)
    lt = np.zeros((n, n), dtype=bool)
    for k in range(f.shape[1]):
        col = f[:, k]
        le &= col[:, None] <= col[None, :]
        lt |= col[:, None] < col[None, :]
    dominates = le & lt
    n_dominators = dominates.sum(axis=0)
    ranks = np.zeros(n, dtype=np.int64)
    current = np.flatnonzero(n_dominators == 0)
    rank = 1
    while current.size:
        ranks[current] = rank
        n_dominators = n_dominators - dominates[current].sum(axis=0)
        n_dominators[ranks > 0] = -1
        current = np.flatnonzero(n_dominators == 0)
        rank += 1
    return ranks


#: Fronts with more active HAPS than this have their repeated points collapsed before the
#: pairwise distances of :func:`annd_matrix` (bounds its memory; below, sorting costs more).
_ANND_UNIQUE_MIN = 512


def annd_matrix(
    positions_norm: ArrayLike, counts: ArrayLike, aggregation: str = "mean"
) -> NDArray[np.float64]:
    """Pairwise ANND distances between individuals (alg. Sec. 2.4, paper Sec. III-B).

    ``ANND(A -> B)`` aggregates, over the HAPS of ``A``, the distance to the nearest HAPS of
    ``B`` (one-sided Chamfer distance): mean (recommended) or sum. The distance of a pair is
    ``ANND(smaller -> larger)`` when the counts differ and the average of both directions when
    they are equal.

    Parameters
    ----------
    positions_norm : (m, N_max, 3) float
        Positions (box-normalised for the recommended setting).
    counts : (m,) int
        Counts (the first ``count`` slots are used).
    aggregation : {"mean", "sum"}

    Returns
    -------
    (m, m) float
        Symmetric distance matrix with zero diagonal.
    """
    z = np.asarray(positions_norm, dtype=float)
    c = np.asarray(counts, dtype=np.int64)
    m, n_max = z.shape[0], z.shape[1]
    active = np.arange(n_max)[None, :] < c[:, None]
    # Distances between the active HAPS only (distinct ones when a front is full of clones),
    # then gathered per individual: the same subtractions and norms as over all (m, m, N, N)
    # slot pairs, so the result is bit-identical, at a fraction of the work and memory.
    points = z[active].reshape(-1, 3)
    if len(points) > _ANND_UNIQUE_MIN:  # many clones: collapse repeated points first
        points, slot = np.unique(points, axis=0, return_inverse=True)
    else:
        slot = np.arange(len(points))
    n_pts = len(points)
    dist = np.full((n_pts + 1, n_pts + 1), np.inf)  # row/column n_pts: an unused slot
    diff = points[:, None, :] - points[None, :, :]
    dx, dy, dz = diff[..., 0], diff[..., 1], diff[..., 2]
    dist[:n_pts, :n_pts] = np.sqrt((dx * dx + dy * dy) + dz * dz)  # == np.linalg.norm(diff)
    slots = np.full((m, n_max), n_pts)
    slots[active] = slot.reshape(-1)
    to_nearest = dist[:, slots].min(axis=2)  # [point, j]: point to the nearest HAPS of j
    nearest = np.ascontiguousarray(to_nearest[slots].transpose(0, 2, 1))  # [i, j, k]
    nearest = np.where(active[:, None, :], nearest, 0.0)
    total = nearest.sum(axis=2)
    if aggregation not in ("mean", "sum"):
        raise ValueError(f"unknown aggregation {aggregation!r}")
    directed = total / c[:, None] if aggregation == "mean" else total
    ci, cj = c[:, None], c[None, :]
    d = np.where(ci < cj, directed, np.where(ci > cj, directed.T, 0.5 * (directed + directed.T)))
    np.fill_diagonal(d, 0.0)
    return d


def decision_crowding(distances: ArrayLike, rule: str = "two_nearest") -> NDArray[np.float64]:
    """Decision-space crowding of the members of one front from their ANND matrix.

    alg. Sec. 2.4 [R]: with ``d_(1) <= d_(2)`` the distances to the nearest and second-nearest
    other members and ``D_max`` the largest pairwise distance of the front:
    one member -> 1; ``D_max = 0`` -> 0 for all; two members -> ``2 d_(1) / D_max`` (Yue's
    boundary rule); otherwise ``(d_(1) + d_(2)) / D_max``. With ``rule="nearest"``:
    ``d_(1) / D_max`` (one member -> 1).

    Parameters
    ----------
    distances : (m, m) float
        Symmetric pairwise distances (:func:`annd_matrix`).
    rule : {"two_nearest", "nearest"}

    Returns
    -------
    (m,) float
    """
    d = np.asarray(distances, dtype=float)
    m = d.shape[0]
    if m == 1:
        return np.ones(1)
    off = d[~np.eye(m, dtype=bool)].reshape(m, m - 1)
    d_max = off.max()
    if d_max <= 0.0:
        return np.zeros(m)
    nearest = np.sort(off, axis=1)
    if rule == "nearest":
        return nearest[:, 0] / d_max
    if rule != "two_nearest":
        raise ValueError(f"unknown rule {rule!r}")
    if m == 2:
        return 2.0 * nearest[:, 0] / d_max
    return (nearest[:, 0] + nearest[:, 1]) / d_max


def objective_crowding(
    objectives: ArrayLike,
    rng: np.random.Generator | None = None,
    aggregation: str = "mean",
) -> NDArray[np.float64]:
    """Yue's objective-space crowding of the members of one front (alg. Sec. 1.3).

    Per objective, sorted ascending: interior members get ``(f_next - f_prev) / range``, the
    minimum gets 1 and the maximum 0 (minimisation; Yue's replacement for Omni-optimizer's
    infinity); a single member gets 1 and a zero-range objective gives 1 to every member
    (Xavier Ma's guard, pitfall P7). Contributions are averaged (Yue's code) or summed (paper
    figure). Ties are ordered at random (``rng``; stable sort after a shuffle, pitfall P6).
    ``+inf`` values are replaced by ``max_finite + max(range_finite, 1)`` so that they rank
    last without producing NaN.

    Parameters
    ----------
    objectives : (m, M) float
        Objective vectors of the front.
    rng : numpy.random.Generator, optional
        Tie shuffling; None keeps the input order for ties.
    aggregation : {"mean", "sum"}

    Returns
    -------
    (m,) float
    """
    f = _sanitize(objectives)
    m, n_obj = f.shape
    if aggregation not in ("mean", "sum"):
        raise ValueError(f"unknown aggregation {aggregation!r}")
    total = np.zeros(m)
    perm = rng.permutation(m) if rng is not None else np.arange(m)
    for k in range(n_obj):
        v = f[:, k].copy()
        finite = np.isfinite(v)
        if not finite.all():
            if finite.any():
                lo, hi = v[finite].min(), v[finite].max()
                v[~finite] = hi + max(hi - lo, 1.0)
            else:
                v[:] = 0.0
        contrib = np.ones(m)
        if m > 1:
            order = perm[np.argsort(v[perm], kind="stable")]
            span = v[order[-1]] - v[order[0]]
            if span > 0.0:
                contrib = np.empty(m)
                contrib[order[1:-1]] = (v[order[2:]] - v[order[:-2]]) / span
                contrib[order[0]] = 1.0
                contrib[order[-1]] = 0.0
        total += contrib
    return total / n_obj if aggregation == "mean" else total


def special_crowding_distance(d_dec: ArrayLike, d_obj: ArrayLike) -> NDArray[np.float64]:
    """Special crowding distance of one front (Yue et al. eqs. 6-7; alg. Sec. 1.3).

    ``SCD_i = max(d_dec_i, d_obj_i)`` if ``d_dec_i > mean(d_dec)`` or ``d_obj_i > mean(d_obj)``
    (strict), else ``min(d_dec_i, d_obj_i)``; the means are over the front.
    """
    dx = np.asarray(d_dec, dtype=float)
    df = np.asarray(d_obj, dtype=float)
    above = (dx > dx.mean()) | (df > df.mean())
    return np.where(above, np.maximum(dx, df), np.minimum(dx, df))


def _front_crowding(
    positions_dist: NDArray[np.float64],
    counts: NDArray[np.int64],
    f1: NDArray[np.float64],
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    d_mat = annd_matrix(positions_dist, counts, settings.annd_aggregation)
    d_dec = decision_crowding(d_mat, settings.d_dec_rule)
    f = np.column_stack([f1, counts.astype(float)])
    d_obj = objective_crowding(f, rng, settings.cd_aggregation)
    return d_dec, d_obj, special_crowding_distance(d_dec, d_obj)


def population_crowding(
    ranks: ArrayLike,
    positions_dist: ArrayLike,
    counts: ArrayLike,
    f1: ArrayLike,
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``d_dec``, ``d_obj`` and SCD of every individual, computed front by front (Alg. 1).

    Parameters
    ----------
    ranks : (P,) int
        Front indices (:func:`fast_non_dominated_sort`).
    positions_dist : (P, N_max, 3) float
        Positions in the coordinates used for distances (box-normalised by default).
    counts : (P,) int
    f1 : (P,) float
    settings : OptimizerSettings
        ``annd_aggregation``, ``d_dec_rule``, ``cd_aggregation``.
    rng : numpy.random.Generator
        Tie shuffling in the objective-space sorts.

    Returns
    -------
    d_dec, d_obj, scd : (P,) float
    """
    r = np.asarray(ranks, dtype=np.int64)
    z = np.asarray(positions_dist, dtype=float)
    c = np.asarray(counts, dtype=np.int64)
    f = _sanitize(f1)
    d_dec = np.zeros(len(r))
    d_obj = np.zeros(len(r))
    scd = np.zeros(len(r))
    for rank in np.unique(r):
        idx = np.flatnonzero(r == rank)
        d_dec[idx], d_obj[idx], scd[idx] = _front_crowding(z[idx], c[idx], f[idx], settings, rng)
    return d_dec, d_obj, scd


def ibts(ranks: ArrayLike, scd: ArrayLike, n: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Improved binary tournament selection (paper Sec. III; alg. Sec. 1.4).

    Each of the ``n`` mating slots draws two distinct individuals uniformly at random; the
    lower rank wins, equal ranks go to the larger SCD, equal SCD to a fair coin.

    Returns
    -------
    (n,) int
        Indices of the selected parents.
    """
    r = np.asarray(ranks)
    s = np.asarray(scd, dtype=float)
    p = len(r)
    if p < 2:
        return np.zeros(n, dtype=np.int64)
    a = rng.integers(0, p, size=n)
    b = (a + rng.integers(1, p, size=n)) % p
    coin = rng.random(n) < 0.5
    a_wins = (r[a] < r[b]) | ((r[a] == r[b]) & ((s[a] > s[b]) | ((s[a] == s[b]) & coin)))
    return np.where(a_wins, a, b).astype(np.int64)


def crossover_assignment(
    ranks: ArrayLike,
    d_dec: ArrayLike,
    d_obj: ArrayLike,
    d_dec_threshold: float = 0.5,
    d_obj_threshold: float = 0.5,
) -> NDArray[np.bool_]:
    """Heuristic crossover type per individual (paper Sec. III-C; alg. Sec. 2.5).

    SBX iff ``r = 1`` and ``d_dec > d_dec_threshold`` and ``d_obj > d_obj_threshold``
    (strict), otherwise BLX-alpha.

    Returns
    -------
    (P,) bool
        True where SBX is assigned.
    """
    r = np.asarray(ranks)
    return (
        (r == 1)
        & (np.asarray(d_dec, dtype=float) > d_dec_threshold)
        & (np.asarray(d_obj, dtype=float) > d_obj_threshold)
    )


def elite_index(f1: ArrayLike, counts: ArrayLike, threshold_m: float) -> tuple[int, bool]:
    """Best individual by the lexicographic rule of paper eqs. (1)-(2) (alg. Sec. 2.7).

    Among the individuals with ``f1 <= threshold_m``, take those with the fewest HAPS and of
    them the lowest ``f1`` (ties: lowest index). If none meets the threshold (fallback [R]):
    the lowest ``f1`` overall (the smallest violation), ties to fewer HAPS, then lowest index;
    flagged infeasible.

    Parameters
    ----------
    f1 : (P,) float
        Average 3D CRLB [m] (NaN treated as ``+inf``).
    counts : (P,) int
        HAPS counts.
    threshold_m : float
        ``tau`` [m].

    Returns
    -------
    index : int
    feasible : bool
        Whether the elite meets the threshold.
    """
    f = _sanitize(f1).reshape(-1)
    c = np.asarray(counts, dtype=np.int64).reshape(-1)
    if f.size == 0:
        raise ValueError("empty population")
    feasible = f <= threshold_m
    if feasible.any():
        n_star = c[feasible].min()
        cand = np.flatnonzero(feasible & (c == n_star))
        return int(cand[np.argmin(f[cand])]), True
    order = np.lexsort((np.arange(f.size), c, f))
    return int(order[0]), False


def _elite_key(f1: float, count: int, threshold_m: float) -> tuple[int, float, float]:
    """Sort key of an elite: feasible first, then fewer HAPS, then lower f1 (smaller = better)."""
    if f1 <= threshold_m:
        return (0, float(count), float(f1))
    return (1, float(f1), float(count))


def environmental_selection(
    f1: ArrayLike,
    counts: ArrayLike,
    positions_dist: ArrayLike,
    n_survive: int,
    settings: OptimizerSettings,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int64], bool]:
    """Survivors of the merged parents and offspring (paper Sec. III-D; alg. Sec. 2.8).

    Whole fronts of the fast non-dominated sort on ``(f1, N)`` are copied while they fit; the
    remainder of the last partial front is filled by descending SCD computed on that front
    (ties at random). With ``settings.keep_elite`` the elite of the pool
    (:func:`elite_index`) is guaranteed to survive (see :class:`OptimizerSettings`).

    Parameters
    ----------
    f1 : (Q,) float
    counts : (Q,) int
    positions_dist : (Q, N_max, 3) float
        Positions in distance coordinates.
    n_survive : int
    settings : OptimizerSettings
    rng : numpy.random.Generator

    Returns
    -------
    indices : (n_survive,) int
        Survivors, in front order.
    elite_rescued : bool
        Whether the elite guard had to intervene.
    """
    f = _sanitize(f1)
    c = np.asarray(counts, dtype=np.int64)
    z = np.asarray(positions_dist, dtype=float)
    ranks = fast_non_dominated_sort(np.column_stack([f, c.astype(float)]))
    chosen: list[NDArray[np.int64]] = []
    n_chosen = 0
    partial: NDArray[np.int64] | None = None
    for rank in range(1, int(ranks.max()) + 1):
        front = np.flatnonzero(ranks == rank)
        if n_chosen + front.size <= n_survive:
            chosen.append(front)
            n_chosen += front.size
            if n_chosen == n_survive:
                break
            continue
        _, _, scd = _front_crowding(z[front], c[front], f[front], settings, rng)
        perm = rng.permutation(front.size)
        order = perm[np.argsort(-scd[perm], kind="stable")]
        partial = front[order[: n_survive - n_chosen]]
        chosen.append(partial)
        break
    selected = np.concatenate(chosen).astype(np.int64)
    rescued = False
    if settings.keep_elite and partial is not None and partial.size:
        e, _ = elite_index(f, c, settings.threshold_m)
        same = (c[selected] == c[e]) & (f[selected] == f[e])
        if not same.any():
            selected[-1] = e
            rescued = True
    return selected, rescued


def _canonical(counts: NDArray[np.int64], pos_norm: NDArray[np.float64]) -> NDArray[np.float64]:
    """Positions with each individual's active HAPS sorted lexicographically (unused: zero)."""
    n_max = pos_norm.shape[1]
    active = np.arange(n_max)[None, :] < counts[:, None]
    keys = np.where(active[..., None], pos_norm, np.inf)
    order = np.lexsort((keys[..., 2], keys[..., 1], keys[..., 0]), axis=-1)
    out = np.take_along_axis(np.where(active[..., None], pos_norm, 0.0), order[..., None], axis=1)
    return out.reshape(len(counts), 3 * n_max)


def duplicate_mask(
    counts_new: ArrayLike,
    pos_new_norm: ArrayLike,
    counts_ref: ArrayLike,
    pos_ref_norm: ArrayLike,
    tol: float = 1e-9,
) -> NDArray[np.bool_]:
    """Which new individuals duplicate a reference one or an earlier new one (pitfall P6).

    Two individuals are duplicates when their counts are equal and their HAPS *sets* coincide
    (order-independent) to within ``tol`` per coordinate.

    Returns
    -------
    (C,) bool
    """
    cn = np.asarray(counts_new, dtype=np.int64)
    cr = np.asarray(counts_ref, dtype=np.int64)
    kn = _canonical(cn, np.asarray(pos_new_norm, dtype=float))
    kr = _canonical(cr, np.asarray(pos_ref_norm, dtype=float))
    vs_ref = (cn[:, None] == cr[None, :]) & (
        np.max(np.abs(kn[:, None, :] - kr[None, :, :]), axis=2, initial=0.0) <= tol
    )
    vs_new = (cn[:, None] == cn[None, :]) & (
        np.max(np.abs(kn[:, None, :] - kn[None, :, :]), axis=2, initial=0.0) <= tol
    )
    earlier = np.tril(np.ones((len(cn), len(cn)), dtype=bool), k=-1)
    return vs_ref.any(axis=1) | (vs_new & earlier).any(axis=1)


# =====================================================================================
# State, records, result
# =====================================================================================
def _json_float(x: float) -> float:
    return float(x)


@dataclass
class GenerationRecord:
    """Summary of the population after one generation (generation 0 = initial population).

    Attributes
    ----------
    generation : int
    best_count, best_f1, best_feasible
        The elite of the population (:func:`elite_index`); for generation ``g`` this is the
        paper's ``P*_{g+1}`` (elite selection at the start of the next generation), so the last
        record is the final elite step after the loop (pitfall P12).
    lowest_f1_by_count : dict[int, float]
        Lowest ``f1`` per HAPS count present (paper Fig. 4/5).
    sbx_fraction : float
        Share of crossover children made by SBX in this generation (NaN if none was crossed,
        e.g. generation 0).
    evaluations : int
        Cumulative objective evaluations (unique individuals evaluated).
    crossover_children, sbx_children, mutated_children : int
        Offspring made by crossover, by SBX, and changed by mutation.
    projected_positions : int
        HAPS positions moved by a projection in this generation.
    duplicates_replaced, duplicates_kept : int
        Duplicate offspring replaced by re-mating / kept after the retries.
    elite_rescued : bool
        Whether the elite guard of environmental selection intervened.
    count_histogram : dict[int, int]
        Number of individuals per count.
    """

    generation: int
    best_count: int
    best_f1: float
    best_feasible: bool
    lowest_f1_by_count: dict[int, float]
    sbx_fraction: float
    evaluations: int
    crossover_children: int = 0
    sbx_children: int = 0
    mutated_children: int = 0
    projected_positions: int = 0
    duplicates_replaced: int = 0
    duplicates_kept: int = 0
    elite_rescued: bool = False
    count_histogram: dict[int, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (dict keys as strings)."""
        # Fields are scalars but for the two dicts rebuilt below, so a shallow copy gives
        # what dataclasses.asdict gives, without its recursive deep copy (a checkpoint
        # serialises every record of the history after every generation).
        d = {f.name: getattr(self, f.name) for f in _RECORD_FIELDS}
        d["lowest_f1_by_count"] = {
            str(k): _json_float(v) for k, v in self.lowest_f1_by_count.items()
        }
        d["count_histogram"] = {str(k): int(v) for k, v in self.count_histogram.items()}
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GenerationRecord:
        """Inverse of :meth:`to_dict`."""
        d = dict(data)
        d["lowest_f1_by_count"] = {int(k): float(v) for k, v in d["lowest_f1_by_count"].items()}
        d["count_histogram"] = {int(k): int(v) for k, v in d.get("count_histogram", {}).items()}
        return cls(**d)


@dataclass
class OptimizerState:
    """Complete, explicit state of a run between generations (resumable bit-identically).

    Attributes
    ----------
    generation : int
        Number of completed generations (0 after :meth:`ASDNSGA2.initialize`).
    counts : (P,) int
        HAPS counts of the population ``P_generation``.
    positions : (P, N_max, 3) float
        ENU positions [m] in the region-centre frame; slots beyond the count are zero.
    f1 : (P,) float
        Cached objective values of the population (never re-evaluated, pitfall P11).
    rng_state : dict
        ``numpy.random.Generator.bit_generator.state`` to continue from.
    evaluations : int
        Objective evaluations so far.
    history : list of GenerationRecord
        One record per completed generation, starting with generation 0.
    seed : int
        Seed the run was started with (informational).
    settings : dict
        :meth:`OptimizerSettings.to_dict` of the run; :meth:`ASDNSGA2.step` refuses a state
        whose settings differ from the engine's in anything but ``generations``.
    """

    generation: int
    counts: NDArray[np.int64]
    positions: NDArray[np.float64]
    f1: NDArray[np.float64]
    rng_state: dict[str, Any]
    evaluations: int
    history: list[GenerationRecord]
    seed: int
    settings: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (``json.dumps`` round-trips it exactly; ``inf`` as Infinity)."""
        return {
            "format": _STATE_FORMAT,
            "generation": int(self.generation),
            "counts": [int(v) for v in self.counts],
            "positions": np.asarray(self.positions, dtype=float).tolist(),
            "f1": [float(v) for v in self.f1],
            "rng_state": copy.deepcopy(self.rng_state),
            "evaluations": int(self.evaluations),
            "history": [r.to_dict() for r in self.history],
            "seed": int(self.seed),
            "settings": dict(self.settings),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OptimizerState:
        """Inverse of :meth:`to_dict`."""
        if data.get("format") != _STATE_FORMAT:
            raise ValueError(f"not an optimizer state of format {_STATE_FORMAT}")
        return cls(
            generation=int(data["generation"]),
            counts=np.asarray(data["counts"], dtype=np.int64),
            positions=np.asarray(data["positions"], dtype=float).reshape(
                len(data["counts"]), -1, 3
            ),
            f1=np.asarray(data["f1"], dtype=float),
            rng_state=copy.deepcopy(data["rng_state"]),
            evaluations=int(data["evaluations"]),
            history=[GenerationRecord.from_dict(r) for r in data["history"]],
            seed=int(data["seed"]),
            settings=dict(data["settings"]),
        )


@dataclass
class OptimizationResult:
    """Outcome of :meth:`ASDNSGA2.run`: the elite of the final population (eqs. (1)-(2)).

    Attributes
    ----------
    best_count : int
    best_f1 : float
        Average 3D CRLB [m] of the elite.
    best_feasible : bool
        Whether the elite meets ``tau`` (False: infeasible fallback, alg. Sec. 2.7).
    best_positions_enu_m : (best_count, 3) float
        Elite HAPS positions in the region-centre ENU frame [m].
    lowest_f1_by_count : dict[int, float]
        Lowest ``f1`` per count in the final population (paper Fig. 5).
    history : list of GenerationRecord
    evaluations : int
    state : OptimizerState
        Final state (can be passed back to :meth:`ASDNSGA2.run` with a larger ``N_g``).
    settings : OptimizerSettings
        Settings of the run.
    """

    best_count: int
    best_f1: float
    best_feasible: bool
    best_positions_enu_m: NDArray[np.float64]
    lowest_f1_by_count: dict[int, float]
    history: list[GenerationRecord]
    evaluations: int
    state: OptimizerState
    settings: OptimizerSettings


class _FreshPositions:
    """Uniform feasible positions, drawn from the region in batches to amortise the rejection."""

    def __init__(self, region: HapsRegion, rng: np.random.Generator, batch: int = 32) -> None:
        self._region = region
        self._rng = rng
        self._batch = batch
        self._buffer = np.zeros((0, 3))

    def __call__(self, k: int) -> NDArray[np.float64]:
        if len(self._buffer) < k:
            extra = self._region.sample(self._rng, max(self._batch, k - len(self._buffer)))
            self._buffer = np.concatenate([self._buffer, extra], axis=0)
        out, self._buffer = self._buffer[:k], self._buffer[k:]
        return out


_RECORD_FIELDS = dataclasses.fields(GenerationRecord)


def _rng_from_state(state: dict[str, Any]) -> np.random.Generator:
    bit_gen = getattr(np.random, state["bit_generator"])()
    bit_gen.state = copy.deepcopy(state)
    return np.random.Generator(bit_gen)


def _lowest_by_count(f1: NDArray[np.float64], counts: NDArray[np.int64]) -> dict[int, float]:
    return {int(n): float(np.min(f1[counts == n])) for n in np.unique(counts)}


# =====================================================================================
# Engine
# =====================================================================================
class ASDNSGA2:
    """Step-wise modified ASDNSGA-II (paper Alg. 1; alg. Sec. 2.9).

    Parameters
    ----------
    objective : Objective
        ``objective(haps_enu_m (C, N_max, 3), active (C, N_max)) -> (C,)`` average 3D CRLB [m]
        (``+inf`` allowed, NaN is treated as ``+inf``). Called once per generation on the whole
        offspring batch (and once on the initial population).
    region : HapsRegion
        Feasible set of every HAPS; its ENU frame is the frame of the positions.
    settings : OptimizerSettings, optional
        Defaults to ``OptimizerSettings.preset("paper")``.
    seed : int
        Seed of the single ``numpy.random.Generator`` used throughout.

    Notes
    -----
    One generation (:meth:`step`) is: fast non-dominated sort of the cached ``(f1, N)``;
    ``d_dec``, ``d_obj``, SCD per front; IBTS of ``N_pop`` parents; per consecutive pair,
    crossover with probability ``p_c`` using the heuristic assignment (else copies), projection,
    mutation, projection; optional duplicate replacement; one objective call for the offspring;
    environmental selection of ``N_pop`` out of ``2 N_pop``; a :class:`GenerationRecord` with
    the elite of the new population.
    """

    def __init__(
        self,
        objective: Objective,
        region: HapsRegion,
        settings: OptimizerSettings | None = None,
        seed: int = 0,
    ) -> None:
        self.objective = objective
        self.region = region
        self.settings = settings if settings is not None else OptimizerSettings.preset("paper")
        self.seed = int(seed)
        self._box = np.array(region.box_enu_m, dtype=float)

    # ------------------------------------------------------------------ helpers
    def _dist_coords(self, pos: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.settings.normalize_distances:
            return _normalise(pos, self._box)
        return pos

    def _active(self, counts: NDArray[np.int64]) -> NDArray[np.bool_]:
        return np.arange(self.settings.count_max)[None, :] < counts[:, None]

    def _evaluate(self, counts: NDArray[np.int64], pos: NDArray[np.float64]) -> NDArray[np.float64]:
        active = self._active(counts)
        clean = np.where(active[..., None], pos, 0.0)
        values = np.asarray(self.objective(clean, active), dtype=float)
        if values.shape != (len(counts),):
            raise ValueError(f"objective returned shape {values.shape}, expected ({len(counts)},)")
        return _sanitize(values)

    def _project(
        self,
        counts: NDArray[np.int64],
        pos: NDArray[np.float64],
        rows: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[np.float64], int]:
        active = self._active(counts)
        out = np.where(active[..., None], pos, 0.0)
        if rows is not None:
            # Rows left unchanged since their last projection are fixed points of the
            # (idempotent) projection: only the other rows need it; same result.
            active = active & rows[:, None]
            if not active.any():
                return out, 0
        before = out[active]
        after = self.region.project(before)
        out[active] = after
        moved = int(np.count_nonzero(np.any(after != before, axis=1)))
        return out, moved

    def _record(
        self,
        generation: int,
        counts: NDArray[np.int64],
        f1: NDArray[np.float64],
        evaluations: int,
        stats: dict[str, Any],
    ) -> GenerationRecord:
        e, feasible = elite_index(f1, counts, self.settings.threshold_m)
        crossed = int(stats.get("crossover_children", 0))
        sbx = int(stats.get("sbx_children", 0))
        hist = {int(n): int(np.count_nonzero(counts == n)) for n in np.unique(counts)}
        return GenerationRecord(
            generation=generation,
            best_count=int(counts[e]),
            best_f1=float(f1[e]),
            best_feasible=bool(feasible),
            lowest_f1_by_count=_lowest_by_count(f1, counts),
            sbx_fraction=sbx / crossed if crossed else float("nan"),
            evaluations=int(evaluations),
            crossover_children=crossed,
            sbx_children=sbx,
            mutated_children=int(stats.get("mutated_children", 0)),
            projected_positions=int(stats.get("projected_positions", 0)),
            duplicates_replaced=int(stats.get("duplicates_replaced", 0)),
            duplicates_kept=int(stats.get("duplicates_kept", 0)),
            elite_rescued=bool(stats.get("elite_rescued", False)),
            count_histogram=hist,
        )

    def _check_state(self, state: OptimizerState) -> None:
        # The budget may be extended on resume; everything else must match.
        theirs = {k: v for k, v in state.settings.items() if k != "generations"}
        ours = {k: v for k, v in self.settings.to_dict().items() if k != "generations"}
        if theirs != ours:
            raise ValueError("state was produced with different optimizer settings")
        p, n_max = self.settings.population, self.settings.count_max
        if state.counts.shape != (p,) or state.positions.shape != (p, n_max, 3):
            raise ValueError("state population does not match the settings' shapes")
        if state.f1.shape != (p,):
            raise ValueError("state f1 does not match the population size")

    # ------------------------------------------------------------------ public API
    def initialize(self) -> OptimizerState:
        """Initial population ``P_0`` (alg. Sec. 2.9 step 1), evaluated in one objective call.

        Counts are stratified (each count ``~N_pop / (N_max - N_min + 1)`` times, shuffled) or
        i.i.d. uniform (``settings.init_counts``); positions are uniform in ``S``.
        """
        s = self.settings
        rng = np.random.default_rng(self.seed)
        n_counts = s.count_max - s.count_min + 1
        if s.init_counts == "stratified":
            counts = rng.permutation(s.count_min + np.arange(s.population) % n_counts)
        else:
            counts = rng.integers(s.count_min, s.count_max + 1, size=s.population)
        counts = counts.astype(np.int64)
        pos = np.zeros((s.population, s.count_max, 3))
        pts = self.region.sample(rng, int(counts.sum()))
        pos[self._active(counts)] = pts
        f1 = self._evaluate(counts, pos)
        evaluations = s.population
        record = self._record(0, counts, f1, evaluations, {})
        return OptimizerState(
            generation=0,
            counts=counts,
            positions=pos,
            f1=f1,
            rng_state=copy.deepcopy(rng.bit_generator.state),
            evaluations=evaluations,
            history=[record],
            seed=self.seed,
            settings=s.to_dict(),
        )

    def _make_offspring(
        self,
        n_children: int,
        counts: NDArray[np.int64],
        pos: NDArray[np.float64],
        ranks: NDArray[np.int64],
        d_dec: NDArray[np.float64],
        d_obj: NDArray[np.float64],
        scd: NDArray[np.float64],
        rng: np.random.Generator,
        fresh: Callable[[int], NDArray[np.float64]],
        stats: dict[str, Any],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """IBTS, crossover with the heuristic assignment, mutation and projections (Alg. 1)."""
        s = self.settings
        n_pairs = math.ceil(n_children / 2)
        parents = ibts(ranks, scd, 2 * n_pairs, rng)
        pa, pb = parents[0::2], parents[1::2]
        if s.crossover == "heuristic":
            qualifies = crossover_assignment(
                ranks, d_dec, d_obj, s.d_dec_threshold, s.d_obj_threshold
            )
            sbx_a, sbx_b = qualifies[pa], qualifies[pb]
        elif s.crossover == "sbx":
            sbx_a = sbx_b = np.ones(n_pairs, dtype=bool)
        elif s.crossover == "blx":
            sbx_a = sbx_b = np.zeros(n_pairs, dtype=bool)
        else:
            coin = rng.random(2 * n_pairs) < 0.5
            sbx_a, sbx_b = coin[0::2], coin[1::2]
        if s.pair_semantics == "both":
            sbx_a = sbx_b = sbx_a & sbx_b
        elif s.pair_semantics == "either":
            sbx_a = sbx_b = sbx_a | sbx_b
        crossed = rng.random(n_pairs) < s.crossover_probability

        c1, x1 = counts[pa].copy(), pos[pa].copy()
        c2, x2 = counts[pb].copy(), pos[pb].copy()
        if np.any(crossed):
            k1, y1, k2, y2 = crossover_pairs(
                counts[pa[crossed]],
                pos[pa[crossed]],
                counts[pb[crossed]],
                pos[pb[crossed]],
                sbx_a[crossed],
                sbx_b[crossed],
                s,
                self._box,
                rng,
                fresh,
            )
            c1[crossed], x1[crossed], c2[crossed], x2[crossed] = k1, y1, k2, y2
        child_counts = np.empty(2 * n_pairs, dtype=np.int64)
        child_pos = np.empty((2 * n_pairs, s.count_max, 3))
        child_counts[0::2], child_counts[1::2] = c1, c2
        child_pos[0::2], child_pos[1::2] = x1, x2
        stats["crossover_children"] += 2 * int(np.count_nonzero(crossed))
        stats["sbx_children"] += int(np.count_nonzero(sbx_a[crossed])) + int(
            np.count_nonzero(sbx_b[crossed])
        )
        # Children of pairs that were not crossed are copies of (projected) parents.
        child_pos, moved = self._project(child_counts, child_pos, np.repeat(crossed, 2))
        stats["projected_positions"] += moved

        if s.mutation == "per_pair":
            eligible = np.repeat(rng.random(n_pairs) < s.mutation_probability, 2)
        else:
            eligible = np.ones(2 * n_pairs, dtype=bool)
        child_counts, child_pos, mutated = mutate_population(
            child_counts, child_pos, eligible, s, self._box, rng, fresh
        )
        stats["mutated_children"] += int(np.count_nonzero(mutated))
        child_pos, moved = self._project(child_counts, child_pos, mutated)
        stats["projected_positions"] += moved
        return child_counts[:n_children], child_pos[:n_children]

    def step(self, state: OptimizerState) -> OptimizerState:
        """Run one generation (Alg. 1 body and environmental selection) from ``state``.

        ``state`` is not modified; a new state for ``generation + 1`` is returned.
        """
        self._check_state(state)
        s = self.settings
        rng = _rng_from_state(state.rng_state)
        counts = state.counts.astype(np.int64)
        pos = np.array(state.positions, dtype=float)
        f1 = np.array(state.f1, dtype=float)
        z = self._dist_coords(pos)
        ranks = fast_non_dominated_sort(np.column_stack([f1, counts.astype(float)]))
        d_dec, d_obj, scd = population_crowding(ranks, z, counts, f1, s, rng)
        stats: dict[str, Any] = {
            "crossover_children": 0,
            "sbx_children": 0,
            "mutated_children": 0,
            "projected_positions": 0,
            "duplicates_replaced": 0,
            "duplicates_kept": 0,
        }
        n_off = s.population
        fresh = _FreshPositions(self.region, rng)
        off_counts, off_pos = self._make_offspring(
            n_off, counts, pos, ranks, d_dec, d_obj, scd, rng, fresh, stats
        )
        if s.eliminate_duplicates:
            for attempt in range(s.duplicate_retries + 1):
                dup = duplicate_mask(
                    off_counts,
                    self._dist_coords(off_pos),
                    counts,
                    z,
                    s.duplicate_tol,
                )
                n_dup = int(np.count_nonzero(dup))
                if n_dup == 0:
                    break
                if attempt == s.duplicate_retries:
                    stats["duplicates_kept"] = n_dup
                    break
                stats["duplicates_replaced"] += n_dup
                new_c, new_p = self._make_offspring(
                    n_dup, counts, pos, ranks, d_dec, d_obj, scd, rng, fresh, stats
                )
                idx = np.flatnonzero(dup)
                off_counts[idx], off_pos[idx] = new_c, new_p
        off_f1 = self._evaluate(off_counts, off_pos)
        evaluations = state.evaluations + n_off

        pool_counts = np.concatenate([counts, off_counts])
        pool_pos = np.concatenate([pos, off_pos])
        pool_f1 = np.concatenate([f1, off_f1])
        pool_z = np.concatenate([z, self._dist_coords(off_pos)])  # parents' z is known
        keep, rescued = environmental_selection(pool_f1, pool_counts, pool_z, s.population, s, rng)
        stats["elite_rescued"] = rescued
        new_counts, new_pos, new_f1 = pool_counts[keep], pool_pos[keep], pool_f1[keep]
        generation = state.generation + 1
        record = self._record(generation, new_counts, new_f1, evaluations, stats)
        return OptimizerState(
            generation=generation,
            counts=new_counts,
            positions=new_pos,
            f1=new_f1,
            rng_state=copy.deepcopy(rng.bit_generator.state),
            evaluations=evaluations,
            history=[*state.history, record],
            seed=state.seed,
            settings=s.to_dict(),
        )

    def finalize(self, state: OptimizerState) -> OptimizationResult:
        """Result for ``state``: the elite of its population (final elite step, pitfall P12)."""
        e, feasible = elite_index(state.f1, state.counts, self.settings.threshold_m)
        n = int(state.counts[e])
        return OptimizationResult(
            best_count=n,
            best_f1=float(state.f1[e]),
            best_feasible=bool(feasible),
            best_positions_enu_m=np.array(state.positions[e, :n], dtype=float),
            lowest_f1_by_count=_lowest_by_count(state.f1, state.counts),
            history=list(state.history),
            evaluations=int(state.evaluations),
            state=state,
            settings=self.settings,
        )

    def run(
        self,
        state: OptimizerState | None = None,
        callback: Callable[[OptimizerState], Any] | None = None,
    ) -> OptimizationResult:
        """Run (or resume) until ``settings.generations`` generations are complete.

        Parameters
        ----------
        state : OptimizerState, optional
            State to resume from (e.g. ``OptimizerState.from_dict(json.load(f))``); a fresh
            :meth:`initialize` when omitted.
        callback : callable, optional
            ``callback(state)`` after initialisation and after every generation (progress
            bars, checkpoints). A truthy return value stops the run early.

        Returns
        -------
        OptimizationResult
        """
        if state is None:
            state = self.initialize()
            if callback is not None and callback(state):
                return self.finalize(state)
        while state.generation < self.settings.generations:
            state = self.step(state)
            if callback is not None and callback(state):
                break
        return self.finalize(state)
