"""Validated configuration: one run (RunConfig) and a campaign (base run + a sweep).

Every default is the reference set-up of MODEL.md §7. All quantities are SI. Models forbid
unknown keys, so a typo in a campaign file is an error that names the field, not a silently
ignored setting. Types are strict: a number must be a TOML number (an integer is accepted
where a float is expected, a boolean or a string is not), a flag a TOML boolean, and no
value anywhere may be inf or nan.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

# Part of every packing id: bump it when setup.py changes the packing it makes for the same
# configuration, so that stale cached packings are not reused.
PACKING_ALGORITHM = 1


DEFAULT_PRESSURE = 750.0  # P of the reference set-up [Pa] (MODEL.md §7)
DEFAULT_STIFFNESS = 5e5  # κ of the reference set-up [Pa] (κ/P = 667 at P = 750 Pa)
# threshold mode: below this κ ε_r / P a large share of contacts deflect through the
# roughness onto the gap floor (mean δ/ε ≈ 0.5 at κ/P = 667, 0.9 at κ/P = 167)
MIN_STIFFNESS_MARGIN = 25.0


class ConfigError(Exception):
    """Bad input: the message names the file, the line or the field, and what is allowed."""


class _Model(BaseModel):
    # strict: `pressure = true` must not become 1 Pa nor `"2"` the number 2 (pydantic's
    # strict float still takes an int); allow_inf_nan: an infinite or undefined value is
    # never a setting, and it would surface much later as a cryptic numerical failure
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, strict=True,
                              allow_inf_nan=False)


class Material(_Model):
    """Spheres and their contacts (MODEL.md §2, §3)."""

    density: float = Field(2500.0, gt=0, description="grain density ρ [kg/m³]")
    radius_mean: float = Field(0.025, gt=0, description="mean radius a [m]")
    radius_halfwidth: float = Field(
        0.01, ge=0, description="radii uniform in [a − w, a + w] [m]"
    )
    stiffness: float | None = Field(
        None, gt=0, description="κ = k_n / a [Pa] (None: 5e5 Pa, or stiffness_per_pressure "
        "times P when that is set)")
    stiffness_per_pressure: float | None = Field(
        None, gt=0, description="κ/P: contact stiffness relative to the normal stress (the "
        "reference 5e5 Pa at 750 Pa is 667), so that a series varying P keeps the grains "
        "equally rigid")
    stiffness_ratio: float = Field(0.5, gt=0, le=1, description="k_s / k_n")
    friction_angle: float = Field(30.0, ge=0, lt=90, description="contact friction angle [deg]")
    roughness: float = Field(0.035, ge=0, le=0.5, description="ε_r: roughness ε = ε_r a")
    roughness_mode: Literal["threshold", "offset"] = "threshold"
    restitution: float | None = Field(
        None, gt=0, le=1, description="normal restitution coefficient (None: no contact damping)"
    )

    def kappa(self, pressure: float) -> float:
        """κ [Pa] at the normal stress P [Pa]."""
        if self.stiffness_per_pressure is not None:
            return self.stiffness_per_pressure * pressure
        return DEFAULT_STIFFNESS if self.stiffness is None else self.stiffness

    @model_validator(mode="after")
    def _one_stiffness(self) -> Material:
        if self.stiffness is not None and self.stiffness_per_pressure is not None:
            raise ValueError("give material.stiffness (κ [Pa]) or "
                             "material.stiffness_per_pressure (κ/P), not both")
        return self

    @model_validator(mode="after")
    def _radii_positive(self) -> Material:
        if self.radius_halfwidth >= self.radius_mean:
            raise ValueError(
                f"radius_halfwidth ({self.radius_halfwidth}) must be smaller than "
                f"radius_mean ({self.radius_mean}) so that every radius is positive"
            )
        return self


class Geometry(_Model):
    """The shear cell: N spheres between plates, periodic in x and z (MODEL.md §1, §7)."""

    n_particles: int = Field(1000, ge=20, le=200_000)
    height_ratio: float = Field(
        18.0, ge=4, le=200, description="target height after compaction, H / a (mean radius)"
    )
    aspect_ratio: float = Field(1.0, gt=0.2, le=5, description="L / W (x length over z width)")
    phi_estimate: float = Field(
        0.6, gt=0.3, lt=0.74, description="solid fraction expected after compaction, sizes L, W"
    )


class Loading(_Model):
    """Normal stress, shear rate and viscous number (MODEL.md §1, §7).

    With `viscous_number` set, `iv_control` says which quantity realises it:
    'viscosity' (P and γ̇ as given, η = I_v P / γ̇), 'shear_rate' (P and η given,
    γ̇ = I_v P / η) or 'pressure' (η and γ̇ given, P = η γ̇ / I_v). γ̇, where it is not
    derived, is `shear_rate` or follows from the inertial number I = γ̇ d̄ √(ρ/P).
    """

    pressure: float | None = Field(
        None, gt=0, description="imposed normal stress P [Pa] (None: 750 Pa, or derived "
        "from viscous_number when iv_control = 'pressure')"
    )
    inertial_number: float | None = Field(
        None, gt=0, le=1, description="I = γ̇ d̄ √(ρ/P) setting γ̇ (None: 0.14, lowered to "
        "5 I_v below I_v = 0.028, and 0.005 when dry)"
    )
    shear_rate: float | None = Field(None, gt=0, description="γ̇ [1/s]; overrides inertial_number")
    viscous_number: float | None = Field(None, gt=0, le=10, description="I_v = η γ̇ / P")
    iv_control: Literal["viscosity", "shear_rate", "pressure"] = "viscosity"
    velocity_control: Literal["constant_shear_rate", "constant_velocity"] = "constant_shear_rate"
    strain: float = Field(5.0, gt=0, le=1000, description="total shear strain to run")
    plate_mass: float | None = Field(
        None, gt=0, description="top plate mass [kg] (None: the mass of its glued layer)"
    )

    @model_validator(mode="after")
    def _one_rate(self) -> Loading:
        # the shear rate would win and the inertial number be silently ignored
        if self.shear_rate is not None and self.inertial_number is not None:
            raise ValueError("give loading.shear_rate or loading.inertial_number, not both")
        return self


class Hydrodynamics(_Model):
    """Interstitial fluid and the lubrication terms (MODEL.md §4); η = 0 is a dry run."""

    viscosity: float | None = Field(
        None, ge=0, description="η [Pa s] (None: derived from loading.viscous_number, or dry)"
    )
    normal: bool = Field(True, description="normal lubrication (visco-elastic, Maxwell)")
    shear: bool = Field(True, description="shear lubrication force and its torques")
    rolling: bool = Field(True, description="rolling lubrication torque")
    twist: bool = Field(True, description="twisting lubrication torque")
    shear_model: Literal["frankel_acrivos", "jeffrey_onishi"] = "frankel_acrivos"
    rolling_coefficient: float = Field(
        0.6, gt=0, le=10, description="leading coefficient of c_r: 3/5 (default, Jeffrey & "
        "Onishi's exact pure-rolling value), 3/2 (the paper's printed formula), 3/20 (YADE)")
    min_gap: float = Field(0.01, gt=0, le=1, description="h_min / ε (threshold mode)")
    maxwell_gap: Literal["geometric", "deflected"] = Field(
        "geometric", description="gap of ν_n: h, or h − F/k_n as in YADE"
    )
    pore_pressure: bool = Field(False, description="DEM-PFV pore-pressure coupling")
    permeability_factor: float = Field(
        1.0, gt=0, le=1e4, description="α: conductances K = α S R_h² / (2 η l)"
    )
    pairs: Literal["delaunay", "cutoff"] = "delaunay"
    cutoff: float = Field(1.0, gt=0, le=10, description="h_cut / a for pairs = 'cutoff'")
    remesh_interval: int = Field(100, ge=1, le=100_000, description="steps between meshes")
    remesh_displacement: float = Field(
        0.3, gt=0, le=5, description="re-mesh early once a sphere moved this fraction of a"
    )


class Compaction(_Model):
    """Preparation: random loose packing compacted to P, dry, at reduced friction."""

    initial_phi: float = Field(0.3, gt=0.05, le=0.4, description="solid fraction of the gas")
    friction_angle: float = Field(5.0, ge=0, lt=90, description="friction during compaction [deg]")
    damping: float = Field(0.4, ge=0, lt=1, description="Cundall local damping during compaction")
    plate_speed: float = Field(
        0.05, gt=0, description="largest top plate speed during compaction, in units of "
        "a·√(κ a / m) (keeps impact overlaps near 1 % of a)"
    )
    tolerance: float = Field(0.01, gt=0, lt=0.5, description="|T_y − P| / P and unbalanced force")
    max_steps: int = Field(2_000_000, ge=1000)


class Numerics(_Model):
    """Time step and neighbour search (MODEL.md §2)."""

    dt_factor: float = Field(0.2, gt=0, le=1, description="c_dt, fraction of the critical step")
    skin: float = Field(
        0.4, gt=0, le=2, description="Verlet skin in units of the mean radius"
    )
    max_overlap: float = Field(
        0.3, gt=0, le=2, description="a run stops as diverged beyond this overlap / radius"
    )


class Output(_Model):
    """What is recorded and how the steady state is averaged."""

    record_interval: float = Field(0.01, gt=0, le=1, description="strain between samples")
    steady_min_strain: float = Field(
        1.0, ge=0, description="the steady window starts at the earliest at this strain"
    )
    bulk_band: float = Field(0.6, gt=0, le=1, description="φ_bulk: central fraction of H")
    profile_bins: int = Field(20, ge=2, le=1000, description="height bins for the mean flow")
    microstructure_bins: int = Field(
        18, ge=2, le=360, description="angle bins on [0, π) of the xy-plane microstructure"
    )
    snapshots: bool = Field(
        True, description="write VTK snapshots (spheres and interaction network) of the "
        "final state, and every snapshot_interval of strain if that is set"
    )
    snapshot_interval: float | None = Field(
        None, gt=0, description="strain between VTK snapshots (None: the final state only)"
    )


class RunConfig(_Model):
    """Everything that determines one run; its hash is the run id."""

    seed: int = Field(0, ge=0, lt=2**32)
    material: Material = Material()
    geometry: Geometry = Geometry()
    loading: Loading = Loading()
    hydrodynamics: Hydrodynamics = Hydrodynamics()
    compaction: Compaction = Compaction()
    numerics: Numerics = Numerics()
    output: Output = Output()

    @property
    def run_id(self) -> str:
        """Stable id: hash of the canonical JSON (sorted keys) of the configuration."""
        return _hash(self.model_dump(mode="json"))

    @property
    def packing_id(self) -> str:
        """Hash of what determines the prepared packing, so that a series reuses one."""
        m = self.material
        return _hash(
            {
                "algorithm": PACKING_ALGORITHM,
                "seed": self.seed,
                "geometry": self.geometry.model_dump(mode="json"),
                "compaction": self.compaction.model_dump(mode="json"),
                "pressure": self.rates().pressure,
                "material": m.model_dump(
                    mode="json", exclude={"friction_angle", "restitution"}
                ),
                "skin": self.numerics.skin,
                "dt_factor": self.numerics.dt_factor,
            }
        )

    @model_validator(mode="after")
    def _rates_consistent(self) -> RunConfig:
        try:
            rates = self.rates()  # raises ValueError naming the fields in conflict
        except ArithmeticError as exc:  # finite inputs whose combination overflows
            raise ValueError(f"the loading cannot be resolved: {exc}") from None
        bad = [f"{name} = {value!r}" for name, value in
               (("P [Pa]", rates.pressure), ("shear rate [1/s]", rates.shear_rate),
                ("viscosity [Pa s]", rates.viscosity),
                ("kappa [Pa]", self.material.kappa(rates.pressure)))
               if not math.isfinite(value) or (value <= 0 and not name.startswith("visc"))]
        if bad:
            raise ValueError("the loading resolves to " + ", ".join(bad)
                             + ": the values given are too large or too small to combine")
        return self

    def rates(self) -> Rates:
        """P, γ̇, η and the I target of this run, resolved as Loading's docstring says."""
        load, eta = self.loading, self.hydrodynamics.viscosity
        pressure = DEFAULT_PRESSURE if load.pressure is None else load.pressure
        d_mean = 2.0 * self.material.radius_mean
        rho = self.material.density
        iv = load.viscous_number
        if iv is not None and load.inertial_number is None and load.shear_rate is None:
            i_target = 0.14 if iv >= 0.028 else 5.0 * iv
        elif iv is None and load.inertial_number is None:
            i_target = 0.005 if not eta else 0.14
        else:
            i_target = load.inertial_number

        def rate_at(pressure: float) -> float:
            if load.shear_rate is not None:
                return load.shear_rate
            return i_target / (d_mean * math.sqrt(rho / pressure))

        if iv is None:
            return Rates(pressure, rate_at(pressure), eta or 0.0)
        if load.iv_control == "viscosity":
            if eta is not None:
                raise ValueError(
                    "hydrodynamics.viscosity is derived from loading.viscous_number when "
                    "loading.iv_control = 'viscosity': give one of them"
                )
            rate = rate_at(pressure)
            return Rates(pressure, rate, iv * pressure / rate)
        if eta is None or eta <= 0:
            raise ValueError(
                f"loading.iv_control = '{load.iv_control}' needs hydrodynamics.viscosity > 0"
            )
        if load.iv_control == "shear_rate":
            if load.shear_rate is not None or load.inertial_number is not None:
                raise ValueError(
                    "loading.shear_rate and loading.inertial_number are derived from "
                    "loading.viscous_number when loading.iv_control = 'shear_rate'"
                )
            return Rates(pressure, iv * pressure / eta, eta)
        if load.pressure is not None:
            raise ValueError(
                "loading.pressure is derived from loading.viscous_number when "
                "loading.iv_control = 'pressure'"
            )
        if load.shear_rate is None:
            raise ValueError("loading.iv_control = 'pressure' needs loading.shear_rate")
        return Rates(eta * load.shear_rate / iv, load.shear_rate, eta)

    def shear_rate(self) -> float:
        """Imposed γ̇ [1/s]."""
        return self.rates().shear_rate


