"""Campaign execution: expand into runs, skip finished ones, run the rest (in order, or to a
process pool or a Dask cluster dearest first); status of each run (collection: collect.py).

Runs never share mutable files: each writes its own dataset, checkpoint and status file
(atomic renames), so any number of processes (a pool, job-array tasks, Dask workers) can
work on one output folder. A process claims a run before computing it (lease.Lease on
DIR/leases/<run_id>.lock): another process skips a run a live process holds, and takes
over the claim of a dead one. An unreadable dataset or checkpoint is moved aside
(<name>.corrupt), reported, and the run recomputed; it never stops the campaign.

Threads: each run sets its own numba thread count (run_entry, the one place that does it,
whichever the executor: numba's count is per Python thread, and a Dask worker runs its
tasks in threads). Results are bit-identical for a given thread count only (threads.py).
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from . import files, io, packings, provenance
from .campaign_file import Campaign
from .config import RunConfig
from .layout import RunPaths, check_writable, runs_dir
from .lease import Lease, live_holder
from .numba_env import numba_threads_problem
from .progress import CampaignProgress, NullProgress, RunRow
from .runner import STOP_SIGNALS, Interrupted, RunFailed, StopFlag, execute
from .spec import RunSpec, resolve
from .threads import max_threads, set_threads
from .uncertainty import pm
from .warmup import warm_up


class CampaignError(ValueError):
    """The campaign cannot start: nothing was run."""


class InfeasibleRuns(CampaignError):
    """Runs of the campaign cannot be built (the message lists them, with the fields)."""


class OutputNotWritable(CampaignError):
    """The output folder cannot be written (the message names the folder)."""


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
    'failed' (recorded: its dataset says why), 'interrupted', or 'skipped' (another live
    process holds it, or finished it meanwhile)."""

    task: int
    status: str
    steady: dict = field(default_factory=dict)
    message: str = ""
    recorded: bool = True


def default_out_dir(campaign: Campaign) -> Path:
    return Path("results") / campaign.name


def entries(campaign: Campaign, out_dir: Path) -> list[RunEntry]:
    return [RunEntry(task, p.config, p.labels, Path(out_dir))
            for task, p in enumerate(campaign.expand())]


def extended(entry: RunEntry, strain: float) -> RunEntry:
    """The entry with loading.strain raised to `strain` (unchanged if it is that long
    already). loading.strain is not part of the run id: a finished run of the entry is
    continued from its final state, and its dataset, which then holds the longer run,
    stays finished for the campaign as written (it asks for less)."""
    load = entry.config.loading
    if load.strain >= strain:
        return entry
    config = entry.config.model_copy(update={"loading": load.model_copy(
        update={"strain": float(strain)})})
    return RunEntry(entry.task, config, entry.labels, entry.out_dir)


def adopt_renamed(items: list[RunEntry], log: Callable[[str], None] | None = None) -> int:
    """Give the results that an earlier version of suspsim stored under another run id
    (its hash covered the strain and the VTK settings, config.NOT_IDENTITY now leaves them
    out) the id their configuration has now, when that is a run of `items` without a
    dataset: the dataset, final state and VTK folder are renamed, nothing is recomputed.
    Returns how many runs were adopted."""
    if not items:
        return 0
    wanted = {e.run_id: e for e in items}
    folder = items[0].paths.dataset.parent
    adopted = 0
    for path in sorted(folder.glob("*.nc")) if folder.is_dir() else []:
        if path.stem in wanted:
            continue
        try:
            run_id = RunConfig.model_validate_json(io.read_attrs(path)["config"]).run_id
        except (files.CorruptFile, KeyError, ValueError):
            continue  # unreadable, or a configuration this version no longer reads
        entry = wanted.get(run_id)
        if entry is None or entry.paths.dataset.exists():
            continue
        old = RunPaths(entry.out_dir, path.stem)
        for a, b in ((old.final_state, entry.paths.final_state), (old.vtk, entry.paths.vtk),
                     (old.dataset, entry.paths.dataset)):  # the dataset last: it marks done
            if a.exists() and not b.exists():
                b.parent.mkdir(parents=True, exist_ok=True)
                a.rename(b)
        adopted += 1
        if log:
            log(f"task {entry.task}: results of run {path.stem} (an earlier id of the same "
                f"configuration) adopted as {entry.run_id}")
    return adopted


