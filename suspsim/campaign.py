"""Campaign execution: expand into runs, skip finished ones, run the rest in order, in a
process pool or on a Dask cluster; status of each run; collection into one dataset.

Runs never share mutable files: each writes its own dataset, checkpoint and status file
(atomic renames), so any number of processes (a pool, job-array tasks, Dask workers) can
work on one output folder.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from . import io
from . import microstructure as micro
from .config import Campaign, RunConfig
from .runner import (
    Interrupted, RunFailed, checkpoint_path, execute, run_directory_paths, status_path,
    warm_up,
)

STALE_AFTER = 120.0  # s: a status file older than this belongs to a run that was stopped


@dataclass(frozen=True)
class RunEntry:
    """One run of a campaign: task index, configuration, labels of what varies, output."""

    task: int
    config: RunConfig
    labels: dict[str, Any]
    out_dir: Path

    @property
    def run_id(self) -> str:
        return self.config.run_id

    @property
    def path(self) -> Path:
        return run_directory_paths(self.out_dir, self.run_id)[0]


@dataclass
class Outcome:
    """What became of one run: 'done', 'failed' or 'interrupted'."""

    task: int
    status: str
    steady: dict = field(default_factory=dict)
    message: str = ""


def default_out_dir(campaign: Campaign) -> Path:
    return Path("results") / campaign.name


def entries(campaign: Campaign, out_dir: Path) -> list[RunEntry]:
    return [RunEntry(task, p.config, p.labels, Path(out_dir))
            for task, p in enumerate(campaign.expand())]


def label_columns(items: list[RunEntry]) -> list[str]:
    """Label names in order of first appearance."""
    cols: list[str] = []
    for e in items:
        cols += [k for k in e.labels if k not in cols]
    return cols


def status(entry: RunEntry) -> tuple[str, str]:
    """(status, detail): 'done' or 'failed' from the run's dataset; 'running' while its
    status file is fresh (detail: the strain reached); 'interrupted' when only a checkpoint
    is left; 'todo' otherwise."""
    if entry.path.exists():
        with xr.open_dataset(entry.path, engine="netcdf4") as ds:
            return str(ds.attrs.get("status", "failed")), str(ds.attrs.get("error", ""))
    live = status_path(entry.out_dir, entry.run_id)
    if live.exists() and time.time() - live.stat().st_mtime < STALE_AFTER:
        info = json.loads(live.read_text())
        return "running", f"strain {info['strain']:.3f}/{info['target']:g}"
    if checkpoint_path(entry.out_dir, entry.run_id).exists():
        return "interrupted", "resumes from its checkpoint"
    return "todo", ""


# -- running ---------------------------------------------------------------------------
_STOP = None  # in pool workers: the campaign's stop event (set by _worker_init)


def run_entry(entry: RunEntry, campaign: str, checkpoint_every: float,
              show_progress: bool) -> Outcome:
    """Run one entry; failures are returned, not raised (for pools and Dask)."""
    if _STOP is not None and _STOP.is_set():
        return Outcome(entry.task, "interrupted", message="not started: the campaign stops")
    try:
        _, steady = execute(
            entry.config, entry.out_dir, campaign=campaign, labels=entry.labels,
            task=entry.task, log=_stderr,
            progress_label=f"[{entry.task}] {entry.run_id}" if show_progress else None,
            checkpoint_every=checkpoint_every,
        )
    except Interrupted as exc:
        return Outcome(entry.task, "interrupted", message=str(exc))
    except RunFailed as exc:
        return Outcome(entry.task, "failed", message=str(exc))
    except Exception as exc:  # noqa: BLE001 - one bad run must not stop the campaign
        return Outcome(entry.task, "failed", message=f"{type(exc).__name__}: {exc}")
    return Outcome(entry.task, "done", steady=steady)


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _worker_init(stop) -> None:
    global _STOP
    _STOP = stop  # runs queued before a stop request must not start
    # one numba thread per worker: the workers already fill the cores. (Not through the
    # NUMBA_NUM_THREADS variable: numba refuses a change of it once its threads exist.)
    import numba

    numba.set_num_threads(1)
    # idle workers ignore both signals: the parent cancels what has not started and
    # forwards SIGTERM; a worker running a run handles it there (checkpoint, then stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def run_campaign(
    campaign: Campaign, out_dir: Path, task: int | None = None, workers: int = 1,
    executor: str = "local", scheduler: str | None = None, checkpoint_every: float = 300.0,
    log: Callable[[str], None] | None = None,
    on_outcome: Callable[[RunEntry, Outcome], None] | None = None,
) -> list[Outcome]:
    """Run every run that is not done (or only `task`). Runs go one after the other,
    over `workers` processes, or to the Dask scheduler at `scheduler`
    (executor = 'dask'). Returns the outcomes of the runs that were started."""
    log = log or (lambda msg: None)
    items = entries(campaign, out_dir)
    if task is not None:
        if not 0 <= task < len(items):
            raise IndexError(f"task {task} out of range: the campaign has {len(items)} runs")
        items = [items[task]]
    todo = []
    for e in items:
        if status(e)[0] == "done":
            log(f"task {e.task} ({e.run_id}): done already, skipped")
        else:
            todo.append(e)
    by_task = {e.task: e for e in todo}

    def report(outcome: Outcome) -> None:
        e = by_task[outcome.task]
        if outcome.status == "done":
            mu, phi = outcome.steady["mu"], outcome.steady["phi"]
            log(f"task {e.task} ({e.run_id}): done, mu = {mu[0]:.4g} ± {mu[1]:.2g}, "
                f"phi = {phi[0]:.4g} ± {phi[1]:.2g}")
        else:
            log(f"task {e.task} ({e.run_id}): {outcome.status.upper()}: {outcome.message}")
        if on_outcome:
            on_outcome(e, outcome)

    if not todo:
        return []
    if executor == "dask":
        return _run_dask(todo, campaign.name, scheduler, checkpoint_every, report)
    if workers > 1 and len(todo) > 1:
        return _run_pool(todo, campaign.name, workers, checkpoint_every, report)
    outcomes = []
    for e in todo:
        outcome = run_entry(e, campaign.name, checkpoint_every, show_progress=True)
        outcomes.append(outcome)
        report(outcome)
        if outcome.status == "interrupted":
            break
    return outcomes


def _run_pool(todo, name, workers, checkpoint_every, report) -> list[Outcome]:
    warm_up()  # compile or load every kernel once; forked workers inherit them
    ctx = multiprocessing.get_context("fork" if sys.platform != "win32" else "spawn")
    outcomes = []
    stop = ctx.Event()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                             initargs=(stop,)) as pool:
        futures = [pool.submit(run_entry, e, name, checkpoint_every, False) for e in todo]
        forward = _forward_signals(pool, futures, stop)
        try:
            display = CampaignDisplay(todo)
            pending = set(futures)
            while pending:
                finished = [f for f in pending if f.done()]
                for f in finished:
                    pending.discard(f)
                    if f.cancelled():
                        continue
                    outcome = f.result()
                    if outcome.message.startswith("not started"):
                        continue
                    outcomes.append(outcome)
                    display.clear()
                    report(outcome)
                display.show(outcomes)
                time.sleep(0.5)
            display.clear()
        finally:
            forward.restore()
    return outcomes


def _run_dask(todo, name, scheduler, checkpoint_every, report) -> list[Outcome]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise RuntimeError(
            "--executor dask needs the 'distributed' package: pip install 'suspsim[dask]'"
        ) from None
    if not scheduler:
        raise ValueError("--executor dask needs --scheduler ADDRESS of a running scheduler")
    outcomes = []
    with Client(scheduler) as client:
        futures = [client.submit(run_entry, e, name, checkpoint_every, False, pure=False,
                                 key=f"suspsim-{e.run_id}") for e in todo]
        for f in dask_completed(futures):
            outcomes.append(f.result())
            report(outcomes[-1])
    return outcomes


class _forward_signals:
    """While a pool runs, SIGTERM / SIGINT to this process cancel the runs not started yet
    and go on to the workers, whose running runs checkpoint and stop; the campaign then
    returns their 'interrupted' outcomes."""

    def __init__(self, pool: ProcessPoolExecutor, futures, stop):
        self.pool = pool
        self.futures = futures
        self.stop = stop
        self.previous = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            self.previous[sig] = signal.signal(sig, self._handler)

    def _handler(self, signum, frame):
        self.stop.set()  # runs already handed to a worker's queue check it before starting
        for f in self.futures:
            f.cancel()  # only those not queued yet
        for proc in list(getattr(self.pool, "_processes", {}).values()):
            try:
                os.kill(proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass

    def restore(self) -> None:
        for sig, h in self.previous.items():
            signal.signal(sig, h)


class CampaignDisplay:
    """Campaign progress on a terminal: runs done / running / failed and each running
    run's strain, read from the runs' status files; silent when not on a terminal."""

    def __init__(self, todo: list[RunEntry], stream=None):
        self.todo = todo
        self.stream = stream or sys.stderr
        self.active = self.stream.isatty()
        self.width = 0

    def show(self, outcomes: list[Outcome]) -> None:
        if not self.active:
            return
        finished = {o.task for o in outcomes}
        failed = sum(o.status == "failed" for o in outcomes)
        running = []
        for e in self.todo:
            if e.task not in finished:
                st, detail = status(e)
                if st == "running":
                    running.append(f"[{e.task}] {detail}")
        line = (f"runs: {len(outcomes) - failed} done, {len(running)} running, {failed} failed,"
                f" {len(self.todo) - len(outcomes) - len(running)} waiting  "
                + "  ".join(running))
        self.width = max(self.width, len(line))
        self.stream.write("\r" + line.ljust(self.width))
        self.stream.flush()

    def clear(self) -> None:
        if self.active and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()


# -- collection ------------------------------------------------------------------------
COORDINATES = ("I_v", "pressure", "viscosity", "shear_rate", "roughness", "variant",
               "series", "seed", "run_id", "task")


def collect(out_dir: Path) -> xr.Dataset:
    """Merge the finished runs' steady-state results into one dataset on dimension `run`,
    with coordinates for what the campaign varies (I_v: the nominal value; the measured
    one is I_v_measured), written to DIR/steady.nc atomically."""
    out_dir = Path(out_dir)
    rows = []
    for path in sorted((out_dir / "runs").glob("*.nc")):
        ds = io.read_run(path)
        if ds.attrs.get("status") != "done":
            continue
        rows.append(ds)
    if not rows:
        raise FileNotFoundError(f"no finished run in {out_dir / 'runs'}")
    rows.sort(key=lambda ds: int(ds.attrs.get("task", 0)))
    coords: dict[str, list] = {k: [] for k in COORDINATES}
    data: dict[str, list] = {}
    names = sorted({v[: -len("_steady")] for ds in rows for v in ds.data_vars
                    if v.endswith("_steady")})
    for ds in rows:
        labels = json.loads(ds.attrs.get("labels", "{}"))
        cfg = RunConfig.model_validate_json(ds.attrs["config"])
        rates = cfg.rates()
        values = {
            "I_v": labels.get("I_v", rates.viscous_number), "pressure": rates.pressure,
            "viscosity": rates.viscosity, "shear_rate": rates.shear_rate,
            "roughness": cfg.material.roughness, "variant": labels.get("variant", ""),
            "series": labels.get("series", ""), "seed": cfg.seed, "run_id": ds.attrs["run_id"],
            "task": int(ds.attrs.get("task", -1)),
        }
        for k in COORDINATES:
            coords[k].append(values[k])
        for name in names:
            # the coordinate I_v is the campaign's nominal value; the measured one is a
            # variable of its own
            out_name = f"{name}_measured" if name in COORDINATES else name
            for suffix in ("", "_err"):
                var = f"{name}_steady{suffix}"
                data.setdefault(out_name + suffix, []).append(
                    float(ds[var]) if var in ds else np.nan)
        data.setdefault("steady_strain_start", []).append(float(ds.get("steady_strain_start", np.nan)))
    out = xr.Dataset(
        {k: ("run", np.asarray(v), {"units": _unit(rows[0], k)}) for k, v in data.items()},
        coords={k: ("run", np.asarray(v)) for k, v in coords.items()},
    )
    out = out.merge(_microstructure(rows))
    out.attrs.update(campaign=str(rows[0].attrs.get("campaign", "")),
                     stress_sign_convention=str(rows[0].attrs["stress_sign_convention"]),
                     suspsim_version=io.suspsim_version(), n_runs=len(rows))
    io.write_atomic(out, out_dir / "steady.nc")
    return out


def _microstructure(rows: list[xr.Dataset]) -> xr.Dataset:
    """The runs' microstructure profiles on (run, theta); NaN rows for runs without them
    (too short for a steady window). Empty when no run has them or the bins differ."""
    with_theta = [ds for ds in rows if "theta" in ds.dims]
    if not with_theta or any(ds.sizes["theta"] != with_theta[0].sizes["theta"]
                             for ds in with_theta):
        return xr.Dataset()
    theta = with_theta[0]["theta"]
    out = {}
    for name in micro.PROFILES:
        if name not in with_theta[0]:
            continue
        values = np.full((len(rows), theta.size), np.nan)
        for k, ds in enumerate(rows):
            if name in ds:
                values[k] = ds[name].values
        out[name] = (("run", "theta"), values, dict(with_theta[0][name].attrs))
    return xr.Dataset(out, coords={"theta": theta})


def _unit(ds: xr.Dataset, name: str) -> str:
    base = name[:-4] if name.endswith("_err") else name
    base = base.removesuffix("_measured")
    var = ds.get(f"{base}_steady")
    return str(var.attrs.get("units", "1")) if var is not None else "1"
