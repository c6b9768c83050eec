"""Threaded kernels (suspsim/threads.py, the `*_threaded` kernels of _kernels/): a run on 2
threads is bit-identical to itself; with one chunk a threaded kernel computes exactly what
the serial one does, with two chunks the same numbers on one thread as on two (the result
depends on the chunk count only) and the serial numbers to round-off; Newton's third law
and the moment balance hold; 1 thread still reproduces the stored regression reference;
the thread count is set per Python thread and checked by the campaign."""

import json
import os
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import numba
import numpy as np
import pytest

from suspsim import campaign as camp
from suspsim import threads
from suspsim._kernels import backward_euler as kbe
from suspsim._kernels import block_update as kbu
from suspsim._kernels import contact as kc
from suspsim._kernels import dashpots as kd
from suspsim._kernels import integrate as kint
from suspsim._kernels import lubrication as kl
from suspsim.config import Material, RunConfig
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.lubrication import Lubrication, LubricationParams
from suspsim.runner import ShearRun
from suspsim.spec import resolve
from suspsim.testing import random_cluster

sys.path.insert(0, str(Path(__file__).parent / "reference"))
import regression_cases as rc

DATA = json.loads(rc.REFERENCE.read_text())
EXACT = os.environ.get("SUSPSIM_EXACT_REGRESSION") == "1"
LAW = ContactLaw.from_material(Material(roughness=0.01, roughness_mode="threshold"))
ETA = 98.0  # η of the reference set-up at I_v = 0.2 [Pa s]
ROUND_OFF = 1e-12  # relative agreement of 1 and 2 threads (different summation orders)

pytestmark = pytest.mark.skipif(threads.max_threads() < 2,
                                reason="numba has a single thread here")


@pytest.fixture(autouse=True)
def serial_afterwards():
    """Every test leaves this Python thread on the serial kernels, as it found it."""
    yield
    threads.set_threads(1)


@pytest.fixture
def small_chunks(monkeypatch):
    """Threaded kernels down to chunks of 8 items: the small test systems run threaded (the
    default MIN_CHUNK keeps loops of a few thousand items serial)."""
    monkeypatch.setattr(threads, "MIN_CHUNK", 8)


# -- systems ------------------------------------------------------------------------------
def cluster_run(steps=20):
    """A random cluster with contacts and every lubrication term (cut-off pairs, backward
    Euler dashpots, the default), after `steps` steps: springs and Maxwell forces loaded."""
    s = random_cluster(120, 4, spread=0.11)
    lub = Lubrication(LubricationParams(viscosity=ETA, pairs="cutoff",
                                        rolling_coefficient=0.6), LAW)
    sim = Simulation(s, Contacts(LAW, 0.005), PlateControl(pressure=1.0, servo_speed=0.0),
                     terms=(lub,))
    for _ in range(steps):
        sim.step()
    return sim


def sheared_config(integration="implicit"):
    """The stored regression packing's lubrication case (threshold mode, triangulation
    pairs, every term) with the default implicit dashpots: glued plates, a moving top."""
    cfg = json.loads(json.dumps(DATA["cases"]["lubrication_threshold"]["config"]))
    cfg["numerics"]["lubrication_integration"] = integration
    return cfg


def sheared_run(steps=15):
    packing = rc.load_packing(DATA)
    run = ShearRun(resolve(RunConfig.model_validate(sheared_config())), packing)
    run.sim.state.v[:] = DATA["initial"]["v"]
    run.sim.state.omega[:] = DATA["initial"]["omega"]
    for _ in range(steps):
        run.sim.step()
    return run.sim


@pytest.fixture(scope="module")
def systems():
    with warnings.catch_warnings():  # a cluster in a big box: triangulation fallbacks
        warnings.simplefilter("ignore")
        return {"cluster": cluster_run(), "sheared": sheared_run()}


