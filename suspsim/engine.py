"""Simulation: a State, its force terms, the re-mesh schedule, the time step and the
integrator (suspsim.integrators: the top plate and the spheres).

One step: every term prepares (the contacts rebuild their Verlet list if needed), the
re-mesh schedule re-meshes the terms that follow it, dt is re-estimated if a pair list or
mesh changed (suspsim.timestep), then the forces (contacts first, then the other terms in
order), then the integrator's solve (implicit dashpots), then the integrator moves the top
plate (a rigid body with its glued spheres under −P S plus the load of the sample; or,
during compaction, a velocity servo) and the spheres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._kernels import integrate as ki
from .integrators import IntegratorParams, Leapfrog, make_integrator
from .physics.contact import Contacts
from .physics.remesh import RemeshPolicy, RemeshSchedule
from .physics.term import ForceTerm, PairForces
from .state import TOP, State
from .timestep import TimeStep


@dataclass
class PlateControl:
    """How the plates move.

    pressure: imposed normal stress P [Pa]; shear_rate: γ̇ [1/s] (0 during compaction);
    constant_velocity: hold V fixed at its initial γ̇ H instead of γ̇; plate_mass: [kg];
    servo_speed: if set, the top plate is velocity-driven, v_y = −servo_speed ·
    clip((P − T_y)/P, −1, 1) [m/s], instead of moving as a rigid body (0: held fixed).
    """

    pressure: float
    shear_rate: float = 0.0
    constant_velocity: bool = False
    plate_mass: float = 1.0
    servo_speed: float | None = None

    @property
    def rigid_body(self) -> bool:
        """True when the top plate's y velocity is integrated (not imposed by the servo)."""
        return self.servo_speed is None


