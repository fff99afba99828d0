"""The scenario: city, receivers, epoch(s), satellites, error models and the HAPS region.

A :class:`Scenario` evaluates the paper's objective, the average over receivers of the
3D CRLB ``sqrt(tr [I^-1]_{1:3,1:3})`` (paper eq. (1)), for one or many HAPS configurations.

What is computed once, when the scenario is built:

* each receiver's satellite links: the elevation mask from the receiver's own geodetic up,
  the LOS/NLOS verdict by ray casting through the city mesh, and the ten-number Fisher
  summary of the satellites (:func:`hapsplan.crlb.fisher_sums`), per epoch;
* the affine map from the HAPS-region frame (ENU about the region centre ``p_c``) to the
  city frame, and each receiver's up vector in the city frame.

What is computed per HAPS candidate batch: the links of the active HAPS slots only, one ray
per link above the receiver's elevation mask from a HAPS position the scenario has not seen
before (a link's verdict depends only on its two ends, and the optimiser's children keep
many of their parents' HAPS, so the verdicts of a known position are reused; the new rays of
a batch go to the engine in one call), the HAPS Fisher summaries, and the closed-form CRLB
of satellites plus HAPS. HAPS are quasi-stationary, so their LOS is computed once and
reused for every epoch of a multi-epoch scenario. Every value is the one of the plain
formula over all slots, bit for bit (``tests/test_fast_paths.py``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property, partial
from itertools import repeat
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan import achievable, geodesy, receivers
from hapsplan.build import scenario_parts
from hapsplan.config import RunConfig, load_config
from hapsplan.crlb import (
    crlb_3d_from_planes,
    crlb_3d_from_sums,
    fisher_sums,
    fisher_terms,
    sum_in_numpy_order,
)
from hapsplan.errors import PAPER_TABLE_I, LinkErrorModels
from hapsplan.visibility import los_segments, split_over_threads

if TYPE_CHECKING:
    from hapsplan.city import City
    from hapsplan.orbits import Constellation, SatelliteSet
    from hapsplan.region import HapsRegion

__all__ = ["EvaluationResult", "Scenario", "TimeAggregate"]

TimeAggregate = Literal["mean", "max", "p95"]

#: Candidates x receivers x HAPS links evaluated per chunk (bounds the memory of a batch).
_LINKS_PER_CHUNK = 400_000
#: Batches with at least this many candidate x receiver x HAPS links are split over threads
#: by candidates (about 40 default candidates); smaller ones split only their rays, since the
#: GIL hand-offs of short numpy operations on two threads cost more than they save.
_PARALLEL_MIN_LINKS = 32_768
#: Chunks of candidates per thread when a batch is split (balances their ray costs).
_CHUNKS_PER_THREAD = 2
#: Objective values a scenario remembers (about 300 bytes each).
_MEMO_MAX = 65_536
#: Bytes of HAPS LOS verdicts a scenario remembers (one byte per receiver and HAPS position).
_LOS_CACHE_BYTES = 1 << 25


def _norm_last_axis(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.linalg.norm(d, axis=-1)`` of 3-vectors, bit for bit, without its temporaries.

    numpy's norm is ``sqrt(add.reduce(d * d, axis=-1))`` and its reduction of three terms adds
    left to right, so ``sqrt((x*x + y*y) + z*z)`` is the same number; elementwise on strided
    views it skips the conjugate copy and the short per-row reduction
    (``tests/test_fast_paths.py`` checks it against ``np.linalg.norm``).
    """
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.sqrt((x * x + y * y) + z * z)


def _drop_oldest(memo: dict, limit: int) -> None:
    """Remove the oldest entries (dicts keep insertion order) until ``limit`` are left."""
    while len(memo) > limit:
        del memo[next(iter(memo))]


def _row_keys(*arrays: NDArray[Any]) -> list[bytes]:
    """``[a[i].tobytes() + b[i].tobytes() + ... for i]`` of arrays with one first axis, at once.

    The rows' bytes in C order, concatenated, as dictionary keys of a memo.
    """
    n = len(arrays[0])
    if n == 0:
        return []
    flat = np.concatenate(
        [np.ascontiguousarray(a).reshape(n, -1).view(np.uint8) for a in arrays], axis=1
    )
    if flat.shape[1] == 0:
        return [b""] * n
    return flat.view(np.dtype((np.void, flat.shape[1]))).ravel().tolist()


def _utc_text(epoch: datetime) -> str:
    return epoch.isoformat().replace("+00:00", "Z")