def label_columns(items: list[RunEntry]) -> list[str]:
    """Label names in order of first appearance."""
    cols: list[str] = []
    for e in items:
        cols += [k for k in e.labels if k not in cols]
    return cols


def infeasible(items: list[RunEntry]) -> list[str]:
    """Why runs cannot be built, one line each naming the task and the fields: the cell
    check of the preparation itself (packings.cell_problem), so that it fails here, before
    anything runs, and not after the other runs."""
    seen: dict = {}
    return [p for p in (cell_problem_of(e, seen) for e in items) if p]


def cell_problem_of(e: RunEntry, seen: dict, run_id: str = "") -> str:
    """infeasible's line for one run ('' if its cell can be built); `seen` caches the cell
    check by what decides it (the seed, the geometry and the radii: runs that share them
    share their cell)."""
    m = e.config.material
    key = (e.config.seed, e.config.geometry, m.radius_mean, m.radius_halfwidth)
    if key not in seen:
        seen[key] = packings.cell_problem(e.spec)
    if not seen[key]:
        return ""
    where = ", ".join(f"{k} = {v}" for k, v in e.labels.items())
    return f"task {e.task} ({run_id or e.run_id}{', ' + where if where else ''}): {seen[key]}"


def status(entry: RunEntry) -> tuple[str, str]:
    """(status, detail) of a run, from its files: 'done' or 'unsteady' from its dataset;
    'running' while a live process holds its claim (detail: the holder, and the strain
    reached or 'preparing'); 'failed' from its dataset (`run` retries it); 'corrupt' when
    its dataset or checkpoint cannot be read, 'mismatch' when it is another run's or of a
    newer format (files.ForeignFile; `run` moves either aside and recomputes);
    'interrupted' when a checkpoint is left; 'todo' otherwise. Details name the files of
    the run that were moved aside as unreadable."""
    paths = entry.paths
    failed = None
    if paths.dataset.exists():
        try:
            attrs = io.read_attrs(paths.dataset)
            io.check_run_dataset(attrs, paths.dataset)
        except PermissionError:
            return "unreadable", files.not_permitted(paths.dataset)
        except files.ForeignFile as exc:
            return "mismatch", f"{exc}: `run` moves it aside and recomputes the run"
        except files.CorruptFile as exc:
            return "corrupt", f"{exc}: `run` moves it aside and recomputes the run"
        st = str(attrs.get("status", "failed"))
        more = _still_to_do(entry, attrs) if st in FINISHED else ""
        if st in FINISHED and more:
            more = "; ".join([more, *_attempt(paths)])
        if st in FINISHED and not more:
            notes = [_unsteady_advice(attrs) if st == "unsteady" else str(attrs.get("error", "")),
                     *_longer(entry, attrs), *_attempt(paths)]
            return st, "; ".join(n for n in notes if n)
        if st not in FINISHED:
            failed = str(attrs.get("error", ""))
    holder = live_holder(paths.lease)
    if holder is not None:
        return "running", f"{holder.describe()}: {_progress(paths, holder.pid)}"
    if failed is not None:
        return "failed", failed
    notes = [f"{aside} set aside as " + ("another run's" if aside.suffix == ".foreign"
                                          else "unreadable")
             for p in (paths.dataset, paths.checkpoint) for aside in files.aside_paths(p)]
    packing = paths.packings / f"{entry.config.packing_id}.npz"
    if packing.exists():
        try:
            files.check_npz(packing)
            files.npz_identity(packing, entry.config.packing_id, files.PACKING_FORMAT, "packing")
        except files.CorruptFile as exc:
            notes.append(f"its packing {exc}: `run` moves it aside and makes it again")
        except PermissionError:
            notes.append(f"its packing {files.not_permitted(packing)}")
    if paths.checkpoint.exists():
        try:
            files.check_npz(paths.checkpoint)
            files.npz_identity(paths.checkpoint, entry.run_id, files.CHECKPOINT_FORMAT, "run")
        except files.ForeignFile as exc:
            return "mismatch", f"{exc}: `run` moves it aside and starts the shear again"
        except files.CorruptFile as exc:
            return "corrupt", f"{exc}: `run` moves it aside and starts the shear again"
        except PermissionError:
            return "unreadable", files.not_permitted(paths.checkpoint)
        return "interrupted", "; ".join(["resumes from its checkpoint", *notes])
    if paths.dataset.exists() and failed is None:  # finished, to be continued
        return "todo", "; ".join([more, *notes])
    return "todo", "; ".join(notes)


