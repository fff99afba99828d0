"""The plan of a run as plain geodetic data: what ``plan.geojson`` and ``plan.kml`` show.

A :class:`Plan` holds, in geodetic coordinates (latitude [deg], longitude [deg],
ellipsoidal height [m]), the best HAPS configuration the run found for each HAPS count, the
receivers with their 3D CRLB for each count (count 0: satellites only), the region of
interest and the outline of the feasible HAPS region (paper Sec. II). It is built from the
scenario of a run and its summary (:func:`plan_from_scenario`, at the end of a run) or from
a run folder written before (:func:`plan_from_run`, which rebuilds the scenario from
``config.toml``; nothing is re-optimised).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hapsplan import rundir

if TYPE_CHECKING:
    from hapsplan.region import HapsRegion
    from hapsplan.scenario import Scenario

__all__ = ["Plan", "feasible_outline_lla", "plan_from_run", "plan_from_scenario"]

#: Azimuths of the feasible region's outline (one vertex per degree).
OUTLINE_VERTICES = 360


@dataclass(frozen=True)
class Plan:
    """A run's plan in geodetic coordinates.

    Attributes
    ----------
    haps_lla_by_count : dict of int to (K, 3) float
        The best configuration of each HAPS count ``K`` in the final population: latitude
        [deg], longitude [deg], ellipsoidal height [m] of each HAPS (``summary.json``
        ``by_count``).
    best_count : int
        The HAPS count of the run's chosen plan.
    receivers_lla : (N, 3) float
        Receiver positions (deg, deg, m).
    crlb_m_by_count : dict of int to (N,) float
        3D CRLB of each receiver [m] with the best configuration of each count; count 0 is
        satellites only. ``inf`` where a receiver is unobservable.
    mean_crlb_m_by_count : dict of int to float
        Mean over receivers of ``crlb_m_by_count`` [m] (with one epoch, the run's objective
        of each count's configuration).
    roi_lla : (V, 2) float
        Region of interest vertices: latitude [deg], longitude [deg].
    outline_lla : (M, 3) float
        Outline of the feasible region: the edge of its upper altitude shell (the widest
        part of the region, paper Sec. II), latitude [deg], longitude [deg], height [m].
    region_center_lla : (3,) float
        The region centre ``p_c`` (deg, deg, m).
    alt_min_m, alt_max_m, min_elevation_deg : float
        The feasible region's altitude band [m] and minimum elevation [deg].
    threshold_m : float
        The CRLB threshold tau [m].
    """

    haps_lla_by_count: dict[int, NDArray[np.float64]]
    best_count: int
    receivers_lla: NDArray[np.float64]
    crlb_m_by_count: dict[int, NDArray[np.float64]]
    mean_crlb_m_by_count: dict[int, float]
    roi_lla: NDArray[np.float64]
    outline_lla: NDArray[np.float64]
    region_center_lla: NDArray[np.float64]
    alt_min_m: float
    alt_max_m: float
    min_elevation_deg: float
    threshold_m: float

    @property
    def counts(self) -> list[int]:
        """The counts with receiver bounds, ascending (0 first: satellites only)."""
        return sorted(self.crlb_m_by_count)


def feasible_outline_lla(region: HapsRegion, n: int = OUTLINE_VERTICES) -> NDArray[np.float64]:
    """Outline of the feasible region: its upper edge curve, ``(n, 3)`` (deg, deg, m).

    The horizontal extent of the region is largest on the upper altitude shell, where it
    meets the minimum-elevation cone (:meth:`hapsplan.region.HapsRegion.edge_point_enu_m`),
    so that edge curve, at ``n`` azimuths from north clockwise, is the region's outline in
    plan view.
    """
    azimuth_deg = np.linspace(0.0, 360.0, n, endpoint=False)
    enu = region.edge_point_enu_m(azimuth_deg, np.full(n, region.alt_max_m))
    return region.to_lla(enu)


def _haps_lla(entries: Any) -> NDArray[np.float64]:
    return np.array(
        [[h["lat_deg"], h["lon_deg"], h["alt_m"]] for h in entries], dtype=float
    ).reshape(-1, 3)


def plan_from_scenario(scenario: Scenario, summary: Mapping[str, Any]) -> Plan:
    """The plan of a run: its scenario and its ``summary.json`` contents.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (receivers, region, city frame).
    summary : mapping
        The run's summary (``by_count``, ``best``, ``threshold_m``).

    Returns
    -------
    Plan
        Receiver bounds are computed with :meth:`Scenario.crlb_m` for each count's
        configuration.
    """
    haps = {int(k): _haps_lla(v["haps"]) for k, v in summary["by_count"].items()}
    crlb = {0: np.asarray(scenario.satellite_only_crlb_m, dtype=float)}
    for count, lla in sorted(haps.items()):
        crlb[count] = np.asarray(scenario.crlb_m(lla), dtype=float)
    region = scenario.region
    return Plan(
        haps_lla_by_count=dict(sorted(haps.items())),
        best_count=int(summary["best"]["count"]),
        receivers_lla=np.asarray(scenario.receivers_lla, dtype=float),
        crlb_m_by_count=crlb,
        mean_crlb_m_by_count={k: float(np.mean(v)) for k, v in crlb.items()},
        roi_lla=np.asarray(scenario.provenance.get("roi_lla"), dtype=float).reshape(-1, 2),
        outline_lla=feasible_outline_lla(region),
        region_center_lla=np.asarray(region.center_lla, dtype=float),
        alt_min_m=region.alt_min_m,
        alt_max_m=region.alt_max_m,
        min_elevation_deg=region.min_elevation_deg,
        threshold_m=rundir.summary_float(summary["threshold_m"]),
    )


def plan_from_run(run_dir: str | Path) -> Plan:
    """The plan of a run folder written before: ``summary.json`` and a rebuilt scenario.

    Parameters
    ----------
    run_dir : str or Path
        A finished run folder (``summary.json`` and ``config.toml``).

    Returns
    -------
    Plan

    Raises
    ------
    ValueError
        When the folder is not a finished run, or its configuration no longer builds the
        run's scenario (another region centre or number of receivers).
    """
    from hapsplan.config import load_config
    from hapsplan.scenario import Scenario

    run_dir = rundir.finished_run(run_dir)
    try:
        summary = rundir.read_summary(run_dir / rundir.SUMMARY)
        settings = summary["settings"]
        summary["by_count"], summary["best"]["count"], summary["threshold_m"]  # noqa: B018
    except (ValueError, KeyError, TypeError):
        raise ValueError(
            f"{run_dir / rundir.SUMMARY} is not the summary of a finished hapsplan run"
        ) from None
    scenario = Scenario.from_config(load_config(run_dir / rundir.CONFIG))
    center = settings.get("region_center_lla")
    if center is not None and not np.allclose(scenario.region.center_lla, center, atol=1e-9):
        raise ValueError(
            f"{run_dir / rundir.CONFIG} no longer builds the run's scenario: its region centre "
            "differs from the one in summary.json (has an input file changed?)"
        )
    n_rx = settings.get("receivers", {}).get("count")
    if n_rx is not None and int(n_rx) != scenario.n_receivers:
        raise ValueError(
            f"{run_dir / rundir.CONFIG} no longer builds the run's scenario: it gives "
            f"{scenario.n_receivers} receivers, summary.json {n_rx} (has an input file changed?)"
        )
    return plan_from_scenario(scenario, summary)
