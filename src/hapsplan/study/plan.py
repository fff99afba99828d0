"""The plan of a study: a study file read and validated, and its cells.

Each (city, method, seed) is one :class:`StudyCell` of a :class:`Study`; see
:mod:`hapsplan.study` for the study file.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hapsplan.baselines import BUDGETED, METHODS
from hapsplan.config import (
    ITU_P1410_ENVIRONMENTS,
    ITU_P1410_PREFIX,
    ConfigError,
    RunConfig,
    load_config,
    parse_config,
    read_toml,
)

__all__ = ["BASE_CITY", "Study", "StudyCell", "load_study"]

#: The name of the base configuration's own city.
BASE_CITY = "wall-street"
_TOP_KEYS = ("base", "study", "settings", "cities")
_STUDY_KEYS = ("out", "cities", "methods", "seeds", "budget", "workers")
_PATH_KEYS = ("source", "terrain")


def _closest(word: str, options: Sequence[str]) -> str:
    near = difflib.get_close_matches(word, options, n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


@dataclass(frozen=True)
class StudyCell:
    """One (city, method, seed) of a study.

    Attributes
    ----------
    city : str
    method : str
        Key of :data:`hapsplan.baselines.BUDGETED`.
    seed : int
    budget : int
        Unique evaluations.
    config : RunConfig
        The city's run configuration.
    path : Path
        The cell's result file.
    """

    city: str
    method: str
    seed: int
    budget: int
    config: RunConfig
    path: Path


@dataclass(frozen=True)
class Study:
    """A study file, read and validated.

    Attributes
    ----------
    path : Path or None
    out : Path
    cities : dict[str, RunConfig]
        City name -> run configuration, in file order.
    methods : tuple of str
    seeds : tuple of int
    budget : int
    workers : int or None
    """

    path: Path | None
    out: Path
    cities: dict[str, RunConfig]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int
    workers: int | None

    @property
    def cells(self) -> list[StudyCell]:
        """Every cell, city-major, then method, then seed."""
        return [
            StudyCell(
                city,
                method,
                seed,
                self.budget,
                config,
                self.out / "cells" / city / f"{method}-seed{seed}.json",
            )
            for city, config in self.cities.items()
            for method in self.methods
            for seed in self.seeds
        ]

    def settings(self, city: str) -> Any:
        """The optimiser settings of a city's configuration."""
        from hapsplan.optimize import OptimizerSettings

        return OptimizerSettings.from_config(self.cities[city])


