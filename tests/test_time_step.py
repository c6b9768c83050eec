"""The spectral time step (numerics.time_step = "spectral"): the stiffness operator against
the springs' energy, its Lanczos estimate against the stability limit of the leapfrog, the
one-sphere limit, the run id, and a short run against the per-sphere estimate."""

import math

import numpy as np
import pytest

from suspsim import packings, runner
from suspsim._kernels import stiffness as kk
from suspsim.config import RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.spec import resolve
from suspsim.state import FREE, TOP, State
from suspsim.testing import random_cluster, seed_difference, small_run_config, steady_mu_phi

LAW = ContactLaw.from_material(RunConfig().material)


def held(state: State) -> Simulation:
    """A Simulation of `state` with the contacts only and both plates held."""
    return Simulation(state, Contacts(LAW, 0.005), PlateControl(pressure=750.0, servo_speed=0.0),
                      time_step="spectral")


def test_operator_is_the_hessian_of_the_spring_energy():
    """uᵀ K u = Σ k_n (n·Δv)² + k_s |P_t Δv + n × (a_i ω_i + a_j ω_j)|² + ground terms, for
    random springs and velocities, with top-glued spheres moving with the plate's u_p and
    bottom-glued ones fixed; and K is symmetric."""
    rng = np.random.default_rng(3)
    s = random_cluster(40, seed=3)
    s.group[:5] = TOP
    s.group[5:9] = 1  # bottom
    p = 300
    si, sj = rng.integers(0, s.n, p), rng.integers(0, s.n, p)
    keep = si != sj
    si, sj = si[keep], sj[keep]
    kn, ks = rng.uniform(1e3, 1e4, len(si)), rng.uniform(1e2, 1e4, len(si))
    g_t, g_r = rng.uniform(0, 1e3, s.n), rng.uniform(0, 1.0, s.n)

    def velocities(u, up):
        v, w = u[:, :3].copy(), u[:, 3:].copy()
        v[s.group == TOP], w[s.group != FREE] = (0.0, up, 0.0), 0.0
        v[s.group == 1] = 0.0
        return v, w

    def energy(u, up):
        v, w = velocities(u, up)
        e = 0.0
        for i, j, a, b in zip(si, sj, kn, ks):
            d = s.x[j] - s.x[i]
            d[[0, 2]] -= np.round(d[[0, 2]] / s.length) * s.length
            n = d / np.linalg.norm(d)
            dv = v[j] - v[i]
            t = dv - (dv @ n) * n + np.cross(n, s.radius[i] * w[i] + s.radius[j] * w[j])
            e += a * (dv @ n) ** 2 + b * (t @ t)
        free = s.group == FREE
        return e + (g_t[free] * (u[free, :3] ** 2).sum(1)).sum() + (
            g_r[free] * (u[free, 3:] ** 2).sum(1)).sum()

    def product(u, up):
        out = np.empty((s.n, 6))
        row = kk.spring_product(s.x, s.radius, s.group, si, sj, kn, ks, g_t, g_r, s.length,
                                s.width, u, up, out)
        return out, row

    free = s.group == FREE
    u, up = rng.normal(size=(s.n, 6)), 0.7
    w, wp = rng.normal(size=(s.n, 6)), -0.3
    ku, ku_p = product(u, up)
    kw, kw_p = product(w, wp)
    quad = (u[free] * ku[free]).sum() + up * ku_p
    assert quad == pytest.approx(energy(u, up), rel=1e-10)
    assert (w[free] * ku[free]).sum() + wp * ku_p == pytest.approx(
        (u[free] * kw[free]).sum() + up * kw_p, rel=1e-10)


