"""Campaign execution: expand into runs, skip finished ones, run the rest in order, in a
process pool or on a Dask cluster; status of each run (collection: collect.py).

Runs never share mutable files: each writes its own dataset, checkpoint and status file
(atomic renames), so any number of processes (a pool, job-array tasks, Dask workers) can
work on one output folder.

Threads: each run sets its own numba thread count (run_entry, the one place that does it,
whichever the executor: numba's count is per Python thread, and a Dask worker runs its
tasks in threads). Results are bit-identical for a given thread count only (threads.py).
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
from functools import cached_property
from pathlib import Path
from typing import Any

import xarray as xr

from .config import Campaign, RunConfig
from .layout import RunPaths
from .model import RunSpec, resolve
from .runner import Interrupted, RunFailed, execute
from .threads import max_threads, set_threads
from .warmup import warm_up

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
    def paths(self) -> RunPaths:
        return RunPaths(self.out_dir, self.run_id)

    @property
    def path(self) -> Path:
        return self.paths.dataset

    @cached_property
    def spec(self) -> RunSpec:
        return resolve(self.config)


FINISHED = ("done", "unsteady")  # statuses of runs that are not run again


@dataclass
class Outcome:
    """What became of one run: 'done', 'unsteady' (finished without a steady state),
    'failed' or 'interrupted'."""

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
    live = entry.paths.status
    if live.exists() and time.time() - live.stat().st_mtime < STALE_AFTER:
        info = json.loads(live.read_text())
        return "running", f"strain {info['strain']:.3f}/{info['target']:g}"
    if entry.paths.checkpoint.exists():
        return "interrupted", "resumes from its checkpoint"
    return "todo", ""


# -- running ---------------------------------------------------------------------------
_STOP = None  # in pool workers: the campaign's stop event (set by _worker_init)


def run_entry(entry: RunEntry, campaign: str, checkpoint_every: float,
              show_progress: bool, threads: int = 1) -> Outcome:
    """Run one entry on `threads` numba threads; failures are returned, not raised (for
    pools and Dask)."""
    if _STOP is not None and _STOP.is_set():
        return Outcome(entry.task, "interrupted", message="not started: the campaign stops")
    try:
        # here, in the thread that runs the kernels: the serial path, a pool worker or a
        # Dask task (the count is per Python thread); 1 = the serial kernels
        set_threads(threads)
        result = execute(
            entry.spec, entry.out_dir, campaign=campaign, labels=entry.labels,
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
    return Outcome(entry.task, result.status, steady=result.steady, message=result.reason)


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _worker_init(stop) -> None:
    global _STOP
    _STOP = stop  # runs queued before a stop request must not start
    # (the worker's numba threads are set by run_entry, as for every run: --threads, 1 by
    # default since the workers already fill the cores; not through the NUMBA_NUM_THREADS
    # variable: numba refuses a change of it once its threads exist)
    # idle workers ignore both signals: the parent cancels what has not started and
    # forwards SIGTERM; a worker running a run handles it there (checkpoint, then stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def run_campaign(
    campaign: Campaign, out_dir: Path, task: int | None = None, workers: int = 1,
    executor: str = "local", scheduler: str | None = None, checkpoint_every: float = 300.0,
    log: Callable[[str], None] | None = None,
    on_outcome: Callable[[RunEntry, Outcome], None] | None = None, threads: int = 1,
) -> list[Outcome]:
    """Run every run that is not done (or only `task`). Runs go one after the other,
    over `workers` processes, or to the Dask scheduler at `scheduler`
    (executor = 'dask'), each on `threads` numba threads. Returns the outcomes of the runs
    that were started. Raises ValueError for a thread count numba cannot give here (local
    executor; a Dask worker that cannot fails the run)."""
    log = log or (lambda msg: None)
    if executor != "dask":
        check_threads(threads, workers, log)
    items = entries(campaign, out_dir)
    if task is not None:
        if not 0 <= task < len(items):
            raise IndexError(f"task {task} out of range: the campaign has {len(items)} runs")
        items = [items[task]]
    todo = []
    for e in items:
        st = status(e)[0]
        if st in FINISHED:
            log(f"task {e.task} ({e.run_id}): {st} already, skipped")
        else:
            todo.append(e)
    by_task = {e.task: e for e in todo}

    def report(outcome: Outcome) -> None:
        e = by_task[outcome.task]
        if outcome.status in FINISHED:
            mu, phi = outcome.steady["mu"], outcome.steady["phi"]
            log(f"task {e.task} ({e.run_id}): {outcome.status}, mu = {mu[0]:.4g} ± "
                f"{mu[1]:.2g}, phi = {phi[0]:.4g} ± {phi[1]:.2g}"
                + (f" ({outcome.message})" if outcome.message else ""))
        else:
            log(f"task {e.task} ({e.run_id}): {outcome.status.upper()}: {outcome.message}")
        if on_outcome:
            on_outcome(e, outcome)

    if not todo:
        return []
    if executor == "dask":
        return _run_dask(todo, campaign.name, scheduler, checkpoint_every, report, threads)
    if workers > 1 and len(todo) > 1:
        return _run_pool(todo, campaign.name, workers, checkpoint_every, report, threads)
    outcomes = []
    for e in todo:
        outcome = run_entry(e, campaign.name, checkpoint_every, show_progress=True,
                            threads=threads)
        outcomes.append(outcome)
        report(outcome)
        if outcome.status == "interrupted":
            break
    return outcomes


def check_threads(threads: int, workers: int, log: Callable[[str], None]) -> None:
    """ValueError if numba cannot run `threads` threads in this process; a warning through
    `log` when threads × workers exceeds the cores available to it."""
    if not 1 <= threads <= max_threads():
        raise ValueError(f"--threads {threads}: numba can use 1 to {max_threads()} threads "
                         "here (NUMBA_NUM_THREADS, by default the number of cores)")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if threads * workers > (cores or 1):
        log(f"warning: --threads {threads} x --workers {workers} = {threads * workers} "
            f"threads on {cores} cores: they will compete for them")


def _warm_up_threads(threads: int) -> None:
    """In a child process: compile (or load) the threaded kernels into numba's cache."""
    from . import threads as thr

    set_threads(threads)
    thr.MIN_CHUNK = 1  # (this process only) the tiny warm-up systems take them too
    warm_up()


def _run_pool(todo, name, workers, checkpoint_every, report, threads=1) -> list[Outcome]:
    warm_up()  # compile or load every kernel once; forked workers inherit them
    ctx = multiprocessing.get_context("fork" if sys.platform != "win32" else "spawn")
    if threads > 1:
        # the threaded kernels are compiled into the cache by a child, which the workers
        # then load: compiling or running them here would start numba's threading layer
        # in this process before it forks (GNU OpenMP, if chosen, does not survive that)
        child = ctx.Process(target=_warm_up_threads, args=(threads,))
        child.start()
        child.join()
    outcomes = []
    stop = ctx.Event()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                             initargs=(stop,)) as pool:
        futures = [pool.submit(run_entry, e, name, checkpoint_every, False, threads)
                   for e in todo]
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


def _run_dask(todo, name, scheduler, checkpoint_every, report, threads=1) -> list[Outcome]:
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
        futures = [client.submit(run_entry, e, name, checkpoint_every, False, threads,
                                 pure=False, key=f"suspsim-{e.run_id}") for e in todo]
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
