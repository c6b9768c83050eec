"""A small sheared packing: boundary vs bulk stress, imposed normal stress, determinism."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from suspsim import packings, runner
from suspsim.config import RunConfig
from suspsim.schema import MICRO_FIELD, STRESS_TERMS
from suspsim.spec import resolve
from suspsim.testing import small_run_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sheared(packing_cache):
    cfg = small_run_config(n_particles=250, strain=5.0, inertial_number=0.05)
    packing = packings.prepare(resolve(cfg), packing_cache)
    samples, sim = runner.shear(resolve(cfg), packing)
    result = runner.steady_state(resolve(cfg), samples)
    window, steady = result.window, result.values()
    return cfg, samples, window, steady


def test_packing_is_compacted_and_glued(sheared):
    cfg, samples, window, steady = sheared
    packing = packings.prepare(resolve(cfg), None)
    assert 0.5 < samples["phi"][0] < 0.66
    assert (packing.group == 1).sum() > 5 and (packing.group == 2).sum() > 5
    h_over_a = packing.height / cfg.material.radius_mean
    assert abs(h_over_a - cfg.geometry.height_ratio) < 0.15 * cfg.geometry.height_ratio


def test_normal_stress_holds_imposed_pressure(sheared):
    cfg, samples, window, steady = sheared
    assert window is not None and window.strain_end - window.strain_start > 2
    t_y, err = steady["T_y"]
    pressure = cfg.rates().pressure
    assert abs(t_y - pressure) < 0.02 * pressure


def test_bulk_stress_matches_boundary_stress(sheared):
    cfg, samples, window, steady = sheared
    sl = slice(window.start, window.stop)
    tau = sum(samples[f"tau_{t}"][sl] for t in STRESS_TERMS).mean()
    syy = sum(samples[f"sigma_yy_{t}"][sl] for t in STRESS_TERMS).mean()
    assert abs(tau / samples["T_x"][sl].mean() - 1) < 0.05
    assert abs(syy / samples["T_y"][sl].mean() - 1) < 0.05
    assert 0.2 < steady["mu"][0] < 0.6  # dry friction at small I, not a broken cell
    assert steady["mu"][1] > 0 and steady["phi"][1] > 0


def test_measured_rates(sheared):
    cfg, samples, window, steady = sheared
    np.testing.assert_allclose(samples["shear_rate"], cfg.shear_rate(), rtol=1e-9)
    np.testing.assert_allclose(steady["I"][0], 0.05, rtol=0.03)
    assert np.all(np.diff(samples["strain"]) > 0)


def test_same_seed_same_result(tmp_path):
    cfg = small_run_config(n_particles=200, strain=0.2, inertial_number=0.1)
    runs = []
    for k in range(2):
        packing = packings.make_packing(resolve(cfg))
        samples, _ = runner.shear(resolve(cfg), packing)
        runs.append((packing, samples))
    (p1, s1), (p2, s2) = runs
    np.testing.assert_array_equal(p1.x, p2.x)
    for name in ("T_x", "T_y", "phi", "tau_contact"):
        np.testing.assert_array_equal(s1[name], s2[name])
    other = packings.make_packing(resolve(cfg.model_copy(update={"seed": cfg.seed + 1})))
    assert not np.array_equal(other.x, p1.x)


@pytest.fixture(scope="module")
def sheared_wet(packing_cache):
    cfg = small_run_config(n_particles=200, strain=3.0, viscous_number=0.2,
                           hydrodynamics={"rolling": False, "twist": False})
    packing = packings.prepare(resolve(cfg), packing_cache)
    samples, sim = runner.shear(resolve(cfg), packing)
    return cfg, samples, sim


def test_v7_wet_bulk_stress_matches_boundary_stress(sheared_wet):
    """V7 with normal + shear lubrication on the triangulation's pairs (small, fast)."""
    cfg, samples, sim = sheared_wet
    sl = samples["strain"] >= 1.0
    tau = sum(samples[f"tau_{t}"][sl] for t in STRESS_TERMS).mean()
    syy = sum(samples[f"sigma_yy_{t}"][sl] for t in STRESS_TERMS).mean()
    assert abs(tau / samples["T_x"][sl].mean() - 1) < 0.05
    assert abs(syy / samples["T_y"][sl].mean() - 1) < 0.05
    # lubrication carries a real share of the shear stress at I_v = 0.2
    assert samples["tau_lub_normal"][sl].mean() > 0.1 * samples["T_x"][sl].mean()
    assert samples["tau_lub_shear"][sl].mean() > 0.05 * samples["T_x"][sl].mean()
    np.testing.assert_allclose(samples["I_v"][sl].mean(), 0.2, rtol=0.05)
    assert sim.remesh.n_remesh > 10