class Simulation:
    """DEM shear cell: a contact term plus other force terms. Arrays are owned by the State
    and the terms, and updated in place."""

    def __init__(
        self,
        state: State,
        contacts: Contacts,
        plates: PlateControl,
        terms: tuple[ForceTerm, ...] = (),
        remesh: RemeshPolicy | None = None,
        dt_factor: float = 0.2,
        damping: float = 0.0,
        time_step: str = "per_sphere",
        maxwell_dt_factor: float | None = None,
        integrator: Leapfrog | None = None,
    ):
        """contacts: the contact term; terms: the other force terms, evaluated after the
        contacts in this order; remesh: the re-mesh policy of the terms that follow one
        (default RemeshPolicy()); dt_factor: c_dt, the fraction of the critical step;
        damping: Cundall local damping (compaction only); time_step: how the elastic
        critical time is estimated, "per_sphere" or "spectral"; maxwell_dt_factor: c_M of
        the Maxwell lubrication springs, or None to count them with the contacts under
        dt_factor (timestep.TimeStep); integrator: how a step advances (default: the
        default scheme, backward-Euler dashpots: integrators.make_integrator)."""
        self.state = state
        self.contacts = contacts
        self.plates = plates
        self.terms: tuple[ForceTerm, ...] = (contacts, *terms)
        self.time_step = TimeStep(dt_factor, time_step, maxwell_dt_factor)
        self.integrator = integrator or make_integrator(IntegratorParams())
        self.damping = damping
        n = state.n
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.v_bottom = np.zeros(3)  # plate velocities [m/s], from the state's plate speed
        self.v_top = np.zeros(3)
        self.n_steps = 0
        self.dt = 0.0
        self.dt_stale = False  # a pair list or mesh changed: dt is re-estimated
        state.plate_speed = plates.shear_rate * state.height
        self.set_plate_velocities()
        meshed = [t for t in self.terms if t.uses_remesh]
        self.remesh = RemeshSchedule(remesh or RemeshPolicy()) if meshed else None
        mesh = self.remesh.start(state) if meshed else None
        for term in self.terms:
            self.integrator.adopt(term)
            term.attach(self, mesh if term.uses_remesh else None)
        self.update_dt()

    def add_term(self, term: ForceTerm, remesh: RemeshPolicy | None = None) -> None:
        """Add a force term to a running simulation (e.g. the fluid after a dry settling);
        remesh: the policy of the schedule if this is its first re-meshing term."""
        self.terms = (*self.terms, term)
        mesh = None
        if term.uses_remesh:
            if self.remesh is None:
                self.remesh = RemeshSchedule(remesh or RemeshPolicy())
                mesh = self.remesh.start(self.state)
            else:
                mesh = self.remesh.current(self.state)
        self.integrator.adopt(term)
        term.attach(self, mesh)
        self.update_dt()

    # -- checkpoints ----------------------------------------------------------------------
    def checkpoint(self) -> dict[str, np.ndarray]:
        """All state needed to continue bit for bit: the State, the step counter and dt,
        the re-mesh schedule, the integrator's and each term's own (keys prefixed 'state/',
        'sim/', 'remesh/', 'integrator/', 'term/<name>/'). Arrays are copies."""
        out = {f"state/{k}": np.array(v) for k, v in vars(self.state).items()}
        out["sim/dt"] = np.array(self.dt)
        out["sim/n_steps"] = np.array(self.n_steps)
        if self.remesh is not None:
            out.update({f"remesh/{k}": v for k, v in self.remesh.checkpoint().items()})
        out.update({f"integrator/{k}": v for k, v in self.integrator.checkpoint().items()})
        for term in self.terms:
            out.update({f"term/{term.name}/{k}": v for k, v in term.checkpoint().items()})
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Continue from a checkpoint of a Simulation built with the same configuration."""

        def part(prefix: str) -> dict[str, np.ndarray]:
            return {k[len(prefix):]: v for k, v in snap.items() if k.startswith(prefix)}

        for name, value in part("state/").items():
            setattr(self.state, name, value[()] if value.ndim == 0 else value.copy())
        self.dt = float(snap["sim/dt"])
        self.n_steps = int(snap["sim/n_steps"])
        if self.remesh is not None:
            self.remesh.restore(part("remesh/"))
        self.integrator.restore(part("integrator/"))
        for term in self.terms:
            term.restore(part(f"term/{term.name}/"))
        self.set_plate_velocities()

    # -- time step ------------------------------------------------------------------------
    def update_dt(self) -> None:
        """Re-estimate dt; the integrator chooses between the limits it is given (the "auto"
        scheme may switch between explicit and implicit dashpots here)."""
        self.dt = self.integrator.estimate_dt(self, self.time_step)
        self.dt_stale = False

    # -- one step ----------------------------------------------------------------------
    def compute_forces(self) -> None:
        """Forces and torques at the current positions.

        Pair lists and meshes are updated first, then dt once: every force of a step must
        use the dt the step is advanced with (a spring increment k_s u dt with another dt
        than the position update would not match the displacement)."""
        s = self.state
        for term in self.terms:
            term.prepare(self)
        if self.remesh is not None and self.remesh.due(s):
            mesh = self.remesh.remesh(s)
            for term in self.terms:
                if term.uses_remesh:
                    term.on_remesh(self, mesh)
        if self.dt_stale:
            self.update_dt()
        self.force.fill(0.0)
        self.torque.fill(0.0)
        for term in self.terms:
            term.add_forces(self)
        self.integrator.solve(self)

    def top_load(self) -> np.ndarray:
        """Force [3] [N] the sample exerts on the top plate and its glued spheres."""
        plates = np.zeros((2, 3))
        for term in self.terms:
            load = term.plate_load()
            if load is not None:
                plates += load
        return ki.group_force(self.force, self.state.group, TOP) + plates[1]

    def advance(self) -> None:
        """Move the top plate, then the spheres, by one step (forces must be current)."""
        self.integrator.advance(self)
        self.state.time += self.dt
        self.state.strain += self.shear_rate * self.dt
        self.n_steps += 1

    def step(self) -> None:
        self.compute_forces()
        self.advance()

    def set_plate_velocities(self) -> None:
        """The plates' velocities [3] [m/s] from the state's plate speed and y velocity."""
        s = self.state
        self.v_bottom[:] = (-0.5 * s.plate_speed, 0.0, 0.0)
        self.v_top[:] = (0.5 * s.plate_speed, s.plate_vy, 0.0)

    # -- what the recorder and the writers read ------------------------------------------
    @property
    def shear_rate(self) -> float:
        """Measured γ̇ = V/H [1/s]."""
        return self.state.plate_speed / self.state.height

    def pair_forces(self) -> dict[str, PairForces]:
        """The pairs of every term that has pairs, by term name."""
        out = {}
        for term in self.terms:
            pairs = term.pairs(self)
            if pairs is not None:
                out[term.name] = pairs
        return out

    def statistics(self) -> dict[str, float | int]:
        """Counters of the run for the dataset attributes."""
        out: dict[str, float | int] = {"steps": self.n_steps}
        for term in self.terms:
            out.update(term.statistics())
        out.update(self.integrator.statistics())
        return out
