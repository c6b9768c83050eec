"""Angular microstructure bins: hand-made pairs, signs under shear, normalisation."""

import math

import numpy as np
import pytest

from suspsim import microstructure as micro
from suspsim._kernels.stress import pair_stress
from suspsim.physics.term import PairForces
from suspsim.schema import MICRO_PROFILES, MICRO_SUMS
from suspsim.spec import resolve
from suspsim.state import State, branch_vectors

ROW = {name: k for k, name in enumerate(MICRO_SUMS)}
BINS = 4  # [0, π/4), [π/4, π/2), [π/2, 3π/4), [3π/4, π)


def hand_made(rate=2.0):
    """Four spheres of radius a in a 1 m cell: pair (0, 1) along θ = π/4 + 0.1 (extension
    side) with a gap, pair (0, 2) along θ = 3π/4 + 0.1 (compression side) overlapping by
    0.2 a, pair (3, 0) crossing the periodic x boundary along θ ≈ 0.1 (x_0 - x_3 wraps).
    Velocities follow the mean shear u_x = γ̇ y, spins the mean vorticity −γ̇/2."""
    a = 0.05
    x0 = np.array([0.05, 0.5, 0.5])
    u = lambda t: np.array([math.cos(t), math.sin(t), 0.0])
    x1 = x0 + (2 * a + 0.2 * a) * u(math.pi / 4 + 0.1)
    x2 = x0 + (2 * a - 0.2 * a) * u(3 * math.pi / 4 + 0.1)
    x3 = x0 - (2 * a + 0.1 * a) * u(0.1)  # at x < 0: wrapped to near x = 1
    x3[0] %= 1.0
    x = np.array([x0, x1, x2, x3])
    s = State.from_spheres(x, np.full(4, a), 2500.0, 1.0, 1.0, 1.0)
    s.v[:, 0] = rate * s.x[:, 1]
    s.omega[:, 2] = -0.5 * rate
    return s, a


def test_counts_signs_and_periodic_pair():
    s, a = hand_made()
    pi, pj = np.array([0, 0, 3]), np.array([1, 2, 0])
    l = branch_vectors(s.x, pi, pj, s.length, s.width)
    assert np.allclose(np.linalg.norm(l, axis=1), [2.2 * a, 1.8 * a, 2.1 * a])  # not the box
    # repulsive contact force on i of the overlapping pair only: −F n
    n02 = l[1] / np.linalg.norm(l[1])
    fc = np.zeros((3, 3))
    fc[1] = -3.0 * n02
    # offset mode: contact while h < 0
    touching = np.linalg.norm(l, axis=1) < 2 * a
    contacts = PairForces(pi, pj, {"contact": fc}, touching)
    out = micro.sample_bins(s, 2.0, BINS, contacts)
    # without lubrication the interactions are the contacts: one, on the compression side
    assert out[ROW["n_contact"]].tolist() == [0, 0, 0, 1]
    assert out[ROW["n_pairs"]].tolist() == [0, 0, 0, 1]
    assert out[ROW["gap"], 3] == pytest.approx(-0.1)  # h / 2a = −0.2 a / 2a
    # a compressive contact along the compression axis resists the shear (τ > 0) ...
    assert out[ROW["tau_contact"], 3] > 0
    # ... and its share is exactly what the Love–Weber sum gives
    tau = -pair_stress(s.x, pi, pj, s.length, s.width, fc)[0, 1] / s.volume
    assert out[ROW["tau_contact"]].sum() == pytest.approx(tau, rel=1e-12)
    # approaching pair on the compression side in the mean shear: vn < 0
    assert out[ROW["vn"], 3] < 0

    # with lubrication pairs = all three: bins, signs of the normal velocity by side
    f_pair = np.zeros((3, 2, 3))
    f_pair[0, 0] = 1.0 * l[0] / np.linalg.norm(l[0])  # attractive (separating) on i
    lub = micro.sample_bins(s, 2.0, BINS, contacts, PairForces(
        pi, pj, {"lub_normal": f_pair[:, 0], "lub_shear": f_pair[:, 1]}))
    assert lub[ROW["n_pairs"]].tolist() == [1, 1, 0, 1]
    assert lub[ROW["vn"], 0] > 0 and lub[ROW["vn"], 1] > 0 and lub[ROW["vn"], 3] < 0
    # vn / (2a γ̇) of a pair in the mean shear: (d / 2a) cos θ sin θ
    theta = math.pi / 4 + 0.1
    assert lub[ROW["vn"], 1] == pytest.approx(1.1 * math.cos(theta) * math.sin(theta))
    # in-plane surface shear velocity in the mean flow with spin −γ̇/2:
    # (d/2a) (−sin²θ) + 1/2
    assert lub[ROW["vs"], 1] == pytest.approx(-1.1 * math.sin(theta) ** 2 + 0.5)
    # a separating (attractive on i) normal lubrication force on the extension side
    # also resists the shear
    assert lub[ROW["tau_lub_normal"], 1] > 0
    assert lub[ROW["tau_lub_shear"]].sum() == 0


