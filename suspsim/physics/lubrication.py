"""Lubrication between sphere pairs (docs/model.md §4): parameters, pair selection, history.

Pairs are the sphere–sphere edges of the periodic regular triangulation (`delaunay`,
default) or all pairs with h < h_cut (`cutoff`). They are re-selected at every re-mesh of
the Simulation's schedule (physics/remesh.py); the Maxwell normal force follows its pair
of ids across re-selections. Pairs of spheres glued to the same plate are skipped (they
move rigidly together).

Their dashpot parts (shear force and its torques, rolling, twist) are integrated with the
other forces unless an implicit integrator claims them (suspsim.integrators, the default):
the term then tabulates them at every force evaluation, leaves their viscous limits out of
the time step and adds the integrator's correction to its recorded shear forces, until it
releases them again (the "auto" scheme's switch to explicit dashpots).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import outputs
from .._kernels import dashpots as kd
from .._kernels import lubrication as kl
from .._kernels import neighbours as kn
from .._kernels.stress import pair_stress
from ..state import branch_vectors, checkpoint_attributes, restore_attributes
from ..threads import call
from .contact import ContactLaw
from .term import Dashpots, PairForces, Springs, TermBase

# hydrodynamics.resistance → the kernel record's pair_law (docs/model.md §4.2)
PAIR_LAWS = {"leading": kl.LEADING_LAW, "reduced_radius": kl.REDUCED_RADIUS,
             "logarithmic": kl.LOGARITHMIC, "full": kl.FULL, "leading_cut": kl.LEADING_CUT}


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
    resistance: str = "leading"
    min_gap: float = 0.01
    deflected_gap: bool = False
    pairs: str = "delaunay"
    cutoff: float = 1.0
    remesh_displacement: float = 0.3

    def kernel(self, law: ContactLaw) -> kl.LubricationKernel:
        """The record the lubrication kernels take, with the contact law's stiffness (of the
        Maxwell spring), roughness and gap convention: the configuration's names, plain
        floats, bools and the shear model's code; cutoff is inf for triangulation pairs."""
        return kl.LubricationKernel(
            stiffness=float(law.stiffness), viscosity=float(self.viscosity),
            roughness=float(law.roughness), offset_mode=bool(law.offset_mode),
            min_gap=float(self.min_gap),
            cutoff=float(self.cutoff) if self.pairs == "cutoff" else math.inf,
            normal=bool(self.normal), shear=bool(self.shear), rolling=bool(self.rolling),
            twist=bool(self.twist),
            shear_model=(kl.JEFFREY_ONISHI if self.shear_model == "jeffrey_onishi"
                         else kl.FRANKEL_ACRIVOS),
            rolling_coefficient=float(self.rolling_coefficient),
            deflected_gap=bool(self.deflected_gap), pair_law=PAIR_LAWS[self.resistance])

    @classmethod
    def from_config(cls, cfg, rates) -> LubricationParams | None:
        """From the run configuration and its resolved rates (config.Rates: η [Pa s]); None
        when the term is off (dry, or all four lubrication terms off)."""
        hydro = cfg.hydrodynamics
        if rates.viscosity <= 0 or not (hydro.normal or hydro.shear or hydro.rolling
                                        or hydro.twist):
            return None
        return cls(
            viscosity=rates.viscosity, normal=hydro.normal, shear=hydro.shear,
            rolling=hydro.rolling, twist=hydro.twist, shear_model=hydro.shear_model,
            rolling_coefficient=hydro.rolling_coefficient, resistance=hydro.resistance,
            min_gap=hydro.min_gap,
            deflected_gap=hydro.maxwell_gap == "deflected", pairs=hydro.pairs,
            cutoff=hydro.cutoff, remesh_displacement=hydro.remesh_displacement,
        )

    def make_term(self, law: ContactLaw) -> Lubrication:
        return Lubrication(self, law)

    def describe(self) -> str:
        """The terms that are on and the pair selection, in words (dataset attribute)."""
        on = [t for t in ("normal", "shear", "rolling", "twist") if getattr(self, t)]
        law = "" if self.resistance == "leading" else f"; pair law: {self.resistance}"
        return ", ".join(on) + f" lubrication; pairs: {self.pairs}" + law


