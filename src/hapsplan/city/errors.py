"""The one exception every city loader raises for input it cannot turn into a city."""

from __future__ import annotations

__all__ = ["CityError"]


class CityError(ValueError):
    """A city file or footprint set cannot be turned into a city model.

    The message is one sentence that names the offending file (or source); the command line
    prints it and exits with status 2.
    """