# -- each kernel: serial, threaded with 1, 2, 3 chunks -------------------------------------
def kernel_cases(sim):
    """(name, serial, threaded, args, indices of the arguments the kernel writes) of every
    threaded kernel, on copies of the system's arrays."""
    s, c, law = sim.state, sim.contacts, sim.contacts.law
    lub = sim.terms[1]
    # the forces of the step so far (accumulated onto, as when lubrication follows contacts)
    f0, t0 = sim.force.copy(), sim.torque.copy()
    table = lub.table.copy()
    blocks, plate = sim.integrator.damping_blocks(sim, lub.dashpots(sim))
    factors = np.empty((s.n, 6, 6))
    kbe.factor_blocks(blocks, s.mass, s.inertia, s.group, sim.dt, factors)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(s.n, 6))
    rhs = sim.dt * np.concatenate((sim.force, sim.torque), axis=1)
    du = rng.normal(size=(s.n, 6)) * 1e-6
    weights = rng.uniform(0, 1, s.n)
    pairs3 = np.zeros((len(lub.li), 3))
    # plates: free spheres seldom touch them; the spheres moved into a slab between plates
    # 0.02 below the lowest and 0.01 above the highest centre, with some spring history
    xp = s.x.copy()
    xp[:, 1] += 0.02 - xp[:, 1].min()
    height = xp[:, 1].max() + 0.01
    fs_plate = rng.normal(0, 1e-3 * law.stiffness * s.radius.mean() ** 2, (s.n, 2, 3))
    return [
        ("pair_contacts", kc.pair_contacts, kc.pair_contacts_threaded,
         [s.x, s.v, s.omega, s.radius, s.mass, c.pi, c.pj, c.fs, c.fc, s.length, s.width,
          c.kernel, sim.dt, f0, t0, np.zeros(s.n, np.int64)], (7, 8, 13, 14, 15)),
        ("plate_contacts", kc.plate_contacts, kc.plate_contacts_threaded,
         [xp, s.v, s.omega, s.radius, s.mass, s.group, fs_plate, height, sim.v_bottom,
          sim.v_top, c.kernel, sim.dt, f0, t0, np.zeros((3, 3)), np.zeros(s.n, np.int64),
          np.zeros((2, 3))], (6, 12, 13, 14, 15, 16)),
        ("lubrication", kl.lubrication, kl.lubrication_threaded,
         [s.x, s.v, s.omega, s.radius, lub.li, lub.lj, lub.f_normal, lub.f_pair, s.length,
          s.width, lub.kernel, sim.dt, f0, t0, table], (6, 7, 12, 13, 14)),
        ("damping_blocks", kd.damping_blocks, kd.damping_blocks_threaded,
         [table, lub.li, lub.lj, s.radius, s.mass, s.inertia, s.group, kd.MOBILITY,
          np.empty((s.n, kd.NSUM))], (8,)),
        ("factor_blocks", kbe.factor_blocks, kbe.factor_blocks_threaded,
         [blocks, s.mass, s.inertia, s.group, sim.dt, np.empty((s.n, 6, 6))], (5,)),
        ("implicit_forces", kbu.implicit_forces, kbu.implicit_forces_threaded,
         [sim.force, sim.torque, s.mass, s.inertia, s.group, blocks, 1.0, sim.dt,
          np.empty((s.n, 3)), np.empty((s.n, 3)), np.empty((s.n, 6)), np.empty(s.n)],
         (8, 9, 10, 11)),
        ("pair_corrections", kbu.pair_corrections, kbu.pair_corrections_threaded,
         [table, lub.li, lub.lj, s.radius, s.mass, s.inertia, s.group, kd.MOBILITY, du,
          weights, pairs3, pairs3], (10, 11)),
        ("pair_dashpot_forces", kd.pair_dashpot_forces, kd.pair_dashpot_forces_threaded,
         [table, lub.li, lub.lj, s.radius, s.group, du, 1e-6, pairs3], (7,)),
        ("solve_backward_euler", kbe.solve_backward_euler, kbe.solve_backward_euler_threaded,
         [table, lub.li, lub.lj, s.radius, s.group, s.mass, s.inertia, 1.0, True, factors,
          1.0 + sim.dt * plate, sim.dt, rhs, 1e-7, np.zeros((s.n, 6)), 1e-10, 200], (14,)),
        ("leapfrog", kint.leapfrog, kint.leapfrog_threaded,
         [s.x, s.v, s.omega, sim.force, sim.torque, s.mass, s.inertia, s.group, sim.dt,
          s.length, s.width, sim.v_bottom, sim.v_top, 0.0], (0, 1, 2)),
        ("max_overlap_ratio", kc.max_overlap_ratio, kc.max_overlap_ratio_threaded,
         [s.x, 1.05 * s.radius, c.pi, c.pj, s.length, s.width], ()),  # radii: overlaps
        ("dashpot_product", kd.dashpot_product, _dashpot_threaded,
         [table, lub.li, lub.lj, s.radius, s.group, u, 1e-6, np.empty((s.n, 6))], (7,)),
    ]


def _dashpot_threaded(table, li, lj, radius, group, u, up, out, chunks):
    scratch = np.empty((chunks - 1, len(radius), 6))
    return kd.dashpot_product_threaded(table, li, lj, radius, group, u, up, out, chunks,
                                       scratch)