class Lubrication(TermBase):
    """The lubrication force term of a Simulation (see physics.term.ForceTerm)."""

    name = "lubrication"
    records = outputs.LUBRICATION  # what it records: its declaration in suspsim.outputs
    uses_remesh = True

    def __init__(self, params: LubricationParams, law: ContactLaw):
        self.p = params
        self.law = law
        self.li = np.zeros(0, np.int64)
        self.lj = np.zeros(0, np.int64)
        self.f_normal = np.zeros(0)
        self.f_pair = np.zeros((0, 2, 3))  # normal and shear force on i of each pair [N]
        self.table = np.zeros((0, 7))  # claimed: each pair's dashpots (lubrication kernel)
        self.n_remesh = 0
        self.floor_hits = 0  # pair-steps whose gap was floored at h_min
        self.pair_steps = 0
        self.kernel = params.kernel(law)
        self.claimed = False  # an implicit integrator integrates the dashpots
        self.claimed_normal = False  # ... and the visco-elastic normal element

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
        self.table = self._new_table(len(li))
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
    _CHECKPOINT = ("li", "lj", "f_normal", "n_remesh", "floor_hits", "pair_steps")

    def checkpoint(self) -> dict[str, np.ndarray]:
        return checkpoint_attributes(self, self._CHECKPOINT)

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        restore_attributes(self, snap, self._CHECKPOINT)
        self.f_pair = np.zeros((len(self.li), 2, 3))
        self.table = self._new_table(len(self.li))

    # -- forces -----------------------------------------------------------------------
    def add_forces(self, sim) -> None:
        s = sim.state
        self.floor_hits += call(
            kl.lubrication, kl.lubrication_threaded,
            s.x, s.v, s.omega, s.radius, self.li, self.lj, self.f_normal, self.f_pair,
            s.length, s.width, self.kernel, sim.dt, sim.force, sim.torque,
            self.table if self.claimed else None, work=len(self.li),
        )
        self.pair_steps += len(self.li)

    # -- dashpots, when an implicit integrator claims them ---------------------------
    def claim_dashpots(self, normal: bool = False) -> bool:
        self.claimed = True
        self.claimed_normal = normal and self.p.normal
        self.table = self._new_table(len(self.li))
        return True

    def release_dashpots(self) -> None:
        """Back to explicit dashpots (integrators.AutoDashpots): no table, viscous limits."""
        self.claimed = False
        self.claimed_normal = False
        self.table = self._new_table(len(self.li))

    def _new_table(self, pairs: int) -> np.ndarray:
        """[pairs, 7] or, with the normal element claimed, [pairs, 8] (Dashpots); a
        correction pair law adds its arm column (two more: kl.ARM_COLUMN)."""
        width = 8 if self.claimed_normal else 7
        if kl.is_correction.py_func(self.kernel):  # the kernels' own test, in Python
            width += 2
        return np.zeros((pairs, width))

    def dashpots(self, sim) -> Dashpots:
        return Dashpots(self.li, self.lj, self.table)

    def correct_dashpots(self, sim, correction: np.ndarray) -> None:
        """Each pair's recorded forces become its forces at the step's new velocities (the
        stress shares, the microstructure and the VTK files hold the force the step
        exerts). With the normal element claimed, the correction's part along n is its
        (c_n n·Δu: the shear dashpots act across n) and goes into the Maxwell force's
        history too, so that the next step starts from the force this one exerted."""
        kd.add_pair_corrections(correction, self.table, self.f_pair, self.f_normal,
                                self.claimed_normal)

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
        return {"lubrication_remeshes": self.n_remesh, "lubrication_pairs_last": len(self.li),
                "lubrication_floor_fraction": self.floor_hits / max(1, self.pair_steps)}

    def add_limits(self, sim, limits) -> None:
        """Maxwell springs into k_stability; the viscous sums only while no implicit integrator
        has claimed the dashpots (its update is stable at the elastic limit, docs/model.md
        §2), or into the limits' own dashpot sums when it asks for them (Limits: the time
        step of both schemes, integrators.AutoDashpots)."""
        s = sim.state
        c_trans, c_rot, k_film = limits.c_trans, limits.c_rot, limits.k_stability
        if limits.c_trans_dashpots is not None:
            c_trans, c_rot = limits.c_trans_dashpots, limits.c_rot_dashpots
        elif self.claimed:
            c_trans, c_rot = np.zeros_like(c_trans), np.zeros_like(c_rot)
        if self.claimed_normal:  # a position-implicit spring in the solve: no limit
            k_film = np.zeros_like(k_film)
        kl.lubrication_limits(s.x, s.radius, self.li, self.lj, s.length, s.width, self.kernel,
                              sim.dt, k_film, c_trans, c_rot)

    def springs(self, sim) -> Springs | None:
        """The Maxwell springs k_n of the normal lubrication pairs (below the cut-off gap),
        as add_limits counts them (none once the implicit solve holds them)."""
        if not self.p.normal or self.claimed_normal:
            return None
        s = sim.state
        i, j = self.li, self.lj
        ai, aj = s.radius[i], s.radius[j]
        gap = np.linalg.norm(branch_vectors(s.x, i, j, s.length, s.width), axis=1) - ai - aj
        on = gap < self.kernel.cutoff * 0.5 * (ai + aj)
        k = self.law.stiffness * 2.0 * ai * aj / (ai + aj)
        return Springs(i[on], j[on], k[on], np.zeros(np.count_nonzero(on)))