def _int(value: Any, what: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{what} must be an integer of at least {low}, got {value!r}.")
    return int(value)


def load_study(path: str | Path, out: str | Path | None = None) -> Study:
    """Read and validate a study file (see the module docstring).

    Parameters
    ----------
    path : str or Path
    out : str or Path, optional
        Study folder (default ``[study] out`` or ``runs/study-<file stem>``).

    Returns
    -------
    Study

    Raises
    ------
    ConfigError
        One sentence for an unknown key, method or city, or a bad value.
    """
    path = Path(path)
    data = read_toml(path, "study file")
    here = path.parent
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(
                f"study file {path}: unknown key {key!r}{_closest(key, _TOP_KEYS)}; "
                f"use {', '.join(_TOP_KEYS)}."
            )
    section = data.get("study", {})
    if not isinstance(section, dict):
        raise ConfigError(f"study file {path}: [study] must be a table.")
    for key in section:
        if key not in _STUDY_KEYS:
            raise ConfigError(
                f"study file {path}: unknown key study.{key}{_closest(key, _STUDY_KEYS)}; "
                f"use {', '.join(_STUDY_KEYS)}."
            )
    if "base" in data:
        if not isinstance(data["base"], str):
            raise ConfigError(f"study file {path}: base must be a file name.")
        base_path = Path(data["base"])
        base = load_config(base_path if base_path.is_absolute() else here / base_path)
    else:
        base = RunConfig()
    base_data = base.model_dump(mode="json", exclude_none=True)
    base_data.pop("output", None)
    settings = data.get("settings", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"study file {path}: [settings] must be a table of dotted keys.")
    for dotted, value in settings.items():
        parts = dotted.split(".")
        if len(parts) != 2:
            raise ConfigError(
                f"study file {path}: settings key {dotted!r} must be SECTION.KEY, e.g. "
                "'receivers.count'."
            )
        if parts[0] == "city":
            raise ConfigError(
                f"study file {path}: settings key {dotted!r} would apply to every city; "
                "set city keys in the base file or a [cities.<name>] table."
            )
        base_data.setdefault(parts[0], {})[parts[1]] = value
    tables = data.get("cities", {})
    if not isinstance(tables, dict) or not all(isinstance(v, dict) for v in tables.values()):
        raise ConfigError(f"study file {path}: [cities.<name>] must be tables of [city] keys.")
    names = section.get("cities", [BASE_CITY, *ITU_P1410_ENVIRONMENTS])
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"study file {path}: study.cities must be a list of city names.")
    if len(set(names)) != len(names):
        raise ConfigError(f"study file {path}: study.cities names a city twice.")
    known = [BASE_CITY, *ITU_P1410_ENVIRONMENTS, *tables]
    cities: dict[str, RunConfig] = {}
    for name in names:
        city = dict(base_data.get("city", {}))
        if name in tables:
            city = {
                k: (str(here / v) if k in _PATH_KEYS and _is_relative_file(v) else v)
                for k, v in tables[name].items()
            }
        elif name in ITU_P1410_ENVIRONMENTS:
            city = {k: v for k, v in city.items() if k not in ("source", "format")}
            city["source"] = f"{ITU_P1410_PREFIX}{name}"
        elif name != BASE_CITY:
            raise ConfigError(
                f"study file {path}: unknown city {name!r}{_closest(name, known)}; use "
                f"{', '.join(known)} or add a [cities.{name}] table."
            )
        if not all(c.isalnum() or c in "-_" for c in name):
            raise ConfigError(
                f"study file {path}: city name {name!r} may hold only letters, digits, - and _."
            )
        cities[name] = parse_config({**base_data, "city": city}, where=f"study city {name!r}")
    methods = section.get("methods", list(METHODS))
    if not isinstance(methods, list) or not methods:
        raise ConfigError(f"study file {path}: study.methods must be a list of method names.")
    for m in methods:
        if m not in BUDGETED:
            raise ConfigError(
                f"study file {path}: unknown method {m!r}{_closest(str(m), list(BUDGETED))}; "
                f"use {', '.join(BUDGETED)}."
            )
    seeds_value = section.get("seeds", 5)
    if isinstance(seeds_value, list):
        seeds = tuple(_int(s, "each of study.seeds", 0) for s in seeds_value)
        if not seeds or len(set(seeds)) != len(seeds):
            raise ConfigError(f"study file {path}: study.seeds must be distinct and not empty.")
    else:
        seeds = tuple(range(1, _int(seeds_value, "study.seeds", 1) + 1))
    first = next(iter(cities.values()))
    pop = first.optimizer.population
    budget = _int(
        section.get("budget", pop * (1 + first.optimizer.generations)), "study.budget", pop
    )
    if budget % pop:
        raise ConfigError(
            f"study file {path}: study.budget ({budget}) must be a multiple of the population "
            f"({pop}), which the generational ASDNSGA-II spends exactly, so that every method "
            "gets the same number of evaluations."
        )
    workers = section.get("workers")
    if workers is not None:
        workers = _int(workers, "study.workers", 0)
    out_value = out if out is not None else section.get("out")
    if out_value is None:
        out_path = Path("runs") / f"study-{path.stem}"
    else:
        out_path = Path(out_value)
        if out is None and not out_path.is_absolute():
            out_path = here / out_path
    return Study(path, out_path, cities, tuple(methods), seeds, budget, workers)


def _is_relative_file(value: Any) -> bool:
    return (
        isinstance(value, str)
        and not value.startswith(ITU_P1410_PREFIX)
        and not (Path(value).is_absolute())
    )
