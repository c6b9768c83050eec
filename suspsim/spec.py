"""The run configuration resolved once into a frozen RunSpec, and the Simulation it builds.

`resolve(cfg)` decides everything a run's physics and numerics need: the loading (P, γ̇, η
from whichever of them the configuration gives), the contact law, the parameters of the
optional force terms that are on (each term of outputs.TERMS makes its own from the
configuration: this module names none of them), the plate control, the re-mesh policy,
the time-step factor and the Verlet skin in metres. Everything downstream of the
configuration (the preparation, the Simulation, the recorder, the dataset attributes)
reads RunSpec fields and never the configuration's sections again.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from . import outputs
from .config import MIN_STIFFNESS_MARGIN, Output, RunConfig
from .engine import PlateControl, Simulation
from .integrators import IntegratorParams, make_integrator
from .physics.contact import ContactLaw, Contacts
from .physics.remesh import RemeshPolicy
from .physics.term import TermParams
from .state import TOP, State

# The coupled start of shear (hydrodynamics.pore_pressure) sucks the sample: its transient
# lasts a time proportional to η (H/a)²/α (docs/model.md, the paper's targets), a strain
# proportional to I_v (H/ā)²/α. Measured (docs/validation.md, "The pore pressure at steady
# state"; N = 1000, H = 18 ā, κ/P = 667, α = 100): every coupled run at I_v <= 0.2 ran
# through, I_v (H/ā)²/α <= 0.65; at I_v = 0.3 and 0.45 (0.97 and 1.46) three of four stopped
# on the overlap guard in the start of shear.
SUCTION_RAN_THROUGH = 0.2 * 18.0**2 / 100.0  # the largest I_v (H/ā)²/α all runs survived


class ModelError(ValueError):
    """The configuration cannot be turned into a simulation (e.g. no glued top layer)."""


@dataclass(frozen=True)
class RunSpec:
    """Everything a run's physics and numerics are made of, resolved from a RunConfig.

    pressure P [Pa], shear_rate γ̇ [1/s], viscosity η [Pa s] (0: dry); density ρ [kg/m³],
    radius_mean ā [m]; law: the contact law; terms: the parameters of the optional force
    terms that are on, in evaluation order (physics.term.TermParams); remesh: their re-mesh
    policy; constant_velocity: hold V
    fixed instead of γ̇; plate_mass: top plate mass [kg] (None: the mass of its glued
    layer); integration: how a step advances (the dashpots' scheme, suspsim.integrators);
    dt_factor c_dt; maxwell_dt_factor: c_M of the Maxwell springs, or None (counted with the
    contacts); time_step: the elastic critical time, "per_sphere" or "spectral" (both:
    timestep.TimeStep); skin: Verlet skin [m]; max_overlap: the
    divergence threshold (overlap over the smaller radius); strain: total shear strain;
    output: what to record.
    config: the source configuration (for identity and the preparation's own settings).
    """

    config: RunConfig
    pressure: float
    shear_rate: float
    viscosity: float
    density: float
    radius_mean: float
    law: ContactLaw
    terms: tuple[TermParams, ...]
    remesh: RemeshPolicy
    constant_velocity: bool
    plate_mass: float | None
    integration: IntegratorParams
    dt_factor: float
    maxwell_dt_factor: float | None
    time_step: str
    skin: float
    max_overlap: float
    strain: float
    output: Output

    @property
    def run_id(self) -> str:
        return self.config.run_id

    @property
    def wet(self) -> bool:
        """True when a fluid acts (a term is on in a run of viscosity η > 0)."""
        return self.viscosity > 0 and bool(self.terms)

    def term(self, name: str) -> TermParams | None:
        """The parameters of the term `name` (ForceTerm.name), or None when it is off."""
        for decl, params in zip(_declarations(self.terms), self.terms, strict=True):
            if decl.term == name:
                return params
        return None

    @property
    def viscous_number(self) -> float:
        """Imposed I_v = η γ̇ / P."""
        return self.viscosity * self.shear_rate / self.pressure

    @property
    def mean_diameter(self) -> float:
        return 2.0 * self.radius_mean

    def warnings(self) -> list[str]:
        """What in this run's set-up is likely to spoil its results (validate prints it)."""
        out = []
        margin = self.law.stiffness * self.law.roughness / self.pressure
        if not self.law.offset_mode and margin < MIN_STIFFNESS_MARGIN:
            out.append(
                f"κ ε_r / P = {margin:.3g} < {MIN_STIFFNESS_MARGIN:g} in threshold mode: "
                "contacts deflect through the roughness layer onto the gap floor; raise "
                "material.stiffness or set material.stiffness_per_pressure (κ/P)")
        out += self._suction_warning()
        return out

    def _suction_warning(self) -> list[str]:
        """A warning when a coupled run's start-up suction lasts longer (in strain) than in
        any measured coupled run that ran through: I_v (H/ā)²/α above
        SUCTION_RAN_THROUGH."""
        pore = self.term("pore_flow")
        if pore is None or self.pressure <= 0:
            return []
        alpha, height = pore.alpha, self.config.geometry.height_ratio
        iv = self.viscous_number
        strain = iv * height**2 / alpha
        if strain <= SUCTION_RAN_THROUGH * (1 + 1e-9):
            return []
        needed = iv * height**2 / SUCTION_RAN_THROUGH
        return [(f"pore pressure with hydrodynamics.permeability_factor α = {alpha:g} at "
                 f"I_v = {iv:.3g} and H = {height:g} ā: the strain over which the suction of "
                 f"the start of shear relaxes grows like I_v (H/ā)²/α, here {strain:.3g}, "
                 f"{strain / SUCTION_RAN_THROUGH:.3g} times the most at which the measured "
                 "coupled runs all ran through (0.65); at 1.5 and 2.2 times that, three of "
                 "four stopped on the overlap guard (docs/validation.md). The run is likely "
                 f"to stop there early: set permeability_factor >= {needed:.3g} (α = 100, as "
                 "in the paper's shear campaigns, suffices up to I_v = 0.2 at H = 18 ā), or "
                 "stiffer contacts (material.stiffness_per_pressure)")]

    def hydrodynamic_terms(self) -> str:
        """Which hydrodynamic terms are on, in words (dataset attribute)."""
        if not self.wet:
            return "none (dry)"
        words = [p.describe() for p in self.terms]
        if self.term("lubrication") is None:
            words.insert(0, "no lubrication")
        return "; ".join(words)


def _params_class(decl: outputs.TermOutputs) -> type:
    """The TermParams class a term's declaration names ("module:class")."""
    module, name = decl.params.split(":")
    return getattr(importlib.import_module(module), name)


def _declarations(terms: tuple[TermParams, ...]) -> list[outputs.TermOutputs]:
    """The declaration (outputs.TERMS) of each term's parameters."""
    by_class = {_params_class(d): d for d in outputs.TERMS if d.params}
    return [by_class[type(p)] for p in terms]


def resolve(cfg: RunConfig) -> RunSpec:
    """The RunSpec of a configuration."""
    rates = cfg.rates()
    m, hydro, num = cfg.material, cfg.hydrodynamics, cfg.numerics
    eta = rates.viscosity
    law = ContactLaw.from_material(m, rates.pressure)
    made = (_params_class(d).from_config(cfg, rates) for d in outputs.TERMS if d.params)
    return RunSpec(
        config=cfg, pressure=rates.pressure, shear_rate=rates.shear_rate, viscosity=eta,
        density=m.density, radius_mean=m.radius_mean, law=law,
        terms=tuple(p for p in made if p is not None),
        remesh=RemeshPolicy(hydro.remesh_interval, hydro.remesh_displacement,
                            hydro.remesh_method),
        constant_velocity=cfg.loading.velocity_control == "constant_velocity",
        plate_mass=cfg.loading.plate_mass, integration=IntegratorParams.from_config(num),
        dt_factor=num.dt_factor,
        maxwell_dt_factor=num.maxwell_dt_factor,
        time_step=num.time_step, skin=num.skin * m.radius_mean, max_overlap=num.max_overlap,
        strain=cfg.loading.strain, output=cfg.output,
    )


def force_terms(spec: RunSpec) -> tuple:
    """The force terms after the contacts, in the order of outputs.TERMS (lubrication,
    then the pore-pressure coupling)."""
    return tuple(p.make_term(spec.law) for p in spec.terms)


def build_simulation(spec: RunSpec, state: State) -> Simulation:
    """The shear Simulation of a prepared state (glued layers set, spheres at rest)."""
    plate_mass = spec.plate_mass or float(state.mass[state.group == TOP].sum())
    if plate_mass <= 0:
        raise ModelError("no sphere is glued to the top plate")
    plates = PlateControl(
        pressure=spec.pressure, shear_rate=spec.shear_rate,
        constant_velocity=spec.constant_velocity, plate_mass=plate_mass,
    )
    return Simulation(
        state, Contacts(spec.law, spec.skin), plates, terms=force_terms(spec),
        remesh=spec.remesh, dt_factor=spec.dt_factor, time_step=spec.time_step,
        maxwell_dt_factor=spec.maxwell_dt_factor, integrator=make_integrator(spec.integration),
    )
