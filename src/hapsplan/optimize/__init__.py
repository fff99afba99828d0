"""Modified ASDNSGA-II for the joint optimisation of HAPS count and 3D placement.

Implements Algorithm 1 of the paper [HAPS]_ (Sec. III) with its ambiguities resolved as
described in ``docs/search.md`` (cited below as "docs/search.md Sec. x"):

* encoding (docs/search.md Sec. 1): an individual is a count ``N`` and ``N`` ENU positions; a
  population is ``counts (P,)`` and ``positions (P, N_max, 3)`` with the first ``count`` slots
  used and the rest zero;
* variation (:mod:`hapsplan.optimize.operators`; paper Sec. III-A, docs/search.md Sec. 2):
  bounded SBX, BLX-alpha and bounded polynomial mutation on the count (as a real on
  ``[N_min - 0.5, N_max + 0.5]``, rounded by ``floor(x + 0.5)``) and on the positions, after a
  Hungarian alignment of the two parents' HAPS; every position is projected onto the feasible
  set after crossover and after mutation (:meth:`HapsRegion.project`);
* sorting, crowding and selection (:mod:`hapsplan.optimize.selection`; paper Sec. III-B to
  III-D, docs/search.md Sec. 3-5): fast non-dominated sorting on ``(f1, N)``, decision-space
  crowding from the aggregated nearest-neighbour distance (ANND), Yue's objective-space
  crowding and the special crowding distance (SCD) per front, improved binary tournament
  selection (IBTS), the heuristic crossover-type assignment, environmental selection and the
  lexicographic elite selection of eqs. (1)-(2);
* the explicit, JSON-serialisable run state (:mod:`hapsplan.optimize.state`) and the step-wise
  engine :class:`ASDNSGA2` (:mod:`hapsplan.optimize.engine`; paper Alg. 1, docs/search.md
  Sec. 6).

The genetic operators act on the raw ENU genes with the operator box
(:attr:`HapsRegion.box_enu_m`) as variable bounds. SBX, BLX-alpha and polynomial mutation are
equivariant under per-axis affine maps, so this is the same as running them on genes normalised
to the box (docs/search.md Sec. 1), but leaves unchanged genes bit-identical. Distances
(Hungarian alignment, ANND, duplicate tests) use box-normalised coordinates.

The objective is generic (:data:`Objective`) and always called once per generation on the whole
offspring batch; survivors keep their cached objective values (docs/search.md Sec. 6). The engine
is step-wise and its whole state (:class:`OptimizerState`) is explicit and JSON-serialisable,
so a run can be checkpointed and resumed bit-identically.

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

from hapsplan.optimize.engine import ASDNSGA2, Objective
from hapsplan.optimize.operators import (
    align_positions,
    assemble_child,
    blx_alpha_crossover,
    crossover_pairs,
    mutate_population,
    polynomial_mutation,
    round_count,
    sbx_crossover,
)
from hapsplan.optimize.selection import (
    annd_matrix,
    crossover_assignment,
    decision_crowding,
    duplicate_mask,
    elite_index,
    environmental_selection,
    fast_non_dominated_sort,
    ibts,
    objective_crowding,
    population_crowding,
    special_crowding_distance,
)
from hapsplan.optimize.settings import OptimizerSettings
from hapsplan.optimize.state import GenerationRecord, OptimizationResult, OptimizerState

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
