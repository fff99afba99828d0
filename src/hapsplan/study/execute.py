"""Running a study on Dask: every unfinished cell, then the tables.

The cells run on the Dask machinery of :mod:`hapsplan.sweep`: a local cluster of
single-threaded worker processes by default, or the scheduler at ``--scheduler``.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from hapsplan.rundir import atomic_write_text
from hapsplan.study.cell import _float, read_cell, run_cell
from hapsplan.study.plan import Study, StudyCell, load_study
from hapsplan.study.tables import STUDY_CSV, summarise, write_study

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["execute_study", "run_study"]


def run_study(
    study: Study,
    *,
    client: Client | None = None,
    serial: bool = False,
    resume: bool = False,
    log: TextIO | None = None,
) -> dict[str, Any]:
    """Run every unfinished cell and write the study's files.

    Parameters
    ----------
    study : Study
    client : distributed.Client, optional
        Where to run; required unless ``serial``.
    serial : bool
        Run in this process.
    resume : bool
        Skip cells whose result file is complete; without it ``study.out`` must not hold
        a study yet.
    log : file, optional
        Progress lines (default ``sys.stderr``).

    Returns
    -------
    dict
        ``cells`` (total), ``skipped``, ``failed`` (list of (cell name, message)),
        ``elapsed_s``, ``workers``, ``paths`` and ``fewest`` (city -> fewest HAPS meeting
        tau).
    """
    stream = log if log is not None else sys.stderr

    def say(text: str) -> None:
        print(text, file=stream, flush=True)

    if client is None and not serial:
        raise ValueError("run_study needs a Dask client, or serial=True")
    if not resume and (study.out / "cells").exists():
        raise ValueError(
            f"{study.out} already holds a study; continue it with --resume or choose another --out"
        )
    t0 = time.perf_counter()
    cells = study.cells
    results: dict[Path, dict[str, Any]] = {}
    todo = []
    for cell in cells:
        done = read_cell(cell.path) if resume else None
        if done is None:
            todo.append(cell)
        else:
            results[cell.path] = done
    n_workers = 0 if serial else len(client.scheduler_info().get("workers", {}))
    where = "this process" if serial else f"{n_workers} worker{'s' if n_workers != 1 else ''}"
    say(
        f"study: {len(study.cities)} cities x {len(study.methods)} methods x "
        f"{len(study.seeds)} seeds = {len(cells)} cells"
        + (f" ({len(cells) - len(todo)} already complete)" if len(todo) < len(cells) else "")
        + f", budget {study.budget} unique evaluations per cell, in {where}"
    )
    failed: list[tuple[str, str]] = []
    finished = len(cells) - len(todo)

    def done(cell: StudyCell, res: Mapping[str, Any]) -> None:
        nonlocal finished
        finished += 1
        results[cell.path] = dict(res)
        say(
            f"[{finished}/{len(cells)}] {cell.city} {cell.method} seed {cell.seed}: "
            f"{res['best_count']} HAPS, mean 3D CRLB {_float(res['best_f1_m']):.3f} m"
            f"{'' if res['best_feasible'] else ' (misses tau)'}, {_float(res['elapsed_s']):.1f} s"
        )

    def fail(cell: StudyCell, message: str, tb: str) -> None:
        nonlocal finished
        finished += 1
        failed.append((f"{cell.city}/{cell.method}-seed{cell.seed}", message))
        with contextlib.suppress(OSError):
            atomic_write_text(cell.path.with_suffix(".error.txt"), tb or message + "\n")
        say(
            f"[{finished}/{len(cells)}] {cell.city} {cell.method} seed {cell.seed}: failed: "
            f"{message}"
        )

    if serial:
        for cell in todo:
            try:
                res = run_cell(cell)
            except Exception as exc:
                fail(cell, " ".join(f"{type(exc).__name__}: {exc}".split()), traceback.format_exc())
            else:
                done(cell, res)
    else:
        from distributed import as_completed

        futures = {client.submit(run_cell, cell, retries=1, pure=False): cell for cell in todo}
        for future in as_completed(list(futures)):
            cell = futures[future]
            if future.status == "finished":
                done(cell, future.result())
            else:
                exc = future.exception()
                tb = "".join(traceback.format_exception(type(exc), exc, future.traceback()))
                fail(cell, " ".join(f"{type(exc).__name__}: {exc}".split()), tb)
            future.release()
    ordered = [results[c.path] for c in cells if c.path in results]
    paths = write_study(study, ordered) if ordered else {}
    fewest = summarise(study, ordered)["fewest"] if ordered else {}
    elapsed = time.perf_counter() - t0
    say(
        f"study: {len(cells) - len(failed)} of {len(cells)} cells complete"
        + (f", {len(failed)} failed" if failed else "")
        + f", in {elapsed:.1f} s; results in {study.out / STUDY_CSV}"
    )
    return {
        "cells": len(cells),
        "skipped": len(cells) - len(todo),
        "failed": failed,
        "elapsed_s": elapsed,
        "workers": n_workers,
        "paths": paths,
        "fewest": fewest,
    }


def execute_study(
    study_file: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    log: TextIO | None = None,
) -> dict[str, Any]:
    """What ``hapsplan study`` does: read, validate and run a study file.

    Parameters
    ----------
    study_file : str or Path
    scheduler : str, optional
        Address of a running Dask scheduler; default: a local cluster started here.
    workers : int, optional
        Local worker processes (default ``[study] workers`` or one per core; 0: serially in
        this process). Not allowed with ``scheduler``.
    out : str or Path, optional
        Study folder.
    resume : bool
        Skip finished cells.
    log : file, optional

    Returns
    -------
    dict
        What :func:`run_study` returns.

    Raises
    ------
    ConfigError
        For a bad study file, before anything runs.
    ValueError
        For ``workers`` with ``scheduler``, or an ``out`` that already holds a study.
    """
    study = load_study(study_file, out)
    if scheduler is not None and workers is not None:
        raise ValueError("--workers sets the size of a local cluster; drop it with --scheduler")
    n_workers = workers if workers is not None else study.workers
    if n_workers is None:
        n_workers = os.cpu_count() or 1
    if not resume and (study.out / "cells").exists():
        raise ValueError(
            f"{study.out} already holds a study; continue it with --resume or choose another --out"
        )
    if scheduler is None and n_workers == 0:
        return run_study(study, serial=True, resume=resume, log=log)
    import logging

    import dask
    from distributed import Client, LocalCluster

    from hapsplan.sweep.execute import _TRIM_KEY, _workers_ignore_ctrl_c

    if scheduler is not None:
        with Client(scheduler) as client:
            return run_study(study, client=client, resume=resume, log=log)
    with dask.config.set({_TRIM_KEY: None}), _workers_ignore_ctrl_c():
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            silence_logs=logging.CRITICAL,
            dashboard_address=None,
        )
    with cluster, Client(cluster) as client:
        client.wait_for_workers(n_workers)
        return run_study(study, client=client, resume=resume, log=log)
