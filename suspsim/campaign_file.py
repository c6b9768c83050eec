"""The campaign file: its models (Campaign with its series, variants, roughness values, seeds
and sweep) and their expansion into runs, one validated RunConfig each (PlannedRun).

A campaign is the product of variants × series values × roughness values × seeds × sweep
values, each applied to the base configuration in that order; the task number of a run is
its place in that product (docs/configuration.md, "How a file expands"). Only pydantic and
suspsim.config are imported: validating a campaign of 100 000 runs loads no simulator code.
"""

from __future__ import annotations

import itertools
import math
import tomllib
import unicodedata
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, ValidationInfo, field_validator, model_validator

from .config import SECTIONS, ConfigError, RunConfig, StrictModel, format_errors


def _no_control_characters(text: str) -> str:
    """`text` unchanged, or ValueError if it holds a control character (a terminal escape
    sequence, a newline, NUL, a bidirectional override, ...): names and labels are printed
    to terminals and stored in netCDF coordinates, where those act or truncate."""
    for k, char in enumerate(text):
        if unicodedata.category(char) in ("Cc", "Cf", "Zl", "Zp"):
            raise ValueError(f"control character {char!r} at position {k}: names may hold "
                             "letters, digits, spaces and punctuation only")
    return text


class Overrides(StrictModel):
    """Partial run configuration: any fields of the RunConfig sections (checked when the
    campaign is expanded, where an unknown or bad field is reported with its path)."""

    seed: int | None = Field(None, description="packing seed of these runs; unset: the "
                             "base's")
    material: dict[str, Any] = Field({}, description="fields of material to override, e.g. "
                                     "{ friction_angle = 20.0 }")
    geometry: dict[str, Any] = Field({}, description="fields of geometry to override")
    loading: dict[str, Any] = Field({}, description="fields of loading to override")
    hydrodynamics: dict[str, Any] = Field({}, description="fields of hydrodynamics to "
                                          "override, e.g. { shear = false }")
    compaction: dict[str, Any] = Field({}, description="fields of compaction to override")
    numerics: dict[str, Any] = Field({}, description="fields of numerics to override")
    output: dict[str, Any] = Field({}, description="fields of output to override")

    def apply(self, data: dict) -> None:
        if self.seed is not None:
            data["seed"] = self.seed
        for section in self.sections():
            data[section].update(getattr(self, section))

    def sections(self) -> list[str]:
        """The sections these overrides change."""
        return [section for section in SECTIONS if getattr(self, section)]


class Series(Overrides):
    """A series of viscous numbers realised by one control quantity (docs/model.md §7)."""

    name: str = Field("", description="label of the series in tables and figures; empty: "
                      "the control")
    control: Literal["viscosity", "shear_rate", "pressure"] = Field(
        "viscosity", description="the quantity that realises each viscous number, set as "
        "loading.iv_control of its runs: 'viscosity' (η follows), 'shear_rate' (γ̇ follows, "
        "give hydrodynamics.viscosity) or 'pressure' (P follows, give "
        "hydrodynamics.viscosity and loading.shear_rate)")
    viscous_number: list[float] = Field(
        min_length=1, description="viscous numbers I_v, one run each (set as "
        "loading.viscous_number)")

    _plain_name = field_validator("name")(_no_control_characters)

    @property
    def label(self) -> str:
        return self.name or self.control


class Variant(Overrides):
    """Named overrides of the base (e.g. which hydrodynamic terms are on)."""

    name: str = Field(min_length=1, description="label of the variant in tables and figures")
    cross_series: bool = Field(
        True, description="true: the variant is applied to every series value; false: it "
        "makes a single run without a series (e.g. the dry reference)"
    )

    _plain_name = field_validator("name")(_no_control_characters)


