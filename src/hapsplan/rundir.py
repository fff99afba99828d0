"""The run folder: its file names, atomic writes, and the encoding of its files.

A run folder written by :func:`hapsplan.runner.run_experiment` holds

====================  ==================================================================
``config.toml``       the resolved configuration (reruns with ``hapsplan run --config``)
``checkpoint.json``   the optimiser state after the last complete generation (resume)
``history.csv``       one row per generation (:func:`history_csv_text`, :class:`History`)
``summary.json``      the result (:func:`summary_json_text`, :func:`read_summary`)
``fig_*.png|pdf``     the figures of :data:`FIGURES` (:mod:`hapsplan.report`)
``report.html``       the self-contained report
``view3d.html``       the interactive 3D view
``plan.geojson``      the plan for GIS tools (RFC 7946; :mod:`hapsplan.export`)
``plan.kml``          the plan for virtual globes (KML 2.2; :mod:`hapsplan.export`)
``simulate.json``     Monte-Carlo positioning of the plans (``hapsplan simulate``;
                      :mod:`hapsplan.simulate`)
====================  ==================================================================

This module writes and reads those files; :mod:`hapsplan.runner` and
:mod:`hapsplan.report` both go through it, so the format lives in one place.

Every file is written atomically (a temporary file in the same folder, then renamed over the
target), so an interrupted or killed run never leaves a half-written file. The run's own
results (``config.toml``, ``checkpoint.json``, ``history.csv`` at the end, ``summary.json``,
``simulate.json``) are flushed to disk before the rename; the figures, the two pages and
the plan files, which ``hapsplan report`` and ``hapsplan export`` rebuild from them, are not
(``durable=False``: an operating-system crash just after a run may lose them, but never
leaves them half-written), which spares a run's outputs a dozen ``fsync`` calls.
``summary.json`` is strict JSON: non-finite floats (unbounded CRLBs, undefined ratios) are
written as ``null`` and read back as ``inf`` by :func:`summary_float`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CHECKPOINT",
    "SUMMARY",
    "HISTORY",
    "CONFIG",
    "REPORT",
    "VIEW3D",
    "PLAN_GEOJSON",
    "PLAN_KML",
    "SIMULATE",
    "SIMULATE_FIGURES",
    "FIGURES",
    "atomic_write_bytes",
    "atomic_write_text",
    "remove_stale_temporaries",
    "json_ready",
    "summary_json_text",
    "finished_run",
    "read_summary",
    "summary_float",
    "history_csv_text",
    "History",
    "read_history",
]

CHECKPOINT = "checkpoint.json"
SUMMARY = "summary.json"
HISTORY = "history.csv"
CONFIG = "config.toml"
REPORT = "report.html"
VIEW3D = "view3d.html"
PLAN_GEOJSON = "plan.geojson"
PLAN_KML = "plan.kml"
SIMULATE = "simulate.json"

#: Figure files a run writes (stem -> what it shows); each as ``<stem>.png`` and
#: ``<stem>.pdf``; ``fig_crlb_over_time`` only with several epochs.
FIGURES = {
    "fig_receivers_map": "Receivers on the streets of the region of interest (paper Fig. 2)",
    "fig_count_over_generations": "Number of HAPS in the best solution per generation "
    "(paper Fig. 3)",
    "fig_crlb_by_count_over_generations": "Lowest average 3D CRLB per HAPS count per "
    "generation (paper Fig. 4)",
    "fig_crlb_by_count_final": "Lowest average 3D CRLB per HAPS count in the final generation "
    "(paper Fig. 5)",
    "fig_crlb_maps": "3D CRLB of every receiver, satellites only and with the chosen HAPS",
    "fig_skyplot": "Sky of the worst satellite-only receiver",
    "fig_haps_plan": "Plan view of the chosen HAPS and the feasible region",
    "fig_crlb_over_time": "Average 3D CRLB over time",
}
#: Figures of ``hapsplan report`` once ``hapsplan simulate`` has written ``simulate.json``.
SIMULATE_FIGURES = {
    "fig_achieved_by_count": "Bound and achieved positioning errors against the HAPS count",
}

_UMASK = os.umask(0)
os.umask(_UMASK)
_TMP_SUFFIX = ".tmp"
_HISTORY_PREFIX = "lowest_mean_crlb_m_count_"


# =========================================================================== atomic writes
def atomic_write_bytes(path: Path, data: bytes, *, durable: bool = True) -> None:
    """Write ``data`` to ``path`` atomically.

    The data go to a temporary file in the same folder, are flushed to disk, and the file
    is renamed over ``path`` (``os.replace``, atomic on POSIX and Windows); the folder entry
    is then flushed too where the platform allows. A crash or signal at any point leaves
    either the old file or the new one, never a mix; on an exception the temporary file is
    removed (a killed process may leave it behind: :func:`remove_stale_temporaries` deletes
    such leftovers). The file gets the permissions of any new file under the umask
    (``mkstemp`` makes 0600).

    Parameters
    ----------
    path : Path
        Target file; its folder is created if needed.
    data : bytes
        Contents.
    durable : bool
        Flush the file and its folder entry to disk (two ``fsync`` calls). ``False`` keeps
        the atomic rename, so a killed process still leaves the old file or the new one,
        but an operating-system crash may lose the new one: for files that are refreshed
        for watching and can be rebuilt, such as ``history.csv`` during a run.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=_TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        _fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str, *, durable: bool = True) -> None:
    """Write ``text`` as UTF-8 (no newline translation) with :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, text.encode("utf-8"), durable=durable)


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (makes a rename durable); a no-op where unsupported."""
    if os.name != "posix":
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def remove_stale_temporaries(run_dir: Path) -> None:
    """Delete the temporary files a killed writer left in a run folder.

    They are named ``.<target>.<random>.tmp`` (see :func:`atomic_write_bytes`); the targets
    themselves are never touched.
    """
    for tmp in Path(run_dir).glob(f".*.*{_TMP_SUFFIX}"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)


