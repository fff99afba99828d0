"""Validated configuration of a scenario and a run (one TOML file).

Every section is a frozen pydantic model that rejects unknown keys. The defaults are the
paper's Wall Street experiment; ``hapsplan config`` prints them as commented TOML, and
:func:`load_config` reads such a file back. Validation errors become one sentence
(:class:`ConfigError`) naming the key, the allowed range with its unit and, for unknown keys,
the nearest valid key.

This module is the schema alone: turning a configuration into a city, orbits, receivers
and error models is :mod:`hapsplan.build`, and into a scenario
:meth:`hapsplan.scenario.Scenario.from_config`.
"""

# No ``from __future__ import annotations`` in this module: pydantic would then evaluate every
# field's annotation from its text (compiling each one), a tenth of the time the models take to
# build at start-up.
import tomllib
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

__all__ = [
    "ConfigError",
    "ITU_P1410_PREFIX",
    "ITU_P1410_ENVIRONMENTS",
    "is_synthetic_city",
    "CityConfig",
    "ReceiversConfig",
    "OrbitsConfig",
    "HapsConfig",
    "ErrorModelConfig",
    "LinkModelsConfig",
    "ErrorsConfig",
    "OptimizerConfig",
    "OutputConfig",
    "RunConfig",
    "load_config",
    "read_toml",
    "parse_config",
    "config_reference_markdown",
    "to_commented_toml",
]


