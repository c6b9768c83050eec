"""Samples of a shear run: boundary stress, decomposed bulk stress, solid fractions, rates,
each term's scalar observables, the angular microstructure and the gap profiles, one row
per sample."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import microstructure as micro
from . import observables as obs
from .engine import Simulation
from .schema import (
    MICRO_FIELD,
    PROFILE_FIELD,
    SAMPLE_FIELDS,
    STRESS_TERMS,
    TENSOR_TERMS,
    TERM_SCALARS,
)


@dataclass
class Recorder:
    """Samples of the observables: one list per SAMPLE_FIELDS name, the stress tensors
    [3, 3] [Pa] of TENSOR_TERMS (compression-positive), the angular sums of the
    microstructure (MICRO_FIELD, micro_bins bins) and the height profiles (PROFILE_FIELD:
    observables.profile_sums, `bins` bins).

    viscosity η [Pa s], density ρ [kg/m³], mean_diameter d̄ [m] (for I and I_v); band:
    central fraction of H for φ_bulk; bins: height bins of the mean flow (inertial stress)
    and of the gap profiles; micro_bins: angle bins of the microstructure."""

    viscosity: float
    density: float
    mean_diameter: float
    band: float
    bins: int
    micro_bins: int = 18
    data: dict[str, list] = field(default_factory=dict)

    def sample(self, sim: Simulation) -> None:
        """Record one sample; forces of the current positions must have been computed."""
        s = sim.state
        load = sim.top_load()
        t_x, t_y = -load[0] / s.area, load[1] / s.area
        rate = sim.shear_rate
        sums = {t: np.zeros((3, 3)) for t in STRESS_TERMS}  # Σ f ⊗ l [N m]
        # the scalars of terms that are off take their declared value (outputs.py)
        scalars = {n: s.absent for n, s in TERM_SCALARS.items() if s.absent is not None}
        for term in sim.terms:
            for share, sig in term.stress_parts(sim).items():
                sums[share] = sums[share] + sig
            # the glued layers: each share of the force holding a glued sphere to its
            # plate (m a − F) goes to the term that exerts it, so the shares stay exact
            for share, f in term.glued_forces(sim).items():
                sums[share] = sums[share] - obs.glued_moment(s, f)
            scalars.update(term.sample(sim))
        sums["inertial"] = sums["inertial"] + obs.glued_moment(s, obs.glued_inertia(s))
        sigma = {t: sig / s.volume for t, sig in sums.items()}
        sigma["inertial"] = sigma["inertial"] + obs.inertial_stress(s, self.bins)
        law = sim.contacts.law
        row = {
            "time": s.time, "strain": s.strain, "shear_rate": rate, "height": s.height,
            "T_x": t_x, "T_y": t_y, "mu": t_x / t_y if t_y > 0 else math.nan,
            "phi": obs.solid_fraction(s),
            "phi_contact": obs.solid_fraction(s, radius=law.contact_radius(s.radius)),
            "phi_bulk": obs.solid_fraction(s, band=self.band),
            "I": rate * self.mean_diameter * math.sqrt(self.density / t_y) if t_y > 0 else math.nan,
            "I_v": self.viscosity * rate / t_y if t_y > 0 else math.nan,
            "dt": sim.dt, **scalars,
        }
        for term, sig in sigma.items():
            row[f"tau_{term}"], row[f"sigma_yy_{term}"] = obs.shear_and_normal(sig)
        for name in SAMPLE_FIELDS:
            self.data.setdefault(name, []).append(float(row[name]))
        for term in TENSOR_TERMS:
            self.data.setdefault(f"sigma_{term}", []).append(sigma[term])
        pairs = sim.pair_forces()
        self.data.setdefault(MICRO_FIELD, []).append(self.microstructure(sim, pairs))
        self.data.setdefault(PROFILE_FIELD, []).append(
            obs.profile_sums(s, rate, self.bins, pairs))

    def microstructure(self, sim: Simulation, pairs: dict | None = None) -> np.ndarray:
        """Angular sums [len(micro.SUMS), micro_bins] of the current configuration (pairs:
        sim.pair_forces(), if already at hand)."""
        pairs = sim.pair_forces() if pairs is None else pairs
        return micro.sample_bins(sim.state, sim.shear_rate, self.micro_bins, pairs["contact"],
                                 pairs.get("lubrication"))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.data.items()}