def _unsteady_advice(attrs: dict) -> str:
    """What an unsteady run lacks, from its dataset's attributes: the strain to shear to
    (steady_strain_needed) when known, else its steady_reason."""
    needed = float(attrs.get("steady_strain_needed", float("nan")))
    reached = io.stored_strain(attrs)
    if math.isfinite(needed) and reached is not None and needed > reached:
        return (f"shear to strain {needed:.3g} ({needed - reached:.2g} more) for a steady "
                "state (set loading.strain; `run` continues it)")
    return str(attrs.get("steady_reason", ""))


def _longer(entry: RunEntry, attrs: dict) -> list[str]:
    """A note when the finished run went further than the campaign asks now (its
    loading.strain was lowered): the longer run is kept, and used whole."""
    have = io.stored_strain(attrs)
    want = entry.config.loading.strain
    if have is None or have <= want + 1e-9:
        return []
    return [(f"kept at strain {have:g}, more than loading.strain = {want:g} asks (its "
             "samples and steady window are those of the longer run)")]


def _attempt(paths: RunPaths) -> list[str]:
    """A note on the last attempt that did not replace the finished dataset, if any."""
    if not paths.attempt.exists():
        return []
    try:
        attrs = io.read_attrs(paths.attempt)
    except files.CorruptFile:
        return [f"an attempt to continue it left {paths.attempt}"]
    why = str(attrs.get("error", "")) or "it reached less strain"
    return [f"kept: the last attempt to continue it ({paths.attempt}) failed: {why}"
            if attrs.get("status") == "failed" else
            f"kept: the last attempt ({paths.attempt}) was not used: {why}"]


def _still_to_do(entry: RunEntry, attrs: dict) -> str:
    """What a finished run lacks for the requested configuration ('' if nothing): a longer
    strain, or another steady-window start (the two settings of config.NOT_IDENTITY that
    change its dataset). `run` continues it from its final state."""
    try:
        stored = RunConfig.model_validate_json(attrs["config"])
    except (KeyError, ValueError):
        return ""  # a dataset of another version: it stands as it is
    want, have = entry.config, stored
    start = "from the start (no final state kept)"
    if entry.paths.final_state.exists():
        try:
            files.check_npz(entry.paths.final_state)
            files.npz_identity(entry.paths.final_state, entry.run_id, files.CHECKPOINT_FORMAT, "run")
            start = "from its final state"
        except files.CorruptFile as exc:
            start = f"from the start ({exc}: `run` moves it aside)"
        except PermissionError:
            start = f"from the start? ({files.not_permitted(entry.paths.final_state)})"
    if want.loading.strain > have.loading.strain + 1e-9:
        return (f"extends from strain {have.loading.strain:g} to {want.loading.strain:g}, "
                f"{start}")
    if (want.output.steady_min_strain != have.output.steady_min_strain
            and (start == "from its final state"
                 or want.loading.strain >= have.loading.strain - 1e-9)):
        # (from the start to a shorter strain would not replace the longer run: it stands)
        return (f"re-analysed with output.steady_min_strain = "
                f"{want.output.steady_min_strain:g}, {start}")
    return ""


def _progress(paths: RunPaths, pid: int) -> str:
    """The strain a running run reached, from its status file (if it is the holder's)."""
    try:
        info = json.loads(paths.status.read_text())
        if int(info.get("pid", pid)) == pid:
            return f"strain {info['strain']:.3f}/{info['target']:g}"
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return "preparing"


