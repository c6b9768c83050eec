"""The triangulation updated by flips (physics/pfv/flips.py) is the one Qhull rebuilds: the
same tetrahedra, shifts and order after moves like those between two re-meshes, across the
periodic faces and with the top plate moving; it declines what it cannot vouch for; a
lubricated run made with it is the rebuilding run bit for bit, and a coupled one resumes
bit for bit."""

import numpy as np
import pytest
from test_triangulation import CELL, rsa_sample

from suspsim import packings, runner
from suspsim.physics.pfv import flips
from suspsim.physics.pfv.triangulation import triangulate
from suspsim.spec import resolve
from suspsim.testing import small_run_config


def rebuilt(x, radius, cell):
    return flips.canonical(triangulate(x, radius, *cell))


def moved(x, radius, seed, amount, cell=CELL):
    """x with every sphere displaced by up to amount × the smallest radius (uniform in a
    cube), kept between the plates."""
    rng = np.random.default_rng(seed)
    out = x + rng.uniform(-1.0, 1.0, x.shape) * amount * radius.min() / np.sqrt(3.0)
    out[:, 1] = np.clip(out[:, 1], 1e-3 * cell[2], (1 - 1e-3) * cell[2])
    return out


def assert_same(a, b):
    np.testing.assert_array_equal(a.tets, b.tets)
    np.testing.assert_array_equal(a.shifts, b.shifts)
    for u, v in zip(a.sphere_pairs(), b.sphere_pairs()):
        np.testing.assert_array_equal(u, v)
    np.testing.assert_allclose(a.power_centres(), b.power_centres(), rtol=0, atol=1e-12)
    assert a.band_needed == pytest.approx(b.band_needed, rel=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_three_updates_in_a_row_are_the_rebuilt_triangulations(seed):
    x, radius = rsa_sample(seed)
    tri = rebuilt(x, radius, CELL)
    total = 0
    for k in range(3):
        x = moved(x, radius, 100 * seed + k, 0.15)  # independent moves: harsher than shear
        up = flips.update(tri, x, radius, *CELL)
        assert up is not None
        total += up.flips
        assert_same(up, rebuilt(x, radius, CELL))
        tri = up
    assert total > 3 * 0.01 * tri.n_tets  # the moves changed the triangulation


def test_spheres_crossing_the_periodic_faces_and_a_moving_plate():
    x, radius = rsa_sample(3)
    length, width, height = CELL
    tri = rebuilt(x, radius, CELL)
    # the spheres nearest the x = L and z = 0 faces cross them; the top plate rises with an
    # affine dilation of 1 %
    y = moved(x, radius, 7, 0.2)
    near_x = np.argsort(length - x[:, 0])[:5]
    near_z = np.argsort(x[:, 2])[:5]
    y[near_x, 0] = x[near_x, 0] + (length - x[near_x, 0]) + 0.1 * radius.min()
    y[near_z, 2] = x[near_z, 2] - x[near_z, 2] - 0.1 * radius.min()
    y[:, 1] *= 1.01
    cell = (length, width, 1.01 * height)
    up = flips.update(tri, y, radius, *cell)
    assert up is not None and up.flips > 0
    assert_same(up, rebuilt(y, radius, cell))
    assert up.height == cell[2]


def test_what_it_cannot_vouch_for_is_left_to_qhull():
    x, radius = rsa_sample(4)
    tri = rebuilt(x, radius, CELL)
    # moves of a whole diameter turn tetrahedra over: no update
    assert flips.update(tri, moved(x, radius, 1, 4.0), radius, *CELL) is None
    # another cell length: other plate points and images
    assert flips.update(tri, x, radius, CELL[0] * 1.01, CELL[1], CELL[2]) is None
    # a triangulation straight from Qhull has no adjacency to update
    assert flips.update(triangulate(x, radius, *CELL), x, radius, *CELL) is None


def test_canonical_form_does_not_depend_on_how_qhull_ran():
    x, radius = rsa_sample(5)
    a = triangulate(x, radius, *CELL)
    b = triangulate(x, radius, *CELL, band=0.3)  # other images: another facet order
    assert not np.array_equal(a.tets, b.tets)
    assert_same(flips.canonical(a), flips.canonical(b))


def lubricated(n, strain, method, hydro=None, seed=1):
    cfg = small_run_config(n_particles=n, strain=strain, viscous_number=0.2,
                           hydrodynamics={"remesh_method": method, **(hydro or {})})
    return resolve(cfg.model_validate({**cfg.model_dump(), "seed": seed}))


@pytest.fixture
def count_updates(monkeypatch):
    made = []
    update = flips.update

    def counting(*args, **kwargs):
        tri = update(*args, **kwargs)
        made.append(tri is not None)
        return tri

    monkeypatch.setattr(flips, "update", counting)
    return made


def test_a_lubricated_run_with_flips_is_the_rebuilding_run_bit_for_bit(packing_cache,
                                                                      count_updates):
    spec = lubricated(200, 0.3, "rebuild")
    samples, sim = runner.shear(spec, packings.prepare(spec, packing_cache))
    assert not count_updates
    spec = lubricated(200, 0.3, "flips")
    samples_f, sim_f = runner.shear(spec, packings.prepare(spec, packing_cache))
    assert sum(count_updates) > 10  # most re-meshes were updates
    np.testing.assert_array_equal(sim_f.state.x, sim.state.x)
    for name, values in samples.items():
        np.testing.assert_array_equal(samples_f[name], values, err_msg=name)


def test_a_coupled_run_with_flips_resumes_bit_for_bit(packing_cache, count_updates):
    hydro = {"rolling": False, "twist": False, "pore_pressure": True,
             "permeability_factor": 100.0}
    spec = lubricated(200, 0.08, "flips", hydro)
    pk = packings.prepare(spec, packing_cache)
    whole = runner.ShearRun(spec, pk)
    whole.run()
    assert sum(count_updates) >= 3
    first = runner.ShearRun(spec, pk)
    snaps = []
    first.run(checkpoint=lambda r: snaps.append(r.checkpoint()), checkpoint_every=0.0)
    resumed = runner.ShearRun(spec, pk)
    resumed.restore(snaps[len(snaps) // 2])
    resumed.run()
    for name in ("T_x", "T_y", "pore_pressure", "phi"):
        np.testing.assert_array_equal(resumed.recorder.arrays()[name],
                                      whole.recorder.arrays()[name], err_msg=name)


def test_the_schedule_updates_the_last_made_mesh_and_holds_no_older_one(count_updates):
    """With method "flips" a re-mesh updates the last mesh's triangulation when it was made,
    rebuilds when it was not (cut-off pairs make none), and keeps nothing older."""
    from suspsim.physics.remesh import RemeshPolicy, RemeshSchedule
    from suspsim.state import State

    x, radius = rsa_sample(6)
    state = State.from_spheres(x, radius, 2500.0, *CELL)
    schedule = RemeshSchedule(RemeshPolicy(method="flips"))
    first = schedule.start(state)
    first.triangulation  # made
    state.x = moved(state.x, radius, 3, 0.1)
    second = schedule.remesh(state)  # from first's triangulation
    assert second._previous is first.triangulation
    state.x = moved(state.x, radius, 4, 0.1)
    third = schedule.remesh(state)  # second's was never made: a rebuild, no chain
    assert third._previous is None
    assert_same(third.triangulation, rebuilt(state.x, radius, CELL))
    assert count_updates == []
    state.x = moved(state.x, radius, 5, 0.1)
    fourth = schedule.remesh(state)
    assert_same(fourth.triangulation, rebuilt(state.x, radius, CELL))
    assert count_updates == [True] and fourth._previous is None