@dataclass(frozen=True)
class EvaluationResult:
    """What ``hapsplan evaluate`` reports of a scenario, satellite-only and with given HAPS.

    :meth:`to_dict` is the ``hapsplan evaluate --json`` object, key for key.

    Attributes
    ----------
    epochs_utc : tuple of str
        The epochs, ISO 8601 in UTC with a ``Z``; the first is ``epoch_utc`` of the JSON.
    city, orbits : str or None
        Where the city model and the orbits came from.
    constellation : list of str or None
        The GNSS systems used.
    region_center_lla : (3,) list of float
        The region centre ``p_c``: latitude [deg], longitude [deg], height [m].
    roi_lla : list of [lat, lon] or None
        The region of interest [deg].
    roi_area_m2 : float or None
        Area of the region of interest [m^2] (shown by the CLI; not part of the JSON).
    receivers : int
        Number of receivers.
    receivers_source : str or None
        How the receivers were made (sampled with a seed, or a CSV file).
    elevation_mask_deg : float
        The elevation mask [deg].
    los_share : float
        Share of receiver-satellite links above the mask that are line of sight.
    satellite_links : int
        Receiver-satellite links above the mask, over all epochs.
    satellite_only_mean_crlb_m : float
        Mean 3D CRLB over receivers with satellites only [m] (``inf`` if any is unobservable).
    satellite_only_unobservable_receivers : int
        Receivers whose satellite-only CRLB is infinite.
    satellites : list of dict
        Satellites above the mask from the region centre
        (:meth:`Scenario.region_center_satellites`).
    haps : list of dict or None
        The evaluated HAPS (``lat_deg``, ``lon_deg``, ``alt_m``), or ``None`` for none given.
    with_haps_mean_crlb_m : float or None
        Mean 3D CRLB over receivers with satellites and those HAPS [m].
    with_haps_unobservable_receivers : int or None
        Receivers whose CRLB with the HAPS is still infinite.
    city_load : dict or None
        The city's load report (:meth:`hapsplan.city.LoadReport.to_dict`): buildings
        loaded, where their heights came from, skipped per reason, and a warning line.
    satellite_only_achievable, with_haps_achievable : dict or None
        Beside the bound (``docs/achievable.md``): ``mean_wls_rms_m`` (the mean-corrected
        WLS, eq. (2)), ``mean_naive_rms_m`` and ``mean_naive_bias_m`` (a receiver that
        weights links by their nominal LOS variance and ignores NLOS means, eq. (3)), means
        over receivers [m]; the HAPS one only when HAPS were given.
    clocks : int
        Receiver clocks estimated (one per GNSS system in use, and one for HAPS with a time
        of their own; 1 with one shared clock).
    """

    epochs_utc: tuple[str, ...]
    city: str | None
    orbits: str | None
    constellation: list[str] | None
    region_center_lla: list[float]
    roi_lla: list[list[float]] | None
    roi_area_m2: float | None
    receivers: int
    receivers_source: str | None
    elevation_mask_deg: float
    los_share: float
    satellite_links: int
    satellite_only_mean_crlb_m: float
    satellite_only_unobservable_receivers: int
    satellites: list[dict[str, Any]]
    haps: list[dict[str, float]] | None = None
    with_haps_mean_crlb_m: float | None = None
    with_haps_unobservable_receivers: int | None = None
    city_load: dict[str, Any] | None = None
    satellite_only_achievable: dict[str, float] | None = None
    with_haps_achievable: dict[str, float] | None = None
    clocks: int = 1

    def to_dict(self) -> dict[str, Any]:
        """The ``hapsplan evaluate --json`` object (the HAPS keys only when HAPS were given)."""
        out = {
            "epoch_utc": self.epochs_utc[0],
            "epochs_utc": list(self.epochs_utc),
            "city": self.city,
            "city_load": self.city_load,
            "orbits": self.orbits,
            "constellation": self.constellation,
            "region_center_lla": self.region_center_lla,
            "roi_lla": self.roi_lla,
            "receivers": self.receivers,
            "receivers_source": self.receivers_source,
            "elevation_mask_deg": self.elevation_mask_deg,
            "los_share": self.los_share,
            "satellite_links": self.satellite_links,
            "satellite_only_mean_crlb_m": self.satellite_only_mean_crlb_m,
            "satellite_only_unobservable_receivers": self.satellite_only_unobservable_receivers,
            "satellites": self.satellites,
            "clocks": self.clocks,
        }
        for key, value in (self.satellite_only_achievable or {}).items():
            out[f"satellite_only_{key}"] = value
        if self.haps is not None:
            out["haps"] = self.haps
            out["with_haps_mean_crlb_m"] = self.with_haps_mean_crlb_m
            out["with_haps_unobservable_receivers"] = self.with_haps_unobservable_receivers
            for key, value in (self.with_haps_achievable or {}).items():
                out[f"with_haps_{key}"] = value
        return out


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything needed to evaluate the average 3D CRLB of a HAPS configuration.

    Parameters
    ----------
    city : City
        Buildings, in the ENU frame of ``city.origin_lla``.
    receivers_enu_m : (N, 3) float
        Receiver antenna positions in the city frame [m].
    satellites : sequence of SatelliteSet
        GNSS satellites at each epoch (one entry for the paper's single-epoch problem).
    region : HapsRegion
        The feasible HAPS region; its centre ``p_c`` defines the HAPS frame.
    satellite_errors, haps_errors : LinkErrorModels
        LOS and NLOS pseudorange error models (default: the paper's Table I).
    elevation_mask_deg : float
        Elevation mask for satellites and HAPS alike, from each receiver [deg].
    time_aggregate : {"mean", "max", "p95"}
        How a multi-epoch objective combines the per-epoch average CRLBs.
    provenance : dict
        What the scenario was built from (city source, orbit source, seeds, ...), for reports.
    clock_per_system : bool
        One receiver clock per GNSS system in use (``docs/achievable.md`` Sec. 1); ``False``
        gives every system one shared clock. With one system both are the paper's model.
    haps_time_reference : str
        The system whose time the HAPS keep (``"GPS"``, ``"GAL"``, ``"BDS"``, ``"GLO"``), so
        their links share that system's clock; ``"own"``: the HAPS keep a time of their own
        and the receiver estimates one more clock for them. A system no satellite has counts
        as a time of its own. Only with ``clock_per_system``.
    """

    city: City
    receivers_enu_m: NDArray[np.float64]
    satellites: tuple[SatelliteSet, ...]
    region: HapsRegion
    satellite_errors: LinkErrorModels = PAPER_TABLE_I["satellite"]
    haps_errors: LinkErrorModels = PAPER_TABLE_I["haps"]
    elevation_mask_deg: float = 10.0
    time_aggregate: TimeAggregate = "mean"
    provenance: dict[str, Any] = field(default_factory=dict)
    clock_per_system: bool = True
    haps_time_reference: str = "GPS"

    def __post_init__(self) -> None:
        rx = np.array(self.receivers_enu_m, dtype=float, copy=True)
        if rx.ndim != 2 or rx.shape[1] != 3 or rx.shape[0] == 0:
            raise ValueError(f"receivers_enu_m must be a non-empty (N, 3) array, got {rx.shape}")
        if not np.all(np.isfinite(rx)):
            raise ValueError("receivers_enu_m contains non-finite coordinates")
        rx.setflags(write=False)
        object.__setattr__(self, "receivers_enu_m", rx)
        sats = tuple(self.satellites) if isinstance(self.satellites, Sequence) else None
        if not sats:
            raise ValueError("a scenario needs satellites for at least one epoch")
        object.__setattr__(self, "satellites", sats)
        if self.time_aggregate not in ("mean", "max", "p95"):
            raise ValueError(
                f"time_aggregate must be 'mean', 'max' or 'p95', got {self.time_aggregate!r}"
            )
        if self.haps_time_reference not in ("GPS", "GAL", "BDS", "GLO", "own"):
            raise ValueError(
                "haps_time_reference must be 'GPS', 'GAL', 'BDS', 'GLO' or 'own', "
                f"got {self.haps_time_reference!r}"
            )

    # ----------------------------------------------------------------- constructors
    @classmethod
    def wall_street(cls, **overrides: Any) -> Scenario:
        """The embedded default: the paper's Wall Street experiment.

        Parameters
        ----------
        **overrides
            Nested configuration overrides, e.g. ``receivers={"count": 50}``.
        """
        return cls.from_config(RunConfig.model_validate(overrides))

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Build a scenario from a hapsplan TOML configuration file."""
        return cls.from_config(load_config(path))

    @classmethod
    def from_config(
        cls,
        config: RunConfig,
        *,
        city: City | None = None,
        constellation: Constellation | None = None,
    ) -> Scenario:
        """Build a scenario from a validated :class:`hapsplan.config.RunConfig`.

        Parameters
        ----------
        config : RunConfig
            The validated configuration.
        city : City, optional
            The city ``config.city`` names, already loaded
            (:func:`hapsplan.build.load_city`); a sweep worker passes the one it keeps.
        constellation : Constellation, optional
            The orbits ``config.orbits`` names, already loaded
            (:func:`hapsplan.build.load_orbits`).

        Returns
        -------
        Scenario
            The same scenario, bit for bit, whether or not ``city`` and ``constellation``
            are given.
        """
        return cls(**scenario_parts(config, city=city, constellation=constellation))

    # ----------------------------------------------------------------- geometry
    @property
    def epochs_utc(self) -> tuple[datetime, ...]:
        """Epoch of each satellite set."""
        return tuple(s.epoch_utc for s in self.satellites)

    @property
    def n_receivers(self) -> int:
        """Number of receivers."""
        return int(self.receivers_enu_m.shape[0])

    @cached_property
    def receivers_ecef_m(self) -> NDArray[np.float64]:
        """Receiver positions, ECEF [m], (N, 3)."""
        return geodesy.enu_to_ecef(self.receivers_enu_m, self.city.origin_lla)

    @cached_property
    def receivers_lla(self) -> NDArray[np.float64]:
        """Receiver positions: latitude [deg], longitude [deg], height [m], (N, 3)."""
        return geodesy.ecef_to_lla(self.receivers_ecef_m)

    @cached_property
    def _receiver_up_city(self) -> NDArray[np.float64]:
        # each receiver's geodetic up, expressed in the city ENU frame, (N, 3)
        up_ecef = geodesy.enu_rotation(self.receivers_lla[:, 0], self.receivers_lla[:, 1])[:, 2]
        rot_city = geodesy.enu_rotation(self.city.origin_lla[0], self.city.origin_lla[1])
        return up_ecef @ rot_city.T

    @cached_property
    def _region_to_city(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        # affine map x_city = x_region @ M + t (both ENU frames are rigid motions of ECEF)
        rot_region = geodesy.enu_rotation(self.region.center_lla[0], self.region.center_lla[1])
        rot_city = geodesy.enu_rotation(self.city.origin_lla[0], self.city.origin_lla[1])
        matrix = rot_region @ rot_city.T
        offset = geodesy.ecef_to_enu(
            geodesy.lla_to_ecef(self.region.center_lla), self.city.origin_lla
        )
        return matrix, offset

    def region_to_city_enu(self, enu_region_m: ArrayLike) -> NDArray[np.float64]:
        """Map positions from the HAPS-region ENU frame to the city ENU frame [m]."""
        matrix, offset = self._region_to_city
        return np.asarray(enu_region_m, dtype=float) @ matrix + offset

    def haps_lla_to_region_enu(self, haps_lla: ArrayLike) -> NDArray[np.float64]:
        """HAPS geodetic positions (deg, deg, m) to the region ENU frame [m]."""
        return geodesy.lla_to_enu(haps_lla, self.region.center_lla)

    # ----------------------------------------------------------------- satellites
    @cached_property
    def satellite_links(self) -> tuple[dict[str, NDArray], ...]:
        """Per epoch: satellite visibility, LOS and Fisher summaries of every receiver.

        Each entry has ``visible`` (N, M) bool (above the elevation mask), ``los`` (N, M)
        bool (line of sight, only meaningful where visible), ``elevation_deg`` and
        ``azimuth_deg`` (N, M), ``sums`` (N, 10) (one shared clock), ``n_links`` (N,) and
        ``unit`` (N, M, 3) receiver-to-satellite unit vectors in the city frame.
        """
        out = []
        rx_ecef = self.receivers_ecef_m
        for sats in self.satellites:
            angles = geodesy.look_angles(rx_ecef, sats.ecef_m)  # (N, M, 3)
            sat_city = geodesy.ecef_to_enu(sats.ecef_m, self.city.origin_lla)
            d = sat_city[None, :, :] - self.receivers_enu_m[:, None, :]
            u = d / np.linalg.norm(d, axis=-1, keepdims=True)
            # each receiver's own up, the rule shared with the HAPS links (docs/theory.md §2)
            visible = geodesy.above_elevation_mask(
                u, self._receiver_up_city, self.elevation_mask_deg
            )
            los = np.zeros_like(visible)
            rows, cols = np.nonzero(visible)
            if rows.size:
                los[rows, cols] = self.city.los_pairs(self.receivers_enu_m[rows], sat_city[cols])
            psi = np.where(
                visible,
                np.where(
                    los, self.satellite_errors.psi_los_per_m2, self.satellite_errors.psi_nlos_per_m2
                ),
                0.0,
            )
            out.append(
                {
                    "visible": visible,
                    "los": los & visible,
                    "azimuth_deg": angles[..., 0],
                    "elevation_deg": angles[..., 1],
                    "sums": fisher_sums(u, psi),
                    "n_links": visible.sum(axis=1),
                    "unit": u,
                }
            )
        return tuple(out)

    @cached_property
    def _satellite_sums(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        links = self.satellite_links
        return (
            np.stack([lk["sums"] for lk in links]),  # (E, N, 10)
            np.stack([lk["n_links"] for lk in links]),  # (E, N)
        )

    @cached_property
    def clock_groups(self) -> tuple[tuple[NDArray[np.int64], ...], int, int]:
        """The receiver clocks: each satellite's and the HAPS' clock, and how many there are.

        Returns
        -------
        tuple
            ``(satellite_clock, haps_clock, n_clocks)``: per epoch an (M,) int array of each
            satellite's clock index, the HAPS' clock index, and the number of clocks ``S``.
            With ``clock_per_system`` the systems get indices in the order GPS, GAL, BDS, GLO
            (those with a satellite), and the HAPS the index of ``haps_time_reference`` or,
            for ``"own"`` (or a reference no satellite has), the index ``S - 1`` of their own;
            without it every index is 0 (``docs/achievable.md`` Sec. 1).
        """
        if not self.clock_per_system:
            return tuple(np.zeros(len(s), np.int64) for s in self.satellites), 0, 1
        present = {sys for sats in self.satellites for sys in sats.systems}
        order = [sys for sys in ("GPS", "GAL", "BDS", "GLO") if sys in present]
        index = {sys: i for i, sys in enumerate(order)}
        sat_clock = tuple(
            np.array([index[sys] for sys in sats.systems], dtype=np.int64)
            for sats in self.satellites
        )
        if self.haps_time_reference in index:
            return sat_clock, index[self.haps_time_reference], max(len(order), 1)
        return sat_clock, len(order), len(order) + 1

    @cached_property
    def _link_moments(self) -> dict[str, tuple[float, float, float, float]]:
        # per source type: (LOS mean, LOS variance, NLOS mean, NLOS variance), from the
        # configured models (docs/achievable.md Sec. 2-3)
        out = {}
        for kind, models in (("satellite", self.satellite_errors), ("haps", self.haps_errors)):
            los_mean, los_var = achievable.error_moments(models.los)
            nlos_mean, nlos_var = achievable.error_moments(models.nlos)
            out[kind] = (los_mean, los_var, nlos_mean, nlos_var)
        return out

    def _link_weights(
        self, kind: str, visible: NDArray[np.bool_], los: NDArray[np.bool_], metric: str
    ) -> tuple[NDArray[np.float64], ...]:
        """Per-link weights of a metric: ``psi`` (crlb), ``1 / V`` (wls), or the naive
        receiver's ``(w, w mu, V w^2)`` with ``w`` the source type's nominal LOS ``1 / V``."""
        los_mean, los_var, nlos_mean, nlos_var = self._link_moments[kind]
        if metric == "crlb":
            models = self.satellite_errors if kind == "satellite" else self.haps_errors
            psi = np.where(los, models.psi_los_per_m2, models.psi_nlos_per_m2)
            return (np.where(visible, psi, 0.0),)
        if metric == "wls":
            return (np.where(visible, np.where(los, 1.0 / los_var, 1.0 / nlos_var), 0.0),)
        w = np.where(visible, 1.0 / los_var, 0.0)
        mean = np.where(los, los_mean, nlos_mean)
        var = np.where(los, los_var, nlos_var)
        return w, mean, var * w * w

    def _system_sums(
        self,
        unit: NDArray[np.float64],
        visible: NDArray[np.bool_],
        los: NDArray[np.bool_],
        clock: ArrayLike,
        kind: str,
        metric: str,
    ) -> tuple[NDArray[np.float64], ...]:
        """Per-clock link summaries of a metric: (..., S, 10) sums and, for the naive
        receiver, also its (..., S, 4) bias sums and (..., S, 10) variance sums."""
        n_clocks = self.clock_groups[2]
        weights = self._link_weights(kind, visible, los, metric)
        clock = np.broadcast_to(np.asarray(clock, dtype=np.int64), visible.shape)
        sums = achievable.system_fisher_sums(unit, weights[0], clock, n_clocks)
        if metric != "naive":
            return (sums,)
        w, mean, var_w2 = weights
        return (
            sums,
            achievable.system_bias_sums(unit, w, mean, clock, n_clocks),
            achievable.system_fisher_sums(unit, var_w2, clock, n_clocks),
        )

    @cached_property
    def _satellite_system_sums(self) -> dict[str, tuple[NDArray[np.float64], ...]]:
        # metric -> per-clock satellite summaries stacked over epochs, (E, N, S, .)
        sat_clock = self.clock_groups[0]
        out = {}
        for metric in ("crlb", "wls", "naive"):
            per_epoch = [
                self._system_sums(
                    lk["unit"], lk["visible"], lk["los"], sat_clock[e][None, :], "satellite", metric
                )
                for e, lk in enumerate(self.satellite_links)
            ]
            out[metric] = tuple(np.stack(parts) for parts in zip(*per_epoch, strict=True))
        return out

    def satellite_los_share(self) -> float:
        """Share of receiver-satellite links above the mask that are line of sight."""
        visible = sum(int(lk["visible"].sum()) for lk in self.satellite_links)
        los = sum(int(lk["los"].sum()) for lk in self.satellite_links)
        return los / visible if visible else float("nan")

    # ----------------------------------------------------------------- evaluation
    def haps_links(
        self, haps_enu_m: ArrayLike, active: ArrayLike | None = None
    ) -> dict[str, NDArray]:
        """Visibility and LOS of HAPS links for a batch of configurations.

        Parameters
        ----------
        haps_enu_m : (C, K, 3) float
            HAPS positions in the region ENU frame [m].
        active : (C, K) bool, optional
            Which slots hold a HAPS (default: all).

        Returns
        -------
        dict
            ``unit`` (C, N, K, 3) receiver-to-HAPS unit vectors in the city frame,
            ``visible`` (C, N, K) above the receiver's elevation mask and active,
            ``los`` (C, N, K) line of sight (False where not visible).
        """
        haps = np.asarray(haps_enu_m, dtype=float)
        if haps.ndim != 3 or haps.shape[-1] != 3:
            raise ValueError(f"haps_enu_m must be (C, K, 3), got {haps.shape}")
        n_cand, n_slots = haps.shape[:2]
        act = np.ones((n_cand, n_slots), bool) if active is None else np.asarray(active, bool)
        haps_city = self.region_to_city_enu(haps)  # (C, K, 3)
        rx = self.receivers_enu_m
        # Receiver-to-HAPS vectors, ranges and unit vectors coordinate by coordinate ((C, N, K)
        # arrays, no slow length-3 inner axis): the same subtractions, _norm_last_axis and
        # divisions, so the same floats.
        d = [haps_city[:, None, :, k] - rx[None, :, None, k] for k in range(3)]  # 3 x (C, N, K)
        rng = np.sqrt((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2])
        den = np.where(rng > 0, rng, 1.0)
        unit = np.empty((n_cand, rx.shape[0], n_slots, 3))
        for k in range(3):
            np.divide(d[k], den, out=unit[..., k])
        visible = (
            geodesy.above_elevation_mask(unit, self._receiver_up_city, self.elevation_mask_deg)
            & act[:, None, :]
        )
        los = np.zeros(visible.shape, dtype=bool)
        cand, slot = np.nonzero(act)
        if cand.size:
            los[cand, :, slot] = self._haps_los(haps_city[cand, slot], visible[cand, :, slot])
        return {"unit": unit, "visible": visible, "los": los}

    @cached_property
    def _los_cache(self) -> tuple[dict[bytes, bytes], threading.Lock]:
        # HAPS position in the city frame (3 float64, as bytes) -> the (N,) LOS verdicts of
        # its links to the receivers (False where below the mask), as bytes; and its lock
        return {}, threading.Lock()

    def _haps_los(self, pos: NDArray[np.float64], visible: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(A, N) LOS of the links from each receiver to HAPS at ``pos`` (A, 3), city frame.

        Only links where ``visible`` (A, N) are cast, and only for positions this scenario has
        not seen: a link's verdict depends on nothing but its two ends, so the verdicts of a
        position (the optimiser keeps many HAPS of the parents in the children) are those it
        had before, bit for bit. The new positions of a batch go to the engine in one call.
        """
        n_rows, n_rx = visible.shape
        cache, lock = self._los_cache
        keys = _row_keys(pos)
        rows = list(map(cache.get, keys))
        los = np.zeros((n_rows, n_rx), dtype=bool)
        known_rows = [a for a, row in enumerate(rows) if row is not None]
        if known_rows:
            known = b"".join([rows[a] for a in known_rows])
            los[known_rows] = np.frombuffer(known, dtype=bool).reshape(-1, n_rx)
        first: dict[bytes, int] = {}  # a position's first row among the unknown ones
        repeats = []
        for a in range(n_rows) if len(known_rows) < n_rows else ():
            if rows[a] is None and first.setdefault(keys[a], a) != a:
                repeats.append(a)
        new_rows = list(first.values())
        if new_rows:
            new = np.array(new_rows)
            fresh = np.zeros((len(new), n_rx), dtype=bool)
            flat = np.flatnonzero(visible[new])  # the links to cast, row by row
            if flat.size:
                row_of, rx_index = np.divmod(flat, n_rx)
                # the rays of City.los_pairs(rx, src) from src - rx (visibility.los_segments)
                rx = np.take(self.receivers_enu_m, rx_index, axis=0)
                fresh.reshape(-1)[flat] = los_segments(
                    self.city.engine, rx, np.take(pos, new[row_of], axis=0) - rx
                )
                los[new] = fresh
            limit = max(1024, min(_MEMO_MAX, _LOS_CACHE_BYTES // max(n_rx, 1)))
            fresh_bytes = fresh.tobytes()
            with lock:
                cache.update(
                    zip(
                        [keys[a] for a in new_rows],
                        [fresh_bytes[i : i + n_rx] for i in range(0, len(fresh_bytes), n_rx)],
                        strict=True,
                    )
                )
                _drop_oldest(cache, limit)
        if repeats:
            los[repeats] = los[[first[keys[a]] for a in repeats]]
        return los

    @cached_property
    def _slot_frames(self) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        # receivers and their ups coordinate by coordinate, (3, N) each, and sin(mask)
        return (
            np.ascontiguousarray(self.receivers_enu_m.T),
            np.ascontiguousarray(self._receiver_up_city.T),
            float(np.sin(np.radians(self.elevation_mask_deg))),
        )

    @cached_property
    def _satellite_planes(self) -> NDArray[np.float64]:
        # the satellites' Fisher summaries as (E, 10, N) planes
        return np.ascontiguousarray(np.moveaxis(self._satellite_sums[0], -1, 1))

    def _haps_sums_planes(
        self, haps: NDArray[np.float64], act: NDArray[np.bool_] | None
    ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
        """The Fisher summaries of the HAPS links of a chunk, for its active slots only.

        Returns ``(10, C, N)`` planes and ``(C, N)`` counts of visible links with the
        candidates in the order ``order`` (C,), which groups them by active-slot pattern:
        the numbers of ``fisher_sums(haps_links(...)["unit"], psi)`` and
        ``haps_links(...)["visible"].sum(-1)`` for candidates ``order``, bit for bit. Each
        link gets the same elementwise operations (ranges, unit vectors, ``sin(el)``, the
        terms of :func:`hapsplan.crlb.fisher_terms`), and each candidate's terms are added
        over its K slots in numpy's order with its inactive slots left out
        (:func:`hapsplan.crlb.sum_in_numpy_order`), where the full batch adds their
        ``psi = 0`` terms, zeros that change no sum (``tests/test_fast_paths.py``).
        """
        n_cand, n_slots = haps.shape[:2]
        rx_t, up_t, sin_mask = self._slot_frames
        n_rx = rx_t.shape[1]
        if act is None:
            act = np.ones((n_cand, n_slots), dtype=bool)
        # candidates grouped by pattern of active slots (contiguous rows of each group below)
        code = np.zeros(n_cand, dtype=np.int64)
        for k in range(n_slots):
            code = code * 2 + act[:, k]
        order = np.argsort(code, kind="stable")
        code, act = code[order], act[order]
        cand, slot = np.nonzero(act)
        pos = self.region_to_city_enu(haps)[order[cand], slot]  # (A, 3), as in haps_links
        d = pos.T[:, :, None] - rx_t[:, None, :]  # (3, A, N)
        rng = np.sqrt((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2])
        unit = d / np.where(rng > 0, rng, 1.0)
        visible = geodesy.sin_elevation(*unit, *up_t) >= sin_mask
        los = self._haps_los(pos, visible)
        psi = np.where(
            visible,
            np.where(los, self.haps_errors.psi_los_per_m2, self.haps_errors.psi_nlos_per_m2),
            0.0,
        )
        terms = np.empty((10,) + psi.shape)  # (10, A, N)
        fisher_terms(*unit, psi, out=terms)
        planes = np.zeros((10, n_cand, n_rx))
        counts = np.zeros((n_cand, n_rx), dtype=np.int64)
        bounds = np.flatnonzero(np.diff(code, prepend=-1, append=-1))
        row = 0
        for g0, g1 in zip(bounds[:-1], bounds[1:], strict=True):
            slots = np.flatnonzero(act[g0])
            m = len(slots)
            if m == 0:
                continue
            rows = slice(row, row + (g1 - g0) * m)
            row = rows.stop
            group = terms[:, rows].reshape(10, g1 - g0, m, n_rx)
            parts: list[NDArray[np.float64] | None] = [None] * n_slots
            for i, k in enumerate(slots):
                parts[k] = group[:, :, i]
            planes[:, g0:g1] = sum_in_numpy_order(parts)
            counts[g0:g1] = visible[rows].reshape(g1 - g0, m, n_rx).sum(axis=1)
        return planes, counts, order

    def crlb_batch_m(
        self, haps_enu_m: ArrayLike, active: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Per-receiver 3D CRLB for a batch of HAPS configurations, at every epoch.

        Parameters
        ----------
        haps_enu_m : (C, K, 3) float
            HAPS positions in the region ENU frame [m]; ``K`` may be 0.
        active : (C, K) bool, optional
            Which slots hold a HAPS (default: all).

        Returns
        -------
        (E, C, N) float
            3D CRLB [m] per epoch, candidate and receiver (``inf`` where unobservable).
        """
        return self._batched(haps_enu_m, active, self._crlb_chunk, 1)[0]

    def wls_batch_m(
        self, haps_enu_m: ArrayLike, active: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Per-receiver RMS error of the mean-corrected WLS for a batch, at every epoch.

        The closed form of ``docs/achievable.md`` eq. (2), ``sqrt(tr [(H^T V^-1 H)^-1]_pos)``
        with ``V`` the LOS variance or NLOS mixture variance of each link and one clock per
        clock group (:attr:`clock_groups`); as cheap as :meth:`crlb_batch_m`.

        Parameters
        ----------
        haps_enu_m, active
            As in :meth:`crlb_batch_m`.

        Returns
        -------
        (E, C, N) float
            RMS 3D error [m] per epoch, candidate and receiver (``inf`` where unobservable).
        """
        return self._batched(haps_enu_m, active, partial(self._achievable_chunk, "wls"), 1)[0]

    def naive_batch_m(
        self, haps_enu_m: ArrayLike, active: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """RMS error and bias norm of the naive receiver for a batch, at every epoch.

        The naive receiver does not know which links are NLOS: it weights every link by its
        source type's nominal LOS ``1 / sigma^2`` and subtracts no error mean, so its position
        is biased by the NLOS means the clocks cannot absorb (``docs/achievable.md`` eq. (3)).

        Returns
        -------
        rms_m, bias_norm_m : (E, C, N) float
            RMS 3D error and norm of the position bias [m] (``inf`` where unobservable).
        """
        out = self._batched(haps_enu_m, active, partial(self._achievable_chunk, "naive"), 2)
        return out[0], out[1]

    def _batched(
        self,
        haps_enu_m: ArrayLike,
        active: ArrayLike | None,
        chunk_fn: Callable[..., NDArray[np.float64]],
        n_fields: int,
    ) -> NDArray[np.float64]:
        """(F, E, C, N) values of ``chunk_fn(haps, active) -> (F, E, c, N)`` over chunks of
        candidates, split over threads as the batch's size asks."""
        haps = np.asarray(haps_enu_m, dtype=float)
        if haps.ndim != 3 or haps.shape[-1] != 3:
            raise ValueError(f"haps_enu_m must be (C, K, 3), got {haps.shape}")
        act = None if active is None else np.asarray(active, bool)
        n_cand, n_slots = haps.shape[:2]
        out = np.empty((n_fields, len(self.satellites), n_cand, self.n_receivers))
        if n_cand == 0:
            return out
        # Cached geometry is built here, once, before any worker thread needs it.
        _ = self._satellite_sums, self._receiver_up_city, self._region_to_city
        _ = self.clock_groups, self._los_cache, self._slot_frames, self._satellite_planes
        # the plain CRLB (one clock): per-slot planes of the active slots only
        plain = chunk_fn == self._crlb_chunk and self.clock_groups[2] == 1  # bound methods: ==
        if not plain:
            _ = self._satellite_system_sums
        links_per_cand = self.n_receivers * max(n_slots, 1)
        step = max(1, _LINKS_PER_CHUNK // links_per_cand)
        n_chunks = -(-n_cand // step)
        # Geometry and Fisher sums of active slots only are a small share of the plain CRLB:
        # a chunk casts its new rays in one call, split over the threads there.
        threads = self.city.engine.n_threads if n_slots and not plain else 1
        if threads > 1 and n_cand * links_per_cand >= _PARALLEL_MIN_LINKS:
            # Candidates are independent: chunks of them run whole (geometry, rays, Fisher
            # sums, CRLB) on both cores; each chunk's rays are cast on its own thread.
            n_chunks = max(n_chunks, min(n_cand, threads * _CHUNKS_PER_THREAD))

        def work(chunks: slice) -> None:
            for k in range(chunks.start, chunks.stop):
                sl = slice(k * n_cand // n_chunks, (k + 1) * n_cand // n_chunks)
                out[:, :, sl] = chunk_fn(haps[sl], None if act is None else act[sl])

        split_over_threads(n_chunks, threads, work, n_chunks=n_chunks)
        return out

    def _crlb_chunk(
        self, haps: NDArray[np.float64], act: NDArray[np.bool_] | None
    ) -> NDArray[np.float64]:
        """(1, E, c, N) CRLB of a chunk of candidates (see :meth:`crlb_batch_m`)."""
        if self.clock_groups[2] > 1:
            return self._achievable_chunk("crlb", haps, act)
        sat_sums, sat_links = self._satellite_sums
        n_cand, n_slots = haps.shape[:2]
        if n_slots == 0:
            sums = np.zeros((n_cand, self.n_receivers, 10))
            n_haps = np.zeros((n_cand, self.n_receivers), int)
            crlb = crlb_3d_from_sums(
                sat_sums[:, None] + sums[None], sat_links[:, None] + n_haps[None]
            )
            return crlb[None]
        planes, n_haps, order = self._haps_sums_planes(haps, act)  # (10, c, N), (c, N), (c,)
        sat = self._satellite_planes  # (E, 10, N)
        total = [sat[:, j, None, :] + planes[j][None] for j in range(10)]  # 10 x (E, c, N)
        crlb = np.empty((1, len(sat), n_cand, self.n_receivers))
        crlb[0][:, order] = crlb_3d_from_planes(total, sat_links[:, None] + n_haps[None])
        return crlb

    def _achievable_chunk(
        self, metric: str, haps: NDArray[np.float64], act: NDArray[np.bool_] | None
    ) -> NDArray[np.float64]:
        """(F, E, c, N) of a chunk of candidates with one clock per clock group: the CRLB or
        the WLS RMS (F = 1), or the naive receiver's RMS and bias norm (F = 2)."""
        sat_parts = self._satellite_system_sums[metric]
        sat_links = self._satellite_sums[1]
        n_cand, n_slots = haps.shape[:2]
        n_rx = self.n_receivers
        if n_slots == 0:
            haps_parts = tuple(np.zeros((n_cand, n_rx) + p.shape[-2:]) for p in sat_parts)
            n_haps = np.zeros((n_cand, n_rx), int)
        else:
            links = self.haps_links(haps, act)
            haps_parts = self._system_sums(
                links["unit"], links["visible"], links["los"], self.clock_groups[1], "haps", metric
            )
            n_haps = links["visible"].sum(axis=-1)
        total = [sat[:, None] + hp[None] for sat, hp in zip(sat_parts, haps_parts, strict=True)]
        n_links = sat_links[:, None] + n_haps[None]
        if metric == "naive":
            err = achievable.naive_bias_from_sums(total[0], total[1], n_links, total[2])
            return np.stack([err.rms_m, err.bias_norm_m])
        return achievable.crlb_from_system_sums(total[0], n_links)[None]

    def aggregate_over_epochs(self, per_epoch: NDArray[np.float64]) -> NDArray[np.float64]:
        """Combine per-epoch values (axis 0) with the scenario's ``time_aggregate``."""
        if per_epoch.shape[0] == 1:
            return per_epoch[0]
        if self.time_aggregate == "mean":
            # epoch by epoch, so a candidate's value does not depend on its batch (memo)
            total = per_epoch[0].copy()
            for values in per_epoch[1:]:
                total += values
            return total / per_epoch.shape[0]
        if self.time_aggregate == "max":
            return per_epoch.max(axis=0)
        return np.percentile(per_epoch, 95, axis=0)

    def mean_crlb_m(
        self, haps_enu_m: ArrayLike, active: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """The optimisation objective: average 3D CRLB over receivers [m], per candidate.

        This is the optimiser's objective signature: ``haps_enu_m`` (C, K, 3) in the region
        frame and ``active`` (C, K). Over several epochs the per-epoch averages are combined
        with ``time_aggregate``.

        Candidates already evaluated by this scenario (the optimiser re-submits unchanged
        copies of its parents, about a quarter of the paper preset's evaluations) are answered
        from a memo: a candidate's value does not depend on the rest of its batch, so the
        result is the same, bit for bit (reductions run along each candidate's own axes,
        and :meth:`aggregate_over_epochs` adds epochs one by one).
        """
        return self._mean_objective(haps_enu_m, active, self.crlb_batch_m, self._objective_memo)

    def mean_wls_rms_m(
        self, haps_enu_m: ArrayLike, active: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """The ``"wls"`` objective: average RMS error of the mean-corrected WLS [m].

        The signature and the memo of :meth:`mean_crlb_m`, on :meth:`wls_batch_m`.
        """
        return self._mean_objective(haps_enu_m, active, self.wls_batch_m, self._wls_memo)

    def objective(self, metric: str = "crlb") -> Callable[..., NDArray[np.float64]]:
        """The optimiser's objective for ``[optimizer] metric``: ``"crlb"`` (the paper's
        average 3D CRLB, :meth:`mean_crlb_m`) or ``"wls"`` (:meth:`mean_wls_rms_m`)."""
        if metric == "crlb":
            return self.mean_crlb_m
        if metric == "wls":
            return self.mean_wls_rms_m
        raise ValueError(f"metric must be 'crlb' or 'wls', got {metric!r}")

    @cached_property
    def _wls_memo(self) -> dict[bytes, float]:
        return {}

    def _mean_objective(
        self,
        haps_enu_m: ArrayLike,
        active: ArrayLike | None,
        batch: Callable[..., NDArray[np.float64]],
        memo: dict[bytes, float],
    ) -> NDArray[np.float64]:
        haps = np.asarray(haps_enu_m, dtype=float)
        n_cand = haps.shape[0] if haps.ndim == 3 and haps.shape[-1] == 3 else 0
        act = np.ones(haps.shape[:2], bool) if active is None else np.asarray(active, bool)
        if n_cand == 0 or act.shape != haps.shape[:2]:
            return self.aggregate_over_epochs(batch(haps, active).mean(axis=-1))
        keys = _row_keys(haps, act)  # haps[c].tobytes() + act[c].tobytes()
        out = np.array(list(map(memo.get, keys, repeat(np.nan))), dtype=float)
        todo = np.flatnonzero(np.isnan(out))
        if todo.size:
            new = self.aggregate_over_epochs(batch(haps[todo], act[todo]).mean(axis=-1))
            out[todo] = new
            memo.update(zip([keys[c] for c in todo], new.tolist(), strict=True))
            _drop_oldest(memo, _MEMO_MAX)
        return out

    @cached_property
    def _objective_memo(self) -> dict[bytes, float]:
        # candidate (positions and active mask, as bytes) -> objective value [m]
        return {}

    def crlb_m(self, haps_lla: ArrayLike = ()) -> NDArray[np.float64]:
        """Per-receiver 3D CRLB [m] for one HAPS configuration.

        Parameters
        ----------
        haps_lla : (K, 3) float
            HAPS latitude [deg], longitude [deg], altitude [m]; ``K`` may be 0 for the
            satellite-only case.

        Returns
        -------
        (N,) float
            3D CRLB [m] of each receiver (``inf`` where unobservable); over several epochs,
            the per-receiver values combined with ``time_aggregate``.
        """
        lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
        enu = self.haps_lla_to_region_enu(lla)[None]
        return self.aggregate_over_epochs(self.crlb_batch_m(enu)[:, 0])

    def wls_rms_m(self, haps_lla: ArrayLike = ()) -> NDArray[np.float64]:
        """Per-receiver RMS error of the mean-corrected WLS [m] for one HAPS configuration.

        ``docs/achievable.md`` eq. (2); the counterpart of :meth:`crlb_m`, with the same
        arguments (``K = 0`` for satellites only) and the same combination over epochs.

        Returns
        -------
        (N,) float
            RMS 3D error [m] of each receiver (``inf`` where unobservable).
        """
        lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
        enu = self.haps_lla_to_region_enu(lla)[None]
        return self.aggregate_over_epochs(self.wls_batch_m(enu)[:, 0])

    def naive_error_m(
        self, haps_lla: ArrayLike = ()
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-receiver RMS error and bias norm [m] of the naive receiver (:meth:`naive_batch_m`)
        for one HAPS configuration, each combined over epochs like :meth:`crlb_m`."""
        lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
        rms, bias = self.naive_batch_m(self.haps_lla_to_region_enu(lla)[None])
        return self.aggregate_over_epochs(rms[:, 0]), self.aggregate_over_epochs(bias[:, 0])

    @cached_property
    def satellite_only_crlb_m(self) -> NDArray[np.float64]:
        """Per-receiver 3D CRLB with satellites only [m], (N,)."""
        return self.crlb_m(np.zeros((0, 3)))

    def region_center_satellites(self, epoch_index: int = 0) -> list[dict[str, Any]]:
        """Satellites above the elevation mask from the region centre: name, azimuth, elevation."""
        sats = self.satellites[epoch_index]
        center_ecef = geodesy.lla_to_ecef(self.region.center_lla)
        angles = geodesy.look_angles(center_ecef, sats.ecef_m)[0]
        above = geodesy.elevation_mask(center_ecef, sats.ecef_m, self.elevation_mask_deg)[0]
        rows = [
            {"name": name, "system": system, "az_deg": float(az), "el_deg": float(el)}
            for name, system, (az, el, _), keep in zip(
                sats.names, sats.systems, angles, above, strict=True
            )
            if keep
        ]
        return sorted(rows, key=lambda r: -r["el_deg"])

    def evaluate(self, haps_lla: ArrayLike | None = None) -> EvaluationResult:
        """The scenario's summary, satellite-only and, with ``haps_lla``, with those HAPS.

        Parameters
        ----------
        haps_lla : (K, 3) float, optional
            HAPS latitude [deg], longitude [deg], altitude [m]; ``None`` for no HAPS.

        Returns
        -------
        EvaluationResult
            Its :meth:`~EvaluationResult.to_dict` is the ``hapsplan evaluate --json`` object.
        """
        sat_only = self.satellite_only_crlb_m
        roi_lla = self.provenance.get("roi_lla")
        roi_area_m2 = (
            float(receivers.roi_polygon_enu(roi_lla, self.city.origin_lla).area)
            if roi_lla
            else None
        )
        haps = with_haps_mean = with_haps_unobservable = with_haps_achievable = None
        if haps_lla is not None:
            lla = np.asarray(haps_lla, dtype=float).reshape(-1, 3)
            with_haps = self.crlb_m(lla)
            with_haps_achievable = self._achievable_means(lla)
            haps = [
                {"lat_deg": float(lat), "lon_deg": float(lon), "alt_m": float(alt)}
                for lat, lon, alt in lla
            ]
            with_haps_mean = float(np.mean(with_haps))
            with_haps_unobservable = int(np.count_nonzero(~np.isfinite(with_haps)))
        return EvaluationResult(
            epochs_utc=tuple(_utc_text(e) for e in self.epochs_utc),
            city=self.provenance.get("city"),
            orbits=self.provenance.get("orbits"),
            constellation=self.provenance.get("systems"),
            region_center_lla=[float(v) for v in self.region.center_lla],
            roi_lla=roi_lla,
            roi_area_m2=roi_area_m2,
            receivers=self.n_receivers,
            receivers_source=self.provenance.get("receivers"),
            elevation_mask_deg=self.elevation_mask_deg,
            los_share=self.satellite_los_share(),
            satellite_links=int(sum(lk["visible"].sum() for lk in self.satellite_links)),
            satellite_only_mean_crlb_m=float(np.mean(sat_only)),
            satellite_only_unobservable_receivers=int(np.count_nonzero(~np.isfinite(sat_only))),
            satellites=self.region_center_satellites(),
            haps=haps,
            with_haps_mean_crlb_m=with_haps_mean,
            with_haps_unobservable_receivers=with_haps_unobservable,
            city_load=self.city.load_report.to_dict(),
            satellite_only_achievable=self._achievable_means(np.zeros((0, 3))),
            with_haps_achievable=with_haps_achievable,
            clocks=self.clock_groups[2],
        )

    def _achievable_means(self, haps_lla: NDArray[np.float64]) -> dict[str, float]:
        """Means over receivers of the closed forms beside the bound [m]."""
        naive_rms, naive_bias = self.naive_error_m(haps_lla)
        return {
            "mean_wls_rms_m": float(np.mean(self.wls_rms_m(haps_lla))),
            "mean_naive_rms_m": float(np.mean(naive_rms)),
            "mean_naive_bias_m": float(np.mean(naive_bias)),
        }