class Sweep(StrictModel):
    """One parameter varied over a list of values (dotted path into RunConfig)."""

    field: str = Field(description="dotted path of the varied field in the run "
                       "configuration, e.g. 'loading.inertial_number'")
    values: list[Any] = Field(min_length=1, description="its values, one run each: "
                              "numbers, strings or booleans (a run's label stores its value)")

    @field_validator("values")
    @classmethod
    def _scalar_values(cls, values: list[Any]) -> list[Any]:
        # a table or an array would pass the run configuration's checks (a sweep over a
        # whole section) and then fail every run at the end, on the dataset's label
        for k, value in enumerate(values):
            if isinstance(value, str):
                _no_control_characters(value)
            if isinstance(value, dict | list):
                kind = "a table" if isinstance(value, dict) else "an array"
                raise ValueError(  # noqa: TRY004 - pydantic reports ValueError, not TypeError
                    f"value {k} is {kind}: a sweep varies one field (a number, a string or "
                    "a boolean); give the field's full path, e.g. field = 'loading.strain'")
        return values


@dataclass(frozen=True)
class PlannedRun:
    """One run of a campaign: its configuration, the labels of what varies and its run id
    (config.run_id, computed once: it hashes the whole configuration)."""

    config: RunConfig
    labels: dict[str, Any]
    run_id: str = ""