class ConfigError(ValueError):
    """An invalid configuration; the message is one sentence for the user."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


#: ``[city] source`` of a seeded ITU-R P.1410 synthetic city: this prefix and an environment.
ITU_P1410_PREFIX = "itu-p1410:"
#: The environments of ``hapsplan.city.itu_p1410.ENVIRONMENTS`` (the schema imports no other
#: hapsplan module; a test keeps the two lists equal).
ITU_P1410_ENVIRONMENTS = ("suburban", "urban", "dense-urban", "high-rise-urban")


def is_synthetic_city(source: object) -> bool:
    """Whether a ``[city] source`` value names an ITU-R P.1410 synthetic city, not a file."""
    return isinstance(source, str) and source.startswith(ITU_P1410_PREFIX)


def _city_source(value: Path | str | None) -> Path | str | None:
    """A city file (which must exist) as a Path, or ``"itu-p1410:<environment>"`` as text."""
    if value is None or not is_synthetic_city(str(value)):
        return _existing_path(value)
    value = str(value)
    name = value.removeprefix(ITU_P1410_PREFIX)
    if name not in ITU_P1410_ENVIRONMENTS:
        raise ValueError(
            f"unknown ITU-R P.1410 environment {name!r}; choose one of "
            + ", ".join(f"{ITU_P1410_PREFIX}{e}" for e in ITU_P1410_ENVIRONMENTS)
        )
    return value


def _existing_path(value: Path | None) -> Path | None:
    if value is not None and not Path(value).expanduser().exists():
        raise ValueError(f"file {value} does not exist")
    return None if value is None else Path(value).expanduser()


Latitude = Annotated[float, Field(ge=-90.0, le=90.0, allow_inf_nan=False)]
Longitude = Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)]
#: An ellipsoidal height on or near the ground [m]: the range of
#: hapsplan.validate.GROUND_HEIGHT_M (the schema imports no other hapsplan module).
GroundHeight = Annotated[float, Field(ge=-500.0, le=9_000.0, allow_inf_nan=False)]


class CityConfig(_Section):
    """The 3D city model and the region of interest."""

    source: Path | str | None = Field(
        None,
        description="City file, or 'itu-p1410:<environment>' for a seeded ITU-R P.1410 city "
        "(suburban, urban, dense-urban, high-rise-urban); empty = the embedded Wall Street "
        "model (NYC Open Data).",
    )
    seed: int | None = Field(
        None,
        ge=0,
        description="Seed of an itu-p1410 city's building heights; empty = 0 (only with an "
        "itu-p1410 source).",
    )
    extent_m: float | None = Field(
        None,
        gt=0.0,
        le=20_000.0,
        allow_inf_nan=False,
        description="Side of an itu-p1410 city's square [m]; empty = 1000 m (only with an "
        "itu-p1410 source).",
    )
    format: Literal["auto", "geojson", "osm", "cityjson", "mesh", "mitsuba"] = Field(
        "auto",
        description="File format; 'auto' infers it from the file suffix (a .json file whose "
        "type is CityJSON is read as CityJSON).",
    )
    origin_lla: tuple[Latitude, Longitude, GroundHeight] | None = Field(
        None,
        description="Geodetic origin (deg, deg, m) of mesh/Mitsuba coordinates and of the "
        "city frame; empty = centre of the footprints (required for meshes).",
    )
    height_property: str = Field("height_roof", description="GeoJSON roof-height property.")
    ground_property: str | None = Field(
        "ground_elevation", description="GeoJSON ground-elevation property (empty = none)."
    )
    height_units: Literal["m", "ft"] = Field("ft", description="Units of the GeoJSON heights.")
    metres_per_level: float = Field(
        3.0,
        gt=0.0,
        le=10.0,
        description="Storey height for building:levels (+ roof:levels) when an OSM or "
        "GeoJSON building has no height [m].",
    )
    default_height_m: float = Field(
        9.0,
        gt=0.0,
        le=500.0,
        allow_inf_nan=False,
        description="Height of an OSM or GeoJSON building with neither a height nor "
        "building:levels [m] (three storeys, the OSM2World default).",
    )
    default_height_by_type: bool = Field(
        True,
        description="Give such buildings the storeys of their type instead where it is "
        "listed (1 for garage, carport, shed, hut, cabin, greenhouse, roof; 5 for a "
        "multi-storey car park), times metres_per_level.",
    )
    crs: str | None = Field(
        None,
        description="CRS of a CityJSON file's coordinates (e.g. 'EPSG:7415') when its "
        "metadata.referenceSystem names none; empty = the file's own.",
    )
    terrain: Path | None = Field(
        None,
        description="GeoTIFF DEM the city stands on (needs hapsplan[terrain]): buildings "
        "on its lowest point under each footprint, receivers on its surface, its triangles "
        "occlude; empty = flat ground at each building's base (docs/city.md Sec. 4).",
    )
    roi_lla: list[tuple[Latitude, Longitude]] | None = Field(
        None,
        description="Region of interest as (lat, lon) vertices; empty = the Wall Street "
        "corridor for the embedded model, else the model's extent less margin_m.",
    )
    margin_m: float = Field(
        150.0, ge=0.0, description="Least distance from the ROI to the model's edge [m]."
    )

    _check_source = field_validator("source")(_city_source)
    _check_terrain = field_validator("terrain")(_existing_path)

    @model_validator(mode="after")
    def _synthetic_keys(self):
        if not is_synthetic_city(self.source):
            given = [k for k in ("seed", "extent_m") if getattr(self, k) is not None]
            if given:
                raise ValueError(
                    f"city.{given[0]} applies only to an itu-p1410 city source, not to "
                    f"{self.source or 'the embedded Wall Street model'}"
                )
        return self

    @field_validator("roi_lla")
    @classmethod
    def _roi_polygon(cls, value):
        if value is not None and len(value) < 3:
            raise ValueError("a region of interest needs at least 3 vertices")
        return value


class ReceiversConfig(_Section):
    """Receivers: sampled on the streets of the ROI, or read from a CSV file."""

    count: int = Field(100, ge=1, le=100_000, description="Number of street receivers.")
    seed: int = Field(2026, ge=0, description="Seed of the receiver sampling.")
    clearance_m: float = Field(2.0, ge=0.0, description="Least distance to any footprint [m].")
    height_m: float = Field(1.5, ge=0.0, le=100.0, description="Antenna height above ground [m].")
    csv: Path | None = Field(
        None, description="CSV with lat_deg, lon_deg, height_m columns (replaces sampling)."
    )
    height_reference: Literal["ground", "ellipsoid"] = Field(
        "ground",
        description="What a receiver CSV's height_m is measured from: 'ground' = antenna "
        "height above the ground surface (as height_m); 'ellipsoid' = absolute height in "
        "the city's vertical datum.",
    )
    on_invalid: Literal["error", "drop"] = Field(
        "error",
        description="A CSV receiver inside a building or below the ground: 'error' = stop "
        "naming its line (exit 2); 'drop' = leave it out and count it.",
    )

    _check_csv = field_validator("csv")(_existing_path)


class OrbitsConfig(_Section):
    """GNSS orbits and the epoch(s)."""

    source: Literal["tle", "almanac", "rinex", "nominal"] = Field(
        "tle", description="Orbit source kind."
    )
    path: Path | None = Field(
        None, description="Orbit file; empty = the embedded GPS TLE snapshot (CelesTrak)."
    )
    systems: list[Literal["GPS", "GAL", "BDS", "GLO"]] = Field(
        ["GPS"], min_length=1, description="Constellations to use."
    )
    epoch_utc: datetime | None = Field(
        None, description="Epoch (ISO 8601, UTC); empty = the pinned default epoch."
    )
    epochs_utc: list[datetime] | None = Field(
        None, description="Several epochs for a time-robust plan (overrides epoch_utc)."
    )
    window_start_utc: datetime | None = Field(None, description="Start of an epoch window.")
    window_end_utc: datetime | None = Field(None, description="End of an epoch window.")
    window_step_s: float | None = Field(None, gt=0.0, description="Step of an epoch window [s].")
    time_aggregate: Literal["mean", "max", "p95"] = Field(
        "mean", description="How per-epoch average CRLBs combine in a multi-epoch objective."
    )
    elevation_mask_deg: float = Field(
        10.0, ge=0.0, lt=90.0, description="Elevation mask for satellites and HAPS [deg]."
    )
    clock_per_system: bool = Field(
        True,
        description="One receiver clock per GNSS system (docs/achievable.md Sec. 1); false: "
        "one clock shared by all systems, as before. The same with one system.",
    )

    _check_path = field_validator("path")(_existing_path)

    @field_validator("epoch_utc", "window_start_utc", "window_end_utc")
    @classmethod
    def _utc(cls, value: datetime | None) -> datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return None if value is None else value.astimezone(UTC)

    @field_validator("epochs_utc")
    @classmethod
    def _utc_list(cls, value: list[datetime] | None) -> list[datetime] | None:
        if value is None:
            return None
        if not value:
            raise ValueError("epochs_utc needs at least one epoch")
        return [(v if v.tzinfo else v.replace(tzinfo=UTC)).astimezone(UTC) for v in value]

    @model_validator(mode="after")
    def _window(self):
        parts = (self.window_start_utc, self.window_end_utc, self.window_step_s)
        if any(p is not None for p in parts) and not all(p is not None for p in parts):
            raise ValueError(
                "an epoch window needs window_start_utc, window_end_utc and window_step_s"
            )
        if self.window_start_utc and self.window_end_utc < self.window_start_utc:
            raise ValueError("window_end_utc must not be before window_start_utc")
        if self.source != "tle" and self.path is None and self.source != "nominal":
            raise ValueError(f"orbit source '{self.source}' needs a path")
        return self

    def resolved_epochs_utc(self, default_epoch_utc: datetime) -> list[datetime]:
        """The epochs this configuration asks for, in order."""
        if self.epochs_utc:
            return list(self.epochs_utc)
        if self.window_start_utc is not None:
            step = timedelta(seconds=self.window_step_s)
            out, t = [], self.window_start_utc
            while t <= self.window_end_utc:
                out.append(t)
                t += step
            return out
        return [self.epoch_utc or default_epoch_utc]


class HapsConfig(_Section):
    """The feasible HAPS region (paper Section II) and the count range."""

    alt_min_m: float = Field(18_000.0, gt=0.0, description="Lowest HAPS altitude [m].")
    alt_max_m: float = Field(22_000.0, gt=0.0, description="Highest HAPS altitude [m].")
    min_elevation_deg: float = Field(
        10.0, ge=0.0, lt=90.0, description="Least HAPS elevation from the region centre [deg]."
    )
    count_min: int = Field(1, ge=1, le=64, description="Fewest HAPS (N_min).")
    count_max: int = Field(8, ge=1, le=64, description="Most HAPS (N_max).")
    time_reference: Literal["gps", "gal", "bds", "glo", "own"] = Field(
        "gps",
        description="The GNSS system time the HAPS are synchronised to (their links share "
        "its receiver clock), or 'own': a time of their own, one more receiver clock "
        "(docs/achievable.md Sec. 1).",
    )

    @model_validator(mode="after")
    def _ranges(self):
        if self.alt_max_m <= self.alt_min_m:
            raise ValueError("haps.alt_max_m must be greater than haps.alt_min_m")
        if self.count_max < self.count_min:
            raise ValueError("haps.count_max must be at least haps.count_min")
        return self


class ErrorModelConfig(_Section):
    """One pseudorange error model: a Gaussian or a Gaussian mixture."""

    kind: Literal["gaussian", "mixture"]
    sigma_m: float | None = Field(None, gt=0.0, description="Gaussian standard deviation [m].")
    means_m: list[float] | None = Field(None, description="Mixture means [m].")
    sigmas_m: list[Annotated[float, Field(gt=0.0)]] | None = Field(
        None, description="Mixture standard deviations [m]."
    )
    weights: list[Annotated[float, Field(ge=0.0)]] | None = Field(
        None, description="Mixture weights (sum to 1)."
    )

    @model_validator(mode="after")
    def _complete(self):
        if self.kind == "gaussian" and self.sigma_m is None:
            raise ValueError("a gaussian error model needs sigma_m")
        if self.kind == "mixture":
            if self.means_m is None or self.sigmas_m is None or self.weights is None:
                raise ValueError("a mixture error model needs means_m, sigmas_m and weights")
            if not len(self.means_m) == len(self.sigmas_m) == len(self.weights):
                raise ValueError("means_m, sigmas_m and weights must have the same length")
            if abs(sum(self.weights) - 1.0) > 1e-9:
                raise ValueError("mixture weights must sum to 1")
        return self


def _gauss(sigma_m: float) -> ErrorModelConfig:
    return ErrorModelConfig(kind="gaussian", sigma_m=sigma_m)


def _mix(means, sigmas, weights) -> ErrorModelConfig:
    return ErrorModelConfig(kind="mixture", means_m=means, sigmas_m=sigmas, weights=weights)


class LinkModelsConfig(_Section):
    """LOS and NLOS error models of one source type."""

    los: ErrorModelConfig
    nlos: ErrorModelConfig


_SATELLITE_DEFAULT = LinkModelsConfig(
    los=_gauss(10.0), nlos=_mix([20.0, 40.0, 120.0], [15.0, 20.0, 50.0], [0.5, 0.4, 0.1])
)
_HAPS_DEFAULT = LinkModelsConfig(
    los=_gauss(7.0), nlos=_mix([14.0, 28.0, 84.0], [10.0, 15.0, 35.0], [0.5, 0.4, 0.1])
)


class ErrorsConfig(_Section):
    """Pseudorange error models; the defaults are the paper's Table I."""

    @model_validator(mode="before")
    @classmethod
    def _merge_onto_defaults(cls, data: Any) -> Any:
        # a file may set one model (say errors.haps.los) and keep Table I for the others
        if not isinstance(data, dict):
            return data
        merged = {
            source: {"los": None, "nlos": None, **(data.get(source) or {})}
            if isinstance(data.get(source, {}), dict)
            else data[source]
            for source in ("satellite", "haps")
        }
        defaults = {"satellite": _SATELLITE_DEFAULT, "haps": _HAPS_DEFAULT}
        for source, links in merged.items():
            if isinstance(links, dict):
                for link in ("los", "nlos"):
                    if links[link] is None:
                        links[link] = getattr(defaults[source], link)
        extra = {k: v for k, v in data.items() if k not in merged}
        return {**merged, **extra}

    satellite: LinkModelsConfig = Field(
        default_factory=lambda: _SATELLITE_DEFAULT, description="Satellite links."
    )
    haps: LinkModelsConfig = Field(default_factory=lambda: _HAPS_DEFAULT, description="HAPS links.")