def evaluate(kernel, args, written, *chunks):
    """Outputs of kernel(*args, *chunks) on fresh copies of the arrays it writes: each
    written array, then the return value if any."""
    args = [a.copy() if k in written else a for k, a in enumerate(args)]
    ret = kernel(*args, *chunks)
    out = [np.asarray(args[k], float) for k in written]
    return out if ret is None else out + [np.asarray(ret, float)]


@pytest.mark.parametrize("which", ["cluster", "sheared"])
def test_each_threaded_kernel_one_chunk_is_the_serial_kernel_two_any_threads(systems, which):
    """One chunk: bit for bit the serial kernel (same operations, same order). Two and
    three chunks: the same numbers on one thread as on two (only the chunks matter), and
    the serial numbers to round-off."""
    sim = systems[which]
    threads.set_threads(2)
    for name, serial, threaded, args, written in kernel_cases(sim):
        ref = evaluate(serial, args, written)
        assert any(np.abs(r).max() > 0 for r in ref), f"{name}: nothing to compare"
        for a, b in zip(evaluate(threaded, args, written, 1), ref):
            np.testing.assert_array_equal(a, b, err_msg=f"{name}, 1 chunk")
        for chunks in (2, 3):
            two = evaluate(threaded, args, written, chunks)
            numba.set_num_threads(1)
            try:
                one = evaluate(threaded, args, written, chunks)
            finally:
                numba.set_num_threads(2)
            for k, (a, b, r) in enumerate(zip(two, one, ref)):
                np.testing.assert_array_equal(a, b, err_msg=f"{name}, {chunks} chunks, "
                                              f"output {k}: 1 vs 2 threads")
                scale = max(np.abs(r).max(), 1e-300)
                assert np.abs(a - r).max() <= ROUND_OFF * scale, (
                    f"{name}, {chunks} chunks, output {k}: off the serial kernel by "
                    f"{np.abs(a - r).max() / scale:.2g}")


def test_pair_kernels_on_two_chunks_keep_newton_third_law_and_moments(systems):
    """On the free cluster (no plates, no periodic images): the contact and lubrication
    forces of two chunks sum to zero, and so do their moments Σ x × F + T."""
    sim = systems["cluster"]
    s = sim.state
    assert np.abs(s.x - 0.5).max() < 0.4  # far from the box's faces: no images
    threads.set_threads(2)
    for name, _, threaded, args, written in kernel_cases(sim):
        if name not in ("pair_contacts", "lubrication"):
            continue
        at = written[2]  # force, then torque (after the histories and the pair forces)
        args[at], args[at + 1] = np.zeros((s.n, 3)), np.zeros((s.n, 3))  # this kernel's only
        out = evaluate(threaded, args, written, 2)
        force, torque = out[written.index(at)], out[written.index(at + 1)]
        fscale = np.abs(force).sum()
        assert fscale > 0
        assert np.abs(force.sum(axis=0)).max() <= ROUND_OFF * fscale, name
        moment = np.cross(s.x, force).sum(axis=0) + torque.sum(axis=0)
        mscale = np.abs(np.cross(s.x, force)).sum() + np.abs(torque).sum()
        assert np.abs(moment).max() <= ROUND_OFF * mscale, name


# -- runs --------------------------------------------------------------------------------
def cluster_state(steps):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = cluster_run(steps)
    s = sim.state
    return np.concatenate([s.x.ravel(), s.v.ravel(), s.omega.ravel(), sim.force.ravel(),
                           sim.torque.ravel(), sim.terms[1].f_pair.ravel()])


def test_a_cluster_run_on_two_threads_is_bit_identical_to_itself(small_chunks):
    threads.set_threads(2)
    first, second = cluster_state(40), cluster_state(40)
    np.testing.assert_array_equal(first, second)
    threads.set_threads(1)
    serial = cluster_state(40)
    assert not np.array_equal(first, serial)  # two chunks did sum in another order...
    assert np.abs(first - serial).max() <= 1e-9 * np.abs(serial).max()  # ...and only that


def sheared_trajectory(n_threads, config=None):
    threads.set_threads(n_threads)
    packing = rc.load_packing(DATA)
    return rc.trajectory(config or sheared_config(), packing, np.array(DATA["initial"]["v"]),
                         np.array(DATA["initial"]["omega"]))


