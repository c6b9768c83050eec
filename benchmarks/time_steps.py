"""The time step of each model and what limits it (run by hand; prints a table).

    python benchmarks/time_steps.py [--n 1000] [--steps 300] [--iv 0.2]

Set-up of docs/model.md §7 (P = 750 Pa, I = 0.14, η from I_v), on one prepared packing
(cached in results/bench/packings), sheared for --steps steps before the time step is read.
For each model (dry; normal + shear lubrication in the earlier benchmark set-up: threshold
roughness, rolling and twist off; the defaults: offset roughness, all four terms; each with
the explicit and the implicit dashpots; and the defaults with the pore pressure, α = 100)
the table gives dt = c_dt · min(limits) and the four limits of docs/model.md §2 times c_dt,
each from the sums every force term adds:

    √(m/Σk)       elastic, translation (contacts and the Maxwell springs of lubrication)
    √(J/Σk_s λ²)  elastic, rotation (contact shear springs)
    m/Σc          viscous, translation (explicit dashpots; the pore-pressure drag guard m λ)
    J/Σc λ²       viscous, rotation (explicit shear, rolling and twist dashpots)

The implicit dashpots add nothing to the viscous sums (docs/model.md §2, implicit
lubrication dashpots), which is why their dt is the wet elastic limit.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from suspsim import packings
from suspsim.config import RunConfig
from suspsim.physics.term import Limits
from suspsim.spec import build_simulation, resolve
from suspsim.state import FREE

CACHE = "results/bench/packings"
OLD_SETUP = {"material": {"roughness_mode": "threshold", "stiffness": 5e5},
             "hydrodynamics": {"rolling": False, "twist": False}}
MODELS = {
    "dry": ({}, False),
    "n+s, threshold, explicit": (OLD_SETUP, "explicit"),
    "n+s, threshold, implicit": (OLD_SETUP, "implicit"),
    "all, offset, explicit": ({}, "explicit"),
    "all, offset, implicit": ({}, "implicit"),
    "all + pore p, offset, explicit": ({"hydrodynamics": {"pore_pressure": True}}, "explicit"),
    "all + pore p, offset, implicit": ({"hydrodynamics": {"pore_pressure": True}}, "implicit"),
}


def config(n: int, iv: float, extra: dict, integration) -> RunConfig:
    data = {"geometry": {"n_particles": n}, "hydrodynamics": {"permeability_factor": 100.0}}
    if integration:
        data["loading"] = {"viscous_number": iv}
        data["numerics"] = {"lubrication_integration": integration}
    else:
        data["loading"] = {"inertial_number": 0.14}
    for key, section in extra.items():
        data.setdefault(key, {}).update(section)
    return RunConfig.model_validate(data)


def limits(sim) -> np.ndarray:
    """[4] the four limits of docs/model.md §2 [s] (before c_dt), as TimeStep.critical_dt."""
    s = sim.state
    k_trans, k_rot, c_trans, c_rot = (np.zeros(s.n) for _ in range(4))
    # the Maxwell springs in Σk with the contacts (docs/model.md §2)
    lim = Limits(k_trans, k_rot, c_trans, c_rot, k_stability=k_trans)
    for term in sim.terms:
        term.add_limits(sim, lim)
    free = s.group == FREE
    m, j = s.mass[free], s.inertia[free]
    with np.errstate(divide="ignore"):
        return np.array([np.sqrt(m / k_trans[free]).min(), np.sqrt(j / k_rot[free]).min(),
                         (m / c_trans[free]).min(), (j / c_rot[free]).min()])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--iv", type=float, default=0.2)
    args = ap.parse_args()
    print(f"N = {args.n}, I_v = {args.iv}, after {args.steps} steps; limits times c_dt [s]")
    print(f"{'model':32s} {'dt':>9s} {'sqrt(m/k)':>10s} {'sqrt(J/kl2)':>11s} "
          f"{'m/c':>9s} {'J/cl2':>9s}  limited by")
    names = ("sqrt(m/k)", "sqrt(J/kl2)", "m/c", "J/cl2")
    for name, (extra, integration) in MODELS.items():
        spec = resolve(config(args.n, args.iv, extra, integration))
        sim = build_simulation(spec, packings.prepare(spec, CACHE).state(spec.density))
        for _ in range(args.steps):
            sim.step()
        lim = limits(sim) * sim.time_step.dt_factor
        cells = " ".join(f"{v:9.3g}" if np.isfinite(v) else f"{'-':>9s}" for v in lim)
        print(f"{name:32s} {sim.dt:9.3g} {cells}  {names[int(np.argmin(lim))]}")


if __name__ == "__main__":
    main()
