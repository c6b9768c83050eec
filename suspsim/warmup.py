"""Compile (or load from numba's cache) the kernels of a run before processes fork."""

from __future__ import annotations

import warnings

from .config import RunConfig
from .engine import PlateControl, Simulation
from .integrators import IntegratorParams, make_integrator
from .physics.contact import ContactLaw, Contacts
from .physics.lubrication import Lubrication, LubricationParams
from .testing import random_cluster


def warm_up() -> None:
    """Run one step of every kernel of a run on a tiny system, so that processes forked
    afterwards do not each compile them."""
    s = random_cluster(40, 0, spread=0.1)
    law = ContactLaw.from_material(RunConfig().material)
    with warnings.catch_warnings():  # a cluster in a big box: triangulation fallbacks
        warnings.simplefilter("ignore")
        for pairs, scheme in (("cutoff", "explicit"), ("delaunay", "implicit"),
                              ("cutoff", "implicit_block")):
            lub = Lubrication(LubricationParams(viscosity=1.0, pairs=pairs), law)
            sim = Simulation(s, Contacts(law, 0.005), PlateControl(pressure=1.0, servo_speed=0.0),
                             terms=(lub,), integrator=make_integrator(IntegratorParams(scheme)))
            sim.step()
            for term in sim.terms:
                term.stress_parts(sim)
                term.pairs(sim)