@dataclass(frozen=True)
class Rates:
    """Resolved loading of a run: P [Pa], γ̇ [1/s], η [Pa s]."""

    pressure: float
    shear_rate: float
    viscosity: float

    @property
    def viscous_number(self) -> float:
        return self.viscosity * self.shear_rate / self.pressure


SECTIONS = ("material", "geometry", "loading", "hydrodynamics", "compaction", "numerics",
            "output")


class _Overrides(_Model):
    """Partial run configuration: any fields of the RunConfig sections (checked when the
    campaign is expanded, where an unknown or bad field is reported with its path)."""

    seed: int | None = None
    material: dict[str, Any] = {}
    geometry: dict[str, Any] = {}
    loading: dict[str, Any] = {}
    hydrodynamics: dict[str, Any] = {}
    compaction: dict[str, Any] = {}
    numerics: dict[str, Any] = {}
    output: dict[str, Any] = {}

    def apply(self, data: dict) -> None:
        if self.seed is not None:
            data["seed"] = self.seed
        for section in SECTIONS:
            data[section].update(getattr(self, section))


class Series(_Overrides):
    """A series of viscous numbers realised by one control quantity (MODEL.md §7)."""

    name: str = Field("", description="label (default: the control)")
    control: Literal["viscosity", "shear_rate", "pressure"] = "viscosity"
    viscous_number: list[float] = Field(min_length=1, description="I_v values")

    @property
    def label(self) -> str:
        return self.name or self.control