class OptimizerConfig(_Section):
    """The modified ASDNSGA-II: the paper's Table II, and the preset's algorithm switches."""

    preset: Literal["paper", "robust"] = Field(
        "paper",
        description="'paper' follows Algorithm 1 literally; 'robust' mutates per gene, "
        "removes duplicate offspring and adds a rare +-1 count step (see docs/design.md).",
    )
    seed: int = Field(1, ge=0, description="Seed of the optimiser (receivers have their own).")
    population: int = Field(50, ge=4, le=100_000, description="N_pop (even).")
    generations: int = Field(100, ge=1, le=1_000_000, description="N_g.")
    crossover_probability: float = Field(0.9, ge=0.0, le=1.0, description="p_c per pair.")
    mutation_probability: float = Field(0.01, ge=0.0, le=1.0, description="p_m.")
    eta_crossover: float = Field(20.0, gt=0.0, description="SBX distribution index eta_c.")
    eta_mutation: float = Field(20.0, gt=0.0, description="PM distribution index eta_m.")
    threshold_m: float = Field(
        20.0, gt=0.0, description="Threshold tau on the metric (the CRLB by default) [m]."
    )
    metric: Literal["crlb", "wls"] = Field(
        "crlb",
        description="What is planned for: 'crlb', the average 3D CRLB (the paper), or 'wls', "
        "the average RMS error of the mean-corrected WLS (docs/achievable.md Sec. 2).",
    )
    d_dec_threshold: float = Field(0.5, ge=0.0, description="d_dec^th (SBX only above it).")
    d_obj_threshold: float = Field(0.5, ge=0.0, description="d_obj^th (SBX only above it).")
    blx_alpha: float = Field(0.5, ge=0.0, description="BLX-alpha alpha (not in the paper).")
    mutation: Literal["per_pair", "per_gene"] | None = Field(
        None,
        description="What p_m gates: one draw per parent pair (Algorithm 1) or each gene; "
        "empty = the preset's (paper: per_pair, robust: per_gene).",
    )
    eliminate_duplicates: bool | None = Field(
        None, description="Re-mate offspring identical to others; empty = the preset's."
    )
    count_step_prob: float | None = Field(
        None, ge=0.0, le=1.0, description="Chance of a +-1 count step per child; empty = preset's."
    )

    @field_validator("population")
    @classmethod
    def _even(cls, value: int) -> int:
        if value % 2:
            raise ValueError("the population must be even (parents are paired)")
        return value


