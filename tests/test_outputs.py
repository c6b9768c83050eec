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
from suspsim.runner import ShearRun
from suspsim.spec import resolve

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


# A new term made with the edits a developer would make, and only those: its module (here
# a file in the test's folder), its switch in config.py and its declaration in outputs.py
# (both edits made in the process before anything else of suspsim is imported, as editing
# the files would). Then a real `suspsim run`: the run spec, the Simulation, the recorder,
# the dataset, the VTK writer and the figures' labels take the term with no other edit. The
# term is a weak spring between every pair of neighbouring spheres, with a share of the
# stress, a sampled scalar in its own unit, its own pair kind and a counter.
TETHER_MODULE = r"""
from dataclasses import dataclass

import numpy as np

from suspsim._kernels.stress import pair_stress
from suspsim.physics.term import PairForces, TermBase
from suspsim.state import branch_vectors


@dataclass(frozen=True)
class TetherParams:
    stiffness: float  # [N/m]

    @classmethod
    def from_config(cls, cfg, rates):
        hydro = cfg.hydrodynamics
        return cls(hydro.tether_stiffness) if hydro.tether else None

    def make_term(self, law):
        return Tether(self)

    def describe(self):
        return f"tethers ({self.stiffness:g} N/m)"


class Tether(TermBase):
    name = "tether"

    def __init__(self, params):
        from suspsim import outputs
        self.records = outputs.TERMS[-1]
        self.k = params.stiffness

    def attach(self, sim, mesh):
        s = sim.state
        i, j = np.triu_indices(s.n, 1)
        d = np.linalg.norm(branch_vectors(s.x, i, j, s.length, s.width), axis=1)
        near = d < 2.2 * s.radius.mean()
        self.i, self.j = i[near], j[near]
        self.f = np.zeros((len(self.i), 3))

    def add_forces(self, sim):
        s = sim.state
        self.f = self.k * 1e-3 * branch_vectors(s.x, self.i, self.j, s.length, s.width)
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
"""

NEW_TERM = r"""
import json, sys
from pydantic import Field

# the edit of config.py: the term's switch and setting
from suspsim import config

class Hydrodynamics(config.Hydrodynamics):
    tether: bool = Field(False, description="weak springs between neighbouring spheres")
    tether_stiffness: float = Field(1e-3, gt=0, description="their stiffness [N/m]")

class RunConfig(config.RunConfig):
    hydrodynamics: Hydrodynamics = Field(Hydrodynamics(), description="hydrodynamics")

config.Hydrodynamics, config.RunConfig = Hydrodynamics, RunConfig

# the edit of outputs.py: the term's declaration, last in the evaluation order
from suspsim import outputs
outputs.TERMS = (*outputs.TERMS, outputs.TermOutputs(
    term="tether", params="tether_term:TetherParams",
    shares=(outputs.Share("tether", "tethers between neighbours", "tethers", r"\tau_t"),),
    scalars=(outputs.Scalar("tether_tension", "N", "mean tension of the tethers",
                            absent=0.0),),
    pair_kind=7, statistics={"tether_pairs": "tethered pairs"}))

folder = sys.argv[1]
sys.path.insert(0, folder)  # the term's module
from suspsim import io, vtk
from suspsim.cli import app
from suspsim.report.figures import SHARE_LABELS

try:
    app(["run", f"{folder}/tether.toml", "--out", f"{folder}/out"])
except SystemExit as exc:
    assert not exc.code, exc.code
got = {}
for path in sorted((__import__("pathlib").Path(folder) / "out" / "runs").glob("*.nc")):
    ds = io.read_run(path)
    on = bool(json.loads(ds.attrs["config"])["hydrodynamics"]["tether"])
    networks = sorted((path.parents[1] / "snapshots" / path.stem).glob("*network*.vtu"))
    got["on" if on else "off"] = {
        "units": {k: ds[k].attrs.get("units") for k in ("tau_tether", "tether_tension")},
        "tau": float(abs(ds["tau_tether"]).max()),
        "tension": float(ds["tether_tension"].max()),
        "pairs": int(ds.attrs.get("tether_pairs", 0)),
        "terms": ds.attrs["hydrodynamic_terms"],
        "kinds": sorted(set(vtk.read_network(networks[-1]).kind.tolist())),
    }
got["label"] = SHARE_LABELS.get("tether")
print(json.dumps(got))
"""

TETHER_CAMPAIGN = """
name = "tether"
[base]
seed = 1
[base.geometry]
n_particles = 200
[base.loading]
inertial_number = 0.05
viscous_number = 0.1
strain = 0.15
[base.hydrodynamics]
shear = false
rolling = false
twist = false
[base.output]
steady_min_strain = 0.02
snapshot_interval = 0.15
[sweep]
field = "hydrodynamics.tether"
values = [false, true]
"""


def test_a_new_term_runs_with_five_edits_and_no_other(tmp_path):
    """A term with its module, a configuration switch and its declaration (the edits of
    docs/code.md, "Adding a force term"; a numpy term needs no kernel) runs in `suspsim
    run`: made by the run spec when its switch is on, its share and scalar recorded in the
    dataset with their units, its counter an attribute, its description in
    hydrodynamic_terms, its pairs in the VTK network with its kind code, its share labelled
    in the figures; and when the switch is off the run has none of it."""
    (tmp_path / "tether_term.py").write_text(TETHER_MODULE)
    (tmp_path / "tether.toml").write_text(TETHER_CAMPAIGN)
    done = subprocess.run([sys.executable, "-c", NEW_TERM, str(tmp_path)], capture_output=True,
                          text=True, check=False, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    got = json.loads(done.stdout.strip().splitlines()[-1])
    on, off = got["on"], got["off"]
    assert on["units"] == off["units"] == {"tau_tether": "Pa", "tether_tension": "N"}
    assert on["tau"] > 0 and on["tension"] > 0 and on["pairs"] > 0
    assert "tethers (0.001 N/m)" in on["terms"] and "tethers" not in off["terms"]
    assert 7 in on["kinds"] and 7 not in off["kinds"]
    assert off["tau"] == 0 and off["tension"] == 0
    assert got["label"] == r"tethers $\tau_t$"
