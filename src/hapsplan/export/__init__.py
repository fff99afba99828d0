"""Plans usable elsewhere: a run's plan as GeoJSON (GIS tools) and KML (virtual globes).

Every run writes ``plan.geojson`` (:mod:`~hapsplan.export.geojson`, RFC 7946) and
``plan.kml`` (:mod:`~hapsplan.export.kml`, KML 2.2 through simplekml) into its folder
(:func:`write_plan_files`); ``hapsplan export RUN_DIR --format geojson|kml`` writes either
for a run made before (:func:`export_run`), rebuilding the scenario from ``config.toml``.
What both files hold is a :class:`~hapsplan.export.plan.Plan`. Files are written
atomically through :mod:`hapsplan.rundir`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from hapsplan import rundir
from hapsplan.export.geojson import crlb_property, plan_geojson, plan_geojson_text
from hapsplan.export.kml import COLOUR_SCALE, UNBOUNDED_COLOUR, crlb_class, plan_kml_text
from hapsplan.export.plan import Plan, feasible_outline_lla, plan_from_run, plan_from_scenario

__all__ = [
    "COLOUR_SCALE",
    "FORMATS",
    "UNBOUNDED_COLOUR",
    "Plan",
    "crlb_class",
    "crlb_property",
    "export_run",
    "feasible_outline_lla",
    "plan_from_run",
    "plan_from_scenario",
    "plan_geojson",
    "plan_geojson_text",
    "plan_kml_text",
    "write_plan_files",
]

#: Export format -> (run-folder file name, text of a plan).
FORMATS = {
    "geojson": (rundir.PLAN_GEOJSON, plan_geojson_text),
    "kml": (rundir.PLAN_KML, plan_kml_text),
}


def write_plan_files(run_dir: str | Path, plan: Plan) -> list[Path]:
    """Write ``plan.geojson`` and ``plan.kml`` of a plan into a run folder, atomically.

    Parameters
    ----------
    run_dir : str or Path
        The run folder.
    plan : Plan
        The run's plan (:func:`plan_from_scenario`).

    Returns
    -------
    list of Path
        The two files written.
    """
    written = []
    for name, text in FORMATS.values():
        path = Path(run_dir) / name
        rundir.atomic_write_text(path, text(plan), durable=False)
        written.append(path)
    return written


def export_run(
    run_dir: str | Path, fmt: Literal["geojson", "kml"], out: str | Path | None = None
) -> Path:
    """Write the plan of a finished run as GeoJSON or KML (``hapsplan export``).

    Parameters
    ----------
    run_dir : str or Path
        A run folder written by ``hapsplan run`` (any version that wrote ``summary.json``
        with ``by_count``, and ``config.toml``).
    fmt : {"geojson", "kml"}
        The format.
    out : str or Path, optional
        Target file (default ``run_dir/plan.geojson`` or ``run_dir/plan.kml``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        For an unknown format, a folder that is not a finished run, or one whose
        configuration no longer builds its scenario; nothing is written then.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; the formats are geojson and kml")
    name, text = FORMATS[fmt]
    plan = plan_from_run(run_dir)
    path = Path(out) if out is not None else Path(run_dir) / name
    rundir.atomic_write_text(path, text(plan), durable=False)
    return path
