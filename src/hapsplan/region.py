"""Feasible placement set of one HAPS and the exact nearest-point projection onto it.

The feasible set ``S`` of the paper [HAPS]_ (Sec. II, eq. (2c)-(2d)) is, for every HAPS,

* elevation ``theta >= theta_min`` (10 deg) as seen from the region centre ``p_c``, and
* true geodetic altitude ``h`` (height above the WGS-84 ellipsoid) in ``[h_min, h_max]``
  (18-22 km),

a conical shell segment in the sky. All coordinates are in the east-north-up (ENU) frame of
``p_c`` [m] (``docs/design.md``); the elevation is measured from the local horizontal plane of
``p_c`` (geodetic up), so the cone is exact in that frame, while the altitude shells are offset
surfaces of the ellipsoid, not spheres (at the cone edge the ENU up coordinate is ~0.75-1.1 km
below the altitude; ``docs/theory.md`` §7).

Projection (``docs/theory.md`` §7, exact on the ellipsoid)
-----------------------------------------------------------
The nearest point of ``S`` to an exterior query ``q`` lies on one of the boundary pieces; the
candidates are

1. the nearest point of each altitude shell ``h = h_min`` / ``h = h_max``: the point with the
   geodetic latitude and longitude of ``q`` and the shell height (geodetic coordinates *are* the
   normal projection onto the ellipsoid, so this is exact, not a spherical approximation), kept
   only when it satisfies the elevation constraint;
2. the nearest point of the cone band: the orthogonal projection of ``q`` onto the cone
   generator at ``q``'s azimuth, with the slant range clipped to the two edge (corner) ranges
   ``t(h_min)``, ``t(h_max)`` of that azimuth. The edge ranges start from the spherical formula
   ``t(h)`` of ``docs/theory.md`` §7 with the azimuth-dependent normal radius of curvature
   ``1/R(alpha) = cos^2(alpha)/M + sin^2(alpha)/N`` at ``p_c`` (Euler) and are then refined by
   Newton steps on the true geodetic altitude along the ray (the gradient of the geodetic height
   is the unit ellipsoid normal), converged to ``< 1e-7`` m in altitude;
3. when the clipped point is an edge (corner) point, the nearest point of that edge curve:
   on the ellipsoid the edge curves are not circles about the up axis of ``p_c`` (their
   horizontal radius varies by tens of metres with azimuth), so the azimuth is refined by a
   Newton iteration on the squared distance, started at ``q``'s azimuth (taking ``q``'s own
   azimuth would cost up to ~5 mm of distance).

The nearest valid candidate is returned. Against a constrained minimiser (SLSQP on the true
constraints) the result is optimal to < 0.1 mm, and it is feasible to < 1e-6 m.

References
----------
.. [HAPS] H. Zheng, M. Atia, H. Yanikomeroglu, "Optimized Deployment of HAPS Systems for GNSS
   Localization Enhancement in Urban Environments", arXiv 2602.07876v1, Sec. II and III-D.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hapsplan.constants import WGS84_A_M, WGS84_E2
from hapsplan.geodesy import ecef_to_lla, enu_look_angles, enu_rotation, lla_to_ecef, lla_to_enu

__all__ = ["HapsRegion"]

#: Points this close [m] to the feasible set are treated as feasible by :meth:`HapsRegion.project`
#: (keeps the projection idempotent under floating-point round-off of the geodetic conversions).
_PROJECT_TOL_M = 1e-6
#: Convergence tolerance [m] of the Newton iteration for the edge slant range.
_EDGE_TOL_M = 1e-7
#: Margin [m] added around the numerically computed operator box.
_BOX_MARGIN_M = 1e-2
#: Number of azimuths used to find the extremes of the edge curves for the operator box.
_BOX_AZIMUTHS = 7200


#: Groups of one batch of points: ``(start, stop)`` ranges along the last axis of the
#: per-point arrays. The iterations of the projection stop when *all* points of a call have
#: converged, so a point's floats depend on the others of its call; run over groups, each
#: group stops when all of *its* points have converged and keeps its values from then on,
#: which gives every group the floats of a call of its own in one call's numpy operations.
_Groups = tuple[tuple[int, int], ...]


def _live(groups: _Groups, live: list[bool]) -> _Groups:
    """The groups still iterating."""
    return tuple(itertools.compress(groups, live))


def _settle(converged: NDArray[np.bool_], groups: _Groups, live: list[bool]) -> bool:
    """Mark the groups whose points have all converged; whether any group still iterates."""
    for k, (a, b) in enumerate(groups):
        live[k] = live[k] and not converged[..., a:b].all()
    return any(live)


def _live_mask(n: int, groups: _Groups, live: list[bool]) -> NDArray[np.bool_] | None:
    """``(n,)`` mask of the points whose group still iterates (None: every group does).

    Points outside every group are meaningless (:func:`_ecef_to_lla_groups`), so while every
    group iterates they may iterate too.
    """
    if all(live):
        return None
    mask = np.zeros(n, dtype=bool)  # pragma: no mutate (§2.3-1)
    for k, (a, b) in enumerate(groups):
        mask[a:b] = live[k]
    return mask


def _matmul_groups(
    a: NDArray[np.float64], m: NDArray[np.float64], groups: _Groups | None
) -> NDArray[np.float64]:
    """``a @ m`` for points ``a (..., n, 3)``, each group's rows as in a product of its own.

    numpy hands a product with one row per matrix to BLAS ``gemv`` and longer ones to
    ``gemm``, which need not round alike (they do not for the transposed rotation); the rows
    of a ``gemm`` product do not depend on the other rows. So only one-point groups need a
    product of their own.
    """
    out = a @ m
    for lo, hi in groups or ():
        if hi - lo == 1:
            out[..., lo:hi, :] = a[..., lo:hi, :] @ m
    return out


def _ecef_to_lla_groups(ecef_m: NDArray[np.float64], groups: _Groups) -> NDArray[np.float64]:
    """:func:`hapsplan.geodesy.ecef_to_lla` with its fixed-point iteration run per group.

    The same operations on the same floats; each group (:data:`_Groups`, ranges of the
    points along the last axis before the coordinate) stops when all of its points have
    converged, as in a call of its own. Points outside every group are computed but
    meaningless.
    """
    x, y, z0 = ecef_m[..., 0], ecef_m[..., 1], ecef_m[..., 2]
    r2 = x**2 + y**2
    if z0.size <= _SCALAR_POINTS:  # pragma: no mutate (§2.3-4)
        z, v = _fixed_point_scalar(r2, z0, groups)
        return _lla_from_fixed_point(x, y, r2, z, v)
    z = z0.copy()
    live = [True] * len(groups)
    mask = None  # points whose group still iterates (None: all of them, so v is set at once)
    for _ in range(40):  # pragma: no mutate (§2.3-3)
        sin_p = z / np.sqrt(r2 + z**2)
        v_next = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_p**2)
        z_next = z0 + v_next * WGS84_E2 * sin_p
        converged = np.abs(z_next - z) < 1e-6  # pragma: no mutate (§2.3-3)
        if mask is None:
            z, v = z_next, v_next
        else:
            z, v = np.where(mask, z_next, z), np.where(mask, v_next, v)
        if not _settle(converged, groups, live):
            break
        mask = _live_mask(z.shape[-1], groups, live)
    return _lla_from_fixed_point(x, y, r2, z, v)


def _lla_from_fixed_point(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    r2: NDArray[np.float64],
    z: NDArray[np.float64],
    v: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Latitude, longitude [deg] and height [m] from the converged fixed point of ecef_to_lla."""
    lat = np.arctan2(z, np.sqrt(r2))
    lon = np.arctan2(y, x)
    h = np.sqrt(r2 + z**2) - v
    return np.stack([np.degrees(lat), np.degrees(lon), h], axis=-1)