class OutputConfig(_Section):
    """What a run writes."""

    dir: Path | None = Field(None, description="Run folder; empty = runs/<timestamp>.")
    figures: bool = Field(True, description="Write the figures (in each of formats).")
    report: bool = Field(True, description="Write report.html and the 3D view.")
    formats: list[Literal["png", "pdf"]] = Field(
        ["png"],
        min_length=1,
        description='Figure file formats: "png" (200 dpi) and/or "pdf" (vector, slower).',
    )
    checkpoint_interval_s: float = Field(
        5.0,
        ge=0.0,
        description="Least time between two checkpoints during a run [s] (0 = every "
        "generation); the last generation and Ctrl-C are always written.",
    )

    @field_validator("formats")
    @classmethod
    def _distinct_formats(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError(f"formats lists a format twice: {value}")
        return value


class RunConfig(_Section):
    """A whole hapsplan run: scenario, optimiser and outputs."""

    city: CityConfig = CityConfig()
    receivers: ReceiversConfig = ReceiversConfig()
    orbits: OrbitsConfig = OrbitsConfig()
    haps: HapsConfig = HapsConfig()
    errors: ErrorsConfig = ErrorsConfig()
    optimizer: OptimizerConfig = OptimizerConfig()
    output: OutputConfig = OutputConfig()

    @model_validator(mode="after")
    def _haps_time(self):
        ref = self.haps.time_reference
        if self.orbits.clock_per_system and ref != "own" and ref.upper() not in self.orbits.systems:
            raise ValueError(
                f"haps.time_reference '{ref}' is not one of the systems in use "
                f"{self.orbits.systems}; name one of them (lower case) or 'own'"
            )
        return self


# --------------------------------------------------------------------------- errors
def _model_at(loc: tuple) -> type[BaseModel] | None:
    model: Any = RunConfig
    for part in loc:
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        info = model.model_fields.get(part)
        if info is None:
            return model
        model = info.annotation
        if hasattr(model, "__args__"):  # Optional[...] etc.
            models = [a for a in model.__args__ if isinstance(a, type) and issubclass(a, BaseModel)]
            model = models[0] if models else None
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


def _sentence(err: dict, where: str) -> str:
    loc = tuple(p for p in err["loc"] if isinstance(p, str))
    key = ".".join(str(p) for p in err["loc"])
    if err["type"] == "extra_forbidden":
        parent = _model_at(loc[:-1])
        options = sorted(parent.model_fields) if parent else []
        import difflib  # only for a message

        close = difflib.get_close_matches(loc[-1], options, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        section = ".".join(loc[:-1]) or "the top level"
        return f"{where}: unknown key '{key}' in {section}{hint}."
    message = err["msg"].removeprefix("Value error, ")
    model = _model_at(loc[:-1]) if loc else None
    unit = ""
    if model is not None and loc and loc[-1] in model.model_fields:
        desc = model.model_fields[loc[-1]].description or ""
        if desc.endswith("].") and "[" in desc:
            unit = " [" + desc.rsplit("[", 1)[1].rstrip(".")
    got = err.get("input")
    if err["type"] == "missing":
        # a section written in the file replaces its default whole, so its required keys go too
        return (
            f"{where}: {key} is required (a section given in the file replaces its default "
            "whole; 'hapsplan config' prints the defaults to copy)."
        )
    if isinstance(got, dict):
        return f"{where}: {message}."  # a whole-section rule; its message names the keys
    if message.startswith("Input should be "):
        message = "must be " + message.removeprefix("Input should be ")
        return f"{where}: {key}{unit} {message} (got {got!r})."
    return f"{where}: {key}{unit}: {message} (got {got!r})."


def parse_config(data: dict[str, Any], where: str = "configuration") -> RunConfig:
    """Validate a configuration mapping; raise :class:`ConfigError` with one sentence."""
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        # an unknown key first: it is the likely cause of any other error (a mistyped key)
        first = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
        raise ConfigError(_sentence(first, where)) from None


def read_toml(path: Path, what: str = "configuration file") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is one ConfigError sentence."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} {path} does not exist.") from None
    except OSError as exc:
        raise ConfigError(f"{what} {path} cannot be read ({exc.strerror}).") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{what} {path} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
            f"{exc.start}), which TOML requires."
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML ({exc}).") from None


def load_config(path: str | Path) -> RunConfig:
    """Read and validate a hapsplan TOML configuration file."""
    path = Path(path)
    data = read_toml(path)
    base = path.parent

    def rebase(section: str, key: str) -> None:
        value = data.get(section, {}).get(key) if isinstance(data.get(section), dict) else None
        if isinstance(value, str) and value and not Path(value).expanduser().is_absolute():
            data[section][key] = value if is_synthetic_city(value) else str(base / value)

    for section, key in (
        ("city", "source"),
        ("city", "terrain"),
        ("receivers", "csv"),
        ("orbits", "path"),
    ):
        rebase(section, key)
    return parse_config(data, where=str(path))


# --------------------------------------------------------------------------- TOML output
def _toml_value(value: Any) -> str:
    if isinstance(value, list):  # inline arrays read better than tomli_w's multi-line ones
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    import tomli_w  # only when a configuration is written

    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def _emit_section(model: BaseModel, name: str, lines: list[str]) -> None:
    cls = type(model)
    doc = (cls.__doc__ or "").strip().splitlines()[0]
    lines += ["", f"# {doc}", f"[{name}]"]
    nested = []
    for key, info in cls.model_fields.items():
        value = getattr(model, key)
        if isinstance(value, BaseModel):
            nested.append((key, value))
            continue
        if isinstance(model, ErrorModelConfig) and value is None:
            continue  # keys of the other kind of error model
        if info.description:
            lines.append(f"# {info.description}")
        plain = value if not isinstance(value, Path) else str(value)
        if isinstance(plain, datetime):
            plain = plain.isoformat().replace("+00:00", "Z")
        if isinstance(plain, tuple):
            plain = list(plain)
        if plain is None:
            lines.append(f"# {key} =")
        else:
            dumped = model.model_dump(mode="json", include={key})[key]
            lines.append(f"{key} = {_toml_value(dumped)}")
    for key, value in nested:
        _emit_section(value, f"{name}.{key}", lines)


def to_commented_toml(config: RunConfig) -> str:
    """The configuration as commented TOML that :func:`load_config` reads back unchanged.

    Keys whose value is empty (``None``) are written commented out with their meaning.
    """
    lines = [
        "# hapsplan configuration. Every key is optional; the values shown are the defaults",
        "# (the paper's Wall Street experiment). Paths are relative to this file.",
    ]
    for key in type(config).model_fields:
        _emit_section(getattr(config, key), key, lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def config_reference_markdown() -> str:
    """The configuration reference as Markdown tables, generated from the models.

    README.md embeds this text between ``<!-- config-reference -->`` markers; a test keeps
    the two identical, so the documentation cannot drift from the code.
    """
    lines: list[str] = []

    def section(model: type[BaseModel], name: str, default: BaseModel) -> None:
        doc = (model.__doc__ or "").strip().splitlines()[0]
        lines.extend([f"**`[{name}]`** {doc}", "", "| key | default | meaning |", "|---|---|---|"])
        nested = []
        for key, info in model.model_fields.items():
            value = getattr(default, key)
            if isinstance(value, BaseModel):
                nested.append((type(value), f"{name}.{key}", value))
                continue
            dumped = default.model_dump(mode="json", include={key}).get(key)
            shown = "empty" if value is None else f"`{_toml_value(dumped)}`"
            lines.append(f"| `{key}` | {shown} | {info.description or ''} |")
        lines.append("")
        for sub in nested:
            section(*sub)

    config = RunConfig()
    for key in RunConfig.model_fields:
        value = getattr(config, key)
        section(type(value), key, value)
    return "\n".join(lines).rstrip() + "\n"