def set_aside_unreadable(out_dir: Path, log: Callable[[str], None] | None = None,
                         ) -> list[Path]:
    """Move every unreadable dataset in DIR/runs aside (<name>.corrupt), each under its
    run's claim (a run being written is left alone), so that collect and report see the
    readable ones and `run` recomputes the others; returns the files moved. In a folder
    that is not a suspsim output folder (suspsim_folder) nothing is moved nor made: the
    unreadable files are named and skipped."""
    log = log or (lambda msg: None)
    moved = []
    unreadable = []
    for path in sorted(runs_dir(out_dir).glob("*.nc")):
        try:
            io.read_attrs(path)
            continue
        except FileNotFoundError:
            continue
        except PermissionError:
            log(f"warning: {files.not_permitted(path)}, skipped")
            continue
        except files.CorruptFile as exc:
            unreadable.append((path, str(exc)))
    if unreadable and not suspsim_folder(out_dir):
        for path, reason in unreadable:
            log(f"warning: {reason}: skipped, not moved ({out_dir} does not look like a "
                "suspsim output folder: no run there has a readable dataset)")
        return moved
    for path, reason in unreadable:
        claim = Lease(RunPaths(Path(out_dir), path.stem).lease)
        try:
            if claim.try_acquire() is not None:
                log(f"warning: {reason}; its run is being computed: left in place, skipped")
                continue
            target = _set_aside(path)
        except OSError as exc:
            log(f"warning: {reason}; cannot move it aside ({exc}): skipped")
            continue
        finally:
            claim.release()
        if target is not None:
            log(f"warning: {reason}: moved aside to {target}; `suspsim run` recomputes it")
            moved.append(target)
    return moved


def suspsim_folder(out_dir: Path) -> bool:
    """Whether `out_dir` is a suspsim output folder, into which collect and report may
    write (move unreadable datasets aside, take claims): `run` made it (its leases/ or
    status/ folder is there), or a file of its runs/ reads as a run dataset."""
    out_dir = Path(out_dir)
    if (out_dir / "leases").is_dir() or (out_dir / "status").is_dir():
        return True
    for path in runs_dir(out_dir).glob("*.nc"):
        try:
            if "run_id" in io.read_attrs(path):
                return True
        except (OSError, files.CorruptFile):
            continue
    return False


def _set_aside(path: Path) -> Path | None:
    """Quarantine `path` if it is (still) unreadable, under a claim held by the caller."""
    try:
        io.read_attrs(path)
        return None  # replaced by a good one meanwhile
    except (FileNotFoundError, PermissionError):
        return None
    except files.CorruptFile:
        return files.quarantine(path)


# -- running ---------------------------------------------------------------------------
_STOP = None  # in pool workers: the campaign's stop event (set by _worker_init)
_MESSAGES = None  # in pool workers: the queue of log messages to the parent (_worker_init)


def run_entry(entry: RunEntry, campaign: str, checkpoint_every: float, threads: int = 1,
              log: Callable[[str], None] | None = None,
              on_progress: Callable[[dict], None] | None = None,
              command_line: str | None = None) -> Outcome:
    """Claim and run one entry on `threads` numba threads; failures are returned, not
    raised (for pools and Dask). A run another live process holds is skipped; so is one
    that was finished meanwhile. Messages go to `log` (default: the parent's queue in a
    pool worker, else stderr); `on_progress` receives the run's live figures at every
    sample (progress.Progress). The run itself writes no progress line: the campaign's
    parent process shows the runs (progress.CampaignProgress). `command_line`: the one the
    run's files record (a Dask task: its client's), default this process's."""
    with provenance.recorded_command_line(command_line):
        return _run_entry(entry, campaign, checkpoint_every, threads, log or _stderr,
                          on_progress)


