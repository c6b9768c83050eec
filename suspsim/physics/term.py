"""What a force term is: the protocol every term of a Simulation follows, and the pair data
terms hand to the recorder (microstructure) and the VTK writer.

A term owns everything of its physics: its pairs, their history, its share of the stress,
its counters and its contribution to the time-step limits. The Simulation only calls these
methods, in this order within a step: prepare (every term), on_remesh (the terms with
`uses_remesh`, when the re-mesh schedule says so), then add_forces (every term, with the
step's final dt). A term never sees the integrator: one with dashpots offers them
(claim_dashpots), and an implicit integrator (suspsim.integrators) that claims them reads
their table after the forces (dashpots) and hands back each pair's correction
(correct_dashpots).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..outputs import TermOutputs
from ..state import State

if TYPE_CHECKING:  # pragma: no cover (the dataset and report side imports this module too)
    from .remesh import Mesh, RemeshSchedule


class Host(Protocol):
    """What the Simulation a term (or an integrator) is attached to offers it: the state,
    the force and torque accumulators [n, 3] [N, N m], the step's dt [s], the flag that asks
    for a new dt, the step counter, the plates (engine.PlateControl) and their velocities
    [3] [m/s], the re-mesh schedule, every term, the load of the sample on the top plate."""

    state: State
    force: np.ndarray
    torque: np.ndarray
    dt: float
    dt_stale: bool
    n_steps: int
    damping: float
    plates: object
    v_bottom: np.ndarray
    v_top: np.ndarray
    remesh: RemeshSchedule | None
    terms: tuple

    def top_load(self) -> np.ndarray: ...

    def set_plate_velocities(self) -> None: ...



@dataclass(frozen=True)
class PairForces:
    """The pairs of a term with their forces of the last evaluation.

    i, j: [p] sphere indices (i < j); parts: share name -> [p, 3] force on i of each pair
    [N] (e.g. 'lub_normal', 'lub_shear'); in_contact: [p] bool, the pairs that are
    contacts of the contact law (None for terms that are not contacts)."""

    i: np.ndarray
    j: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)
    in_contact: np.ndarray | None = None

    @property
    def total(self) -> np.ndarray:
        """[p, 3] sum of the parts [N]."""
        parts = list(self.parts.values())
        out = parts[0].copy()
        for p in parts[1:]:
            out += p
        return out


@dataclass(frozen=True)
class Dashpots:
    """A term's linear dashpots of the last force evaluation, for an implicit integrator:
    pair p joins spheres i[p] and j[p]; table [p, 7] holds (n0, n1, n2, A/d, c_s, c_r, c_t),
    the unit vector from i to j, the ratio of the radii sum to the distance, the shear
    coefficient [N s/m] and the rolling and twist coefficients [N m s] of the forces the
    term computed, and an eighth column c_n [N s/m] when its normal element was claimed too
    (_kernels/dashpots.py)."""

    i: np.ndarray
    j: np.ndarray
    table: np.ndarray


@dataclass(frozen=True)
class Limits:
    """Per-sphere sums [n] of the critical time step (suspsim.timestep), which the terms add
    to: k_trans [N/m] and k_rot [N m] the springs a step must resolve (contacts, with their
    lever arms); c_trans [N s/m] and c_rot [N m s] the viscous coefficients; k_stability
    [N/m] the springs that need only the leapfrog's stability (the Maxwell springs of the
    normal lubrication): the same array as k_trans unless they have their own factor
    (numerics.maxwell_dt_factor). c_trans_dashpots [N s/m] and c_rot_dashpots [N m s]: when
    set (the time step weighs the explicit and the implicit dashpots against each other,
    numerics.lubrication_integration = "auto"), a term adds the viscous coefficients of the
    dashpots an implicit integrator takes (claim_dashpots) there instead, claimed or not;
    None: into c_trans and c_rot while they are not claimed, nowhere once they are."""

    k_trans: np.ndarray
    k_rot: np.ndarray
    c_trans: np.ndarray
    c_rot: np.ndarray
    k_stability: np.ndarray
    c_trans_dashpots: np.ndarray | None = None
    c_rot_dashpots: np.ndarray | None = None


@dataclass(frozen=True)
class Springs:
    """A term's linearised springs for the spectral time step (_kernels/stiffness.py): pair
    p joins spheres i[p] and j[p] with normal and tangential stiffnesses kn[p], ks[p]
    [N/m]; ground springs g_t [n] [N/m] (translation) and g_r [n] [N m/rad] (rotation)
    join a sphere to the fixed frame (None: none)."""

    i: np.ndarray
    j: np.ndarray
    kn: np.ndarray
    ks: np.ndarray
    g_t: np.ndarray | None = None
    g_r: np.ndarray | None = None


class TermParams(Protocol):
    """The parameters of an optional force term (lubrication, pore pressure, ...), resolved
    once from the run configuration. spec.resolve finds the class through the term's
    declaration (outputs.TermOutputs.params) and keeps the instances of the terms that are
    on in RunSpec.terms; spec.build_simulation makes each term from them."""

    @classmethod
    def from_config(cls, cfg, rates) -> TermParams | None:
        """From the config.RunConfig and its config.Rates (P, γ̇, η); None: the term is
        off for this run."""

    def make_term(self, law) -> ForceTerm:
        """The force term, given the contact law (physics.contact.ContactLaw)."""

    def describe(self) -> str:
        """The term as it is set, in words (the dataset's hydrodynamic_terms attribute)."""


class ForceTerm(Protocol):
    """A force term of a Simulation (contacts, lubrication, pore-pressure coupling)."""

    name: str  # short name: 'contact', 'lubrication', 'pore_flow'
    records: TermOutputs  # what it records: its shares, scalars, pair kind, counters
    uses_remesh: bool  # re-selected on the Simulation's re-mesh schedule

    def attach(self, sim: Host, mesh: Mesh | None) -> None:
        """Allocate for sim's state and select the first pairs (mesh: the first mesh when
        uses_remesh, else None); called once, before the first time-step estimate."""

    def prepare(self, sim: Host) -> None:
        """Before each force evaluation: own updates that do not follow the re-mesh
        schedule (the contacts' Verlet list). Set sim.dt_stale when dt must be re-estimated."""

    def on_remesh(self, sim: Host, mesh: Mesh) -> None:
        """Re-select pairs / rebuild the pore geometry from the new mesh."""

    def add_forces(self, sim: Host) -> None:
        """Accumulate forces and torques into sim.force, sim.torque."""

    def claim_dashpots(self, normal: bool = False) -> bool:
        """An implicit integrator asks for the term's dashpots (once, when the term joins):
        True if the term has some and from now on tabulates them (dashpots) and leaves
        their viscous limits out of add_limits; normal: the visco-elastic normal element
        too (its velocity coefficient in the table's eighth column; its springs then leave
        the time step, and the correction's normal part goes into its history)."""

    def release_dashpots(self) -> None:
        """The inverse of claim_dashpots (an integrator that switches to explicit dashpots,
        integrators.AutoDashpots): the term computes them with its other forces again and
        counts their viscous limits in add_limits."""

    def dashpots(self, sim: Host) -> Dashpots:
        """Claimed terms: the dashpots of the last force evaluation."""

    def correct_dashpots(self, sim: Host, correction: np.ndarray) -> None:
        """Claimed terms: each pair's correction [p, 3] [N] of its force on i from the
        implicit solve (the pair force at the step's new velocities minus the one at the
        old), to be added to what the term records (stress shares, microstructure, VTK)."""

    def plate_load(self) -> np.ndarray | None:
        """[2, 3] force [N] of the last evaluation on the bottom and top plates themselves
        (not on their glued spheres), or None."""

    def stress_parts(self, sim: Host) -> dict[str, np.ndarray]:
        """Love–Weber sums Σ f ⊗ l [3, 3] [N m] of the last forces, by share name (e.g.
        'lub_normal'); called only when a sample is recorded."""

    def sample(self, sim: Host) -> dict[str, float]:
        """Scalar observables of the last evaluation for the recorder (e.g. mean pore
        pressure)."""

    def pairs(self, sim: Host) -> PairForces | None:
        """The term's pairs and their forces (None for terms without pairs)."""

    def glued_forces(self, sim: Host) -> dict[str, np.ndarray]:
        """Force [n, 3] [N] of each share of the term on the spheres glued to a plate (the
        rows of free spheres may hold anything), for the glued layers' stress shares."""

    def statistics(self) -> dict[str, float | int]:
        """Counters for the run dataset's attributes."""

    def add_limits(self, sim: Host, limits: Limits) -> None:
        """Add the term's per-sphere stiffnesses and viscous coefficients at the current
        positions to the sums of the critical time step."""

    def springs(self, sim: Host) -> Springs | None:
        """The term's springs at the current positions, for the spectral time step."""

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Everything needed to continue bit for bit (histories, pair lists, counters)."""

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Inverse of checkpoint."""


def pair_sums(i: np.ndarray, j: np.ndarray, force_on_i: np.ndarray, n: int) -> np.ndarray:
    """Net force [n, 3] [N] on each of n spheres of pair forces [p, 3] on i (−f on j)."""
    out = np.empty((n, 3))
    for c in range(3):
        out[:, c] = (np.bincount(i, weights=force_on_i[:, c], minlength=n)
                     - np.bincount(j, weights=force_on_i[:, c], minlength=n))
    return out


class TermBase:
    """The optional parts of ForceTerm as no-ops: a term inherits them and overrides what it
    has (every term still defines `name` and `add_forces`)."""

    uses_remesh = False

    def attach(self, sim, mesh) -> None:
        pass

    def claim_dashpots(self, normal: bool = False) -> bool:
        return False

    def release_dashpots(self) -> None:
        pass

    def prepare(self, sim) -> None:
        pass

    def on_remesh(self, sim, mesh) -> None:
        pass

    def plate_load(self) -> np.ndarray | None:
        return None

    def stress_parts(self, sim) -> dict[str, np.ndarray]:
        return {}

    def sample(self, sim) -> dict[str, float]:
        return {}

    def pairs(self, sim) -> PairForces | None:
        return None

    def glued_forces(self, sim) -> dict[str, np.ndarray]:
        """From pairs(): each pair's force on i, and its opposite on j."""
        pairs = self.pairs(sim)
        if pairs is None:
            return {}
        return {share: pair_sums(pairs.i, pairs.j, f, sim.state.n)
                for share, f in pairs.parts.items()}

    def statistics(self) -> dict[str, float | int]:
        return {}

    def add_limits(self, sim, limits) -> None:
        pass

    def springs(self, sim) -> Springs | None:
        return None

    def checkpoint(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        pass