class Campaign(StrictModel):
    """A named set of runs: the product of variants × series values × roughness values ×
    seeds × sweep values, each applied to the base configuration in that order."""

    name: str = Field(
        pattern=r"^[A-Za-z0-9_.-]+$", description="campaign name, also its output folder "
        "results/<name>/; in a file it defaults to the file name without .toml")
    description: str = Field("", description="what the campaign is for, in words")
    base: RunConfig = Field(RunConfig(), description="the run configuration every run starts "
                            "from; the fields it does not give take their defaults")
    series: list[Series] = Field([], description="series of viscous numbers, each realised "
                                 "by one control quantity ([[series]] tables)")
    variants: list[Variant] = Field([], description="named sets of overrides of the base, "
                                    "e.g. which lubrication terms are on ([[variants]] tables)")
    roughness: list[float] = Field(
        [], description="values of material.roughness ε_r, one run each (each checked like "
        "material.roughness)")
    seeds: list[int] = Field([], description="packing seeds, one run each; they replace the "
                             "seed of the base, series and variants")
    sweep: Sweep | None = Field(None, description="one more field varied over a list of "
                                "values ([sweep] table); unset: no sweep")

    def _axes(self, variant: Variant | None) -> tuple[list, list, list, list]:
        """The series points, roughness values, seeds and sweep values a variant crosses
        (a list of one None for an axis that does not vary)."""
        points = [(s, v) for s in self.series for v in s.viscous_number] or [None]
        if variant is not None and not variant.cross_series:
            points = [None]
        return (points, self.roughness or [None], self.seeds or [None],
                self.sweep.values if self.sweep else [None])

    def count(self) -> int:
        """How many runs the campaign has (without building them)."""
        return sum(math.prod(len(axis) for axis in self._axes(v))
                   for v in self.variants or [None])

    def _combinations(self):
        """(variant, point, roughness, seed, sweep value) of every run, in task order."""
        for variant in self.variants or [None]:
            for point, eps, seed, value in itertools.product(*self._axes(variant)):
                yield variant, point, eps, seed, value

    def _build(self, task: int, base: dict, variant, point, eps, seed, value) -> PlannedRun:
        """Run `task` of the given combination, validated; ValueError naming the run and
        the field. The sections nothing changes are the base's own (validated) models,
        which pydantic takes as they are: only the changed ones are copied and checked."""
        touched = set()
        for overrides in (point[0] if point is not None else None, variant):
            if overrides is not None:
                touched.update(overrides.sections())
        if point is not None:
            touched.add("loading")
        if eps is not None:
            touched.add("material")
        if value is not None:
            touched.add(self.sweep.field.split(".")[0])
        data = {key: (item if not isinstance(item, dict) else _copy_tree(item)
                      if key in touched else getattr(self.base, key))
                for key, item in base.items()}
        labels: dict[str, Any] = {}
        if point is not None:
            ser, iv = point
            ser.apply(data)
            data["loading"].update(viscous_number=iv, iv_control=ser.control)
            labels.update(series=ser.label, I_v=iv)
        if variant is not None:
            variant.apply(data)
            labels["variant"] = variant.name
        if eps is not None:
            data["material"]["roughness"] = eps
            labels["roughness"] = eps
        if seed is not None:
            data["seed"] = seed
            labels["seed"] = seed
        if value is not None:
            _set_path(data, self.sweep.field, value)
            labels[self.sweep.field] = value
        try:
            cfg = RunConfig.model_validate(data)
        except ValidationError as exc:
            where = ", ".join(f"{k} = {v}" for k, v in labels.items())
            raise ValueError(f"run {task} ({where or 'base'}): "
                             + format_errors(exc, prefix="")) from None
        short = _too_short_for_a_window(cfg)
        if short:
            where = ", ".join(f"{k} = {v}" for k, v in labels.items())
            raise ValueError(f"run {task} ({where or 'base'}): " + short)
        return PlannedRun(cfg, labels, cfg.run_id)

    def iter_expand(self) -> Iterator[PlannedRun]:
        """All runs, in task order, built one at a time (a campaign of 100 000 runs is
        checked in bounded memory: only the run ids are kept, to refuse duplicates);
        raises ValueError naming the run and the field."""
        base = self.base.model_dump()
        seen: dict[str, int] = {}
        for task, combination in enumerate(self._combinations()):
            planned = self._build(task, base, *combination)
            run_id = planned.run_id
            if run_id in seen:
                raise ValueError(
                    f"runs {seen[run_id]} and {task} have the same configuration "
                    f"({planned.labels}): remove the duplicate (runs that differ only in "
                    "loading.strain, the steady window start or the VTK settings are one run)")
            seen[run_id] = task
            yield planned

    def expand(self) -> list[PlannedRun]:
        """All runs, in task order; raises ValueError naming the run and the field."""
        return list(self.iter_expand())

    def planned(self, task: int) -> PlannedRun:
        """Run `task` alone, built without the others (a job-array task costs what its run
        costs; the campaign's other runs and the uniqueness of their ids are checked by
        validate and by a whole `run`); IndexError when out of range."""
        count = self.count()
        if not 0 <= task < count:
            raise IndexError(f"task {task} out of range: the campaign has {count} runs")
        rest = task
        for variant in self.variants or [None]:
            axes = self._axes(variant)
            size = math.prod(len(axis) for axis in axes)
            if rest >= size:
                rest -= size
                continue
            picks = []
            for axis in reversed(axes):  # the sweep value varies fastest
                rest, k = divmod(rest, len(axis))
                picks.append(axis[k])
            point, eps, seed, value = reversed(picks)
            return self._build(task, self.base.model_dump(), variant, point, eps, seed, value)
        raise AssertionError("unreachable: task < count")

    def runs(self) -> list[RunConfig]:
        """Run configurations in task order."""
        return [p.config for p in self.expand()]

    @model_validator(mode="before")
    @classmethod
    def _no_empty_lists(cls, data: Any) -> Any:
        # an empty list would silently mean "not varied": one run with the base's value
        if isinstance(data, dict):
            for key in ("series", "variants", "roughness", "seeds"):
                if data.get(key) == []:
                    raise ValueError(f"{key} = []: give at least one value, or leave {key} "
                                     "out")
        return data

    @model_validator(mode="after")
    def _expandable(self, info: ValidationInfo) -> Campaign:
        # every run must build (context {"expand": False}: the caller expands it itself,
        # or needs one run only)
        if (info.context or {}).get("expand", True):
            for _ in self.iter_expand():
                pass
        return self

    @model_validator(mode="after")
    def _name_is_a_folder_name(self) -> Campaign:
        # the name is the output folder results/<name>: "." and ".." would write into
        # results/ itself or beside it (a slash is already refused by the pattern)
        if self.name in (".", ".."):
            raise ValueError(f"name = {self.name!r} is not a folder name: use letters, digits, "
                             "'_', '-' or '.', not only dots")
        return self


# fewest samples after output.steady_min_strain for a steady window (steady.MIN_SAMPLES)
MIN_STEADY_SAMPLES = 10


