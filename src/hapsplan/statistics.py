"""The distribution of per-receiver 3D CRLBs that a run reports besides their mean."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["receiver_statistics"]


def receiver_statistics(crlb_m: ArrayLike) -> dict[str, float]:
    """Distribution of per-receiver 3D CRLBs [m]: what a planner reads besides the mean.

    Parameters
    ----------
    crlb_m : (N,) float
        3D CRLB of every receiver [m]; ``inf`` for an unobservable receiver.

    Returns
    -------
    dict
        ``mean_m``, ``rms_m``, ``std_m``, ``median_m``, ``p95_m`` and ``worst_m`` [m]; ``cv``
        (std / mean, NaN when the mean is not finite and positive); ``worst_receiver``
        (index of the largest value) and ``unobservable_receivers`` (how many are not
        finite). An ``inf`` spreads to the mean, RMS and worst value as ``inf`` and to the
        std as NaN; the 95th percentile is interpolated linearly, except when a value is
        not finite, where the next larger sample is taken (the conservative choice).
    """
    x = np.asarray(crlb_m, dtype=float)
    finite = x[np.isfinite(x)]
    with np.errstate(invalid="ignore", over="ignore"):  # inf (unobservable) spreads as inf/nan
        mean = float(np.mean(x))
        return {
            "mean_m": mean,
            "rms_m": float(np.sqrt(np.mean(x**2))),
            "std_m": float(np.std(x)),
            "cv": float(np.std(x) / mean) if np.isfinite(mean) and mean > 0 else float("nan"),
            "median_m": float(np.median(x)),
            "p95_m": float(
                np.percentile(x, 95, method="linear" if finite.size == x.size else "higher")
            ),
            "worst_m": float(np.max(x)),
            "worst_receiver": int(np.argmax(x)),
            "unobservable_receivers": int(x.size - finite.size),
        }