class Variant(_Overrides):
    """Named overrides of the base (e.g. which hydrodynamic terms are on)."""

    name: str = Field(min_length=1)
    cross_series: bool = Field(
        True, description="crossed with every series value; False: one run (e.g. dry)"
    )


class Sweep(_Model):
    """One parameter varied over a list of values (dotted path into RunConfig)."""

    field: str = Field(description="dotted path, e.g. 'loading.inertial_number'")
    values: list[Any] = Field(min_length=1)


@dataclass(frozen=True)
class PlannedRun:
    """One run of a campaign: its configuration and the labels of what varies."""

    config: RunConfig
    labels: dict[str, Any]


class Campaign(_Model):
    """A named set of runs: the product of variants × series values × roughness values ×
    seeds × sweep values, each applied to the base configuration in that order."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    base: RunConfig = RunConfig()
    series: list[Series] = []
    variants: list[Variant] = []
    roughness: list[float] = Field([], description="values of material.roughness (ε_r)")
    seeds: list[int] = []
    sweep: Sweep | None = None

    def expand(self) -> list[PlannedRun]:
        """All runs, in task order; raises ValueError naming the run and the field."""
        base = self.base.model_dump()
        series_points = [(s, v) for s in self.series for v in s.viscous_number] or [None]
        planned, seen = [], {}
        for variant in self.variants or [None]:
            points = series_points if variant is None or variant.cross_series else [None]
            for point in points:
                for eps in self.roughness or [None]:
                    for seed in self.seeds or [None]:
                        for value in (self.sweep.values if self.sweep else [None]):
                            data = json.loads(json.dumps(base))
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
                                raise ValueError(
                                    f"run {len(planned)} ({where or 'base'}): "
                                    + _format_errors(exc, prefix="")
                                ) from None
                            short = _too_short_for_a_window(cfg)
                            if short:
                                where = ", ".join(f"{k} = {v}" for k, v in labels.items())
                                raise ValueError(f"run {len(planned)} ({where or 'base'}): "
                                                 + short)
                            if cfg.run_id in seen:
                                raise ValueError(
                                    f"runs {seen[cfg.run_id]} and {len(planned)} have the same "
                                    f"configuration ({labels}): remove the duplicate"
                                )
                            seen[cfg.run_id] = len(planned)
                            planned.append(PlannedRun(cfg, labels))
        return planned

    def runs(self) -> list[RunConfig]:
        """Run configurations in task order."""
        return [p.config for p in self.expand()]

    @model_validator(mode="after")
    def _expandable(self) -> Campaign:
        self.expand()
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


def _set_path(data: dict, path: str, value: Any) -> None:
    keys = path.split(".")
    node = data
    for key in keys[:-1]:
        if not isinstance(node.get(key), dict):
            raise ValueError(f"sweep field {path!r} is not a field of the run configuration")
        node = node[key]
    if keys[-1] not in node:
        raise ValueError(f"sweep field {path!r} is not a field of the run configuration")
    node[keys[-1]] = value


def _hash(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _format_errors(exc: ValidationError, prefix: str) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        where = f"{prefix}{loc}" if loc else prefix.rstrip(".") or "(top level)"
        value = err.get("input")
        shown = "" if isinstance(value, dict) else f" (got {value!r})"
        lines.append(f"{where}: {err['msg']}{shown}")
    return "; ".join(lines)


# the keys that make no runs: a file with nothing else is refused rather than run as the
# defaults (an empty or truncated file is far more often a mistake than a request for the
# 1000-sphere reference run; `[base]` alone asks for the defaults explicitly)
NO_RUN_KEYS = ("name", "description")


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign TOML file; raise ConfigError naming line or field."""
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
    if set(data) <= set(NO_RUN_KEYS):
        raise ConfigError(
            f"{path}: no runs: give a [base] table (an empty one runs the defaults) or "
            "[[series]], [[variants]], roughness, seeds or [sweep]")
    data.setdefault("name", path.stem)
    try:
        return Campaign.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: invalid configuration: {_format_errors(exc, '')}") from None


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
