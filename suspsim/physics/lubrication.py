"""Lubrication between sphere pairs (docs/model.md §4): parameters, pair selection, history.

Pairs are the sphere–sphere edges of the periodic regular triangulation (`delaunay`,
default) or all pairs with h < h_cut (`cutoff`). They are re-selected at every re-mesh of
the Simulation's schedule (physics/remesh.py); the Maxwell normal force follows its pair
of ids across re-selections. Pairs of spheres glued to the same plate are skipped (they
move rigidly together).

With `integration` 'implicit' (backward Euler, the default) or 'implicit_block', the
dashpot parts (shear force and its torques, rolling, twist) are integrated implicitly
(_kernels/implicit.py): at the end of each force evaluation (after_forces) the term solves
for this step's velocity increments, records each pair's dashpot force at the new
velocities, and hands the engine the effective forces that make the leapfrog take those
increments; the time step then keeps only the elastic limits. 'explicit' integrates the
dashpots with the rest, under their viscous time-step limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._kernels import implicit as ki
from .._kernels import lubrication as kl
from .._kernels import neighbours as kn
from .._kernels.stress import pair_stress
from ..observables import branch_vectors
from ..state import checkpoint_attributes, restore_attributes
from ..threads import call
from .contact import ContactLaw
from .term import PairForces, Springs, TermBase


@dataclass(frozen=True)
class LubricationParams:
    """Kernel parameters: η [Pa s], switches, models and the pair selection (the cut-off
    margin allows for the displacement that triggers a re-mesh, remesh_displacement)."""

    viscosity: float
    normal: bool = True
    shear: bool = True
    rolling: bool = True
    twist: bool = True
    shear_model: str = "frankel_acrivos"
    rolling_coefficient: float = 0.6
    min_gap: float = 0.01
    deflected_gap: bool = False
    pairs: str = "delaunay"
    cutoff: float = 1.0
    remesh_displacement: float = 0.3
    # dashpots: 'implicit' (backward Euler), 'implicit_block' (block update) or 'explicit'
    integration: str = "implicit"
    tolerance: float = 1e-4  # relative residual of the backward-Euler solve

    @property
    def implicit(self) -> bool:
        return self.integration != "explicit"

    @classmethod
    def from_config(cls, hydro, viscosity: float, numerics) -> LubricationParams:
        """From config.Hydrodynamics, the resolved η [Pa s] and config.Numerics (how the
        dashpots are integrated)."""
        return cls(
            viscosity=viscosity, normal=hydro.normal, shear=hydro.shear,
            rolling=hydro.rolling, twist=hydro.twist, shear_model=hydro.shear_model,
            rolling_coefficient=hydro.rolling_coefficient, min_gap=hydro.min_gap,
            deflected_gap=hydro.maxwell_gap == "deflected", pairs=hydro.pairs,
            cutoff=hydro.cutoff, remesh_displacement=hydro.remesh_displacement,
            integration=numerics.lubrication_integration,
            tolerance=numerics.implicit_tolerance,
        )


class Lubrication(TermBase):
    """The lubrication force term of a Simulation (see physics.term.ForceTerm); with
    implicit dashpots it provides the engine's effective_forces."""

    name = "lubrication"
    uses_remesh = True
    theta = ki.THETA  # θ of the block update's added-mass weights
    weighting = ki.MOBILITY  # how a pair's block is shared by its two spheres
    max_iterations = 200
    precondition_interval = 20  # steps between rebuilds of the conjugate gradients' blocks

    def __init__(self, params: LubricationParams, law: ContactLaw):
        self.p = params
        self.law = law
        self.li = np.zeros(0, np.int64)
        self.lj = np.zeros(0, np.int64)
        self.f_normal = np.zeros(0)
        self.f_pair = np.zeros((0, 2, 3))  # normal and shear force on i of each pair [N]
        self.table = np.zeros((0, 7))  # implicit: each pair's dashpots (lubrication kernel)
        self.n_remesh = 0
        self.floor_hits = 0  # pair-steps whose gap was floored at h_min
        self.pair_steps = 0
        self._shear_model = (
            kl.JEFFREY_ONISHI if params.shear_model == "jeffrey_onishi" else kl.FRANKEL_ACRIVOS
        )
        self._h_cut = params.cutoff if params.pairs == "cutoff" else math.inf
        self.implicit = params.implicit
        self._effective = None  # implicit: (force, torque, plate net force) of this step
        # the last two steps' increments: the solver starts from their linear extrapolation
        self._du_guess = np.zeros((0, 6))
        self._du_before = np.zeros((0, 6))
        self._preconditioner = None  # (step, block factors, plate term)
        self._touch = None  # indices of the pairs that reach a glued sphere
        self.solver_calls = 0
        self.solver_iterations = 0
        self.solver_unconverged = 0

    # -- pairs ------------------------------------------------------------------------
    def attach(self, sim, mesh) -> None:
        self.on_remesh(sim, mesh)

    def on_remesh(self, sim, mesh) -> None:
        """Re-select the pairs, carry the Maxwell forces over by pair ids."""
        s = sim.state
        li, lj = self.select_pairs(s, mesh)
        hist = kn.carry_history(self.li, self.lj, self.f_normal[:, None], li, lj, s.n)
        self.li, self.lj, self.f_normal = li, lj, hist[:, 0].copy()
        self.f_pair = np.zeros((len(li), 2, 3))
        self.table = np.zeros((len(li), 7))
        self._touch = None
        self.n_remesh += 1
        sim.dt_stale = True

    def select_pairs(self, s, mesh) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (i < j) sorted by (i, j), without pairs glued to the same plate."""
        if self.p.pairs == "cutoff":
            # margin: the cutoff gap plus twice the displacement that forces a re-selection
            margin = self.p.cutoff * s.radius.max() + 2 * self.p.remesh_displacement * (
                s.radius.min()
            )
            return kn.build_pairs(s.x, s.radius, s.group, s.length, s.width, margin)
        li, lj = mesh.triangulation.sphere_pairs()
        keep = (s.group[li] == 0) | (s.group[li] != s.group[lj])
        return np.ascontiguousarray(li[keep]), np.ascontiguousarray(lj[keep])

    # -- checkpoints ------------------------------------------------------------------
    _CHECKPOINT = ("li", "lj", "f_normal", "n_remesh", "floor_hits", "pair_steps",
                   "solver_calls", "solver_iterations", "solver_unconverged")

    def checkpoint(self) -> dict[str, np.ndarray]:
        out = checkpoint_attributes(self, self._CHECKPOINT)
        if self.implicit:  # the solver's start, so that a resumed run is identical
            out["du_guess"] = self._du_guess.copy()
            out["du_before"] = self._du_before.copy()
            if self._preconditioner is not None:
                step, factors, plate = self._preconditioner
                out.update(pre_step=np.array(step), pre_factors=factors.copy(),
                           pre_plate=np.array(plate))
        return out

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        restore_attributes(self, snap, self._CHECKPOINT)
        self._du_guess = snap.get("du_guess", np.zeros((0, 6))).copy()
        self._du_before = snap.get("du_before", np.zeros((0, 6))).copy()
        self._preconditioner = None
        if "pre_factors" in snap:
            self._preconditioner = (int(snap["pre_step"]), snap["pre_factors"].copy(),
                                    float(snap["pre_plate"]))
        self.f_pair = np.zeros((len(self.li), 2, 3))
        self.table = np.zeros((len(self.li), 7))
        self._touch = None

    # -- forces -----------------------------------------------------------------------
    def add_forces(self, sim) -> None:
        s, p, law = sim.state, self.p, self.law
        self.floor_hits += call(
            kl.lubrication, kl.lubrication_threaded,
            s.x, s.v, s.omega, s.radius, self.li, self.lj, self.f_normal, self.f_pair,
            s.length, s.width,
            law.stiffness, p.viscosity, law.roughness, law.offset_mode, p.min_gap, self._h_cut,
            p.normal, p.shear, p.rolling, p.twist, self._shear_model, p.rolling_coefficient,
            p.deflected_gap, sim.dt, sim.force, sim.torque,
            self.table if self.implicit else None, work=len(self.li),
        )
        self.pair_steps += len(self.li)

    # -- implicit dashpots ------------------------------------------------------------
    def after_forces(self, sim) -> None:
        """Implicit: solve for this step's increments once every force is known, record
        each pair's dashpot force at the new velocities in f_pair (so the stress shares,
        the microstructure and the VTK files hold the force the step exerts), and keep the
        effective forces for the engine."""
        if not self.implicit:
            return
        s = sim.state
        plate_net = sim.top_load()[1] - sim.plates.pressure * s.area
        moving = sim.plates.rigid_body
        if self.p.integration == "implicit_block":
            f_eff, t_eff, du, dup, weights = self._block_step(sim, plate_net, moving)
        else:
            f_eff, t_eff, du, dup = self._backward_euler_step(sim, plate_net, moving)
        net = sim.plates.plate_mass * dup / sim.dt if moving else plate_net
        self._effective = (f_eff, t_eff, net)
        self.block_weights = weights if self.p.integration == "implicit_block" else None
        correction = np.empty((len(self.li), 3))
        if self.p.integration == "implicit_block":
            unbalanced = np.empty_like(correction)
            call(ki.pair_corrections, ki.pair_corrections_threaded, self.table, self.li,
                 self.lj, s.radius, s.mass, s.inertia, s.group, self.weighting, du, weights,
                 correction, unbalanced, work=len(self.li))
        else:
            call(ki.pair_shear_forces, ki.pair_shear_forces_threaded, self.table, self.li,
                 self.lj, s.radius, s.group, du, dup, correction, work=len(self.li))
        # the glued spheres feel the pair forces as recorded, so that the load on the top
        # plate (T_x, T_y) and the glued layers' stress shares agree with the pair shares;
        # the free spheres move under the effective forces (sim.force keeps the explicit ones)
        if self._touch is None:  # once per pair list
            glued = s.group != 0
            self._touch = np.flatnonzero(glued[self.li] | glued[self.lj])
        ki.book_corrections(correction, self.li, self.lj, self._touch, s.group, self.f_pair,
                            sim.force)

    def effective_forces(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(force [n, 3], torque [n, 3], top plate net y force [N]) under which the plain
        leapfrog makes this step's implicit increments (after_forces computed them)."""
        return self._effective

    def damping_blocks(self, sim) -> tuple[np.ndarray, float]:
        """Weighted self blocks of the dashpot matrix D of the last force evaluation, as
        sums [n, NSUM] (implicit.block_matrix expands them to [n, 6, 6]; zero for glued
        spheres), and the top plate's weighted y damping [N s/m]
        (_kernels/implicit.damping_blocks)."""
        s = sim.state
        blocks = np.empty((s.n, ki.NSUM))
        plate = call(ki.damping_blocks, ki.damping_blocks_threaded, self.table, self.li,
                     self.lj, s.radius, s.mass, s.inertia, s.group, self.weighting, blocks,
                     work=len(self.li))
        return blocks, plate

    def _block_step(self, sim, plate_net: float, moving: bool) -> tuple:
        """(M + dt Θ B) Δu = dt F with this step's blocks: (f_eff, t_eff, Δu, Δu_plate, θ_k)."""
        s, dt, mass = sim.state, sim.dt, sim.plates.plate_mass
        blocks, plate = self.damping_blocks(sim)
        f_eff, t_eff, du = np.empty((s.n, 3)), np.empty((s.n, 3)), np.empty((s.n, 6))
        weights = np.empty(s.n)
        call(ki.implicit_forces, ki.implicit_forces_threaded, sim.force, sim.torque, s.mass,
             s.inertia, s.group, blocks, self.theta, dt, f_eff, t_eff, du, weights, work=s.n)
        w_plate = ki.added_mass_weight(self.theta, dt * plate / mass)
        dup = plate_net * dt / (mass + w_plate * dt * plate) if moving else 0.0
        return f_eff, t_eff, du, dup, weights

    def _backward_euler_step(self, sim, plate_net: float, moving: bool) -> tuple:
        """(M + dt D) Δu = dt F by preconditioned conjugate gradients, from the linear
        extrapolation of the last two steps' Δu: (f_eff, t_eff, Δu, Δu_plate). The
        preconditioner (the blocks M + dt B) is rebuilt every precondition_interval steps:
        a stale one only slows convergence."""
        s, dt, mass = sim.state, sim.dt, sim.plates.plate_mass
        if (self._preconditioner is None
                or sim.n_steps - self._preconditioner[0] >= self.precondition_interval
                or len(self._preconditioner[1]) != s.n):
            blocks, plate = self.damping_blocks(sim)
            factors = np.empty((s.n, 6, 6))
            call(ki.factor_blocks, ki.factor_blocks_threaded, blocks, s.mass, s.inertia,
                 s.group, dt, factors, work=s.n)
            self._preconditioner = (sim.n_steps, factors, mass + dt * plate)
        _, factors, plate_pre = self._preconditioner
        # the start: 2.2 iterations a step at I_v = 0.2 against 3.0 from the last increment
        rhs, du = np.empty((s.n, 6)), np.empty((s.n, 6))
        ki.backward_euler_start(sim.force, sim.torque, dt, self._du_guess, self._du_before,
                                rhs, du)
        dup, its, residual = call(
            ki.solve_backward_euler, ki.solve_backward_euler_threaded,
            self.table, self.li, self.lj, s.radius, s.group, s.mass, s.inertia, mass, moving,
            factors, plate_pre, dt, rhs, plate_net * dt, du, self.p.tolerance,
            self.max_iterations, work=len(self.li),  # its pair loop is most of the work
        )
        self.solver_iterations += its
        self.solver_calls += 1
        self.solver_unconverged += residual > self.p.tolerance
        self._du_before, self._du_guess = self._du_guess, du  # du is this step's own array
        f_eff, t_eff = np.empty((s.n, 3)), np.empty((s.n, 3))
        ki.backward_euler_forces(du, s.mass, s.inertia, s.group, dt, sim.force, sim.torque,
                                 f_eff, t_eff)
        return f_eff, t_eff, du, dup

    def stress_parts(self, sim) -> dict[str, np.ndarray]:
        """Love–Weber sums [3, 3] [N m] of the last forces, by share name."""
        s = sim.state
        return {
            name: pair_stress(s.x, self.li, self.lj, s.length, s.width, self.f_pair[:, k])
            for k, name in enumerate(("lub_normal", "lub_shear"))
        }

    def pairs(self, sim) -> PairForces:
        return PairForces(self.li, self.lj, {"lub_normal": self.f_pair[:, 0],
                                             "lub_shear": self.f_pair[:, 1]})

    def statistics(self) -> dict[str, float | int]:
        out = {"lubrication_remeshes": self.n_remesh, "lubrication_pairs_last": len(self.li),
               "lubrication_floor_fraction": self.floor_hits / max(1, self.pair_steps)}
        if self.p.integration == "implicit":
            out.update(solver_iterations_per_step=self.solver_iterations
                       / max(1, self.solver_calls), solver_unconverged=self.solver_unconverged)
        return out

    def add_limits(self, sim, k_trans, k_rot, c_trans, c_rot, k_film) -> None:
        """Maxwell springs into k_film; the viscous sums only for the explicit path (the
        implicit update is stable at the elastic limit: _kernels/implicit.py)."""
        s, p, law = sim.state, self.p, self.law
        if self.implicit:
            c_trans, c_rot = np.zeros_like(c_trans), np.zeros_like(c_rot)
        kl.lubrication_limits(
            s.x, s.radius, self.li, self.lj, s.length, s.width, law.stiffness, p.viscosity,
            law.roughness, law.offset_mode, p.min_gap, self._h_cut, p.normal, p.shear,
            p.rolling, p.twist, self._shear_model, p.rolling_coefficient, sim.dt, k_film,
            c_trans, c_rot,
        )

    def springs(self, sim) -> Springs | None:
        """The Maxwell springs k_n of the normal lubrication pairs (below the cut-off gap),
        as add_limits counts them."""
        if not self.p.normal:
            return None
        s = sim.state
        i, j = self.li, self.lj
        ai, aj = s.radius[i], s.radius[j]
        gap = np.linalg.norm(branch_vectors(s.x, i, j, s.length, s.width), axis=1) - ai - aj
        on = gap < self._h_cut * 0.5 * (ai + aj)
        k = self.law.stiffness * 2.0 * ai * aj / (ai + aj)
        return Springs(i[on], j[on], k[on], np.zeros(np.count_nonzero(on)))
