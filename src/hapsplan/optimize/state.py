"""The explicit, JSON-serialisable state of a run, its per-generation records and its result.

:class:`OptimizerState` holds everything between two generations, so a checkpoint resumes
bit-identically (``docs/search.md`` Sec. 6).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hapsplan.optimize.settings import OptimizerSettings

_STATE_FORMAT = "hapsplan.optimizer_state/1"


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
        record is the final elite step after the loop (docs/search.md Sec. 6).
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
        Cached objective values of the population (never re-evaluated, docs/search.md Sec. 6).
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
        Whether the elite meets ``tau`` (False: infeasible fallback, docs/search.md Sec. 5.1).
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


_RECORD_FIELDS = dataclasses.fields(GenerationRecord)
