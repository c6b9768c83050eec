"""The stored regression reference (tests/reference/): same packing, same configuration,
same numbers. Relative agreement to 1e-12 of the largest value of each quantity; with
SUSPSIM_EXACT_REGRESSION=1 (on the machine that generated the reference, or against a local
reference: tests/reference/regression_cases.py says how) bit for bit."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "reference"))
import regression_cases as rc

DATA = json.loads(rc.REFERENCE.read_text())
EXACT = os.environ.get("SUSPSIM_EXACT_REGRESSION") == "1"
RTOL = 1e-12


def assert_close(actual, expected, what):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    if EXACT:
        np.testing.assert_array_equal(actual, expected, err_msg=what)
        return
    scale = np.abs(expected).max() if expected.size else 0.0
    worst = np.abs(actual - expected).max() if expected.size else 0.0
    assert worst <= RTOL * max(scale, 1e-300), f"{what}: off by {worst:.3g} of {scale:.3g}"


@pytest.fixture(scope="module")
def start():
    packing = rc.load_packing(DATA)
    return packing, np.array(DATA["initial"]["v"]), np.array(DATA["initial"]["omega"])


@pytest.mark.parametrize("name", sorted(DATA["cases"]))
def test_trajectory_matches_the_reference(name, start):
    ref = DATA["cases"][name]
    got = rc.trajectory(ref["config"], *start)
    for k, values in ref["samples"].items():
        for step, a, b in zip(DATA["record_at"], got["samples"][k], values):
            assert_close(a, b, f"{name}: {k} at step {step}")
    for k, values in ref["final"].items():
        assert_close(got["final"][k], values, f"{name}: final {k}")


def test_reference_cases_exercise_every_term():
    """The reference is only worth something if each case has the forces it is meant to
    check, and its trajectory re-meshes and rebuilds the neighbour list."""
    cases = DATA["cases"]
    last = {name: {k: v[-1] for k, v in c["samples"].items()} for name, c in cases.items()}
    assert last["dry"]["tau_lub_normal"] == 0.0 and abs(last["dry"]["tau_contact"]) > 0
    for name in ("lubrication_threshold", "lubrication_offset_cutoff", "pore_pressure",
                 "implicit_offset", "implicit_block", "implicit_pore_pressure"):
        assert abs(last[name]["tau_lub_normal"]) > 1 and abs(last[name]["tau_lub_shear"]) > 1
    for name in ("pore_pressure", "implicit_pore_pressure"):
        assert abs(last[name]["pore_pressure"]) > 0 and abs(last[name]["tau_fluid"]) > 0
    # the implicit schemes are what the cases say they are: they step past the explicit
    # dashpots' viscous limit
    assert cases["implicit_offset"]["samples"]["dt"][0] > 2 * cases["lubrication_threshold"][
        "samples"]["dt"][0]
    # the time step changes at re-meshes / rebuilds within the trajectory
    assert len(set(cases["lubrication_threshold"]["samples"]["dt"])) > 1


def test_the_flips_cases_are_the_rebuilding_cases(start, monkeypatch):
    """The re-mesh by flips: a lubricated trajectory is the rebuilding one bit for bit, a
    coupled one the same up to the round-off of the pore network's other numbering; and
    the flips cases do re-mesh by flips."""
    cases = DATA["cases"]
    for part in ("samples", "final"):
        for k, values in cases["implicit_offset"][part].items():
            np.testing.assert_array_equal(cases["flips_offset"][part][k], values, err_msg=k)
            ref = np.asarray(cases["implicit_pore_pressure"][part][k], float)
            got = np.asarray(cases["flips_pore_pressure"][part][k], float)
            assert np.abs(got - ref).max() <= 1e-9 * max(np.abs(ref).max(), 1e-300), k
    from suspsim.physics.pfv import flips

    updated = []
    update = flips.update

    def counting(*args, **kwargs):
        updated.append(update(*args, **kwargs))
        return updated[-1]

    monkeypatch.setattr(flips, "update", counting)
    rc.trajectory(cases["flips_pore_pressure"]["config"], *start)
    assert len(updated) >= 2 and all(t is not None for t in updated)