def _too_short_for_a_window(cfg: RunConfig) -> str:
    """Why the run's strain leaves no steady window to average over, or ''."""
    load, out = cfg.loading, cfg.output
    samples = math.floor((load.strain - out.steady_min_strain) / out.record_interval + 1e-9) + 1
    if samples >= MIN_STEADY_SAMPLES:
        return ""
    return (f"loading.strain = {load.strain:g} leaves {max(samples, 0)} samples after "
            f"output.steady_min_strain = {out.steady_min_strain:g} at output.record_interval"
            f" = {out.record_interval:g} (need {MIN_STEADY_SAMPLES}): raise loading.strain to "
            f"at least {out.steady_min_strain + (MIN_STEADY_SAMPLES - 1) * out.record_interval:g}"
            " or lower output.steady_min_strain")


def _copy_tree(data: dict) -> dict:
    """A copy of nested dicts and lists (JSON-like data), sharing only the scalars (the
    expansion copies the base once per run: the dicts are copied whole, in C)."""
    out = dict(data)
    for k, v in out.items():
        if type(v) is dict:
            out[k] = _copy_tree(v)
        elif type(v) is list:
            out[k] = list(v)
    return out


def _set_path(data: dict, path: str, value: Any) -> None:
    keys = path.split(".")
    node = data
    for key in keys[:-1]:
        if not isinstance(node.get(key), dict):
            raise ValueError(  # noqa: TRY004 - reported as a validation error, a ValueError
                f"sweep field {path!r} is not a field of the run configuration")
        node = node[key]
    if keys[-1] not in node:
        raise ValueError(f"sweep field {path!r} is not a field of the run configuration")
    if isinstance(node[keys[-1]], dict):
        raise ValueError(  # noqa: TRY004 - reported as a validation error, a ValueError
            f"sweep field {path!r} is a table of the run configuration, not one field: "
            f"give the path of a field in it, e.g. '{path}.<name>'")
    node[keys[-1]] = value


# the keys that make no runs: a file with nothing else is refused rather than run as the
# defaults (an empty or truncated file is far more often a mistake than a request for the
# 1000-sphere reference run; `[base]` alone asks for the defaults explicitly)
NO_RUN_KEYS = ("name", "description")


def load_campaign(path: str | Path, expand: bool = True) -> Campaign:
    """Read and validate a campaign TOML file; raise ConfigError naming line or field.
    expand false: every field is checked but the runs are not built (the caller builds
    them itself, with iter_expand or planned, and reports their errors)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    text = _decode(path, raw)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message already carries "(at line L, column C)".
        raise ConfigError(f"{path}: TOML syntax error: {exc}") from None
    except RecursionError:  # arrays or tables nested hundreds deep: no campaign file
        raise ConfigError(f"{path}: arrays or inline tables nested too deeply to read: a "
                          "campaign file needs a few levels at most") from None
    if set(data) <= set(NO_RUN_KEYS):
        raise ConfigError(
            f"{path}: no runs: give a [base] table (an empty one runs the defaults) or "
            "[[series]], [[variants]], roughness, seeds or [sweep]")
    data.setdefault("name", path.stem)
    try:
        return Campaign.model_validate(data, context={"expand": expand})
    except ValidationError as exc:
        raise ConfigError(f"{path}: invalid configuration: {format_errors(exc, '')}") from None


def expansion_error(path: str | Path, exc: ValueError) -> ConfigError:
    """The ConfigError load_campaign gives for a run that does not build (`exc`, from
    iter_expand or planned), for a campaign loaded with expand false."""
    return ConfigError(f"{path}: invalid configuration: (top level): Value error, {exc}")


def _decode(path: Path, raw: bytes) -> str:
    """The text of a campaign file: UTF-8 (TOML's only encoding), with or without the byte
    order mark some editors put first; anything else is a ConfigError saying what it is."""
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(f"{path}: the file is UTF-16 text; TOML files are UTF-8: save it "
                          "as UTF-8")
    if b"\x00" in raw:
        raise ConfigError(f"{path}: not a text file (it contains NUL bytes): give the "
                          "campaign's TOML file")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ConfigError(
            f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at line {line}, column "
            f"{column} (a Latin-1 or Windows-1252 file?); TOML files are UTF-8: save it as "
            "UTF-8") from None
