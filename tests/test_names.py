"""Names are plain text: a variant or series name (or a string swept) with a control
character is refused, naming the field; and user strings printed to the terminal (labels,
errors read from datasets, paths) show control characters as escapes instead of letting
the terminal act on them.
"""

import pytest
import xarray as xr
from test_faults import TINY, invoke

from suspsim import io
from suspsim.campaign_file import load_campaign
from suspsim.layout import RunPaths

OSC = "\x1b]0;pwned\x07"  # retitles the terminal window


@pytest.mark.parametrize("body,field", [
    ('[[variants]]\nname = "x\\u001b]0;pwned\\u0007"\n', "variants.0.name"),
    ('[[series]]\nname = "a\\nb"\nviscous_number = [0.1]\n', "series.0.name"),
    ('[[series]]\nname = "a\\u0000b"\nviscous_number = [0.1]\n', "series.0.name"),
    ('[[variants]]\nname = "abc\\u202edef"\n', "variants.0.name"),
    ('[sweep]\nfield = "numerics.time_step"\nvalues = ["per_sphere\\u001b[2J"]\n',
     "sweep.values"),
])
def test_control_characters_in_names_are_refused(write_toml, body, field):
    path = write_toml(TINY + body)
    result = invoke("validate", path)
    assert result.exit_code == 2, result.output
    assert field in result.output and "control character" in result.output, result.output
    assert "\x1b" not in result.output and "\x00" not in result.output


def test_user_strings_are_escaped_on_the_terminal(tmp_path, write_toml):
    # a failed run whose dataset's error carries an escape sequence: `list` prints it
    path = write_toml(TINY + "[base.compaction]\nmax_steps = 1000\n")
    (run_id,) = [r.run_id for r in load_campaign(path).runs()]
    out = tmp_path / "out"
    assert invoke("run", path, "--out", out).exit_code == 1
    dataset = RunPaths(out, run_id).dataset
    with xr.open_dataset(dataset) as ds:
        ds = ds.load()
    ds.attrs["error"] = f"boom{OSC}\u202e"
    io.write_atomic(ds, dataset)
    listing = invoke("list", path, "--out", out).output
    assert "boom\\x1b]0;pwned\\x07\\u202e" in listing, listing
    assert "\x1b" not in listing and "\u202e" not in listing