def test_a_sheared_lubricated_run_on_two_threads_is_bit_identical_to_itself(small_chunks):
    """The stored packing sheared with every lubrication term and the default implicit
    dashpots (80 steps, re-meshes and neighbour rebuilds within): every recorded
    observable and the final state, twice on two threads; the first force evaluation
    as on one thread to round-off."""
    first, second = sheared_trajectory(2), sheared_trajectory(2)
    assert first == second
    serial = sheared_trajectory(1)
    assert first["final"] != serial["final"]  # the threaded kernels did run
    for k, values in serial["samples"].items():
        scale = max(abs(values[0]), 1e-300)
        assert abs(first["samples"][k][0] - values[0]) <= ROUND_OFF * scale, k
    assert first["samples"]["tau_lub_shear"][0] != 0.0


def test_one_thread_after_two_reproduces_the_stored_reference(small_chunks):
    """Back on one thread, the serial kernels: the regression reference (bit for bit with
    SUSPSIM_EXACT_REGRESSION=1, else to 1e-12 of each quantity's largest value)."""
    threads.set_threads(2)
    threads.set_threads(1)
    assert threads.kernel_threads() == 1
    name = "lubrication_threshold"
    ref = DATA["cases"][name]
    got = sheared_trajectory(1, ref["config"])
    pairs = [(got["samples"][k], v, k) for k, v in ref["samples"].items()]
    pairs += [(got["final"][k], v, f"final {k}") for k, v in ref["final"].items()]
    for a, b, k in pairs:
        a, b = np.asarray(a, float), np.asarray(b, float)
        if EXACT:
            np.testing.assert_array_equal(a, b, err_msg=k)
        else:
            assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300), k


# -- the setting ---------------------------------------------------------------------------
def test_small_loops_take_fewer_chunks_than_threads():
    """Chunks of at least MIN_CHUNK items, so that a thread's share pays for waking it: a
    function of the loop's size only (the numbers stay fixed for a thread count)."""
    m = threads.MIN_CHUNK
    assert threads.chunks_for(10**9) == 1  # serial until a thread count is set
    threads.set_threads(2)
    assert [threads.chunks_for(w) for w in (0, 2 * m - 1, 2 * m, 10**9)] == [1, 1, 2, 2]
    calls = []
    threads.call(lambda *a: calls.append(("serial", a)),
                 lambda *a: calls.append(("threaded", a)), "x", work=2 * m)
    threads.call(lambda *a: calls.append(("serial", a)),
                 lambda *a: calls.append(("threaded", a)), "x", work=m)
    assert calls == [("threaded", ("x", 2)), ("serial", ("x",))]


def test_threads_are_opt_in_and_per_python_thread():
    assert threads.kernel_threads() == 1  # numba's own default is every core
    threads.set_threads(2)
    assert threads.kernel_threads() == 2 == numba.get_num_threads()
    seen = []
    other = threading.Thread(target=lambda: seen.append(threads.kernel_threads()))
    other.start()
    other.join()
    assert seen == [1]  # e.g. a Dask task thread sets its own (campaign.run_entry)
    threads.set_threads(1)
    assert threads.kernel_threads() == 1 == numba.get_num_threads()


def test_threaded_kernels_from_several_python_threads_take_turns():
    """Runs in threads of one process (a Dask worker's tasks) may both use threads: the
    workqueue layer would abort the process on two parallel kernels at once."""
    script = """
import threading
import numpy as np
import numba
from suspsim import threads
from suspsim._kernels import integrate as ki

def run():
    threads.set_threads(2)
    n = 4 * threads.MIN_CHUNK
    x, v, w, f = (np.random.default_rng(1).random((n, 3)) for _ in range(4))
    m, g = np.ones(n), np.zeros(n, np.int8)
    for _ in range(300):
        threads.call(ki.leapfrog, ki.leapfrog_threaded, x, v, w, f, f, m, m, g, 1e-6, 1.0,
                     1.0, np.zeros(3), np.zeros(3), 0.0, work=n)

pool = [threading.Thread(target=run) for _ in range(3)]
for t in pool:
    t.start()
for t in pool:
    t.join()
print(numba.threading_layer())
"""
    env = {**os.environ, "PYTHONPATH": str(Path(threads.__file__).parents[1])}
    env.pop("NUMBA_THREADING_LAYER", None)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() in threads.LAYERS


def test_thread_counts_numba_cannot_give_are_refused_and_oversubscription_warned():
    with pytest.raises(ValueError, match="NUMBA_NUM_THREADS"):
        threads.set_threads(threads.max_threads() + 1)
    with pytest.raises(ValueError, match="--threads 0"):
        camp.check_threads(0, 1, print)
    logged = []
    camp.check_threads(2, 10_000, logged.append)
    assert len(logged) == 1 and "warning" in logged[0]
    logged.clear()
    camp.check_threads(1, 1, logged.append)
    assert logged == []
