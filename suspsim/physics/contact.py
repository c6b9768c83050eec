"""Soft frictional contacts (docs/model.md §3) as a force term: the contact law's parameters, the
Verlet pair list with its tangential springs, and the free spheres' contacts with the
plates. The kernels are in _kernels/contact.py.

The pair list holds every pair within the contact reach plus a skin; it is rebuilt (the
springs carried over by pair ids) once a sphere has moved half the skin since the last
build, which no contact can then have been missed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import outputs
from .._kernels import contact as kc
from .._kernels import neighbours as kn
from .._kernels import stiffness as kk
from .._kernels.stress import pair_stress
from ..state import FREE, branch_vectors, checkpoint_attributes, restore_attributes
from ..threads import call
from .term import PairForces, Springs, TermBase


@dataclass(frozen=True)
class ContactLaw:
    """Parameters of the contact kernel (docs/model.md §3)."""

    stiffness: float  # κ = k_n / a [Pa]
    stiffness_ratio: float  # k_s / k_n
    friction: float  # tan of the friction angle
    roughness: float  # ε_r
    offset_mode: bool  # False: 'threshold', True: 'offset'
    restitution: float = 1.0  # 1: no normal damping

    @classmethod
    def from_material(cls, material, pressure: float = 750.0) -> ContactLaw:
        """From config.Material at the normal stress P [Pa] (κ may be given relative to P)."""
        return cls(
            stiffness=material.kappa(pressure),
            stiffness_ratio=material.stiffness_ratio,
            friction=math.tan(math.radians(material.friction_angle)),
            roughness=material.roughness,
            offset_mode=material.roughness_mode == "offset",
            restitution=1.0 if material.restitution is None else material.restitution,
        )

    def kernel(self) -> kc.ContactKernel:
        """The record the contact kernels take (the same names, plain floats and a bool)."""
        return kc.ContactKernel(
            stiffness=float(self.stiffness), stiffness_ratio=float(self.stiffness_ratio),
            friction=float(self.friction), roughness=float(self.roughness),
            offset_mode=bool(self.offset_mode), restitution=float(self.restitution))

    @property
    def reach(self) -> float:
        """Largest contact reach beyond touching, relative to the larger radius."""
        return 0.0 if self.offset_mode else self.roughness

    def contact_radius(self, radius: np.ndarray) -> np.ndarray:
        """Radius [m] at which equal spheres of radius [n] [m] touch: a in offset mode,
        a (1 + ε_r/2) in threshold mode (half of kc.contact_reach for a pair)."""
        return 0.5 * kc.contact_reach(2.0 * radius, self.roughness, self.offset_mode)


class Contacts(TermBase):
    """The contact force term of a Simulation (see physics.term.ForceTerm)."""

    name = "contact"
    records = outputs.CONTACT  # what it records: its declaration in suspsim.outputs
    uses_remesh = False

    def __init__(self, law: ContactLaw, skin: float):
        """skin: Verlet skin [m]."""
        self.law = law
        self.kernel = law.kernel()
        self.skin = skin
        self.n_rebuilds = 0

    def attach(self, sim, mesh=None) -> None:
        n = sim.state.n
        self.pi = np.zeros(0, np.int64)
        self.pj = np.zeros(0, np.int64)
        self.fs = np.zeros((0, 3))  # tangential spring force on pi of each pair [N]
        self.fc = np.zeros((0, 3))  # contact force on pi of each pair, last evaluation [N]
        self.fs_plate = np.zeros((n, 2, 3))  # springs of the free spheres on the plates [N]
        self.plate_stress = np.zeros((3, 3))  # Σ f ⊗ l of the plate contacts [N m]
        self.plate_force = np.zeros((2, 3))  # force on the bottom / top plate [N]
        self.n_contacts = np.zeros(n, np.int64)
        self.x_ref = sim.state.x.copy()
        self.rebuild(sim.state)

    def rebuild(self, s) -> None:
        """New pair list, tangential history carried over by pair ids."""
        margin = self.law.reach * s.radius.max() + self.skin
        pi, pj = kn.build_pairs(s.x, s.radius, s.group, s.length, s.width, margin)
        self.fs = kn.carry_history(self.pi, self.pj, self.fs, pi, pj, s.n)
        self.pi, self.pj = pi, pj
        self.fc = np.zeros((len(pi), 3))
        self.x_ref[:] = s.x
        self.n_rebuilds += 1

    def prepare(self, sim) -> None:
        s = sim.state
        if kn.max_displacement_sq(s.x, self.x_ref, s.length, s.width) > (0.5 * self.skin) ** 2:
            self.rebuild(s)
            sim.dt_stale = True

    def add_forces(self, sim) -> None:
        s, law = sim.state, self.kernel  # the kernels' parameter record
        self.plate_stress.fill(0.0)
        self.n_contacts.fill(0)
        self.plate_force.fill(0.0)
        call(
            kc.pair_contacts, kc.pair_contacts_threaded,
            s.x, s.v, s.omega, s.radius, s.mass, self.pi, self.pj, self.fs, self.fc, s.length,
            s.width, law, sim.dt, sim.force, sim.torque, self.n_contacts, work=len(self.pi),
        )
        call(
            kc.plate_contacts, kc.plate_contacts_threaded,
            s.x, s.v, s.omega, s.radius, s.mass, s.group, self.fs_plate, s.height,
            sim.v_bottom, sim.v_top, law, sim.dt, sim.force, sim.torque,
            self.plate_stress, self.n_contacts, self.plate_force, work=s.n,
        )

    def plate_load(self) -> np.ndarray:
        return self.plate_force

    def stress_parts(self, sim) -> dict[str, np.ndarray]:
        """Σ f ⊗ l [3, 3] [N m] of the sphere pairs and the free spheres on the plates (the
        glued spheres' constraint forces are the recorder's business)."""
        s = sim.state
        return {"contact": pair_stress(s.x, self.pi, self.pj, s.length, s.width, self.fc)
                + self.plate_stress}

    def sample(self, sim) -> dict[str, float]:
        """coordination: contacts (spheres and plates) per free sphere; overlap_max: the
        largest overlap −h of two spheres over the smaller radius."""
        s = sim.state
        free = s.group == FREE
        return {"coordination": float(self.n_contacts[free].mean()) if free.any() else 0.0,
                "overlap_max": self.max_overlap(s)}

    def max_overlap(self, s) -> float:
        """Largest overlap of the smooth surfaces of a pair over its smaller radius."""
        return float(call(kc.max_overlap_ratio, kc.max_overlap_ratio_threaded, s.x, s.radius,
                          self.pi, self.pj, s.length, s.width, work=len(self.pi)))

    def pairs(self, sim) -> PairForces:
        return PairForces(self.pi, self.pj, {"contact": self.fc}, self.in_contact(sim.state))

    def in_contact(self, s) -> np.ndarray:
        """[p] bool: the pairs of the list within the contact reach."""
        l = branch_vectors(s.x, self.pi, self.pj, s.length, s.width)
        reach = kc.contact_reach(s.radius[self.pi] + s.radius[self.pj], self.law.roughness,
                                 self.law.offset_mode)
        return np.einsum("ij,ij->i", l, l) < reach**2

    def statistics(self) -> dict[str, float | int]:
        return {"neighbour_rebuilds": self.n_rebuilds}

    def add_limits(self, sim, limits) -> None:
        s = sim.state
        kt, kr = kc.contact_stiffness(s.x, s.radius, s.group, self.pi, self.pj, s.length,
                                      s.width, s.height, self.kernel)
        limits.k_trans[:] += kt
        limits.k_rot[:] += kr

    def springs(self, sim) -> Springs:
        """The current contacts' springs, plus ground springs for the plate contacts and
        one contact with an equal sphere on every free sphere (stiffness.contact_springs)."""
        s, law = sim.state, self.law
        mask, k, g_t, g_r = kk.contact_springs(s.x, s.radius, s.group, self.pi, self.pj,
                                               s.length, s.width, s.height, self.kernel)
        return Springs(self.pi[mask], self.pj[mask], k[mask], law.stiffness_ratio * k[mask],
                       g_t, g_r)

    _CHECKPOINT = ("pi", "pj", "fs", "fs_plate", "x_ref", "n_rebuilds")

    def checkpoint(self) -> dict[str, np.ndarray]:
        return checkpoint_attributes(self, self._CHECKPOINT)

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        restore_attributes(self, snap, self._CHECKPOINT)
        self.fc = np.zeros((len(self.pi), 3))
