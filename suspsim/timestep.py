"""The time step of a Simulation from its terms' limits (docs/model.md §2, "Time step").

dt = c_dt × the critical time: the per-sphere elastic limits √(m/Σk), √(J/Σ k_s λ²), or the
spectral one 1/√λmax(M⁻¹K) of the whole packing, and the viscous limits m/Σc, J/Σ(c λ²) of
the dashpots that are integrated explicitly (an implicit integrator claims its dashpots'
terms, which then leave them out: physics.term.ForceTerm.add_limits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._kernels import stiffness as kk
from .physics.term import Host, Limits
from .state import FREE


@dataclass
class TimeStep:
    """How dt is estimated: dt_factor c_dt, the fraction of the critical time; method
    "per_sphere" or "spectral" (the elastic critical time); stability_factor c_M of the
    springs that need only stability (the Maxwell springs: numerics.maxwell_dt_factor), or
    None to count them with the contacts under c_dt."""

    dt_factor: float = 0.2
    method: str = "per_sphere"
    stability_factor: float | None = None

    def estimate(self, sim: Host) -> float:
        """dt [s] of sim at its current positions."""
        return self.critical_dt(sim) * self.dt_factor

    def estimates(self, sim: Host) -> tuple[float, float]:
        """(dt_explicit, dt_implicit) [s] of sim at its current positions: with the viscous
        limits of every dashpot an implicit integrator can take (claim_dashpots), and
        without them, whether they are claimed now or not (integrators.AutoDashpots). Both
        from one evaluation of the terms' limits; the normal Maxwell dashpot's bound k_n dt
        is taken at the current dt (of whichever scheme runs now)."""
        explicit, implicit = self._critical_times(sim, split=True)
        return explicit * self.dt_factor, implicit * self.dt_factor

    def critical_dt(self, sim: Host) -> float:
        """The critical time [s] from every term's contributions: min over free spheres of
        √(m/Σk), √(J/Σ k_s λ²), m/Σc and J/Σ(c λ²); with method "spectral" the two elastic
        ones are replaced by spectral_time().

        The Maxwell springs of the normal lubrication count in Σk with the contacts, unless
        stability_factor c_M is set: then Σk holds the contacts alone, and the contacts with
        the Maxwell springs add the limit (c_M/c_dt) √(m/Σk_all), so that dt = min(c_dt
        √(m/Σk), c_M √(m/Σk_all), ...). Why the second can be looser: c_dt sets how well a
        contact (a collision, a frictional slip) is resolved; the Maxwell springs, one per
        lubrication pair, ~2.5 times as many as the contacts and as stiff, make the
        per-sphere sum 2–4 times larger without making any one interaction faster, and
        only need the leapfrog to stay well inside its stability limit (2 on dt √(Σk/m));
        c_M = 0.5 still gives 12 steps per period of a sphere on all its springs."""
        return self._critical_times(sim, split=False)[0]

    def _critical_times(self, sim: Host, split: bool) -> tuple[float, ...]:
        """split False: (the critical time [s],) of critical_dt; True: (with, without) the
        viscous limits of the claimable dashpots (Limits.c_trans_dashpots)."""
        s = sim.state
        k_trans, k_rot = np.zeros(s.n), np.zeros(s.n)
        separate = self.stability_factor is not None
        limits = Limits(k_trans=k_trans, k_rot=k_rot, c_trans=np.zeros(s.n),
                        c_rot=np.zeros(s.n),
                        k_stability=np.zeros(s.n) if separate else k_trans,
                        c_trans_dashpots=np.zeros(s.n) if split else None,
                        c_rot_dashpots=np.zeros(s.n) if split else None)
        for term in sim.terms:
            term.add_limits(sim, limits)
        free = s.group == FREE
        if not free.any():
            free = np.ones(s.n, bool)
        m, j = s.mass[free], s.inertia[free]
        with np.errstate(divide="ignore"):
            viscous = ((m / limits.c_trans[free]).min(), (j / limits.c_rot[free]).min())
            if self.method == "spectral":
                elastic = (self.spectral_time(sim),)
            else:
                elastic = (np.sqrt(m / k_trans[free]).min(), np.sqrt(j / k_rot[free]).min())
                if separate:
                    ratio = self.stability_factor / self.dt_factor
                    total = k_trans[free] + limits.k_stability[free]
                    elastic = (*elastic, ratio * np.sqrt(m / total).min())
            if not split:
                return (float(min(*elastic, *viscous)),)
            c_t = limits.c_trans[free] + limits.c_trans_dashpots[free]
            c_r = limits.c_rot[free] + limits.c_rot_dashpots[free]
            with_dashpots = ((m / c_t).min(), (j / c_r).min())
        return float(min(*elastic, *with_dashpots)), float(min(*elastic, *viscous))

    @staticmethod
    def spectral_time(sim: Host) -> float:
        """1/√λmax(M⁻¹K) [s]: K the stiffness operator of every term's springs (contacts
        with their rotations, plate contacts, Maxwell lubrication springs;
        _kernels/stiffness.py), M the masses and moments of inertia of the free spheres
        and, when it moves as a rigid body, the top plate's mass. For one sphere on one
        spring it is √(m/k), the per-sphere estimate; in a packing it accounts for the
        neighbours' masses. The leapfrog, with the implicit dashpots too, is stable for dt
        < 2/√λmax (docs/model.md §2). λmax by Lanczos iterations (ARPACK) from a fixed
        start vector, so that dt is reproducible, to a relative tolerance of 1e-2: a Ritz
        value is below λmax, and 1e-2 on λ is 0.5 % on dt, well inside c_dt; 1e-4 costs
        twice as many iterations (~10 against ~20 ms at N = 1000)."""
        from scipy.sparse.linalg import LinearOperator, eigsh

        s = sim.state
        parts = [sp for t in sim.terms if (sp := t.springs(sim)) is not None]
        si = np.concatenate([p.i for p in parts])
        sj = np.concatenate([p.j for p in parts])
        kn = np.concatenate([p.kn for p in parts])
        ks = np.concatenate([p.ks for p in parts])
        g_t = sum((p.g_t for p in parts if p.g_t is not None), np.zeros(s.n))
        g_r = sum((p.g_r for p in parts if p.g_r is not None), np.zeros(s.n))
        free = s.group == FREE
        plate = sim.plates.rigid_body
        mass = np.column_stack([s.mass[free]] * 3 + [s.inertia[free]] * 3).ravel()
        if plate:
            mass = np.append(mass, sim.plates.plate_mass)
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