def _run_entry(entry, campaign, checkpoint_every, threads, log, on_progress) -> Outcome:
    global _RUNNING
    if _STOP is not None and _STOP.is_set():
        return Outcome(entry.task, "interrupted", message="not started: the campaign stops")
    claim = Lease(entry.paths.lease)
    try:
        holder = claim.try_acquire()
    except OSError as exc:
        return Outcome(entry.task, "failed", message=f"cannot claim the run: {exc}",
                       recorded=False)
    if holder is not None:
        return Outcome(entry.task, "skipped", message=f"held by {holder.describe()}")
    try:
        if claim.took_over is not None:
            log(f"task {entry.task} ({entry.run_id}): taking over from "
                f"{claim.took_over.describe()}, which stopped")
        p = entry.paths  # under the claim, no write of these is under way: clear the rest
        removed = files.remove_temporaries((p.dataset, p.checkpoint, p.final_state, p.attempt,
                                         p.status))
        if removed:
            log(f"task {entry.task} ({entry.run_id}): removed {removed} temporary file(s) "
                "left by an interrupted write")
        if entry.paths.dataset.exists():
            try:
                attrs = io.read_attrs(entry.paths.dataset)
                io.check_run_dataset(attrs, entry.paths.dataset)
                st = str(attrs.get("status", "failed"))
            except PermissionError:  # another user's result, maybe fine: not replaced
                return Outcome(entry.task, "failed", message=files.not_permitted(
                    entry.paths.dataset), recorded=False)
            except files.CorruptFile as exc:  # unreadable, or another run's (ForeignFile)
                moved = files.quarantine(entry.paths.dataset, exc)
                log(f"task {entry.task} ({entry.run_id}): {exc}: moved aside to {moved}; "
                    "computing the run again")
            else:
                if status(entry)[0] in FINISHED:  # by another process, since we looked
                    return Outcome(entry.task, "skipped", message=f"{st} by another process")
        # here, in the thread that runs the kernels: the serial path, a pool worker or a
        # Dask task (the count is per Python thread); 1 = the serial kernels
        set_threads(threads)
        _RUNNING = True
        try:
            result = execute(
                entry.spec, entry.out_dir, campaign=campaign, labels=entry.labels,
                task=entry.task, log=log, progress_label=None, on_progress=on_progress,
                checkpoint_every=checkpoint_every,
            )
        finally:
            _RUNNING = False
    except Interrupted as exc:
        return Outcome(entry.task, "interrupted", message=str(exc))
    except RunFailed as exc:
        return Outcome(entry.task, "failed", message=str(exc), recorded=exc.recorded)
    except Exception as exc:  # noqa: BLE001 - one bad run must not stop the campaign
        return Outcome(entry.task, "failed", message=f"{type(exc).__name__}: {exc}",
                       recorded=entry.paths.dataset.exists())
    finally:
        claim.release()
    return Outcome(entry.task, result.status, steady=result.steady, message=result.reason)


def _stderr(msg: str) -> None:
    if _MESSAGES is not None:  # a pool worker: the parent prints it, above its display
        with contextlib.suppress(Exception):  # a message must never fail a run
            _MESSAGES.put(msg)
            return
    print(msg, file=sys.stderr, flush=True)


_RUNNING = False  # in pool workers: a run is being computed (the orphan watch reads it)
ORPHAN_POLL = 1.0  # s between a worker's looks whether its parent is still there


def _watch_parent(parent: int) -> None:
    """In a pool worker (a daemon thread): once the parent is gone (SIGKILL: it never
    told the worker to stop, and the pool's queues lead nowhere), stop the running run as
    SIGTERM would (checkpoint, then stop) and exit; an idle worker exits at once."""
    asked = False
    while True:
        time.sleep(ORPHAN_POLL)
        if os.getppid() == parent:
            continue
        if not _RUNNING:
            os._exit(0)  # nothing of ours to finish: no queue to report to
        if not asked:
            asked = True
            with contextlib.suppress(OSError):  # the run's handler: checkpoint and stop
                os.kill(os.getpid(), signal.SIGTERM)


