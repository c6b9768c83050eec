"""Run-level pieces: progress display, solid fraction of a band, glued-layer stress."""

import io
import math

import numpy as np

from suspsim.observables import solid_fraction, solid_volume_in_band
from suspsim.progress import Progress
from suspsim.state import State


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_quiet_off_terminal_and_informative_on_one():
    quiet = io.StringIO()
    p = Progress(5.0, stream=quiet, every=0.0)
    p.update(1.0, 100)
    p.close()
    assert quiet.getvalue() == ""
    tty = FakeTerminal()
    p = Progress(5.0, label="[0] abc", stream=tty, every=0.0)
    p.update(2.5, 1000)
    p.close()
    out = tty.getvalue()
    assert "[0] abc" in out and "2.500/5" in out and "steps/s" in out and "left" in out


def test_band_volume_of_spheres_is_exact():
    r = np.array([0.02, 0.03])
    y = np.array([0.05, 0.10])
    whole = 4 / 3 * math.pi * np.sum(r**3)
    assert math.isclose(solid_volume_in_band(y, r, -1.0, 1.0), whole, rel_tol=1e-12)
    # half of the first sphere (cut through its centre), nothing of the second
    half = solid_volume_in_band(y, r, 0.0, 0.05)
    assert math.isclose(half, 2 / 3 * math.pi * 0.02**3, rel_tol=1e-12)
    s = State.from_spheres(np.column_stack([[0.1, 0.1], y, [0.1, 0.1]]), r, 1.0, 0.2, 0.2, 0.15)
    assert math.isclose(solid_fraction(s), whole / (0.2 * 0.2 * 0.15), rel_tol=1e-12)


def test_profile_errors_are_the_standard_errors_of_the_bins():
    """Independent per-sample values: the error of a bin is its spread over sqrt(n);
    velocities are per-sample Σ m v / Σ m; a bin no sphere visits has NaN."""
    from suspsim.runner import profile_errors
    from suspsim.schema import PROFILE_SUMS

    rng = np.random.default_rng(4)
    n, bins = 4000, 3
    rows = np.zeros((n, len(PROFILE_SUMS), bins))
    k = {name: j for j, name in enumerate(PROFILE_SUMS)}
    rows[:, k["mass"], :2] = 2.0  # bin 2: empty
    rows[:, k["momentum_x"], :2] = 2.0 * rng.normal(0.1, 0.05, (n, 2))
    rows[:, k["phi"]] = rng.normal(0.55, 0.02, (n, bins))
    errors = profile_errors(rows)
    np.testing.assert_allclose(errors["profile_velocity_err"][:2], 0.05 / np.sqrt(n), rtol=0.15)
    assert np.isnan(errors["profile_velocity_err"][2])
    np.testing.assert_allclose(errors["profile_phi_err"], 0.02 / np.sqrt(n), rtol=0.15)
