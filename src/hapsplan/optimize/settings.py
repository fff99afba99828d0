"""Settings of the modified ASDNSGA-II.

The parameters of paper Table II and one switch per choice the paper leaves open (each marked
[choice] in ``docs/search.md``); ``OptimizerSettings.preset`` names the paper-literal and the
robust readings (docs/search.md Sec. 6).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from hapsplan.config import RunConfig


@dataclass(frozen=True)
class OptimizerSettings:
    """Parameters of the modified ASDNSGA-II (paper Table II) and switches for its ambiguities.

    The defaults are the paper-literal reading (``OptimizerSettings.preset("paper")``).

    Attributes
    ----------
    crossover_probability, mutation_probability : float
        ``p_c`` per parent pair and ``p_m`` (Table II: 0.9, 0.01). What ``p_m`` gates is set by
        ``mutation`` (docs/search.md Sec. 2.5).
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
        BLX-alpha extension (not reported by the paper; 0.5 as in docs/search.md Sec. 2.2).
    sbx_prob_var, sbx_prob_swap : float
        SBX per-variable crossover and child-exchange probabilities (Deb/pymoo: 0.5, 0.5).
    sbx_bounded : bool
        Deb's bounded SBX (True) or the unbounded spread factor followed by clipping
        (PlatEMO's flavour).
    mutation : {"per_pair", "per_gene"}
        ``"per_pair"``: Alg. 1 literally, one Bernoulli(``p_m``) per pair mutates both
        children, each gene then with probability ``mutation_gene_prob`` (default
        ``1/(1 + 3 N)``, Deb's convention) and at least one gene (docs/search.md Sec. 2.5).
        ``"per_gene"``: no pair gate; every gene of every child mutates independently with
        probability ``mutation_gene_prob`` (default ``p_m``: the "p_m is per variable"
        reading of docs/search.md Sec. 2.5).
    mutation_gene_prob : float or None
        Per-gene mutation probability; ``None`` selects the mode's default (above).
    count_step_prob : float
        Probability per child of an extra +-1 step of the count (uniform direction, inward at
        the bounds), added HAPS drawn uniformly in ``S``, removed HAPS chosen at random. A
        documented deviation (docs/search.md Sec. 2.6; BLX-alpha and SBX cannot create counts
        outside their parents' range when the counts are equal or adjacent). 0 = off.
    alignment : {"hungarian", "index"}
        Pairing of the parents' HAPS before crossover (docs/search.md Sec. 2.4): minimum-cost
        matching in box-normalised coordinates, or the literal index-wise pairing.
    crossover : {"heuristic", "sbx", "blx", "random"}
        Crossover-type assignment: the paper's heuristic (Sec. III-C) or ablations (always
        SBX, always BLX-alpha, fair coin per parent).
    pair_semantics : {"per_parent", "both", "either"}
        How the two parents' assignments combine (docs/search.md Sec. 4.2): each child slot uses
        its own parent's operator; or SBX iff both / either parent qualifies.
    annd_aggregation : {"mean", "sum"}
        One-sided Chamfer aggregation in ANND (docs/search.md Sec. 3.3; mean default, sum
        literal).
    d_dec_rule : {"two_nearest", "nearest"}
        Per-individual decision crowding from the ANND matrix of a front
        (docs/search.md Sec. 3.3):
        ``(d_(1) + d_(2)) / D_max`` or ``d_(1) / D_max``.
    cd_aggregation : {"mean", "sum"}
        Aggregation over objectives of Yue's objective-space crowding (code: mean; paper
        figure: sum; docs/search.md Sec. 4.2).
    normalize_distances : bool
        Measure decision-space distances in box-normalised coordinates (docs/search.md
        Sec. 1) or in metres.
    eliminate_duplicates : bool
        Replace offspring that duplicate a parent or an earlier offspring (same count, same
        position set within ``duplicate_tol`` in normalised coordinates) by new matings, up to
        ``duplicate_retries`` rounds (docs/search.md Sec. 5.3; pymoo does this by default).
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
            every child with probability ``p_m``; docs/search.md Sec. 2.5),
            ``eliminate_duplicates=True`` (Sec. 5.3) and ``count_step_prob=0.05`` (Sec. 2.6).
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

    @classmethod
    def from_config(cls, config: RunConfig) -> OptimizerSettings:
        """The settings a run configuration asks for.

        The configured preset (``config.optimizer.preset``), with every optimiser field the
        configuration sets replaced, ``threshold_m`` from ``config.optimizer`` and the count
        range from ``config.haps``.

        Parameters
        ----------
        config : hapsplan.config.RunConfig

        Returns
        -------
        OptimizerSettings
        """
        oc = config.optimizer
        fields = {
            "population": oc.population,
            "generations": oc.generations,
            "crossover_probability": oc.crossover_probability,
            "mutation_probability": oc.mutation_probability,
            "eta_crossover": oc.eta_crossover,
            "eta_mutation": oc.eta_mutation,
            "d_dec_threshold": oc.d_dec_threshold,
            "d_obj_threshold": oc.d_obj_threshold,
            "blx_alpha": oc.blx_alpha,
            "mutation": oc.mutation,
            "eliminate_duplicates": oc.eliminate_duplicates,
            "count_step_prob": oc.count_step_prob,
        }
        changes = {k: v for k, v in fields.items() if v is not None}
        changes["threshold_m"] = oc.threshold_m
        changes["count_min"] = config.haps.count_min
        changes["count_max"] = config.haps.count_max
        return dataclasses.replace(cls.preset(oc.preset), **changes)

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
