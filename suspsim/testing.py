"""Factories for tests: two-sphere states and small random systems made by the package."""

from __future__ import annotations

import numpy as np

from . import packings, runner
from .config import RunConfig
from .engine import PlateControl, Simulation
from .physics.contact import ContactLaw, Contacts
from .spec import resolve
from .state import State


def two_spheres(
    a1: float, a2: float, gap: float, density: float = 2500.0, box: float = 1.0,
    normal=(1.0, 0.0, 0.0),
) -> State:
    """Two spheres of radii a1, a2 [m] with surface gap `gap` [m] along `normal`, in the
    middle of a box periodic in x and z, far from the plates."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    centre = np.full(3, 0.5 * box)
    x = np.array([centre, centre + (a1 + a2 + gap) * n])
    return State.from_spheres(x, np.array([a1, a2]), density, box, box, box)


def random_cluster(n: int, seed: int, box: float = 1.0, radius: float = 0.025,
                   spread: float = 0.15) -> State:
    """n spheres (radii uniform in radius·[0.6, 1.4]) with overlapping random positions in a
    ball of radius `spread` [m] at the centre of the box; random velocities and spins."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.6 * radius, 1.4 * radius, n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    x = 0.5 * box + direction * spread * rng.uniform(0, 1, (n, 1)) ** (1 / 3)
    s = State.from_spheres(x, r, 2500.0, box, box, box)
    s.v[:] = rng.normal(0, 0.05, (n, 3))
    s.omega[:] = rng.normal(0, 2.0, (n, 3))
    return s


def simulation(state: State, law: ContactLaw | None = None, pressure: float = 750.0,
               skin: float = 0.005) -> Simulation:
    """A Simulation of `state` with the default contact law, both plates held at rest."""
    law = law or ContactLaw.from_material(RunConfig().material)
    return Simulation(state, Contacts(law, skin), PlateControl(pressure=pressure, servo_speed=0.0))


def small_run_config(
    n_particles: int = 200, strain: float = 2.0, hydrodynamics: dict | None = None, **loading
) -> RunConfig:
    """A fast RunConfig (small system, short shear) for end-to-end tests."""
    return RunConfig.model_validate(
        {"geometry": {"n_particles": n_particles},
         "loading": {"strain": strain, **loading}, "hydrodynamics": hydrodynamics or {}}
    )


def steady_mu_phi(numerics: dict, seed: int, folder, n_particles: int = 300,
                  strain: float = 6.0, viscous_number: float = 0.2,
                  hydrodynamics: dict | None = None) -> tuple[float, float, float]:
    """Steady μ, φ (averaged from strain 2) and the last dt [s] of a lubricated shear run,
    every other setting at its default except the `numerics` (and `hydrodynamics`) fields
    given: the runs that compare time integrations (validation tests,
    benchmarks/dt_accuracy.py). folder: the packing cache."""
    cfg = small_run_config(n_particles=n_particles, strain=strain, viscous_number=viscous_number,
                           hydrodynamics=hydrodynamics)
    cfg = cfg.model_validate({**cfg.model_dump(), "seed": seed, "numerics": numerics,
                              "output": {"steady_min_strain": 2.0}})
    spec = resolve(cfg)
    samples, sim = runner.shear(spec, packings.prepare(spec, folder))
    values = runner.steady_state(spec, samples).values()
    return values["mu"][0], values["phi"][0], sim.dt


def seed_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """mean(a) − mean(b) over seeds (a, b: one value per seed), and the standard error of
    that difference from the spread of the seeds."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.mean() - b.mean(), float(np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size))


def paired_difference(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """mean(a − b) over seeds whose runs share their packings (a, b: one value per seed, in
    the same seed order), and the standard error of that mean from the spread of the
    per-seed differences."""
    d = np.asarray(a, float) - np.asarray(b, float)
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(d.size))
