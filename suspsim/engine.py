"""Simulation: a State, its force terms, the re-mesh schedule, the leapfrog integrator and the
plate kinematics.

One step: every term prepares (the contacts rebuild their Verlet list if needed), the
re-mesh schedule re-meshes the terms that follow it, dt is re-estimated if a pair list or
mesh changed, then the forces (contacts first, then the other terms in order), then the
top plate (a rigid body with its glued spheres under −P S plus the load of the sample;
or, during compaction, a velocity servo), then the spheres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._kernels import integrate as ki
from ._kernels import stiffness as kk
from .physics.contact import Contacts
from .physics.remesh import RemeshPolicy, RemeshSchedule
from .physics.term import ForceTerm, PairForces
from .state import FREE, TOP, State
from .threads import call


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
    ):
        """contacts: the contact term; terms: the other force terms, evaluated after the
        contacts in this order; remesh: the re-mesh policy of the terms that follow one
        (default RemeshPolicy()); dt_factor: c_dt, the fraction of the critical step;
        damping: Cundall local damping (compaction only); time_step: how the elastic
        critical time is estimated, "per_sphere" or "spectral" (critical_dt);
        maxwell_dt_factor: c_M of the Maxwell lubrication springs, or None to count them
        with the contacts under dt_factor (critical_dt)."""
        self.state = state
        self.contacts = contacts
        self.plates = plates
        self.terms: tuple[ForceTerm, ...] = (contacts, *terms)
        self.dt_factor = dt_factor
        self.damping = damping
        self.time_step = time_step
        self.maxwell_dt_factor = maxwell_dt_factor
        n = state.n
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.v_bottom = np.zeros(3)  # plate velocities [m/s], from the state's plate speed
        self.v_top = np.zeros(3)
        self.n_steps = 0
        self.dt = 0.0
        self.dt_stale = False  # a pair list or mesh changed: dt is re-estimated
        state.plate_speed = plates.shear_rate * state.height
        self._set_plate_velocities()
        meshed = [t for t in self.terms if t.uses_remesh]
        self.remesh = RemeshSchedule(remesh or RemeshPolicy()) if meshed else None
        mesh = self.remesh.start(state) if meshed else None
        for term in self.terms:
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
        term.attach(self, mesh)
        self.update_dt()

    # -- checkpoints ----------------------------------------------------------------------
    def checkpoint(self) -> dict[str, np.ndarray]:
        """All state needed to continue bit for bit: the State, the step counter and dt,
        the re-mesh schedule and each term's own (keys prefixed 'state/', 'sim/',
        'remesh/', 'term/<name>/'). Arrays are copies."""
        out = {f"state/{k}": np.array(v) for k, v in vars(self.state).items()}
        out["sim/dt"] = np.array(self.dt)
        out["sim/n_steps"] = np.array(self.n_steps)
        if self.remesh is not None:
            out.update({f"remesh/{k}": v for k, v in self.remesh.checkpoint().items()})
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
        for term in self.terms:
            term.restore(part(f"term/{term.name}/"))
        self._set_plate_velocities()

    # -- time step ------------------------------------------------------------------------
    def update_dt(self) -> None:
        self.dt = self.critical_dt() * self.dt_factor
        self.dt_stale = False

    def critical_dt(self) -> float:
        """The critical time [s] (docs/model.md §2) from every term's contributions: min
        over free spheres of √(m/Σk), √(J/Σ k_s λ²), m/Σc and J/Σ(c λ²); with time_step
        "spectral" the two elastic ones are replaced by spectral_time().

        The Maxwell springs of the normal lubrication count in Σk with the contacts, unless
        maxwell_dt_factor c_M is set: then Σk holds the contacts alone, and the contacts
        with the Maxwell springs add the limit (c_M/c_dt) √(m/Σk_all), so that dt = min(c_dt
        √(m/Σk), c_M √(m/Σk_all), ...). Why the second can be looser: c_dt sets how well a
        contact (a collision, a frictional slip) is resolved; the Maxwell springs, one per
        lubrication pair, ~2.5 times as many as the contacts and as stiff, make the
        per-sphere sum 2–4 times larger without making any one interaction faster, and
        only need the leapfrog to stay well inside its stability limit (2 on dt √(Σk/m));
        c_M = 0.5 still gives 12 steps per period of a sphere on all its springs."""
        s = self.state
        k_trans, k_rot = np.zeros(s.n), np.zeros(s.n)
        c_trans, c_rot = np.zeros(s.n), np.zeros(s.n)
        separate = self.maxwell_dt_factor is not None
        k_film = np.zeros(s.n) if separate else k_trans  # unset: one sum, docs/model.md §2
        for term in self.terms:
            term.add_limits(self, k_trans, k_rot, c_trans, c_rot, k_film)
        free = s.group == FREE
        if not free.any():
            free = np.ones(s.n, bool)
        m, j = s.mass[free], s.inertia[free]
        with np.errstate(divide="ignore"):
            viscous = ((m / c_trans[free]).min(), (j / c_rot[free]).min())
            if self.time_step == "spectral":
                elastic = (self.spectral_time(),)
            else:
                elastic = (np.sqrt(m / k_trans[free]).min(), np.sqrt(j / k_rot[free]).min())
                if separate:
                    ratio = self.maxwell_dt_factor / self.dt_factor
                    total = k_trans[free] + k_film[free]
                    elastic = (*elastic, ratio * np.sqrt(m / total).min())
        return float(min(*elastic, *viscous))

    def spectral_time(self) -> float:
        """1/√λmax(M⁻¹K) [s]: K the stiffness operator of every term's springs (contacts
        with their rotations, plate contacts, Maxwell lubrication springs;
        _kernels/stiffness.py), M the masses and moments of inertia of the free spheres
        and, when it moves as a rigid body, the top plate's mass. For one sphere on one
        spring it is √(m/k), the per-sphere estimate; in a packing it accounts for the
        neighbours' masses. The leapfrog, with the implicit dashpots too, is stable for dt
        < 2/√λmax (_kernels/implicit.py). λmax by Lanczos iterations (ARPACK) from a fixed
        start vector, so that dt is reproducible, to a relative tolerance of 1e-2: a Ritz
        value is below λmax, and 1e-2 on λ is 0.5 % on dt, well inside c_dt; 1e-4 costs
        twice as many iterations (~10 against ~20 ms at N = 1000)."""
        from scipy.sparse.linalg import LinearOperator, eigsh

        s = self.state
        parts = [sp for t in self.terms if (sp := t.springs(self)) is not None]
        si = np.concatenate([p.i for p in parts])
        sj = np.concatenate([p.j for p in parts])
        kn = np.concatenate([p.kn for p in parts])
        ks = np.concatenate([p.ks for p in parts])
        g_t = sum((p.g_t for p in parts if p.g_t is not None), np.zeros(s.n))
        g_r = sum((p.g_r for p in parts if p.g_r is not None), np.zeros(s.n))
        free = s.group == FREE
        plate = self.plates.rigid_body
        mass = np.column_stack([s.mass[free]] * 3 + [s.inertia[free]] * 3).ravel()
        if plate:
            mass = np.append(mass, self.plates.plate_mass)
        scale = 1.0 / np.sqrt(mass)
        u, out = np.zeros((s.n, 6)), np.empty((s.n, 6))
        n6 = 6 * int(free.sum())

        def product(y):  # (M^-½ K M^-½) y
            y = y.ravel() * scale
            u[free] = y[:n6].reshape(-1, 6)
            row = kk.spring_product(s.x, s.radius, s.group, si, sj, kn, ks, g_t, g_r,
                                    s.length, s.width, u, y[n6] if plate else 0.0, out)
            ky = out[free].ravel()
            return (np.append(ky, row) if plate else ky) * scale

        size = len(mass)
        op = LinearOperator((size, size), matvec=product, dtype=float)
        start = np.random.default_rng(0).standard_normal(size)
        lam = eigsh(op, k=1, which="LA", v0=start, tol=1e-2, return_eigenvectors=False)[0]
        return float(1.0 / np.sqrt(lam))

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
        for term in self.terms:
            term.after_forces(self)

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
        s, p, dt = self.state, self.plates, self.dt
        load_y = self.top_load()[1]
        net_y = load_y - p.pressure * s.area
        force, torque = self.force, self.torque
        for term in self.terms:
            if term.implicit:  # implicit dashpots: the forces that make their increments
                force, torque, net_y = term.effective_forces()
        vy_old = s.plate_vy
        if p.servo_speed is not None:
            ratio = (p.pressure - load_y / s.area) / p.pressure
            s.plate_vy = -p.servo_speed * min(1.0, max(-1.0, ratio))
        else:
            s.plate_vy += net_y / p.plate_mass * dt
        s.height += s.plate_vy * dt
        v_old = s.plate_speed
        if not p.constant_velocity:
            s.plate_speed = p.shear_rate * s.height
        s.plate_accel[:] = ((s.plate_speed - v_old) / (2 * dt), (s.plate_vy - vy_old) / dt, 0)
        self._set_plate_velocities()
        call(
            ki.leapfrog, ki.leapfrog_threaded,
            s.x, s.v, s.omega, force, torque, s.mass, s.inertia, s.group, dt,
            s.length, s.width, self.v_bottom, self.v_top, self.damping, work=s.n,
        )
        s.time += dt
        s.strain += self.shear_rate * dt
        self.n_steps += 1

    def step(self) -> None:
        self.compute_forces()
        self.advance()

    def _set_plate_velocities(self) -> None:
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
        return out
