"""80-column terminals: values rounded to their error's decimal, tables that fit without
splitting a number, help and configuration text wrapped to the terminal, the time left
first on the campaign bar."""

import itertools
import re

import pytest
from typer.testing import CliRunner

from suspsim.cli import _table, app
from suspsim.uncertainty import pm

cli = CliRunner()


@pytest.mark.parametrize("value,err,text", [
    (1.16524, 0.0161, "1.165 ± 0.016"),
    (748.83, 3.71, "748.8 ± 3.7"),
    (12345.6, 234.5, "12350 ± 230"),
    (0.05009, 8.3e-5, "0.050090 ± 0.000083"),
    (1.0, 0.0996, "1.00 ± 0.10"),  # the error rounds up to 0.10: one decimal fewer
    (-0.0123, 0.004, "-0.0123 ± 0.0040"),
    (5.01e-7, 2.3e-8, "(5.01 ± 0.23)e-07"),
    (2.5e7, 3e5, "(2.500 ± 0.030)e+07"),
    (0.4362, float("nan"), "0.4362"),
    (0.4362, 0.0, "0.4362"),
    (float("nan"), 0.1, "n/a"),
])
def test_a_value_is_rounded_to_its_errors_decimal(value, err, text):
    assert pm(value, err) == text


ROWS = [["task", "run_id", "variant", "series", "I_v", "mu", "phi", "I", "I_v", "T_y [Pa]",
         "status"],
        ["0", "49ff80e6c044", "lubricated", "viscosity", "0.1", pm(1.16524, 0.0161),
         pm(0.43621, 0.0016), pm(0.1401, 0.00021), pm(0.1001, 0.0003), pm(749.6, 2.2), "done"],
        ["1", "d11505c61b10", "dry", "", "", pm(0.3981, 0.0058), pm(0.56938, 0.00065),
         pm(0.05009, 5.8e-5), pm(0.0, 0.0), pm(751.4, 1.7), "unsteady"]]


@pytest.mark.parametrize("width", [80, 100, 160])
def test_the_result_table_fits_and_splits_no_number(width):
    text = _table(ROWS, width, optional=("I", "T_y [Pa]"))
    lines = text.splitlines()
    assert max(len(ln) for ln in lines) <= width, text
    words = set(text.split())
    head = " ".join(lines[:2]).split()  # the header (a name may wrap onto a second line)
    kept = [k for k, name in enumerate(ROWS[0]) if name.split()[0] in head]
    for row in ROWS:
        for k in kept:
            for word in row[k].split():
                assert word in words, (word, text)  # whole, on one line
    if width >= 160:
        assert "T_y" in words and "left out" not in text
    if width == 80:
        assert "left out to fit 80 columns" in text


def test_help_paragraphs_are_wrapped_to_the_terminal():
    result = cli.invoke(app, ["run", "--help"], env={"COLUMNS": "80"}, terminal_width=80)
    assert result.exit_code == 0
    intro = result.output.split("Arguments")[0]
    lines = [ln.strip() for ln in intro.splitlines()]
    # no orphan: a line of a paragraph is short only where the paragraph ends
    for line, after in itertools.pairwise(lines):
        if line and after and not line.startswith("Usage"):
            assert len(line) > 50, (line, intro)
    assert max(len(ln) for ln in result.output.splitlines()) <= 80


def test_config_reference_follows_the_terminal_width():
    narrow = cli.invoke(app, ["config"], env={"COLUMNS": "80"}).output
    wide = cli.invoke(app, ["config"], env={"COLUMNS": "200"}).output
    prose = [ln for ln in narrow.splitlines() if ln.startswith("      ")]  # the meanings
    assert prose and max(len(ln) for ln in prose) <= 80
    assert max(len(ln) for ln in wide.splitlines() if ln.startswith("      ")) > 80


def test_the_campaign_bar_shows_the_time_left_first(tmp_path):
    import io

    from suspsim.progress import CampaignProgress, RunRow

    p = CampaignProgress(stream=io.StringIO(), log_every=0.0)
    p.begin([RunRow(k, f"{k:012d}", k + 1, tmp_path / f"{k}.json", tmp_path / f"{k}.lease")
             for k in range(3)])
    p.finished(0, "done")
    assert re.match(r"ETA \S+; 1 done, 0 running, 0 failed, 2 waiting$", p.bar_text())


def test_shell_completion_is_offered():
    result = cli.invoke(app, ["--help"], env={"COLUMNS": "100"})
    assert "--install-completion" in result.output and "--show-completion" in result.output
    shown = cli.invoke(app, ["--show-completion", "bash"], prog_name="suspsim")
    assert shown.exit_code == 0 and "complete" in shown.output
