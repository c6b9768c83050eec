"""Campaign execution: expand into runs, skip finished ones, run the rest in order.

(The process pool, job arrays and Dask executors build on `pending` and `runner.execute`.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import xarray as xr

from .config import Campaign, RunConfig
from .runner import Interrupted, checkpoint_path, execute, run_directory_paths


@dataclass(frozen=True)
class RunEntry:
    """One run of a campaign: task index, configuration, dataset path."""

    task: int
    config: RunConfig
    path: Path

    @property
    def run_id(self) -> str:
        return self.config.run_id


def default_out_dir(campaign: Campaign) -> Path:
    return Path("results") / campaign.name


def entries(campaign: Campaign, out_dir: Path) -> list[RunEntry]:
    return [
        RunEntry(task, cfg, run_directory_paths(out_dir, cfg.run_id)[0])
        for task, cfg in enumerate(campaign.runs())
    ]


def status(entry: RunEntry) -> str:
    """'done' or 'failed' from the run's dataset; 'running' (or interrupted) when only its
    checkpoint exists; 'todo' if there is neither."""
    if not entry.path.exists():
        out_dir = entry.path.parent.parent
        return "running" if checkpoint_path(out_dir, entry.run_id).exists() else "todo"
    with xr.open_dataset(entry.path, engine="netcdf4") as ds:
        return str(ds.attrs.get("status", "failed"))


def varying_fields(campaign: Campaign) -> list[str]:
    return [] if campaign.sweep is None else [campaign.sweep.field]


def field_value(cfg: RunConfig, path: str):
    node = cfg
    for key in path.split("."):
        node = getattr(node, key)
    return node


def run_all(
    campaign: Campaign, out_dir: Path, task: int | None = None,
    on_done: Callable[[RunEntry, dict], None] | None = None,
    log: Callable[[str], None] | None = None, checkpoint_every: float = 300.0,
) -> list[RunEntry]:
    """Run every run that is not done (or only `task`), in task order; a run that fails
    is logged and the others go on. Returns the entries that failed. Interrupted (SIGTERM,
    SIGINT) propagates after the running run has written its checkpoint."""
    todo = entries(campaign, out_dir)
    if task is not None:
        if not 0 <= task < len(todo):
            raise IndexError(f"task {task} out of range: the campaign has {len(todo)} runs")
        todo = [todo[task]]
    failed = []
    for entry in todo:
        if status(entry) == "done":
            if log:
                log(f"task {entry.task} ({entry.run_id}): done already, skipped")
            continue
        try:
            _, steady = execute(
                entry.config, out_dir, campaign=campaign.name, log=log,
                progress_label=f"[{entry.task}] {entry.run_id}",
                checkpoint_every=checkpoint_every,
            )
        except Interrupted:
            raise
        except Exception as exc:  # noqa: BLE001 - one bad run must not stop the campaign
            failed.append(entry)
            if log:
                log(f"task {entry.task} ({entry.run_id}): FAILED: {type(exc).__name__}: {exc}")
            continue
        if on_done:
            on_done(entry, steady)
    return failed