#: Batches of at most this many points run the fixed-point iteration of
#: :func:`_ecef_to_lla_groups` on Python floats: the same IEEE operations (``+ - * /`` and
#: ``sqrt`` are correctly rounded in both), for less than numpy's cost per call.
_SCALAR_POINTS = 32


def _fixed_point_scalar(
    r2: NDArray[np.float64], z0: NDArray[np.float64], groups: _Groups
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fixed-point iteration of :func:`_ecef_to_lla_groups`, point by point."""
    n = z0.shape[-1]
    rows = math.prod(z0.shape[:-1])
    r2_f, z0_f = r2.ravel().tolist(), z0.ravel().tolist()
    z_f, v_f = list(z0_f), [WGS84_A_M] * len(z0_f)
    live = [[j * n + i for j in range(rows) for i in range(a, b)] for a, b in groups]
    sqrt, a_m, e2 = math.sqrt, WGS84_A_M, WGS84_E2
    for _ in range(40):  # pragma: no mutate (§2.3-3)
        still = []
        for members in live:
            converged = True
            for k in members:
                z = z_f[k]
                sin_p = z / sqrt(r2_f[k] + z * z)
                v = a_m / sqrt(1.0 - e2 * (sin_p * sin_p))
                z_next = z0_f[k] + v * e2 * sin_p
                step_ok = abs(z_next - z) < 1e-6  # pragma: no mutate (§2.3-3)
                converged = converged and step_ok
                z_f[k], v_f[k] = z_next, v
            if not converged:
                still.append(members)
        live = still
        if not live:
            break
    return np.array(z_f).reshape(z0.shape), np.array(v_f).reshape(z0.shape)


@dataclass(frozen=True)
class HapsRegion:
    """Feasible set ``S`` of one HAPS: elevation and true geodetic altitude limits.

    Parameters
    ----------
    center_lla : (3,) float
        Region centre ``p_c`` at ground: latitude [deg], longitude [deg], ellipsoidal height [m].
        Defines the ENU frame of all positions and the point the elevation is seen from.
    alt_min_m, alt_max_m : float
        Geodetic altitude band above the WGS-84 ellipsoid [m] (paper: 18-22 km, Sec. II).
    min_elevation_deg : float
        Minimum elevation seen from ``p_c`` [deg] (paper eq. (2c): 10 deg).

    Notes
    -----
    Instances are immutable and hashable; ``center_lla`` is stored as a read-only float array.
    Derived quantities (frame rotation, radii of curvature, operator box) are computed once
    and cached.
    """

    center_lla: np.ndarray
    alt_min_m: float = 18_000.0
    alt_max_m: float = 22_000.0
    min_elevation_deg: float = 10.0

    def __post_init__(self) -> None:
        center = np.array(self.center_lla, dtype=float).ravel()
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise ValueError("center_lla must be three finite numbers (deg, deg, m)")
        if not -90.0 < center[0] < 90.0:
            raise ValueError("center latitude must lie strictly between -90 and 90 deg")
        center.setflags(write=False)
        object.__setattr__(self, "center_lla", center)
        object.__setattr__(self, "alt_min_m", float(self.alt_min_m))
        object.__setattr__(self, "alt_max_m", float(self.alt_max_m))
        object.__setattr__(self, "min_elevation_deg", float(self.min_elevation_deg))
        if not self.alt_max_m > self.alt_min_m > center[2]:
            raise ValueError("need center height < alt_min_m < alt_max_m")
        if not 0.0 < self.min_elevation_deg < 90.0:
            raise ValueError("min_elevation_deg must lie strictly between 0 and 90")

    # ------------------------------------------------------------------ identity
    def _key(self) -> tuple[float, ...]:
        return (
            *map(float, self.center_lla),
            self.alt_min_m,
            self.alt_max_m,
            self.min_elevation_deg,
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, HapsRegion):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    # ------------------------------------------------------------------ frames
    def to_lla(self, enu_m: ArrayLike) -> NDArray[np.float64]:
        """Region-centre ENU [m] to geodetic latitude [deg], longitude [deg], height [m].

        Same as :func:`hapsplan.geodesy.enu_to_lla` about ``center_lla``, with the frame
        rotation and origin cached.
        """
        enu = np.asarray(enu_m, dtype=float)  # pragma: no mutate (§2.3-1)
        return ecef_to_lla(enu @ self._rot + self._origin_ecef)

    def from_lla(self, lla_deg: ArrayLike) -> NDArray[np.float64]:
        """Geodetic (deg, deg, m) to region-centre ENU [m]."""
        return lla_to_enu(lla_deg, self.center_lla)

    def _from_lla_cached(
        self, lla_deg: NDArray[np.float64], groups: _Groups | None = None
    ) -> NDArray[np.float64]:
        """:meth:`from_lla` of points ``(n, 3)`` with the frame cached (the same floats).

        With ``groups`` (:data:`_Groups`) each group's points get the floats of a call of
        their own.
        """
        return _matmul_groups(lla_to_ecef(lla_deg) - self._origin_ecef, self._rot.T, groups)

    def altitude_m(self, enu_m: ArrayLike) -> NDArray[np.float64]:
        """True geodetic altitude above the WGS-84 ellipsoid [m] of ENU positions ``(..., 3)``."""
        return self.to_lla(enu_m)[..., 2]

    def elevation_deg(self, enu_m: ArrayLike) -> NDArray[np.float64]:
        """Elevation [deg] of ENU positions ``(..., 3)`` as seen from the region centre."""
        return enu_look_angles(enu_m)[..., 1]

    # ------------------------------------------------------------------ geometry helpers
    @functools.cached_property
    def _sin_cos_el(self) -> tuple[float, float]:
        el = np.radians(self.min_elevation_deg)
        return float(np.sin(el)), float(np.cos(el))

    @functools.cached_property
    def _rot(self) -> NDArray[np.float64]:
        rot = enu_rotation(self.center_lla[0], self.center_lla[1])
        rot.setflags(write=False)
        return rot

    @functools.cached_property
    def _origin_ecef(self) -> NDArray[np.float64]:
        origin = lla_to_ecef(self.center_lla)
        origin.setflags(write=False)
        return origin

    @functools.cached_property
    def _radii_m(self) -> tuple[float, float]:
        """Meridian (M) and prime-vertical (N) radii of curvature at ``p_c`` [m]."""
        s2 = np.sin(np.radians(self.center_lla[0])) ** 2
        w = 1.0 - WGS84_E2 * s2
        return WGS84_A_M * (1.0 - WGS84_E2) / w**1.5, WGS84_A_M / np.sqrt(w)

    def _cone_margin_m(self, enu: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distance [m] of points to the elevation cone (>= 0 on the feasible side)."""
        s, c = self._sin_cos_el
        rho = np.hypot(enu[..., 0], enu[..., 1])
        return enu[..., 2] * c - rho * s

    def _ray_dir(self, azimuth_rad: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unit ENU direction of the ``theta_min`` cone generator at an azimuth (from north)."""
        s, c = self._sin_cos_el
        az = azimuth_rad  # a float array from every caller
        return np.stack([c * np.sin(az), c * np.cos(az), np.full_like(az, s)], axis=-1)

    def _up_enu(
        self, lla_deg: NDArray[np.float64], groups: _Groups | None = None
    ) -> NDArray[np.float64]:
        """Geodetic normal (gradient of the height) at ``lla_deg`` in the region ENU frame."""
        lat = np.radians(lla_deg[..., 0])
        lon = np.radians(lla_deg[..., 1])
        up_ecef = np.stack(
            [np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1
        )
        return _matmul_groups(up_ecef, self._rot.T, groups)

    def _edge_range(
        self,
        az_rad: NDArray[np.float64],
        alt_m: NDArray[np.float64],
        groups: _Groups | None = None,
    ) -> NDArray[np.float64]:
        """Slant range [m] of the ``theta_min`` cone generator at ``az_rad`` to altitude ``alt_m``.

        Newton steps on the geodetic altitude along the ray until every point is within
        ``_EDGE_TOL_M``; with ``groups``, until every point of each group is (see
        :data:`_Groups`), which gives each group the floats of a call of its own.
        """
        s, _ = self._sin_cos_el
        m_rad, n_rad = self._radii_m
        # pragma: no mutate start (§2.3-3: the spherical first guess of the Newton steps)
        r_az = 1.0 / (np.cos(az_rad) ** 2 / m_rad + np.sin(az_rad) ** 2 / n_rad)
        hc = self.center_lla[2]
        rc = r_az + hc
        t = -rc * s + np.sqrt((rc * s) ** 2 + (r_az + alt_m) ** 2 - rc**2)
        # pragma: no mutate end
        d = self._ray_dir(az_rad)
        live = None if groups is None else [True] * len(groups)
        mask = None  # points whose group still iterates (None: all of them)
        for _ in range(20):  # pragma: no mutate (§2.3-3)
            p = t[..., None] * d
            if groups is None:
                lla = self.to_lla(p)
            else:
                now = _live(groups, live)
                rows = _matmul_groups(p, self._rot, now)  # pragma: no mutate (§2.3-20)
                lla = _ecef_to_lla_groups(rows + self._origin_ecef, now)
            err = lla[..., 2] - alt_m
            converged = np.abs(err) < _EDGE_TOL_M  # pragma: no mutate (§2.3-3)
            if groups is None:
                if converged.all():
                    break
            else:
                if not _settle(converged, groups, live):
                    break
                mask = _live_mask(t.shape[-1], groups, live)
            up = self._up_enu(lla, None if groups is None else _live(groups, live))
            slope = np.sum(up * d, axis=-1)
            t_next = t - err / slope
            t = t_next if mask is None else np.where(mask, t_next, t)
        return t

    def _nearest_on_edge(
        self,
        q: NDArray[np.float64],
        az0_rad: NDArray[np.float64],
        alt_m: float | NDArray[np.float64],
        groups: _Groups,
    ) -> NDArray[np.float64]:
        """Nearest point to ``q`` of the edge curve ``{theta = theta_min, h = alt_m}``.

        Newton iteration over the azimuth with central finite differences of the squared
        distance, started at ``q``'s own azimuth (exact for a rotationally symmetric Earth).
        ``alt_m`` is one altitude or one per point; each group of ``groups`` (:data:`_Groups`,
        ranges of points) iterates as in a call of its own.
        """
        az = np.array(az0_rad, dtype=float)  # pragma: no mutate (§2.3-1)
        delta = 1e-4
        live = [True] * len(groups)
        mask = None
        for _ in range(6):  # pragma: no mutate (§2.3-3)
            trial = az[None, :] + np.array([-delta, 0.0, delta])[:, None]
            ranges = self._edge_range(trial, np.full_like(trial, alt_m), _live(groups, live))
            pts = ranges[..., None] * self._ray_dir(trial)
            phi = np.sum((pts - q[None, :, :]) ** 2, axis=-1)
            num = phi[2] - phi[0]
            den = phi[2] - 2.0 * phi[1] + phi[0]
            step = np.zeros_like(az)
            ok = den > 0.0  # pragma: no mutate (§2.3-3)
            step[ok] = -0.5 * delta * num[ok] / den[ok]
            step = np.clip(step, -0.05, 0.05)  # pragma: no mutate (§2.3-3)
            az_next = az + step
            az = az_next if mask is None else np.where(mask, az_next, az)
            converged = np.abs(step) < 1e-11  # pragma: no mutate (§2.3-3)
            if not _settle(converged, groups, live):
                break
            mask = _live_mask(az.shape[-1], groups, live)
        return self._edge_range(az, np.full_like(az, alt_m), groups)[:, None] * self._ray_dir(az)

    def edge_point_enu_m(self, azimuth_deg: ArrayLike, alt_m: ArrayLike) -> NDArray[np.float64]:
        """ENU point [m] of the ``theta_min`` cone at a given azimuth [deg] and altitude [m]."""
        az = np.radians(np.asarray(azimuth_deg, dtype=float))  # pragma: no mutate (§2.3-1)
        h = np.asarray(alt_m, dtype=float)  # pragma: no mutate (§2.3-1)
        az, h = np.broadcast_arrays(az, h)
        return self._edge_range(az, h)[..., None] * self._ray_dir(az)

    @functools.cached_property
    def box_enu_m(self) -> NDArray[np.float64]:
        """Operator box ``[[e_lo, n_lo, u_lo], [e_hi, n_hi, u_hi]]`` [m]: bounding box of ``S``.

        Computed numerically (``docs/theory.md`` §7): the horizontal half-width is the largest
        horizontal distance of the upper edge curve ``h = h_max`` over all azimuths, the lowest
        up coordinate is that of the lower edge curve ``h = h_min`` and the highest is
        ``h_max - h_c`` (straight above ``p_c``, where ENU up is the ellipsoid normal). A 1 cm
        margin is added on every side.
        """
        az = np.linspace(0.0, 2.0 * np.pi, _BOX_AZIMUTHS, endpoint=False)
        s, c = self._sin_cos_el
        t_hi = self._edge_range(az, np.full_like(az, self.alt_max_m))
        t_lo = self._edge_range(az, np.full_like(az, self.alt_min_m))
        rho_max = float(np.max(t_hi)) * c + _BOX_MARGIN_M
        u_lo = float(np.min(t_lo)) * s - _BOX_MARGIN_M
        u_hi = self.alt_max_m - float(self.center_lla[2]) + _BOX_MARGIN_M
        box = np.array([[-rho_max, -rho_max, u_lo], [rho_max, rho_max, u_hi]])
        box.setflags(write=False)
        return box

    # ------------------------------------------------------------------ set operations
    def contains(self, enu_m: ArrayLike, tol_m: float = 1e-3) -> NDArray[np.bool_]:
        """Whether ENU positions ``(..., 3)`` [m] lie in ``S`` (within ``tol_m`` metres).

        The elevation test uses the signed distance to the cone surface, the altitude test the
        true geodetic height, so ``tol_m`` is a distance in both.
        """
        enu = np.asarray(enu_m, dtype=float)  # pragma: no mutate (§2.3-1)
        h = self.altitude_m(enu)
        return (
            (h >= self.alt_min_m - tol_m)
            & (h <= self.alt_max_m + tol_m)
            & (self._cone_margin_m(enu) >= -tol_m)
        )

    def project(self, enu_m: ArrayLike) -> NDArray[np.float64]:
        """Nearest feasible point of ENU positions ``(..., 3)`` [m] (Euclidean, i.e. ECEF).

        Exact nearest-point projection onto ``S`` (see the module notes; ``docs/theory.md`` §7
        and paper Sec. III-D "projected back to the nearest valid point"). Feasible
        points (within 1e-6 m) are returned unchanged, so the map is idempotent.

        Parameters
        ----------
        enu_m : (..., 3) float
            Query positions in the region-centre ENU frame [m].

        Returns
        -------
        (..., 3) float
            Projected positions [m].
        """
        q_in = np.asarray(enu_m, dtype=float)
        shape = q_in.shape
        q = q_in.reshape(-1, 3)  # pragma: no mutate (§2.3-9)
        out = q.copy()
        lla = self.to_lla(q)
        h = lla[:, 2]
        margin = self._cone_margin_m(q)
        feasible = (
            (h >= self.alt_min_m - _PROJECT_TOL_M)  # pragma: no mutate (§2.3-2)
            & (h <= self.alt_max_m + _PROJECT_TOL_M)  # pragma: no mutate (§2.3-2)
            & (margin >= -_PROJECT_TOL_M)  # pragma: no mutate (§2.3-2)
        )
        bad = np.flatnonzero(~feasible)
        if bad.size == 0:
            return out.reshape(shape)
        qb = q[bad]
        nb = bad.size
        both = ((0, nb), (nb, 2 * nb))  # the lower and the upper altitude, one group each
        # 1-2: nearest points of the altitude shells (normal projection), if inside the cone.
        shell_lla = np.concatenate([lla[bad], lla[bad]])
        shell_lla[:nb, 2] = self.alt_min_m
        shell_lla[nb:, 2] = self.alt_max_m
        shell = self._from_lla_cached(shell_lla, both)
        valid = self._cone_margin_m(shell) >= -_PROJECT_TOL_M  # pragma: no mutate (§2.3-2)
        shell_dist = np.where(
            valid, np.linalg.norm(shell - np.concatenate([qb, qb]), axis=1), np.inf
        )
        # 3: cone band at q's azimuth, slant range clipped to the two edge ranges.
        az = np.arctan2(qb[:, 0], qb[:, 1])
        d = self._ray_dir(az)
        t0 = np.sum(qb * d, axis=1)
        alts = np.concatenate([np.full(nb, self.alt_min_m), np.full(nb, self.alt_max_m)])
        # One call for both edges: the edge ranges reach the answer only through the
        # comparisons below (docs/testing.md §2.3, class 10), so the two altitudes may
        # iterate together.
        t_edge = self._edge_range(np.concatenate([az, az]), alts)
        t_lo, t_hi = t_edge[:nb], t_edge[nb:]
        cand = np.clip(t0, t_lo, t_hi)[:, None] * d  # pragma: no mutate (§2.3-10)
        # An edge (corner) point found at q's azimuth is refined over the azimuth: the edge
        # curves are not circles about the up axis on the ellipsoid (tens of metres of radial
        # variation), which would otherwise cost up to a few millimetres of distance. The
        # refinement gains far less than 1 m, so it is skipped where a shell candidate is
        # nearer by more than that.
        shell_best = np.minimum(shell_dist[:nb], shell_dist[nb:])  # pragma: no mutate (§2.3-10)
        cand_dist = np.linalg.norm(cand - qb, axis=1)
        competitive = cand_dist < shell_best + 1.0  # pragma: no mutate (§2.3-10)
        # both edges in one call, each as a group of its own (the floats of two calls)
        lower = np.flatnonzero((t0 < t_lo) & competitive)  # pragma: no mutate (§2.3-10)
        upper = np.flatnonzero((t0 > t_hi) & competitive)  # pragma: no mutate (§2.3-10)
        edges = ((lower, self.alt_min_m), (upper, self.alt_max_m))
        picks = [(i, alt) for i, alt in edges if i.size]
        if picks:
            which = np.concatenate([i for i, _ in picks])
            sizes = np.cumsum([0] + [i.size for i, _ in picks])
            groups = tuple(itertools.pairwise(sizes.tolist()))
            alt_col = np.concatenate([np.full(i.size, alt) for i, alt in picks])
            refined = self._nearest_on_edge(qb[which], az[which], alt_col, groups)
            for k, (a, b) in enumerate(groups):  # lower edge first, as one call each
                cand[picks[k][0]] = refined[a:b]
        dists = np.stack([shell_dist[:nb], shell_dist[nb:], np.linalg.norm(cand - qb, axis=1)])
        best = np.argmin(dists, axis=0)
        pts = np.stack([shell[:nb], shell[nb:], cand])
        out[bad] = pts[best, np.arange(bad.size)]
        return out.reshape(shape)

    def sample(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """Draw ``n`` positions uniformly (in ENU volume) from ``S``.

        Rejection sampling in :attr:`box_enu_m` (``docs/theory.md`` §7); about half of the box
        is feasible.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of randomness (consumed deterministically).
        n : int
            Number of points.

        Returns
        -------
        (n, 3) float
            Feasible ENU positions [m].
        """
        n = int(n)
        if n < 0:
            raise ValueError("n must be non-negative")
        lo, hi = self.box_enu_m
        chunks: list[NDArray[np.float64]] = []
        have = 0
        while have < n:  # pragma: no mutate (§2.3-11)
            m = 2 * (n - have) + 16  # pragma: no mutate (§2.3-11)
            pts = lo + rng.random((m, 3)) * (hi - lo)
            pts = pts[self.contains(pts, tol_m=0.0)]
            chunks.append(pts)
            have += len(pts)
        if not chunks:
            return np.zeros((0, 3))
        return np.concatenate(chunks)[:n]