def test_microstructure_of_a_sheared_wet_packing(sheared_wet):
    """The steady angular profiles of a real run: signs of docs/model.md §7 that follow from the
    kinematics of shear, and the τ densities integrate to the recorded τ shares."""
    from suspsim import microstructure as micro

    cfg, samples, sim = sheared_wet
    sl = samples["strain"] >= 1.0
    bins = cfg.output.microstructure_bins
    prof = micro.steady_profiles(samples[MICRO_FIELD][sl], sim.state.n,
                                 cfg.rates().pressure)
    theta = micro.bin_centres(bins)
    ext, comp = theta < np.pi / 2, theta > np.pi / 2
    # separating on the extension side, approaching on the compression side
    assert (prof["vn_mean"][ext] > 0).mean() > 0.8 and (prof["vn_mean"][comp] < 0).mean() > 0.8
    # more contacts on the compression side than on the extension side
    assert prof["contact_density"][comp].sum() > 1.5 * prof["contact_density"][ext].sum()
    width = np.pi / bins
    pressure = cfg.rates().pressure
    for term in ("contact", "lub_normal", "lub_shear"):
        # the densities bin the sphere pairs only; the dataset's shares also hold each
        # term's part of the glued layers' constraint (and, for contacts, the free spheres
        # on the plates): ~8 % of T_x at I_v = 0.2, resisting the shear
        share = samples[f"tau_{term}"][sl].mean() / pressure
        pairs = prof[f"tau_{term}_density"].sum() * width
        if term == "contact":
            assert pairs == pytest.approx(share, rel=0.35)
        else:
            assert pairs < share < 1.2 * pairs


def test_divergence_guard_lets_physical_overlaps_through():
    """Offset mode at I_v = 0.2 has a physical start-up transient in which force chains
    deflect contacts to 0.3 of the smaller radius (no energy created, independent of dt);
    the guard, meant for numerical divergence, stopped those runs at 0.3. It now stops at
    half the smaller radius, and overlap_max records the transient."""
    from suspsim.config import Numerics
    from suspsim.testing import simulation, two_spheres

    a = 0.02
    for overlap, diverged in ((0.35, False), (0.55, True)):
        s = two_spheres(a, 1.5 * a, gap=-overlap * a)
        sim = simulation(s)
        sim.compute_forces()
        assert sim.contacts.sample(sim)["overlap_max"] == pytest.approx(overlap)
        if diverged:
            # the message names the fields that help: a stiffer contact or another guard
            with pytest.raises(runner.DivergenceError,
                               match=r"overlap of 0.55.*max_overlap.*material.stiffness"):
                runner.check_sanity(sim, Numerics().max_overlap)
        else:
            runner.check_sanity(sim, Numerics().max_overlap)


@pytest.mark.validation
def test_offset_mode_runs_through_its_start_up_transient_at_iv_0_2(packing_cache):
    """The reported case: N = 1000, seed 1, offset mode, normal + shear lubrication,
    I_v = 0.2; it stopped at strain 0.2-0.29 with an overlap of 0.30."""
    cfg = small_run_config(n_particles=1000, strain=0.6, viscous_number=0.2,
                           hydrodynamics={"rolling": False, "twist": False})
    cfg = cfg.model_copy(update={"seed": 1})
    spec = resolve(cfg)
    assert spec.law.offset_mode
    samples, _ = runner.shear(spec, packings.prepare(spec, packing_cache))
    assert samples["strain"][-1] >= 0.6 - 1e-9
    assert 0.2 < samples["overlap_max"].max() < 0.5


def test_stiff_grains_compact_at_the_default_and_at_the_campaigns_plate_speed():
    """At κ/P = 6670 a plate speed of 0.05 (the value up to κ/P = 2000) rings the servo (the
    spheres never settle): given, the compaction fails, naming compaction.plate_speed.
    Unset, the speed is scaled by 2000/(κ/P) (the gain of κ/P = 2000) and the packing
    settles; so does it at the plate_speed of campaigns/roughness_limit_stiffness.toml."""
    campaign = tomllib.loads(
        (ROOT / "campaigns" / "roughness_limit_stiffness.toml").read_text())
    base = {"seed": 1, "geometry": {"n_particles": 200},
            "material": {"stiffness_per_pressure": 6670.0}}

    def config(compaction):
        return RunConfig.model_validate({**base, "compaction": compaction})

    with pytest.raises(packings.PreparationError, match="lower compaction.plate_speed"):
        packings.make_packing(resolve(config({"plate_speed": 0.05, "max_steps": 300_000})))
    unset = config({"max_steps": 300_000})
    assert unset.plate_speed() == pytest.approx(0.05 * 2000.0 / 6670.0)
    assert packings.make_packing(resolve(unset)).compaction_steps < 300_000
    packing = packings.make_packing(resolve(config({**campaign["base"]["compaction"],
                                                    "max_steps": 300_000})))
    assert packing.compaction_steps < 300_000


def test_the_unset_plate_speed_keeps_the_ids_up_to_the_papers_stiffness():
    """Unset, compaction.plate_speed is 0.05 up to κ/P = 2000, as when 0.05 was its default:
    the run and packing ids are those of a given 0.05 (results made before keep theirs);
    for stiffer grains, whose speed is scaled, they differ from a given 0.05."""
    for ratio, same in ((300.0, True), (667.0, True), (2000.0, True), (6670.0, False)):
        base = {"material": {"stiffness_per_pressure": ratio}}
        unset = RunConfig.model_validate(base)
        given = RunConfig.model_validate({**base, "compaction": {"plate_speed": 0.05}})
        assert (unset.run_id == given.run_id) is same
        assert (unset.packing_id == given.packing_id) is same
    assert RunConfig().plate_speed() == 0.05