def test_steady_profiles_are_normalised_densities():
    rng = np.random.default_rng(3)
    bins = 6
    sums = rng.uniform(0, 5, (10, len(MICRO_SUMS), bins))
    sums[:, ROW["n_pairs"]] += 1
    n_spheres, pressure = 50, 750.0
    prof = micro.steady_profiles(sums, n_spheres, pressure)
    width = math.pi / bins
    mean = sums.mean(axis=0)
    # ∫ P(θ) dθ = mean contacts per sphere; ∫ τ density dθ = τ / P
    assert np.sum(prof["contact_density"]) * width == pytest.approx(
        mean[ROW["n_contact"]].sum() / n_spheres)
    assert np.sum(prof["tau_contact_density"]) * width == pytest.approx(
        mean[ROW["tau_contact"]].sum() / pressure)
    assert np.allclose(prof["tau_lub_density"],
                       prof["tau_lub_normal_density"] + prof["tau_lub_shear_density"])
    # means are per interaction, pooled over the samples
    total = sums.sum(axis=0)
    assert np.allclose(prof["gap_mean"], total[ROW["gap"]] / total[ROW["n_pairs"]])
    assert set(prof) == set(MICRO_PROFILES)


def test_bins_cover_the_half_circle():
    l = np.array([[1.0, 0, 0], [-1.0, 1e-9, 0], [0, 1.0, 0], [-1.0, -1.0, 0], [1.0, -1e-12, 0]])
    # the reverse of a direction is the same direction: θ and θ + π share a bin
    assert micro.angle_bins(l, 4).tolist() == [0, 3, 2, 1, 3]
    assert np.allclose(micro.bin_centres(4), [math.pi / 8 * k for k in (1, 3, 5, 7)])


def test_a_run_writes_vtk_snapshots_of_its_network(tmp_path):
    """execute() writes a snapshot every snapshot_interval and the final state; the network
    holds the contacts and lubrication pairs with the forces of the dataset's last sample."""
    from suspsim import runner, vtk
    from suspsim.layout import RunPaths
    from suspsim.testing import small_run_config

    cfg = small_run_config(n_particles=200, strain=0.1, viscous_number=0.2,
                           hydrodynamics={"rolling": False, "twist": False})
    cfg = cfg.model_copy(update={"output": cfg.output.model_copy(
        update={"snapshot_interval": 0.04, "steady_min_strain": 0.0})})
    path = runner.execute(resolve(cfg), tmp_path, progress_label=None).path
    folder = RunPaths(tmp_path, cfg.run_id).vtk
    # strains 0, 0.04, 0.08 on the way, then the final state at 0.1
    assert sorted(p.name for p in folder.glob("network_*.vtu")) == [
        f"network_{k:04d}.vtu" for k in range(4)]
    net = vtk.read_network(folder / "network_0003.vtu")
    parts = vtk.read_particles(folder / "particles_0003.vtu")
    assert len(parts.radius) == 200 and set(np.unique(parts.group)) == {0, 1, 2}
    kinds = {name: int((net.kind == code).sum()) for name, code in vtk.KIND_CODES.items()}
    assert kinds["contact"] > 50 and kinds["lubrication"] > kinds["contact"]
    # the network's contact forces give the recorded contact share of τ up to the plate and
    # glued-layer contributions, which the network does not hold
    ds = __import__("suspsim.io", fromlist=["read_run"]).read_run(path)
    contact = net.kind == vtk.KIND_CODES["contact"]
    l = net.segments[contact, 1] - net.segments[contact, 0]
    tau = -(net.force[contact, 0] * l[:, 1]).sum() / (parts.length * parts.width * parts.height)
    assert 0.5 < tau / float(ds.tau_contact[-1]) < 1.5
    assert ds.attrs["n_snapshots"] == 4