def test_lanczos_estimate_is_the_leapfrog_stability_limit():
    """A packed cluster's springs (contacts with rotations, ground springs) under the plain
    leapfrog: at dt = 0.95 · 2/√λmax the mass-weighted norm of the displacements stays
    within a few times that of a well-resolved step (0.5 · 2/√λmax; both bounded), at
    1.05 · 2/√λmax it grows without bound, λmax = 1/spectral_time² (so the estimate is the
    top of the spectrum, to its 1 % tolerance)."""
    s = random_cluster(60, seed=5, spread=0.06)
    sim = held(s)
    sp = sim.contacts.springs(sim)
    assert len(sp.i) > 60  # a connected, packed cluster
    lam = sim.time_step.spectral_time(sim) ** -2
    mass = np.column_stack([s.mass] * 3 + [s.inertia] * 3)
    out = np.empty((s.n, 6))

    def growth(dt):
        x = np.random.default_rng(1).normal(size=(s.n, 6)) / np.sqrt(mass)
        v = np.zeros((s.n, 6))
        size0, size = np.sqrt((mass * x * x).sum()), 0.0
        for _ in range(3000):
            kk.spring_product(s.x, s.radius, s.group, sp.i, sp.j, sp.kn, sp.ks, sp.g_t,
                              sp.g_r, s.length, s.width, x, 0.0, out)
            v -= dt * out / mass
            x += dt * v
            size = max(size, np.sqrt((mass * x * x).sum()))
        return size / size0

    limit = 2.0 / math.sqrt(lam)
    resolved = growth(0.5 * limit)
    assert resolved < 3.0
    assert growth(0.95 * limit) < 3.0 * resolved
    with np.errstate(over="ignore", invalid="ignore"):
        assert not growth(1.05 * limit) < 1e6


def test_one_sphere_on_its_ground_springs():
    """A lone free sphere has only its ground springs (the floor of one contact with an
    equal sphere): 1/√λmax = min(√(m/k), √(J/k_s a²)), k = κ a max(1, k_s/k_n)."""
    s = random_cluster(1, seed=2)
    sim = held(s)
    a, m, j = s.radius[0], s.mass[0], s.inertia[0]
    k = LAW.stiffness * a * max(1.0, LAW.stiffness_ratio)
    expected = min(math.sqrt(m / k), math.sqrt(j / (LAW.stiffness_ratio * LAW.stiffness * a**3)))
    assert sim.time_step.spectral_time(sim) == pytest.approx(expected, rel=0.01)


def test_default_time_step_keeps_the_run_id():
    """numerics.time_step came after results existed: at its default it is not part of the
    run id, so that those runs keep their ids; "spectral" is another run."""
    base = RunConfig()
    assert "time_step" not in base.identity()["numerics"]
    spectral = RunConfig.model_validate({"numerics": {"time_step": "spectral"}})
    assert spectral.identity()["numerics"]["time_step"] == "spectral"
    assert spectral.run_id != base.run_id


def test_spectral_run_takes_larger_stable_steps(packing_cache):
    """A lubricated shear run (N = 200, I_v = 0.2) with the spectral estimate: dt larger
    than the per-sphere one on the same state, no divergence, the imposed pressure held."""
    cfg = small_run_config(n_particles=200, strain=0.3, viscous_number=0.2)
    cfg = cfg.model_validate({**cfg.model_dump(), "numerics": {"time_step": "spectral"}})
    spec = resolve(cfg)
    samples, sim = runner.shear(spec, packings.prepare(spec, packing_cache))
    spectral_dt = sim.dt
    sim.time_step.method = "per_sphere"
    sim.update_dt()
    assert spectral_dt > 1.1 * sim.dt
    late = samples["strain"] > 0.1
    assert np.all(np.isfinite(samples["mu"][late]))
    assert abs(samples["T_y"][late].mean() / spec.pressure - 1) < 0.15


@pytest.mark.validation
def test_spectral_and_per_sphere_runs_agree_in_mu_and_phi(tmp_path):
    """N = 300, I_v = 0.2, three seeds, strain 6, all lubrication terms: the spectral time
    step (about 1.4 times larger) and the per-sphere one give the same steady μ and φ
    within the spread of the seeds (two standard errors of the difference)."""
    results = {mode: np.array([steady_mu_phi({"time_step": mode}, seed, tmp_path)[:2]
                               for seed in (1, 2, 3)]) for mode in ("spectral", "per_sphere")}
    for k, name in enumerate(("mu", "phi")):
        diff, err = seed_difference(results["spectral"][:, k], results["per_sphere"][:, k])
        print(f"{name}: spectral {results['spectral'][:, k].mean():.4g}, per-sphere "
              f"{results['per_sphere'][:, k].mean():.4g}, difference {diff:.3g} ± {err:.2g}")
        assert abs(diff) < 2 * err + 1e-12
