"""hapsplan: plan HAPS deployments that make GNSS positioning work in dense cities.

The public API is re-exported here lazily, so that ``import hapsplan`` (and the CLI's
start-up) stays cheap until a name is used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "Scenario": "hapsplan.scenario",
    "EvaluationResult": "hapsplan.scenario",
    "City": "hapsplan.city",
    "Gaussian": "hapsplan.errors",
    "GaussianMixture": "hapsplan.errors",
    "fisher_information": "hapsplan.errors",
    "crlb_3d_m": "hapsplan.crlb",
    "HapsRegion": "hapsplan.region",
}

__all__ = [
    "City",
    "EvaluationResult",
    "Gaussian",
    "GaussianMixture",
    "HapsRegion",
    "Scenario",
    "__version__",
    "crlb_3d_m",
    "fisher_information",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hapsplan' has no attribute {name!r}")


if TYPE_CHECKING:  # pragma: no cover
    from hapsplan.city import City
    from hapsplan.crlb import crlb_3d_m
    from hapsplan.errors import Gaussian, GaussianMixture, fisher_information
    from hapsplan.region import HapsRegion
    from hapsplan.scenario import EvaluationResult, Scenario
