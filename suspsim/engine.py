"""Simulation: a State, its force terms, the leapfrog integrator and the plate kinematics.

One step: forces at the current positions (contacts between spheres, free spheres on the
plates, then each extra force term such as lubrication), then the top plate (rigid body
with its glued spheres, under −P S plus the load of the sample; or, during compaction, a
velocity servo), then the spheres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ._kernels import contact as kc
from ._kernels import integrate as ki
from ._kernels import neighbours as kn
from ._kernels.stress import pair_stress
from .physics.contact import ContactLaw
from .state import FREE, TOP, State


class ForceTerm(Protocol):
    """An extra force term (lubrication, fluid coupling) plugged into a Simulation."""

    def attach(self, sim: Simulation) -> None:
        """Allocate for sim's state (called once, before the first time step estimate)."""

    def prepare(self, sim: Simulation) -> None:
        """Update pair lists / meshes if needed (called before each force evaluation)."""

    def add_forces(self, sim: Simulation) -> None:
        """Accumulate forces and torques into sim.force, sim.torque."""

    def stress(self, sim: Simulation) -> dict[str, np.ndarray]:
        """Love–Weber sums Σ f ⊗ l [3, 3] [N m] of the last forces, by share name (e.g.
        'lub_normal'); called only when a sample is recorded."""

    def snapshot(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit for bit (histories, pair lists, counters)."""

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Inverse of snapshot."""

    def add_limits(
        self, sim: Simulation, k_trans: np.ndarray, c_trans: np.ndarray, c_rot: np.ndarray
    ) -> None:
        """Add per-sphere stiffness [N/m], viscous [N s/m] and rotational viscous [N m s]
        coefficients for the critical time step."""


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


class Simulation:
    """DEM shear cell: contacts plus extra force terms. Arrays are owned by the State and
    updated in place."""

    def __init__(
        self,
        state: State,
        law: ContactLaw,
        plates: PlateControl,
        dt_factor: float = 0.2,
        skin: float = 0.005,
        damping: float = 0.0,
        terms: tuple[ForceTerm, ...] = (),
    ):
        """skin: Verlet skin [m]; damping: Cundall local damping (compaction only);
        terms: extra force terms evaluated after the contacts."""
        self.state = state
        self.law = law
        self.plates = plates
        self.dt_factor = dt_factor
        self.skin = skin
        self.damping = damping
        n = state.n
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.plate_stress = np.zeros((3, 3))  # Σ f ⊗ l of this step's plate contacts [N m]
        self.n_contacts = np.zeros(n, np.int64)
        self.plate_force = np.zeros((2, 3))  # force on bottom / top plate from free spheres
        self.fs_plate = np.zeros((n, 2, 3))
        self.pi = np.zeros(0, np.int64)
        self.pj = np.zeros(0, np.int64)
        self.fs = np.zeros((0, 3))  # tangential spring force on pi of each pair [N]
        self.fc = np.zeros((0, 3))  # contact force on pi of each pair, this step [N]
        self.x_ref = state.x.copy()
        self.v_bottom = np.zeros(3)
        self.v_top = np.zeros(3)
        self.plate_accel = np.zeros(3)  # last acceleration of the top plate [m/s²]
        self.n_rebuilds = 0
        self.n_steps = 0
        self.velocity = plates.shear_rate * state.height  # V, relative plate speed [m/s]
        self._set_plate_velocities()
        self.terms = terms
        self.dt = 0.0
        self.dt_stale = False  # set when a pair list or mesh changed: dt is re-estimated
        self.rebuild()
        for term in terms:
            term.attach(self)
        self.update_dt()

    # -- checkpoints ----------------------------------------------------------------------
    _SNAPSHOT = ("pi", "pj", "fs", "fs_plate", "x_ref", "plate_accel", "velocity", "dt",
                 "n_steps", "n_rebuilds")

    def snapshot(self) -> dict[str, np.ndarray]:
        """All state needed to continue bit for bit: the State, pair lists and histories,
        counters, and each term's snapshot (keys prefixed 'state/', 'sim/', 'term<k>/').
        Arrays are copies: the simulation goes on updating its own in place."""
        out = {f"state/{k}": np.array(v) for k, v in vars(self.state).items()}
        out.update({f"sim/{k}": np.array(getattr(self, k)) for k in self._SNAPSHOT})
        for k, term in enumerate(self.terms):
            out.update({f"term{k}/{name}": v for name, v in term.snapshot().items()})
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Continue from a snapshot of a Simulation built with the same configuration."""
        for key, value in snap.items():
            owner, name = key.split("/", 1)
            value = value[()] if value.ndim == 0 else value.copy()
            if owner == "state":
                setattr(self.state, name, value)
            elif owner == "sim":
                setattr(self, name, value)
        self.fc = np.zeros((len(self.pi), 3))
        for k, term in enumerate(self.terms):
            prefix = f"term{k}/"
            term.restore({key[len(prefix):]: v for key, v in snap.items()
                          if key.startswith(prefix)})
        self._set_plate_velocities()

    # -- neighbour list and time step -------------------------------------------------
    def rebuild(self) -> None:
        """New pair list (tangential history carried over by pair ids); dt is re-estimated
        before the next forces."""
        s = self.state
        margin = self.law.reach * s.radius.max() + self.skin
        pi, pj = kn.build_pairs(s.x, s.radius, s.group, s.length, s.width, margin)
        self.fs = kn.carry_history(self.pi, self.pj, self.fs, pi, pj, s.n)
        self.pi, self.pj = pi, pj
        self.fc = np.zeros((len(pi), 3))
        self.x_ref[:] = s.x
        self.n_rebuilds += 1
        self.dt_stale = True

    def update_dt(self) -> None:
        self.dt = self.critical_dt() * self.dt_factor
        self.dt_stale = False

    def critical_dt(self) -> float:
        """min over free spheres of √(m/Σk), √(J/Σ k_s λ²), m/Σc and J/Σ(c λ²) [s]
        (MODEL.md §2), from the contacts and the extra terms."""
        s, law = self.state, self.law
        kt, kr = kc.contact_stiffness(
            s.x, s.radius, s.group, self.pi, self.pj, s.length, s.width, s.height,
            law.stiffness, law.stiffness_ratio, law.roughness, law.offset_mode,
        )
        c_trans = np.zeros(s.n)
        c_rot = np.zeros(s.n)
        for term in self.terms:
            term.add_limits(self, kt, c_trans, c_rot)
        free = s.group == FREE
        if not free.any():
            free = np.ones(s.n, bool)
        m, j = s.mass[free], s.inertia[free]
        with np.errstate(divide="ignore"):
            limits = (
                np.sqrt(m / kt[free]).min(), np.sqrt(j / kr[free]).min(),
                (m / c_trans[free]).min(), (j / c_rot[free]).min(),
            )
        return float(min(limits))

    # -- one step ----------------------------------------------------------------------
    def compute_forces(self) -> None:
        """Forces and torques at the current positions; stress sums and contact counts."""
        s, law = self.state, self.law
        # pair lists and meshes first, then dt once: every force of a step must use the dt
        # the step is advanced with (a spring increment k_s u dt with another dt than the
        # position update would not match the displacement), and dt is estimated once from
        # the final pair lists, not once per list that changed
        if kn.max_displacement_sq(s.x, self.x_ref, s.length, s.width) > (0.5 * self.skin) ** 2:
            self.rebuild()
        for term in self.terms:
            term.prepare(self)
        if self.dt_stale:
            self.update_dt()
        self.force.fill(0.0)
        self.torque.fill(0.0)
        self.plate_stress.fill(0.0)
        self.n_contacts.fill(0)
        self.plate_force.fill(0.0)
        kc.pair_contacts(
            s.x, s.v, s.omega, s.radius, s.mass, self.pi, self.pj, self.fs, self.fc, s.length,
            s.width, law.stiffness, law.stiffness_ratio, law.friction, law.roughness,
            law.offset_mode, law.restitution, self.dt, self.force, self.torque, self.n_contacts,
        )
        kc.plate_contacts(
            s.x, s.v, s.omega, s.radius, s.mass, s.group, self.fs_plate, s.height,
            self.v_bottom, self.v_top, law.stiffness, law.stiffness_ratio, law.friction,
            law.roughness, law.offset_mode, law.restitution, self.dt, self.force, self.torque,
            self.plate_stress, self.n_contacts, self.plate_force,
        )
        for term in self.terms:
            term.add_forces(self)

    def contact_stress_sum(self) -> np.ndarray:
        """Σ f ⊗ l [3, 3] [N m] of the contacts of the last force evaluation (sphere pairs and
        free spheres on the plates; the glued spheres' constraint forces are not included)."""
        s = self.state
        return pair_stress(s.x, self.pi, self.pj, s.length, s.width, self.fc) + self.plate_stress

    def top_load(self) -> np.ndarray:
        """Force [3] [N] the sample exerts on the top plate and its glued spheres."""
        return ki.group_force(self.force, self.state.group, TOP) + self.plate_force[1]

    def advance(self) -> None:
        """Move the top plate, then the spheres, by one step (forces must be current)."""
        s, p, dt = self.state, self.plates, self.dt
        load_y = self.top_load()[1]
        vy_old = s.plate_vy
        if p.servo_speed is not None:
            ratio = (p.pressure - load_y / s.area) / p.pressure
            s.plate_vy = -p.servo_speed * min(1.0, max(-1.0, ratio))
        else:
            s.plate_vy += (load_y - p.pressure * s.area) / p.plate_mass * dt
        s.height += s.plate_vy * dt
        v_old = self.velocity
        if not p.constant_velocity:
            self.velocity = p.shear_rate * s.height
        self.plate_accel[:] = ((self.velocity - v_old) / (2 * dt), (s.plate_vy - vy_old) / dt, 0)
        self._set_plate_velocities()
        ki.leapfrog(
            s.x, s.v, s.omega, self.force, self.torque, s.mass, s.inertia, s.group, dt,
            s.length, s.width, self.v_bottom, self.v_top, self.damping,
        )
        rate = self.velocity / s.height
        s.time += dt
        s.strain += rate * dt
        self.n_steps += 1

    def step(self) -> None:
        self.compute_forces()
        self.advance()

    def _set_plate_velocities(self) -> None:
        s = self.state
        s.plate_vx = 0.5 * self.velocity
        self.v_bottom[:] = (-0.5 * self.velocity, 0.0, 0.0)
        self.v_top[:] = (0.5 * self.velocity, s.plate_vy, 0.0)

    @property
    def shear_rate(self) -> float:
        """Measured γ̇ = V/H [1/s]."""
        return self.velocity / self.state.height
