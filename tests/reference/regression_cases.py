"""Stored regression reference: forces and a short trajectory of one fixed packing.

Restructuring the code must not change its numbers. This module defines a few cases (dry
contacts; all lubrication terms in threshold mode on triangulation pairs; offset mode with
cut-off pairs, the Jeffrey-Onishi shear model and the deflected Maxwell gap; the pore-pressure
coupling), each a complete run configuration with every field written out, so that a later
change of a default does not move the reference. Each case starts from the same stored
packing with the same stored initial velocities (an affine shear flow with a random part,
so that every force term acts from the first step), runs a short shear and records the
observables at a few steps and the final state.

    python tests/reference/regression_cases.py      # regenerate regression.json
    python tests/reference/regression_cases.py NAME ...   # add or redo these cases only

Regenerate only when a change of the numbers is intended, and say why in the commit.

Bit-for-bit comparisons hold only on the machine (CPU, compiler) that generated the
reference. To check a change bit for bit elsewhere, generate a local reference with the code
before the change, then test the code after it against that file:

    SUSPSIM_REGRESSION_REFERENCE=/tmp/ref.json python tests/reference/regression_cases.py
    SUSPSIM_REGRESSION_REFERENCE=/tmp/ref.json SUSPSIM_EXACT_REGRESSION=1 \
        python -m pytest -q tests/test_regression.py
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from suspsim import packings
from suspsim.config import RunConfig
from suspsim.runner import ShearRun
from suspsim.spec import resolve

HERE = Path(__file__).parent
REFERENCE = Path(os.environ.get("SUSPSIM_REGRESSION_REFERENCE", HERE / "regression.json"))
STEPS = 80  # short: a trajectory of a dense packing is chaotic, differences grow
RECORD_AT = (0, 1, 10, 40, STEPS)
# observables compared at each recorded step (after the force evaluation of that step)
SCALARS = ("T_x", "T_y", "phi", "dt", "height", "strain", "pore_pressure",
           "tau_contact", "tau_lub_normal", "tau_lub_shear", "tau_fluid", "tau_inertial",
           "sigma_yy_contact", "sigma_yy_lub_normal", "sigma_yy_lub_shear", "sigma_yy_fluid",
           "sigma_yy_inertial", "phi_contact",
           "coordination")
FINAL = ("x", "v", "omega")


def _base() -> dict:
    """Every field of a run configuration, pinned to the values of December 2026."""
    return {
        "seed": 7,
        "material": {"density": 2500.0, "radius_mean": 0.025, "radius_halfwidth": 0.01,
                     "stiffness": 5e5, "stiffness_ratio": 0.5, "friction_angle": 30.0,
                     "roughness": 0.035, "roughness_mode": "threshold", "restitution": None},
        "geometry": {"n_particles": 200, "height_ratio": 18.0, "aspect_ratio": 1.0,
                     "phi_estimate": 0.6},
        "loading": {"pressure": 750.0, "inertial_number": 0.14, "shear_rate": None,
                    "viscous_number": None, "iv_control": "viscosity",
                    "velocity_control": "constant_shear_rate", "strain": 1.0,
                    "plate_mass": None},
        "hydrodynamics": {"viscosity": 0.0, "normal": False, "shear": False,
                          "rolling": False, "twist": False, "shear_model": "frankel_acrivos",
                          "rolling_coefficient": 1.5, "min_gap": 0.01,
                          "maxwell_gap": "geometric", "pore_pressure": False,
                          "permeability_factor": 1.0, "pairs": "delaunay", "cutoff": 1.0,
                          "remesh_interval": 25, "remesh_displacement": 0.3,
                          "remesh_method": "rebuild"},
        "compaction": {"initial_phi": 0.3, "friction_angle": 5.0, "damping": 0.4,
                       "plate_speed": 0.05, "tolerance": 0.01, "max_steps": 2_000_000},
        # a small skin: the neighbour list is rebuilt within the short trajectory
        "numerics": {"dt_factor": 0.2, "skin": 0.02, "max_overlap": 0.3,
                     "lubrication_integration": "explicit"},
        "output": {"record_interval": 0.01, "steady_min_strain": 1.0, "bulk_band": 0.6,
                   "profile_bins": 20, "microstructure_bins": 18, "snapshots": False,
                   "snapshot_interval": None},
    }


def _case(**sections) -> dict:
    cfg = _base()
    for section, fields in sections.items():
        cfg[section].update(fields)
    return cfg


ETA = 98.0  # ≈ the viscosity of I_v = 0.2 at I = 0.14 [Pa s]
CASES = {
    "dry": _case(loading={"inertial_number": 0.05}),
    "lubrication_threshold": _case(hydrodynamics={
        "viscosity": ETA, "normal": True, "shear": True, "rolling": True, "twist": True}),
    "lubrication_offset_cutoff": _case(
        material={"roughness_mode": "offset"},
        hydrodynamics={"viscosity": ETA, "normal": True, "shear": True, "rolling": True,
                       "twist": True, "pairs": "cutoff", "shear_model": "jeffrey_onishi",
                       "maxwell_gap": "deflected", "rolling_coefficient": 0.6}),
    "pore_pressure": _case(hydrodynamics={
        "viscosity": ETA, "normal": True, "shear": True, "pore_pressure": True,
        "permeability_factor": 100.0}),
    # the default scheme: backward-Euler dashpots with the top plate in the solve (added
    # with the integrator's own module, generated by the code before it moved)
    "implicit_offset": _case(
        material={"roughness_mode": "offset"},
        hydrodynamics={"viscosity": ETA, "normal": True, "shear": True, "rolling": True,
                       "twist": True, "rolling_coefficient": 0.6},
        numerics={"lubrication_integration": "implicit"}),
    "implicit_block": _case(
        material={"roughness_mode": "offset"},
        hydrodynamics={"viscosity": ETA, "normal": True, "shear": True, "rolling": True,
                       "twist": True, "rolling_coefficient": 0.6},
        numerics={"lubrication_integration": "implicit_block"}),
    "implicit_pore_pressure": _case(
        material={"roughness_mode": "offset"},
        hydrodynamics={"viscosity": ETA, "normal": True, "shear": True, "rolling": True,
                       "twist": True, "rolling_coefficient": 0.6, "pore_pressure": True,
                       "permeability_factor": 100.0},
        numerics={"lubrication_integration": "implicit"}),
    # the re-mesh by flips (added with it): implicit_offset's trajectory bit for bit, and
    # implicit_pore_pressure's up to the round-off of the pore network's other numbering
    "flips_offset": _case(
        material={"roughness_mode": "offset"},
        hydrodynamics={"viscosity": ETA, "normal": True, "shear": True, "rolling": True,
                       "twist": True, "rolling_coefficient": 0.6, "remesh_method": "flips"},
        numerics={"lubrication_integration": "implicit"}),
    "flips_pore_pressure": _case(
        material={"roughness_mode": "offset"},
        hydrodynamics={"viscosity": ETA, "normal": True, "shear": True, "rolling": True,
                       "twist": True, "rolling_coefficient": 0.6, "pore_pressure": True,
                       "permeability_factor": 100.0, "remesh_method": "flips"},
        numerics={"lubrication_integration": "implicit"}),
}


def initial_velocities(packing: packings.Packing, shear_rate: float, seed: int = 11):
    """An affine shear flow v_x = γ̇ (y − H/2), ω_z = −γ̇/2, with a random part of 10 %
    of the plate speed, for the free spheres ([n, 3] each; glued spheres at rest)."""
    rng = np.random.default_rng(seed)
    n = len(packing.radius)
    v = np.zeros((n, 3))
    omega = np.zeros((n, 3))
    v[:, 0] = shear_rate * (packing.x[:, 1] - 0.5 * packing.height)
    v += rng.normal(0.0, 0.05 * shear_rate * packing.height, (n, 3))
    omega[:, 2] = -0.5 * shear_rate
    omega += rng.normal(0.0, 0.1 * shear_rate, (n, 3))
    free = packing.group == 0
    return np.where(free[:, None], v, 0.0), np.where(free[:, None], omega, 0.0)


def make_packing() -> packings.Packing:
    return packings.make_packing(resolve(RunConfig.model_validate(_base())))


def trajectory(config: dict, packing: packings.Packing, v0: np.ndarray, w0: np.ndarray) -> dict:
    """Observables at RECORD_AT and the final FINAL arrays of one case."""
    run = ShearRun(resolve(RunConfig.model_validate(config)), packing)
    sim, rec = run.sim, run.recorder
    sim.state.v[:] = v0
    sim.state.omega[:] = w0
    out = {"samples": {k: [] for k in SCALARS}}
    for step in range(STEPS + 1):
        sim.compute_forces()
        if step in RECORD_AT:
            rec.sample(sim)
            for k in SCALARS:
                out["samples"][k].append(float(rec.data[k][-1]))
        if step < STEPS:
            sim.advance()
    out["final"] = {k: getattr(sim.state, k).tolist() for k in FINAL}
    out["final"]["force"] = sim.force.tolist()
    return out


def generate(names=None, stored: dict | None = None) -> dict:
    """The reference: every case, or only the cases names (a list) added to or redone in
    the stored reference, whose packing and initial velocities they then start from."""
    if names:
        packing = load_packing(stored)
        v0, w0 = np.array(stored["initial"]["v"]), np.array(stored["initial"]["omega"])
        for name in names:
            stored["cases"][name] = {"config": CASES[name],
                                     **trajectory(CASES[name], packing, v0, w0)}
            print(f"{name}: done", file=sys.stderr)
        return stored
    packing = make_packing()
    rate = RunConfig.model_validate(_base()).rates().shear_rate
    v0, w0 = initial_velocities(packing, rate)
    data = {
        "packing": {"x": packing.x.tolist(), "radius": packing.radius.tolist(),
                    "group": packing.group.tolist(),
                    "cell": [packing.length, packing.width, packing.height]},
        "initial": {"v": v0.tolist(), "omega": w0.tolist()},
        "record_at": list(RECORD_AT),
        "cases": {},
    }
    for name, config in CASES.items():
        data["cases"][name] = {"config": config, **trajectory(config, packing, v0, w0)}
        print(f"{name}: done", file=sys.stderr)
    return data


def load_packing(data: dict) -> packings.Packing:
    p = data["packing"]
    length, width, height = p["cell"]
    return packings.Packing(np.array(p["x"]), np.array(p["radius"]),
                         np.array(p["group"], np.int8), length, width, height, 0)


if __name__ == "__main__":
    names = sys.argv[1:]
    stored = json.loads(REFERENCE.read_text()) if names else None
    REFERENCE.write_text(json.dumps(generate(names, stored), separators=(",", ":")))
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size / 1e3:.0f} kB)", file=sys.stderr)