def _worker_init(stop, messages=None) -> None:
    global _STOP, _MESSAGES
    _STOP = stop  # runs queued before a stop request must not start
    _MESSAGES = messages
    threading.Thread(target=_watch_parent, args=(os.getppid(),), name="orphan watch",
                     daemon=True).start()
    # (the worker's numba threads are set by run_entry, as for every run: --threads, 1 by
    # default since the workers already fill the cores; not through the NUMBA_NUM_THREADS
    # variable: numba refuses a change of it once its threads exist)
    # idle workers ignore both signals: the parent cancels what has not started and
    # forwards SIGTERM; a worker running a run handles it there (checkpoint, then stop)
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def run_campaign(
    campaign: Campaign, out_dir: Path, task: int | None = None, workers: int = 1,
    executor: str = "local", scheduler: str | None = None, checkpoint_every: float = 300.0,
    log: Callable[[str], None] | None = None,
    on_outcome: Callable[[RunEntry, Outcome], None] | None = None, threads: int = 1,
    progress: CampaignProgress | None = None, command_line: str | None = None,
    stop: StopFlag | None = None, extend_to: float | None = None,
) -> list[Outcome]:
    """Run every run that is not done (or only `task`). Runs go one after the other,
    over `workers` processes, or to the Dask scheduler at `scheduler`
    (executor = 'dask'), each on `threads` numba threads; to a pool or Dask the dearest
    first (expected_cost). `progress` (default: none) is
    told the runs to do, their starts, live figures and outcomes, and prints the runs' own
    messages (without it they go to stderr); give its `log` as `log` to have the
    campaign's messages printed above its terminal display too. `stop` (set by the
    caller's signal handler): when it is set between two runs, the next one does not start
    (its outcome is 'interrupted'). Returns the outcomes of the runs
    that were started or skipped because another process holds them. With `task`, that
    run alone is built (the campaign may have been loaded without expanding it), and the
    results of earlier ids are not looked for (adopt_renamed). Raises CampaignError,
    before anything runs, when a run's cell cannot be built (InfeasibleRuns) or out_dir
    cannot be written (OutputNotWritable), and ValueError for a thread count numba cannot
    give here (local executor; a Dask worker that cannot fails the run). With Dask, a
    relative out_dir is the client's (made absolute here: the workers run elsewhere), and
    the runs record `command_line` (default: this process's). `extend_to`: the runs whose
    loading.strain is smaller shear to this strain instead (extended: see `extended`)."""
    log = log or (lambda msg: None)
    if executor == "dask":
        out_dir = Path(out_dir).absolute()
        command_line = command_line or provenance.command_line()
    # the runs' own messages (compaction, resumption, ...): through the display, if any,
    # else on stderr, from this process and from the pool's workers alike
    run_log = _stderr if progress is None else progress.log
    progress = progress or NullProgress()
    if executor != "dask":
        check_threads(threads, workers, log)
    if task is not None:  # a job-array task costs what its run costs: it alone is built
        try:
            p = campaign.planned(task)  # IndexError when out of range
        except ValueError as exc:  # its configuration does not build
            raise InfeasibleRuns(f"invalid configuration: {exc}") from None
        items = [RunEntry(task, p.config, p.labels, Path(out_dir))]
    else:
        items = entries(campaign, out_dir)
    if extend_to is not None:
        items = [extended(e, extend_to) for e in items]
    problems = infeasible(items)
    if problems:
        raise InfeasibleRuns("cannot build " + "; ".join(problems))
    try:
        check_writable(out_dir)
    except OSError as exc:
        raise OutputNotWritable(f"output folder: {exc}") from None
    if task is None:  # (a task alone does not look through every dataset of the folder)
        adopt_renamed(items, log)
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
        progress.finished(e.task, outcome.status)
        if outcome.status == "skipped":
            log(f"task {e.task} ({e.run_id}): skipped: {outcome.message}")
        elif outcome.status in FINISHED:
            mu, phi = outcome.steady["mu"], outcome.steady["phi"]
            # an unsteady run's reason comes once, in the command's warning at the end
            log(f"task {e.task} ({e.run_id}): {outcome.status}, mu = {pm(*mu)}, "
                f"phi = {pm(*phi)}" + (" (no steady state: see the warning)"
                                       if outcome.status == "unsteady" else ""))
        else:
            log(f"task {e.task} ({e.run_id}): {outcome.status.upper()}: {outcome.message}")
        if on_outcome:
            on_outcome(e, outcome)

    if not todo:
        return []
    rows = [RunRow(e.task, e.run_id, k + 1, e.paths.status, e.paths.lease)
            for k, e in enumerate(todo)]
    if executor == "dask":
        return _run_dask(todo, campaign.name, scheduler, checkpoint_every, report, threads,
                         progress, rows, command_line, stop)
    if workers > 1 and len(todo) > 1:
        return _run_pool(todo, campaign.name, workers, checkpoint_every, report, threads,
                         progress, rows, run_log)
    outcomes = []
    progress.begin(rows)
    try:
        for e in todo:
            if stop is not None and stop.requested:  # a signal between two runs
                outcomes.append(Outcome(e.task, "interrupted",
                                        message="not started: stopped on request"))
                break
            progress.started(e.task)
            # the run's figures come straight from its samples, in this thread: no polling
            outcome = run_entry(e, campaign.name, checkpoint_every, threads=threads,
                                log=run_log,
                                on_progress=lambda info, task=e.task: progress.update(task, info))
            outcomes.append(outcome)
            report(outcome)
            if outcome.status == "interrupted":
                break
    finally:
        progress.close()
    return outcomes


# the cost of a step relative to a lubricated one at N = 1000 (docs/performance.md, "What a
# shipped campaign costs": a coupled run at I_v = 0.02 took 2.3 times the lubricated one; a
# dry step is about a tenth of a lubricated one, "Against YADE")
COUPLED_STEP_COST, DRY_STEP_COST = 2.3, 0.1


