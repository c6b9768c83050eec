"""What a force term records is declared once (suspsim.outputs): each term produces exactly
what it declares, and a new term's declaration reaches the dataset catalogue, the recorder,
the figures and the VTK writer without editing them."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from suspsim import outputs, schema
from suspsim.config import RunConfig
from suspsim.spec import resolve
from suspsim.runner import ShearRun

sys.path.insert(0, str(Path(__file__).parent / "reference"))
import regression_cases as rc

DATA = json.loads(rc.REFERENCE.read_text())


@pytest.fixture(scope="module")
def coupled():
    """The regression packing with every term on (lubrication and pore pressure), sheared a
    few steps, its forces current."""
    packing = rc.load_packing(DATA)
    run = ShearRun(resolve(RunConfig.model_validate(
        DATA["cases"]["pore_pressure"]["config"])), packing)
    run.sim.state.v[:] = DATA["initial"]["v"]
    run.sim.state.omega[:] = DATA["initial"]["omega"]
    for _ in range(5):
        run.sim.step()
    run.sim.compute_forces()
    return run


def test_every_term_produces_what_it_declares(coupled):
    sim = coupled.sim
    assert [t.records for t in sim.terms] == list(outputs.TERMS)
    stats = sim.statistics()
    for term in sim.terms:
        decl = term.records
        shares = {s.name for s in decl.shares}
        assert decl.term == term.name
        assert set(term.stress_parts(sim)) <= shares
        assert set(term.glued_forces(sim)) <= shares
        assert set(term.sample(sim)) == {s.name for s in decl.scalars}
        assert set(term.statistics()) == set(decl.statistics)
        assert all(k in stats for k in decl.statistics)
        pairs = term.pairs(sim)
        assert (pairs is None) == (decl.pair_kind is None)
        if pairs is not None:
            assert set(pairs.parts) <= shares
        # a declared share that the term computes is not identically zero here
        for name, sigma in term.stress_parts(sim).items():
            assert np.abs(sigma).max() > 0, (term.name, name)


def test_the_catalogue_holds_every_declared_output(coupled):
    """Every share and scalar reaches the sample series with units and a long name, and the
    recorder records it."""
    names = {v.name: v for v in schema.run_variables()}
    for share in outputs.shares():
        for prefix in ("tau_", "sigma_yy_"):
            var = names[f"{prefix}{share.name}"]
            assert var.units == "Pa" and share.long_name in var.long_name
        assert (f"sigma_{share.name}" in names) == share.tensor
    for scalar in outputs.scalars():
        assert names[scalar.name].units == scalar.units
        assert names[scalar.name].long_name == scalar.long_name
    coupled.recorder.sample(coupled.sim)
    data = coupled.recorder.data
    for name in schema.SAMPLE_FIELDS:
        assert name in data and np.isfinite(data[name][-1]), name


# A new term, declared in outputs.TERMS before the modules that derive from it are imported
# (as an edit of outputs.py would): a spring between every pair of neighbouring spheres,
# with a share of the stress, a sampled scalar in its own unit and its own pair kind.
NEW_TERM = r'''
import json, sys
import numpy as np
from suspsim import outputs
outputs.TERMS = (*outputs.TERMS, outputs.TermOutputs(
    term="tether", shares=(outputs.Share("tether", "tethers between neighbours", "tethers",
                                         r"\tau_t"),),
    scalars=(outputs.Scalar("tether_tension", "N", "mean tension of the tethers",
                            absent=0.0),),
    pair_kind=7, statistics={"tether_pairs": "tethered pairs"}))

from suspsim import schema, vtk
from suspsim._kernels.stress import pair_stress
from suspsim.config import Material
from suspsim.engine import PlateControl, Simulation
from suspsim.physics.contact import ContactLaw, Contacts
from suspsim.physics.term import PairForces, TermBase
from suspsim.recorder import Recorder
from suspsim.report.figures import SHARE_LABELS
from suspsim.state import branch_vectors
from suspsim.testing import random_cluster


class Tether(TermBase):
    name = "tether"
    records = outputs.TERMS[-1]

    def attach(self, sim, mesh):
        s = sim.state
        self.i, self.j = np.triu_indices(s.n, 1)
        near = np.linalg.norm(branch_vectors(s.x, self.i, self.j, s.length, s.width),
                              axis=1) < 4 * s.radius.mean()
        self.i, self.j = self.i[near], self.j[near]

    def add_forces(self, sim):
        s = sim.state
        self.f = 1e-3 * branch_vectors(s.x, self.i, self.j, s.length, s.width)  # on i
        np.add.at(sim.force, self.i, self.f)
        np.add.at(sim.force, self.j, -self.f)

    def stress_parts(self, sim):
        s = sim.state
        return {"tether": pair_stress(s.x, self.i, self.j, s.length, s.width, self.f)}

    def sample(self, sim):
        return {"tether_tension": float(np.linalg.norm(self.f, axis=1).mean())}

    def pairs(self, sim):
        return PairForces(self.i, self.j, {"tether": self.f})

    def statistics(self):
        return {"tether_pairs": len(self.i)}


s = random_cluster(30, 1, spread=0.08)
law = ContactLaw.from_material(Material())
sim = Simulation(s, Contacts(law, 0.005), PlateControl(pressure=750.0, servo_speed=0.0),
                 terms=(Tether(),))
for _ in range(3):
    sim.step()
sim.compute_forces()
rec = Recorder(viscosity=0.0, density=2500.0, mean_diameter=0.05, band=0.6, bins=4)
rec.sample(sim)
pairs = {name: (p.i, p.j, p.total) for name, p in sim.pair_forces().items()}
folder = sys.argv[1]
_, network = vtk.write_snapshot(folder, 0, x=s.x, v=s.v, omega=s.omega, radius=s.radius,
                                group=s.group, force=sim.force, torque=sim.torque,
                                length=s.length, width=s.width, height=s.height, pairs=pairs)
variables = {v.name: v.units for v in schema.run_variables()}
print(json.dumps({
    "units": {k: variables.get(k) for k in ("tau_tether", "sigma_tether", "tether_tension")},
    "recorded": {k: rec.data[k][-1] for k in ("tau_tether", "tether_tension")},
    "kinds": sorted(set(vtk.read_network(network).kind.tolist())),
    "label": SHARE_LABELS.get("tether"), "statistics": sim.statistics().get("tether_pairs"),
    "attribute": schema.RUN_ATTRIBUTES.get("tether_pairs"),
}))
'''


def test_a_new_term_needs_no_edit_of_the_modules_that_record_it(tmp_path):
    """Declared once, a new term's share and scalar are dataset variables with their units,
    the recorder records them, the figures label the share and the VTK network files carry
    its pairs with its kind code."""
    done = subprocess.run([sys.executable, "-c", NEW_TERM, str(tmp_path)], capture_output=True,
                          text=True, check=False, timeout=600)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["units"] == {"tau_tether": "Pa", "sigma_tether": "Pa", "tether_tension": "N"}
    assert got["recorded"]["tether_tension"] > 0 and got["recorded"]["tau_tether"] != 0
    assert 7 in got["kinds"]
    assert got["label"] == r"tethers $\tau_t$"
    assert got["statistics"] > 0 and got["attribute"] == "tethered pairs"
