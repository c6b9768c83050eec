"""How a Simulation advances one step: the leapfrog with the top plate's law of motion, the
two implicit treatments of the lubrication dashpots on top of it, and the choice between
explicit and backward-Euler dashpots at each time-step estimate ("auto") (docs/model.md §2).

A Simulation owns one integrator, made by `make_integrator` from IntegratorParams
(numerics.lubrication_integration and numerics.implicit_tolerance). Within a step:

1. the force terms add their forces (Simulation.compute_forces);
2. `solve(sim)`: an implicit integrator solves for the step's velocity increments from
   every force and every claimed term's dashpot table, hands each such term its pairs'
   force corrections (so that the recorded pair forces are the forces the step exerts) and
   books the corrections of the pairs that reach a glued sphere into sim.force (so that the
   load on the top plate agrees with them);
3. the recorder may sample;
4. `advance(sim)`: the top plate, then the spheres, under the forces that make those
   increments.

Forces never see the integrator. A term with dashpots offers them: an implicit integrator
calls its `claim_dashpots()` once when the term joins the Simulation; the term then
tabulates its dashpots at every force evaluation (`dashpots(sim)`, physics.term.Dashpots),
leaves their viscous limits out of the time step, and books the corrections it gets back
(`correct_dashpots`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._kernels import backward_euler as kbe
from ._kernels import block_update as kbu
from ._kernels import dashpots as kd
from ._kernels import integrate as ki
from .physics.term import Dashpots, ForceTerm, Host
from .threads import call

if TYPE_CHECKING:
    from .timestep import TimeStep

SCHEMES = ("implicit", "implicit_block", "explicit", "auto")


@dataclass(frozen=True)
class IntegratorParams:
    """scheme: how the lubrication dashpots are integrated, 'implicit' (backward Euler, the
    default), 'implicit_block' (per-sphere blocks), 'explicit' (with the other forces) or
    'auto' (backward Euler or explicit, whichever costs less per unit strain: AutoDashpots);
    tolerance: relative residual of the backward-Euler solve; maxwell: the visco-elastic
    normal element in the backward-Euler solve too (numerics.maxwell_in_solve)."""

    scheme: str = "implicit"
    tolerance: float = 1e-4
    maxwell: bool = False

    @classmethod
    def from_config(cls, numerics) -> IntegratorParams:
        """From config.Numerics."""
        return cls(scheme=numerics.lubrication_integration,
                   tolerance=numerics.implicit_tolerance, maxwell=numerics.maxwell_in_solve)


def make_integrator(params: IntegratorParams) -> Leapfrog:
    """The integrator of a scheme (IntegratorParams.scheme)."""
    if params.maxwell and params.scheme != "implicit":
        raise ValueError("the Maxwell element joins only the backward-Euler solve "
                         f"(scheme 'implicit'), not {params.scheme!r}")
    if params.scheme == "implicit":
        return BackwardEuler(params.tolerance, maxwell=params.maxwell)
    if params.scheme == "implicit_block":
        return BlockUpdate()
    if params.scheme == "explicit":
        return Leapfrog()
    if params.scheme == "auto":
        return AutoDashpots(params.tolerance)
    raise ValueError(f"unknown integration scheme {params.scheme!r}; expected one of "
                     f"{SCHEMES}")


class Leapfrog:
    """Velocities at half steps, positions at whole steps; the top plate a rigid body with
    its glued spheres under the sample's load − P S (or, during compaction, a velocity
    servo). Every force acts as the terms computed it."""

    name = "explicit"

    def adopt(self, term: ForceTerm) -> None:
        """A term joins the Simulation (the leapfrog claims nothing)."""

    def estimate_dt(self, sim: Host, time_step: TimeStep) -> float:
        """dt [s] at sim's current positions (Simulation.update_dt): the time step's estimate
        with the limits of the dashpots as they are claimed now."""
        return time_step.estimate(sim)

    def solve(self, sim: Host) -> None:
        """After every term's forces, before a sample: nothing to solve for."""

    def step_forces(self, sim: Host, net_y: float) -> tuple[np.ndarray, np.ndarray,
                                                                   float]:
        """(force [n, 3], torque [n, 3], top plate net y force [N]) that the step applies;
        net_y: the plate's explicit net force."""
        return sim.force, sim.torque, net_y

    def advance(self, sim: Host) -> None:
        """Move the top plate, then the spheres, by one step (forces must be current)."""
        s, p, dt = sim.state, sim.plates, sim.dt
        load_y = sim.top_load()[1]
        force, torque, net_y = self.step_forces(sim, load_y - p.pressure * s.area)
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
        sim.set_plate_velocities()
        call(
            ki.leapfrog, ki.leapfrog_threaded,
            s.x, s.v, s.omega, force, torque, s.mass, s.inertia, s.group, dt,
            s.length, s.width, sim.v_bottom, sim.v_top, sim.damping, work=s.n,
        )

    def statistics(self) -> dict[str, float | int]:
        """Counters for the run dataset's attributes."""
        return {}

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit for bit."""
        return {}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Inverse of checkpoint."""


