"""Parameter sweeps on Dask: ``hapsplan sweep SWEEP.toml``.

A sweep file names a base configuration and a grid of values; every point of the grid's
Cartesian product is one ``hapsplan run``::

    base = "wall_street.toml"          # optional; default: the built-in defaults
    [sweep]                            # optional
    out = "runs/threshold-sweep"       # default: runs/sweep-<file stem>
    figures = false                    # figures and report.html for every run (default off)
    workers = 4                        # local worker processes (default: one per core)
    [grid]                             # dotted configuration keys -> lists of values
    "optimizer.threshold_m" = [18, 20, 22]
    "optimizer.seed" = [1, 2, 3]
    "receivers.seed" = [1, 2]
    "optimizer.population" = [20]      # a one-value list sets a key for every run

Relative paths (``base``, ``out``, ``city.source``, ``receivers.csv``, ``orbits.path``) are
relative to the sweep file. Every grid point is validated with
:func:`hapsplan.config.parse_config` before anything runs; a bad key or value ends the
command with the usual one-sentence :class:`~hapsplan.config.ConfigError` (exit status 2).

Each run has a stable id, the first 12 hex digits of the SHA-256 of its fully resolved
configuration (base and grid values; the ``[output]`` section excluded), and its folder
``OUT/runs/<id>/`` is written by :func:`hapsplan.runner.run_experiment`, exactly as
``hapsplan run --out`` writes it (``config.toml``, ``checkpoint.json``, ``history.csv``,
``summary.json``; figures only with ``figures = true``). ``OUT/sweep.csv`` holds one row per
run and is rewritten atomically each time a run finishes; at the end
``OUT/sweep_min_count_vs_threshold.png`` (and ``.pdf``) shows the HAPS count each run needs
against its threshold, with the spread over the other grid values.

Where the runs execute
----------------------
By default a :class:`distributed.LocalCluster` is started in-process with one
single-threaded worker process per core (``--workers N`` for another number;
``--workers 0`` runs everything serially in this process, for debugging). ``--scheduler
tcp://HOST:PORT`` connects to a running Dask scheduler instead, so the same command runs on
any cluster Dask can start, with no change to this code: ``dask scheduler`` and
``dask worker`` by hand, ``dask-jobqueue`` (``SLURMCluster``, ``PBSCluster``, ...) or
``dask-kubernetes`` (``KubeCluster``); start the cluster, then pass its scheduler address.
The workers need the same hapsplan version installed, and ``OUT`` (and any input files)
must be on a filesystem that this process and the workers share: the workers write the run
folders, this process writes ``sweep.csv`` and the figure. Dask starts its worker processes
with ``MALLOC_TRIM_THRESHOLD_=65536``, which makes a run about 30 % slower (page faults on its
many mid-sized temporaries); the local cluster starts them without it, and on a cluster of
your own the Dask setting ``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_: null``
does the same.

Shared inputs are loaded once per worker process, not once per run: the city (its mesh and
Embree scene) and the orbit file are kept in module-level caches of the worker, keyed by
their configuration and the file's size and modification time, and each run's scenario is
built around them (:meth:`hapsplan.scenario.Scenario.from_config` with ``city=`` and
``constellation=``); the result is the same scenario a fresh load gives.

Failures and resuming
---------------------
A run that raises is retried once (Dask ``retries=1``); if it fails again its row in
``sweep.csv`` has status ``failed`` and the error message (the traceback goes to
``runs/<id>/error.txt``), and the sweep goes on. The command's exit status (set by
:mod:`hapsplan.cli`) is 0 when every run completed, 1 when some failed, 130 on Ctrl-C.
``hapsplan sweep --resume`` skips runs whose folder holds a complete ``summary.json`` and
runs the others; a run interrupted mid-way continues from its checkpoint (``hapsplan run
--resume``) to the result an uninterrupted run gives.

Ctrl-C ends the command with one line. The local cluster's worker processes start ignoring
SIGINT (a Ctrl-C while they start, a few seconds, is ignored), so only this process stops
and shuts them down; the temporary files of writers killed then are removed, and each
unfinished run's row in ``sweep.csv`` says ``interrupted`` (its folder holds a checkpoint,
or nothing yet) or stays ``pending`` (never started). Every run folder is thus complete or
resumable.
"""

from hapsplan.sweep.execute import (
    CSV_NAME,
    RESULT_COLUMNS,
    RETRIES,
    execute_sweep,
    run_sweep,
    write_sweep_csv,
)
from hapsplan.sweep.figure import FIGURE_STEM, fig_min_count_vs_threshold, write_summary_figure
from hapsplan.sweep.plan import Sweep, SweepRun, load_sweep, run_id
from hapsplan.sweep.worker import run_one, worker_cache_info

__all__ = [
    "SweepRun",
    "Sweep",
    "load_sweep",
    "run_id",
    "run_one",
    "run_sweep",
    "execute_sweep",
    "write_sweep_csv",
    "write_summary_figure",
    "fig_min_count_vs_threshold",
    "worker_cache_info",
    "CSV_NAME",
    "FIGURE_STEM",
    "RESULT_COLUMNS",
    "RETRIES",
]