def expected_cost(entry: RunEntry) -> float:
    """A run's cost in arbitrary units, to start the dearest first: N × the shear time
    strain / γ̇ [s] (the steps at a dt that depends little on the run), times the relative
    cost of its steps (dry, lubricated, coupled)."""
    cfg = entry.config
    rates = cfg.rates()
    step = (DRY_STEP_COST if rates.viscosity == 0 else
            COUPLED_STEP_COST if cfg.hydrodynamics.pore_pressure else 1.0)
    return cfg.geometry.n_particles * cfg.loading.strain / rates.shear_rate * step


def check_threads(threads: int, workers: int, log: Callable[[str], None]) -> None:
    """ValueError if numba cannot run `threads` threads in this process (or its
    NUMBA_NUM_THREADS is refused: numba_env.numba_threads_problem); a warning through `log`
    when threads × workers exceeds the cores available to it."""
    problem = numba_threads_problem()
    if problem:
        raise ValueError(problem)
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


def _run_pool(todo, name, workers, checkpoint_every, report, threads, progress, rows,
              log) -> list[Outcome]:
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
    messages = ctx.SimpleQueue()  # the workers' log messages, printed here

    def drain() -> None:
        while not messages.empty():
            log(messages.get())

    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                             initargs=(stop, messages)) as pool:
        # the dearest runs first, so that the last ones to start are short and the workers
        # finish together (a sub-campaign whose coupled run started last ran it alone)
        futures = {pool.submit(run_entry, e, name, checkpoint_every, threads): e.task
                   for e in sorted(todo, key=expected_cost, reverse=True)}
        # the display starts after the workers were forked (on the first submit): they
        # must not inherit its thread nor its hold on stderr
        forward = _forward_signals(pool, list(futures), stop)
        progress.begin(rows)
        try:
            pending = set(futures)
            while pending:
                finished = [f for f in pending if f.done()]
                drain()
                for f in finished:
                    pending.discard(f)
                    if f.cancelled():
                        continue
                    outcome = f.result()
                    if outcome.message.startswith("not started"):
                        continue
                    outcomes.append(outcome)
                    report(outcome)
                # running(): handed to a worker (or its one-deep queue): their live files
                progress.poll(futures[f] for f in pending if f.running())
                time.sleep(0.5)
            drain()
        finally:
            forward.restore()
            progress.close()
    return outcomes


def _run_dask(todo, name, scheduler, checkpoint_every, report, threads, progress,
              rows, command_line, stop=None) -> list[Outcome]:
    try:
        from distributed import Client
    except ImportError:
        raise RuntimeError(
            "--executor dask needs the 'distributed' package: pip install 'suspsim[dask]'"
        ) from None
    if not scheduler:
        raise ValueError("--executor dask needs --scheduler ADDRESS of a running scheduler")
    outcomes = []
    try:
        client = Client(scheduler)
    except OSError as exc:  # nothing listens there, or not a scheduler
        raise CampaignError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there "
                            f"({exc})") from None
    with client:
        futures = {client.submit(run_entry, e, name, checkpoint_every, threads,
                                 command_line=command_line, pure=False,
                                 key=f"suspsim-{e.run_id}"): e.task
                   for e in sorted(todo, key=expected_cost, reverse=True)}  # dearest first
        progress.begin(rows)
        try:
            # outcomes from the futures; the running runs' figures from their live files
            # when the workers share the output folder (if not, the display has only the
            # outcomes)
            pending = dict(futures)
            while pending:
                if stop is not None and stop.requested:  # a signal to this client
                    client.cancel(list(pending))
                    outcomes += [Outcome(t, "interrupted", message="cancelled: stopped on "
                                         "request") for t in pending.values()]
                    break
                for f in [f for f in pending if f.done()]:
                    del pending[f]
                    outcomes.append(f.result())
                    report(outcomes[-1])
                progress.poll(pending.values())
                if pending:
                    time.sleep(0.5)
        finally:
            progress.close()
    return outcomes


class _forward_signals:
    """While a pool runs, the STOP_SIGNALS to this process cancel the runs not started yet
    and go on to the workers, whose running runs checkpoint and stop; the campaign then
    returns their 'interrupted' outcomes."""

    def __init__(self, pool: ProcessPoolExecutor, futures, stop):
        self.pool = pool
        self.futures = futures
        self.stop = stop
        self.previous = {}
        for sig in STOP_SIGNALS:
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