# =========================================================================== summary.json
def json_ready(value: Any) -> Any:
    """``value`` with numpy scalars and arrays made plain and non-finite floats ``None``.

    JSON has no ``inf``; in a summary ``null`` means unbounded (an unobservable receiver)
    or undefined, and :func:`summary_float` reads it back as ``inf``.
    """
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if np.isfinite(v) else None
    return value


def summary_json_text(summary: Any) -> str:
    """The text of ``summary.json``: :func:`json_ready`, indented by two, newline-terminated."""
    return json.dumps(json_ready(summary), indent=2) + "\n"


def finished_run(run_dir: str | Path) -> Path:
    """``run_dir`` as a Path, once it holds the ``summary.json`` and ``config.toml`` of a
    finished run (what ``hapsplan report``, ``export`` and ``simulate`` read).

    Raises
    ------
    ValueError
        Naming the files the folder lacks.
    """
    run_dir = Path(run_dir)
    missing = [n for n in (SUMMARY, CONFIG) if not (run_dir / n).is_file()]
    if missing:
        raise ValueError(
            f"{run_dir} is not a finished hapsplan run: it has no {' and no '.join(missing)} "
            "(run 'hapsplan run --out DIR' first)"
        )
    return run_dir


def read_summary(path: str | Path) -> dict[str, Any]:
    """Read a ``summary.json`` (as written by :func:`summary_json_text`)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def summary_float(value: Any) -> float:
    """A summary number as float; JSON ``null`` (non-finite when written) becomes ``inf``.

    The only non-finite values a summary holds are unbounded CRLBs (unobservable receivers)
    and undefined ratios, so ``null`` is read back as ``inf``.
    """
    if value is None:
        return math.inf
    return float(value)


# =========================================================================== history.csv
def history_csv_text(history: Iterable[Any], count_max: int) -> str:
    """The text of ``history.csv``: one row per generation.

    Parameters
    ----------
    history : iterable of GenerationRecord
        The optimiser's per-generation records (``generation``, ``evaluations``,
        ``best_count``, ``best_f1`` [m], ``best_feasible``, ``sbx_fraction``,
        ``lowest_f1_by_count`` [m]).
    count_max : int
        Largest HAPS count: the columns ``lowest_mean_crlb_m_count_1..count_max``.

    Returns
    -------
    str
        CSV with ``\\n`` line ends; CRLBs with six decimals, the SBX share with four; empty
        cells where a generation had no member of a count (or no SBX share).
    """
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    counts = list(range(1, count_max + 1))
    writer.writerow(
        [
            "generation",
            "evaluations",
            "best_count",
            "best_mean_crlb_m",
            "best_feasible",
            "sbx_fraction",
        ]
        + [f"{_HISTORY_PREFIX}{n}" for n in counts]
    )
    for rec in history:
        row = [
            rec.generation,
            rec.evaluations,
            rec.best_count,
            f"{rec.best_f1:.6f}",
            int(bool(rec.best_feasible)),
            f"{rec.sbx_fraction:.4f}" if rec.sbx_fraction == rec.sbx_fraction else "",
        ]
        row += [
            f"{rec.lowest_f1_by_count[n]:.6f}" if n in rec.lowest_f1_by_count else ""
            for n in counts
        ]
        writer.writerow(row)
    return buf.getvalue()


@dataclass(frozen=True)
class History:
    """The per-generation record of a run (``history.csv``).

    Attributes
    ----------
    generation, evaluations, best_count : (G,) int
        Generation index, cumulative objective evaluations and HAPS count of the best
        solution after each generation.
    best_mean_crlb_m : (G,) float
        Average 3D CRLB of the best solution [m].
    best_feasible : (G,) bool
        Whether the best solution meets the threshold.
    lowest_by_count : dict of int to (G,) float
        Lowest average 3D CRLB among the members with that HAPS count [m]; NaN in
        generations where no member had that count.
    """

    generation: NDArray[np.int64]
    evaluations: NDArray[np.int64]
    best_count: NDArray[np.int64]
    best_mean_crlb_m: NDArray[np.float64]
    best_feasible: NDArray[np.bool_]
    lowest_by_count: dict[int, NDArray[np.float64]]

    @classmethod
    def from_csv_text(cls, text: str) -> History:
        """Parse the text of a ``history.csv`` (as written by :func:`history_csv_text`)."""
        rows = list(csv.DictReader(io.StringIO(text)))
        if not rows:
            raise ValueError("history.csv has no generations")

        def col(name: str, dtype: type) -> NDArray:
            values = [r.get(name, "") for r in rows]
            if dtype is float:
                return np.array([float(v) if v not in ("", None) else np.nan for v in values])
            return np.array([int(float(v)) if v not in ("", None) else 0 for v in values])

        prefix = _HISTORY_PREFIX
        counts = sorted(int(k[len(prefix) :]) for k in rows[0] if k and k.startswith(prefix))
        return cls(
            generation=col("generation", int),
            evaluations=col("evaluations", int),
            best_count=col("best_count", int),
            best_mean_crlb_m=col("best_mean_crlb_m", float),
            best_feasible=col("best_feasible", int).astype(bool),
            lowest_by_count={n: col(f"{prefix}{n}", float) for n in counts},
        )


def read_history(path: str | Path) -> History:
    """Read a run's ``history.csv``.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    History
    """
    return History.from_csv_text(Path(path).read_text(encoding="utf-8"))
