"""Large campaigns: validate builds and checks every run one at a time (bounded memory),
and a job-array task builds its run alone. The timings (a 100 000-run sweep) are measured
by benchmarks/bench_campaign_scale.py, not here.
"""

from pathlib import Path

import pytest
from test_faults import TINY, invoke

from suspsim.campaign_file import load_campaign

CAMPAIGNS = sorted((Path(__file__).parents[1] / "campaigns").glob("*.toml"))


@pytest.mark.parametrize("path", CAMPAIGNS, ids=lambda p: p.stem)
def test_a_task_built_alone_is_the_task_of_the_expansion(path):
    whole = load_campaign(path)
    alone = load_campaign(path, expand=False)
    runs = whole.expand()
    assert alone.count() == len(runs)
    for task, planned in enumerate(runs):
        one = alone.planned(task)
        assert one.config == planned.config and one.labels == planned.labels
        assert one.run_id == planned.config.run_id
    with pytest.raises(IndexError, match="out of range"):
        alone.planned(len(runs))


def sweep(values) -> str:
    return TINY + '[sweep]\nfield = "loading.inertial_number"\nvalues = [' + ", ".join(
        map(str, values)) + "]\n"


def test_validate_checks_every_run_of_a_long_sweep(write_toml):
    values = [round(0.01 + 1e-5 * k, 8) for k in range(3000)]
    result = invoke("validate", write_toml(sweep(values)))
    assert result.exit_code == 0 and "3000 runs" in result.output
    # the last run a duplicate of the first, or invalid: found, with the run named
    for bad, words in (([*values, values[0]], "runs 0 and 3000 have the same configuration"),
                       ([*values, -1.0], "run 3000 (loading.inertial_number = -1.0)")):
        result = invoke("validate", write_toml(sweep(bad)))
        assert result.exit_code == 2 and words in result.output, result.output[-500:]


def test_a_task_runs_without_building_the_other_runs(tmp_path, write_toml):
    # the campaign's last run is invalid: validate says so; task 0 alone still runs
    path = write_toml(sweep([0.05, -1.0]))
    assert invoke("validate", path).exit_code == 2
    result = invoke("run", path, "--out", tmp_path / "out", "--task", "1")
    assert result.exit_code == 2 and "run 1 (loading.inertial_number = -1.0)" in result.output
    assert str(path) in result.output
    result = invoke("run", path, "--out", tmp_path / "out", "--task", "0")
    assert result.exit_code == 0, result.output
