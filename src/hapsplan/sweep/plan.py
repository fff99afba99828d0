"""The plan of a sweep: a sweep file read, its grid expanded and every point validated.

Each grid point is one :class:`SweepRun` with a stable id (:func:`run_id`); see
:mod:`hapsplan.sweep` for the sweep file.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import date, datetime
from pathlib import Path
from typing import Any

from hapsplan.config import (
    ConfigError,
    RunConfig,
    is_synthetic_city,
    load_config,
    parse_config,
    read_toml,
)

__all__ = ["Sweep", "SweepRun", "load_sweep", "run_id"]

_TOP_KEYS = ("base", "grid", "sweep")
_SWEEP_KEYS = ("out", "figures", "workers")
_PATH_KEYS = ("city.source", "city.terrain", "receivers.csv", "orbits.path")


@dataclass(frozen=True)
class SweepRun:
    """One point of a sweep's grid.

    Attributes
    ----------
    run_id : str
        Stable id: 12 hex digits of the SHA-256 of the resolved configuration.
    params : dict
        The grid values of this run, dotted key -> JSON-ready value, in grid order.
    config : RunConfig
        The validated configuration of the run (its ``output.dir`` is ``run_dir``).
    run_dir : Path
        ``OUT/runs/<run_id>``.
    """

    run_id: str
    params: dict[str, Any]
    config: RunConfig
    run_dir: Path


@dataclass(frozen=True)
class Sweep:
    """A sweep file, expanded and validated.

    Attributes
    ----------
    path : Path or None
        The sweep file (``None`` for a sweep built in Python).
    out : Path
        The sweep folder.
    keys : tuple of str
        The grid keys, in file order (the ``sweep.csv`` parameter columns).
    runs : tuple of SweepRun
        One per grid point, in row-major order of the grid.
    figures : bool
        Whether every run writes its figures and ``report.html``.
    workers : int or None
        Local worker processes asked for by the file (``None``: one per core).
    """

    path: Path | None
    out: Path
    keys: tuple[str, ...]
    runs: tuple[SweepRun, ...]
    figures: bool = False
    workers: int | None = None


def _plain(value: Any) -> Any:
    """A grid value as JSON-ready data (TOML datetimes become ISO 8601 strings)."""
    if isinstance(value, datetime):
        text = value.isoformat()
        return text[:-6] + "Z" if text.endswith("+00:00") else text
    if isinstance(value, date):
        return value.isoformat()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def run_id(config: RunConfig) -> str:
    """The stable id of a run: 12 hex digits of the SHA-256 of its resolved configuration.

    The ``[output]`` section (folder and figure switches) does not enter the hash.
    """
    data = config.model_dump(mode="json", exclude={"output"})
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def _nearest(key: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _set_dotted(data: dict[str, Any], key: str, value: Any, where: str) -> None:
    parts = key.split(".")
    if any(not p for p in parts):
        raise ConfigError(f"{where}: '{key}' is not a dotted configuration key.")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{where}: '{key}' does not name a configuration value.")
        node = child
    node[parts[-1]] = value


def _rebase(value: Any, base_dir: Path) -> Any:
    if is_synthetic_city(value):  # "itu-p1410:<environment>" names no file
        return value
    if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
        return str((base_dir / value).resolve())
    return value


def _expand(
    base: dict[str, Any],
    grid: Mapping[str, Sequence[Any]],
    out: Path,
    figures: bool,
    where: str,
) -> tuple[SweepRun, ...]:
    """Every grid point as a validated :class:`SweepRun` (ConfigError on the first bad one)."""
    keys = list(grid)
    runs: list[SweepRun] = []
    seen: dict[str, dict[str, Any]] = {}
    for values in itertools.product(*(grid[k] for k in keys)):
        data = json.loads(json.dumps(base))  # a deep copy of plain data
        params = {}
        for key, value in zip(keys, values, strict=True):
            _set_dotted(data, key, value, where)
            params[key] = _plain(value)
        config = parse_config(data, where=where)
        rid = run_id(config)
        if rid in seen:
            raise ConfigError(
                f"{where}: the grid points {seen[rid]} and {params} are the same run; "
                "list each value once."
            )
        seen[rid] = params
        run_dir = out / "runs" / rid
        output = config.output.model_copy(
            update={"dir": run_dir, "figures": figures, "report": figures}
        )
        runs.append(SweepRun(rid, params, config.model_copy(update={"output": output}), run_dir))
    return tuple(runs)


def load_sweep(path: str | Path, out: str | Path | None = None) -> Sweep:
    """Read, expand and validate a sweep file.

    Parameters
    ----------
    path : str or Path
        The sweep TOML file.
    out : str or Path, optional
        The sweep folder (overrides ``[sweep] out``; default ``runs/sweep-<stem>``).

    Returns
    -------
    Sweep

    Raises
    ------
    ConfigError
        One sentence naming the first problem: unreadable file, unknown key, a grid value
        that is not a non-empty list, or an invalid configuration at some grid point.
    """
    path = Path(path)
    doc = read_toml(path, "sweep file")
    where = str(path)
    for key in doc:
        if key not in _TOP_KEYS:
            raise ConfigError(
                f"{where}: unknown key '{key}' at the top level{_nearest(key, _TOP_KEYS)}; "
                "a sweep file has base, [sweep] and [grid]."
            )
    base_dir = path.parent
    settings = doc.get("sweep", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"{where}: 'sweep' must be a table ([sweep]).")
    for key in settings:
        if key not in _SWEEP_KEYS:
            raise ConfigError(
                f"{where}: unknown key '{key}' in [sweep]{_nearest(key, _SWEEP_KEYS)}."
            )
    figures = settings.get("figures", False)
    if not isinstance(figures, bool):
        raise ConfigError(f"{where}: sweep.figures must be true or false (got {figures!r}).")
    workers = settings.get("workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)):
        raise ConfigError(f"{where}: sweep.workers must be an integer (got {workers!r}).")
    if workers is not None and workers < 0:
        raise ConfigError(f"{where}: sweep.workers must be at least 0 (got {workers!r}).")
    if out is None and "out" in settings:
        if not isinstance(settings["out"], str) or not settings["out"]:
            raise ConfigError(
                f"{where}: sweep.out must be a folder name (got {settings['out']!r})."
            )
        out = Path(_rebase(settings["out"], base_dir))
    out = Path(out) if out is not None else Path("runs") / f"sweep-{path.stem}"

    if "base" in doc:
        if not isinstance(doc["base"], str) or not doc["base"]:
            raise ConfigError(f"{where}: base must be the path of a configuration file.")
        base_config = load_config(_rebase(doc["base"], base_dir))
    else:
        base_config = RunConfig()
    base = base_config.model_dump(mode="json", exclude_none=True, exclude={"output"})

    grid = doc.get("grid", {})
    if not isinstance(grid, dict):
        raise ConfigError(f"{where}: 'grid' must be a table ([grid]).")
    clean: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if isinstance(values, dict):
            raise ConfigError(
                f'{where}: [grid] keys are dotted and quoted, e.g. "optimizer.seed" = [1, 2] '
                f"(got a table '{key}')."
            )
        if key.split(".")[0] == "output":
            raise ConfigError(
                f"{where}: [grid] cannot set '{key}'; the sweep decides each run's output "
                "(use [sweep] out and figures)."
            )
        if not isinstance(values, list) or not values:
            raise ConfigError(
                f"{where}: [grid] '{key}' needs a non-empty list of values (got {values!r})."
            )
        if key in _PATH_KEYS:
            values = [_rebase(v, base_dir) for v in values]
        clean[key] = values
    runs = _expand(base, clean, out, figures, f"{where} [grid]")
    return Sweep(path=path, out=out, keys=tuple(clean), runs=runs, figures=figures, workers=workers)
