"""The `suspsim` command line: parsing and printing only (logic lives in campaign/runner)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from . import campaign as camp
from .config import ConfigError, load_campaign
from .runner import Interrupted

EXIT_INTERRUPTED = 75  # EX_TEMPFAIL: stopped on request with a checkpoint, run again

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__)

CampaignArg = Annotated[Path, typer.Argument(help="campaign TOML file")]
OutOpt = Annotated[
    Optional[Path], typer.Option("--out", help="output folder (default results/<campaign>/)")
]


def _load(path: Path):
    try:
        return load_campaign(path)
    except ConfigError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def _log(msg: str) -> None:
    typer.echo(msg, err=True)


def _fmt(value: float, err: float) -> str:
    return f"{value:.4g} ± {err:.2g}"


@app.command()
def run(
    campaign_file: CampaignArg,
    out: OutOpt = None,
    task: Annotated[
        Optional[int],
        typer.Option("--task", help="run only this task index (job arrays); default: "
                     "$SLURM_ARRAY_TASK_ID / $PBS_ARRAYID / $SGE_TASK_ID when set"),
    ] = None,
    checkpoint_every: Annotated[
        float, typer.Option("--checkpoint-every", min=1.0,
                            help="seconds of wall time between checkpoints of a run")
    ] = 300.0,
) -> None:
    """Run every run of the campaign that has no finished result yet.

    A run checkpoints every --checkpoint-every seconds and on SIGTERM / SIGINT (then the
    command exits with code 75); the same command resumes it."""
    campaign = _load(campaign_file)
    out_dir = out or camp.default_out_dir(campaign)
    if task is None:
        for var in ("SLURM_ARRAY_TASK_ID", "PBS_ARRAYID", "SGE_TASK_ID"):
            if os.environ.get(var, "").isdigit():
                task = int(os.environ[var])
                break
    rows = []

    def done(entry, steady):
        rows.append((entry, steady))
        _log(f"task {entry.task} ({entry.run_id}): done, mu = {_fmt(*steady['mu'])}, "
             f"phi = {_fmt(*steady['phi'])}")

    try:
        failed = camp.run_all(campaign, out_dir, task=task, on_done=done, log=_log,
                              checkpoint_every=checkpoint_every)
    except IndexError as exc:
        typer.echo(f"error: --task: {exc}", err=True)
        raise typer.Exit(2) from None
    except Interrupted as exc:
        typer.echo(f"interrupted: {exc}; checkpoint written, run the same command to resume",
                   err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    if rows:
        varying = camp.varying_fields(campaign)
        header = ["task", "run_id", *varying, "mu", "phi", "I", "T_y [Pa]"]
        typer.echo("  ".join(header))
        for entry, st in rows:
            vals = [str(camp.field_value(entry.config, f)) for f in varying]
            typer.echo("  ".join([str(entry.task), entry.run_id, *vals, _fmt(*st["mu"]),
                                  _fmt(*st["phi"]), _fmt(*st["I"]), _fmt(*st["T_y"])]))
    typer.echo(f"results in {out_dir}/runs/")
    if failed:
        typer.echo(f"error: {len(failed)} run(s) failed: tasks "
                   + ", ".join(str(e.task) for e in failed)
                   + " (their datasets say why; run again with --task to retry one)", err=True)
        raise typer.Exit(1)


@app.command()
def validate(campaign_file: CampaignArg) -> None:
    """Check the campaign file and print the expanded runs; run nothing."""
    campaign = _load(campaign_file)
    varying = camp.varying_fields(campaign)
    typer.echo("  ".join(["task", "run_id", *varying]))
    for task, cfg in enumerate(campaign.runs()):
        typer.echo("  ".join([str(task), cfg.run_id,
                              *(str(camp.field_value(cfg, f)) for f in varying)]))


@app.command("list")
def list_runs(campaign_file: CampaignArg, out: OutOpt = None) -> None:
    """One line per run: task, run id, varying parameters, status."""
    campaign = _load(campaign_file)
    out_dir = out or camp.default_out_dir(campaign)
    varying = camp.varying_fields(campaign)
    typer.echo("  ".join(["task", "run_id", *varying, "status"]))
    for e in camp.entries(campaign, out_dir):
        vals = [str(camp.field_value(e.config, f)) for f in varying]
        typer.echo("  ".join([str(e.task), e.run_id, *vals, camp.status(e)]))


def main() -> None:  # pragma: no cover
    sys.exit(app())
if __name__ == "__main__":  # python -m suspsim.cli
    main()