class ImplicitDashpots(Leapfrog):
    """The leapfrog with the claimed terms' dashpots integrated implicitly: `increments`
    (the scheme) gives this step's Δu, the effective forces M Δu/dt that make the plain
    leapfrog take it, and each pair's correction of its shear force."""

    weighting = kd.MOBILITY  # how a pair's block is shared by its two spheres

    def __init__(self, maxwell: bool = False):
        self.maxwell = maxwell  # claim the terms' visco-elastic normal elements too
        self.terms: list[ForceTerm] = []  # the terms whose dashpots this integrator solves
        self._effective = None  # (force, torque, plate net force) of this step, or None
        self._touch = (None, None)  # (pair index array, the pairs that reach a glued sphere)

    def adopt(self, term: ForceTerm) -> None:
        if term.claim_dashpots(normal=self.maxwell):
            self.terms.append(term)

    @staticmethod
    def merged(parts: list[Dashpots]) -> Dashpots:
        """The dashpots of several terms in one table, in term order (tables of one width:
        every term claimed alike)."""
        if len(parts) == 1:
            return parts[0]
        return Dashpots(*(np.concatenate([getattr(d, k) for d in parts])
                          for k in ("i", "j", "table")))

    def damping_blocks(self, sim: Host, dash: Dashpots) -> tuple[np.ndarray, float]:
        """Weighted self blocks of the dashpot matrix D, as sums [n, NSUM]
        (dashpots.block_matrix expands them to [n, 6, 6]; zero for glued spheres), and the
        top plate's weighted y damping [N s/m] (_kernels/dashpots.damping_blocks)."""
        s = sim.state
        blocks = np.empty((s.n, kd.NSUM))
        plate = call(kd.damping_blocks, kd.damping_blocks_threaded, dash.table, dash.i,
                     dash.j, s.radius, s.mass, s.inertia, s.group, self.weighting, blocks,
                     work=len(dash.i))
        return blocks, plate

    def solve(self, sim: Host) -> None:
        if not self.terms:
            self._effective = None
            return
        parts = [term.dashpots(sim) for term in self.terms]
        dash = self.merged(parts)
        s, plates = sim.state, sim.plates
        plate_net = sim.top_load()[1] - plates.pressure * s.area
        moving = plates.rigid_body
        f_eff, t_eff, dup, correction = self.increments(sim, dash, plate_net, moving)
        net = plates.plate_mass * dup / sim.dt if moving else plate_net
        self._effective = (f_eff, t_eff, net)
        start = 0
        for term, part in zip(self.terms, parts):
            term.correct_dashpots(sim, correction[start:start + len(part.i)])
            start += len(part.i)
        # the glued spheres feel the pair forces as recorded, so that the load on the top
        # plate (T_x, T_y) and the glued layers' stress shares agree with the pair shares;
        # the free spheres move under the effective forces (sim.force keeps the explicit ones)
        if self._touch[0] is not dash.i:  # once per pair list
            glued = s.group != 0
            self._touch = (dash.i, np.flatnonzero(glued[dash.i] | glued[dash.j]))
        kd.book_glued_corrections(correction, dash.i, dash.j, self._touch[1], s.group,
                                  sim.force)

    def increments(self, sim: Host, dash: Dashpots, plate_net: float, moving: bool
                   ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """(f_eff [n, 3], t_eff [n, 3], Δu_plate [m/s], correction [p, 3] [N] of each pair's
        shear force on i) of this step; plate_net: the plate's explicit net force [N];
        moving: whether its y velocity is an unknown."""
        raise NotImplementedError

    def step_forces(self, sim, net_y):
        if self._effective is None:
            return sim.force, sim.torque, net_y
        return self._effective


class BackwardEuler(ImplicitDashpots):
    """(M + dt D) Δu = dt F over the free spheres and the top plate by preconditioned
    conjugate gradients, from the linear extrapolation of the last two steps' Δu. The
    preconditioner (the blocks M + dt B) is rebuilt every precondition_interval steps: a
    stale one only slows convergence."""

    name = "implicit"
    max_iterations = 200
    precondition_interval = 20  # steps between rebuilds of the conjugate gradients' blocks

    def __init__(self, tolerance: float = 1e-4, maxwell: bool = False):
        super().__init__(maxwell)
        self.tolerance = tolerance
        # the last two steps' increments: the solver starts from their linear extrapolation
        self._du_guess = np.zeros((0, 6))
        self._du_before = np.zeros((0, 6))
        self._preconditioner = None  # (step, block factors, plate term)
        self.solver_calls = 0
        self.solver_iterations = 0
        self.solver_unconverged = 0

    def increments(self, sim, dash, plate_net, moving):
        s, dt, mass = sim.state, sim.dt, sim.plates.plate_mass
        if (self._preconditioner is None
                or sim.n_steps - self._preconditioner[0] >= self.precondition_interval
                or len(self._preconditioner[1]) != s.n):
            blocks, plate = self.damping_blocks(sim, dash)
            factors = np.empty((s.n, 6, 6))
            call(kbe.factor_blocks, kbe.factor_blocks_threaded, blocks, s.mass, s.inertia,
                 s.group, dt, factors, work=s.n)
            self._preconditioner = (sim.n_steps, factors, mass + dt * plate)
        _, factors, plate_pre = self._preconditioner
        # the start: 2.2 iterations a step at I_v = 0.2 against 3.0 from the last increment
        rhs, du = np.empty((s.n, 6)), np.empty((s.n, 6))
        kbe.backward_euler_start(sim.force, sim.torque, dt, self._du_guess, self._du_before,
                                 rhs, du)
        dup, its, residual = call(
            kbe.solve_backward_euler, kbe.solve_backward_euler_threaded,
            dash.table, dash.i, dash.j, s.radius, s.group, s.mass, s.inertia, mass, moving,
            factors, plate_pre, dt, rhs, plate_net * dt, du, self.tolerance,
            self.max_iterations, work=len(dash.i),  # its pair loop is most of the work
        )
        self.solver_iterations += its
        self.solver_calls += 1
        self.solver_unconverged += residual > self.tolerance
        self._du_before, self._du_guess = self._du_guess, du  # du is this step's own array
        f_eff, t_eff = np.empty((s.n, 3)), np.empty((s.n, 3))
        kbe.backward_euler_forces(du, s.mass, s.inertia, s.group, dt, sim.force, sim.torque,
                                  f_eff, t_eff)
        # each pair's exact share of the correction: its dashpot force at Δu (with the
        # normal element's part when it is in the table)
        correction = np.empty((len(dash.i), 3))
        call(kd.pair_dashpot_forces, kd.pair_dashpot_forces_threaded, dash.table, dash.i, dash.j,
             s.radius, s.group, du, dup, correction, work=len(dash.i))
        return f_eff, t_eff, dup, correction

    def statistics(self) -> dict[str, float | int]:
        if not self.terms:
            return {}
        return {"solver_iterations_per_step": self.solver_iterations / max(1, self.solver_calls),
                "solver_unconverged": self.solver_unconverged}

    _COUNTERS = ("solver_calls", "solver_iterations", "solver_unconverged")

    def checkpoint(self) -> dict[str, np.ndarray]:
        """The counters and the solver's start, so that a resumed run is identical."""
        out = {k: np.array(getattr(self, k)) for k in self._COUNTERS}
        out["du_guess"] = self._du_guess.copy()
        out["du_before"] = self._du_before.copy()
        if self._preconditioner is not None:
            step, factors, plate = self._preconditioner
            out.update(pre_step=np.array(step), pre_factors=factors.copy(),
                       pre_plate=np.array(plate))
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        for k in self._COUNTERS:
            if k in snap:
                setattr(self, k, int(snap[k]))
        self._du_guess = snap.get("du_guess", np.zeros((0, 6))).copy()
        self._du_before = snap.get("du_before", np.zeros((0, 6))).copy()
        self._preconditioner = None
        if "pre_factors" in snap:
            self._preconditioner = (int(snap["pre_step"]), snap["pre_factors"].copy(),
                                    float(snap["pre_plate"]))


class BlockUpdate(ImplicitDashpots):
    """(M_k + θ_k dt B_k) Δu_k = dt F_k sphere by sphere with this step's blocks; the top
    plate's row likewise with its own block."""

    name = "implicit_block"
    theta = kbu.THETA  # θ of the block update's added-mass weights

    def __init__(self):
        super().__init__()
        self.weights = None  # θ_k [n] of the last step

    def increments(self, sim, dash, plate_net, moving):
        s, dt, mass = sim.state, sim.dt, sim.plates.plate_mass
        blocks, plate = self.damping_blocks(sim, dash)
        f_eff, t_eff, du = np.empty((s.n, 3)), np.empty((s.n, 3)), np.empty((s.n, 6))
        weights = np.empty(s.n)
        call(kbu.implicit_forces, kbu.implicit_forces_threaded, sim.force, sim.torque,
             s.mass, s.inertia, s.group, blocks, self.theta, dt, f_eff, t_eff, du, weights,
             work=s.n)
        w_plate = kbu.added_mass_weight(self.theta, dt * plate / mass)
        dup = plate_net * dt / (mass + w_plate * dt * plate) if moving else 0.0
        self.weights = weights
        # the balanced part of each pair's share of the correction acts as a pair force
        correction, unbalanced = np.empty((len(dash.i), 3)), np.empty((len(dash.i), 3))
        call(kbu.pair_corrections, kbu.pair_corrections_threaded, dash.table, dash.i, dash.j,
             s.radius, s.mass, s.inertia, s.group, self.weighting, du, weights, correction,
             unbalanced, work=len(dash.i))
        return f_eff, t_eff, dup, correction


class AutoDashpots(BackwardEuler):
    """The dashpots by backward Euler or explicitly, whichever is predicted to cost less CPU
    per unit strain, decided afresh at every time-step estimate (docs/model.md §2, "Choosing
    the scheme"). The estimate gives both steps (TimeStep.estimates): dt_e with the
    dashpots' viscous limits, dt_i without them. An implicit step costs R times an explicit
    one,

        R = STEP_COST + ITERATION_COST × k,

    k the mean conjugate-gradient iterations of the implicit steps so far (START_ITERATIONS
    before the first): deterministic counts, never timings, so that a run and its resumed
    twin choose alike. Per unit strain the implicit scheme costs R/dt_i against 1/dt_e: it
    wins when r = dt_i/dt_e exceeds R. The first decision takes the cheaper outright; later
    a switch needs a margin HYSTERESIS: explicit → implicit once r > HYSTERESIS × R,
    implicit → explicit once r < R / HYSTERESIS. A switch claims or releases the terms'
    dashpots (their limits and tables follow) and, to implicit, restarts the solve from
    zero (the last increments belong to another step size and scheme)."""

    name = "auto"
    # measured at N = 300 on one thread over shear runs to strain 3 (docs/performance.md):
    # an implicit step cost 1.62 explicit ones at 1.14 iterations (I_v = 0.02) and 1.75 at
    # 2.15 (I_v = 0.2): the fixed part (the table, the blocks, the start and the per-pair
    # forces) and one pair product per iteration
    STEP_COST = 1.47
    ITERATION_COST = 0.13
    START_ITERATIONS = 2.0
    HYSTERESIS = 1.25

    def __init__(self, tolerance: float = 1e-4):
        super().__init__(tolerance)
        self.candidates: list[ForceTerm] = []  # the terms with dashpots, claimed or not
        self.implicit: bool | None = None  # the current scheme; None before the first choice
        self.switches = 0
        self.steps_implicit = 0
        self.steps_explicit = 0
        self.strain_implicit = 0.0
        self.strain_explicit = 0.0

    def adopt(self, term: ForceTerm) -> None:
        if not term.claim_dashpots(normal=False):
            return
        self.candidates.append(term)
        if self.implicit is False:
            term.release_dashpots()
        else:  # the choice is made at the estimate that follows
            self.terms.append(term)

    def cost_ratio(self) -> float:
        """R: the predicted cost of an implicit step over an explicit one's."""
        k = (self.solver_iterations / self.solver_calls if self.solver_calls
             else self.START_ITERATIONS)
        return self.STEP_COST + self.ITERATION_COST * k

    def choose(self, dt_explicit: float, dt_implicit: float) -> bool:
        """Whether the next steps are implicit, by the rule of the class docstring."""
        ratio, cost = dt_implicit / dt_explicit, self.cost_ratio()
        if self.implicit is None:
            return ratio > cost
        if self.implicit:
            return ratio >= cost / self.HYSTERESIS
        return ratio > cost * self.HYSTERESIS

    def estimate_dt(self, sim, time_step):
        dt_explicit, dt_implicit = time_step.estimates(sim)
        if not self.candidates:  # nothing to choose between (dt_explicit = dt_implicit)
            return dt_explicit
        implicit = self.choose(dt_explicit, dt_implicit)
        if implicit != self.implicit:
            self.switches += self.implicit is not None
            self.set_scheme(implicit)
        return dt_implicit if implicit else dt_explicit

    def set_scheme(self, implicit: bool) -> None:
        """Claim or release the candidates' dashpots; to implicit, a cold start of the
        solve (no extrapolation from the last increments, a new preconditioner)."""
        self._claim(implicit)
        if implicit:
            self._du_guess, self._du_before = np.zeros((0, 6)), np.zeros((0, 6))
            self._preconditioner = None

    def _claim(self, implicit: bool) -> None:
        """The candidates' dashpots claimed (implicit) or released, as the scheme says."""
        for term in self.candidates:
            if implicit:
                term.claim_dashpots(normal=False)
            else:
                term.release_dashpots()
        self.terms = list(self.candidates) if implicit else []
        self._effective = None
        self.implicit = implicit

    def advance(self, sim):
        implicit = bool(self.terms)
        super().advance(sim)
        s = sim.state
        strain = float(s.plate_speed / s.height * sim.dt)  # as Simulation.advance counts it
        if implicit:
            self.steps_implicit += 1
            self.strain_implicit += strain
        else:
            self.steps_explicit += 1
            self.strain_explicit += strain

    def statistics(self) -> dict[str, float | int]:
        steps = self.steps_implicit + self.steps_explicit
        strain = self.strain_implicit + self.strain_explicit
        out: dict[str, float | int] = {
            "auto_implicit_step_fraction": self.steps_implicit / max(1, steps),
            "auto_implicit_strain_fraction": float(self.strain_implicit / strain) if strain
            else float("nan"),
            "auto_switches": self.switches}
        if self.solver_calls:
            out.update(solver_iterations_per_step=self.solver_iterations / self.solver_calls,
                       solver_unconverged=self.solver_unconverged)
        return out

    _AUTO = ("switches", "steps_implicit", "steps_explicit", "strain_implicit",
             "strain_explicit")

    def checkpoint(self) -> dict[str, np.ndarray]:
        """The solver's (BackwardEuler.checkpoint), the current scheme (-1 before the first
        choice, 0 explicit, 1 implicit) and the counters."""
        out = super().checkpoint()
        out["auto_scheme"] = np.array(-1 if self.implicit is None else int(self.implicit))
        out.update({f"auto_{k}": np.array(getattr(self, k)) for k in self._AUTO})
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        super().restore(snap)
        for k in self._AUTO:
            if f"auto_{k}" in snap:
                value = snap[f"auto_{k}"][()]
                setattr(self, k, float(value) if k.startswith("strain") else int(value))
        scheme = int(snap.get("auto_scheme", np.array(-1)))
        if scheme >= 0:  # the claims as they were (the solver's start stays as restored)
            self._claim(bool(scheme))
