"""A study: cities x search methods x seeds on equal budgets, ``hapsplan study STUDY.toml``.

A study file names the cities, the methods and the seeds; every (city, method, seed) is one
*cell*, a budgeted run of :mod:`hapsplan.baselines` on that city's scenario::

    base = "wall_street.toml"      # optional run configuration every city shares
    [study]
    out = "runs/study"             # default: runs/study-<file stem>
    cities = ["wall-street", "suburban", "urban", "dense-urban", "high-rise-urban"]
    methods = ["asdnsga2", "pso"]  # default: every method of hapsplan.baselines.METHODS
    seeds = [1, 2, 3, 4, 5]        # or a number n: seeds 1..n
    budget = 1000                  # unique evaluations per cell (default N_pop + N_g N_pop)
    workers = 2                    # local worker processes (default: one per core)
    [settings]                     # dotted configuration keys applied to every city
    "receivers.count" = 60
    [cities.my-city]               # a city of one's own: its [city] keys
    source = "itu-p1410:urban"
    seed = 3

A city name is ``wall-street`` (the base configuration's city, the embedded Wall Street
model by default), one of the ITU-R P.1410 environments (``suburban``, ``urban``,
``dense-urban``, ``high-rise-urban``: ``[city] source = "itu-p1410:<name>"`` and the
base's other ``[city]`` keys, so seed 0 and 1 km unless the base's own city is such a city
and sets them), or the name of a ``[cities.<name>]`` table of ``[city]``
keys. Relative paths are relative to the study file.

Every cell writes ``OUT/cells/<city>/<method>-seed<seed>.json`` (atomically) with, for each
HAPS count, the best deployment the method found and its per-receiver statistics
(:func:`hapsplan.statistics.receiver_statistics`), so ``--resume`` skips finished cells.
At the end :func:`write_study` writes ``study.csv`` (one row per city, method, seed and
count), ``study_summary.csv`` (per city and count, count 0 being satellites only, the best
deployment found by any method and seed, its statistics and their reduction against
satellites only), ``study_methods.csv`` (per city, method and count, the spread over
seeds), ``study_pairwise.csv`` (the Mann-Whitney U tests of
:mod:`hapsplan.baselines.pairwise`) and the report page ``study.html`` with its figures
(:mod:`hapsplan.report.study`).

The cells run on the Dask machinery of :mod:`hapsplan.sweep`: a local cluster of
single-threaded worker processes by default, or the scheduler at ``--scheduler``; each
worker keeps the scenario of the city it last worked on.
"""

from hapsplan.study.cell import STATISTICS, read_cell, run_cell
from hapsplan.study.execute import execute_study, run_study
from hapsplan.study.plan import BASE_CITY, Study, StudyCell, load_study
from hapsplan.study.tables import (
    METHODS_CSV,
    PAIRWISE_CSV,
    STUDY_CSV,
    SUMMARY_CSV,
    summarise,
    write_study,
)

__all__ = [
    "STUDY_CSV",
    "SUMMARY_CSV",
    "METHODS_CSV",
    "PAIRWISE_CSV",
    "STATISTICS",
    "BASE_CITY",
    "Study",
    "StudyCell",
    "load_study",
    "run_cell",
    "read_cell",
    "run_study",
    "execute_study",
    "summarise",
    "write_study",
]
