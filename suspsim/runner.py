"""The life of one run: prepared packing → shear at constant normal stress (checkpointed,
stoppable by signals) → steady state → run dataset, written atomically."""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import files, io, packings, provenance, vtk
from . import microstructure as micro
from . import observables as obs
from .analysis import bulk
from .engine import Simulation
from .layout import RunPaths
from .progress import Progress
from .recorder import Recorder
from .schema import MICRO_FIELD, PROFILE_FIELD, PROFILE_SUMS, PROFILE_TAU_SHARES, steady_names
from .spec import RunSpec, build_simulation
from .state import BOTTOM, FREE, TOP
from .steady import SteadyResult, assess, series_stats
from .threads import kernel_threads


class DivergenceError(RuntimeError):
    """The simulation left the physically meaningful range (NaN, deep overlaps, spheres
    out of the cell)."""


class Interrupted(Exception):
    """The run was asked to stop (STOP_SIGNALS); its checkpoint has been written."""


# the signals that ask a run to checkpoint and stop: SIGTERM (batch systems, kill), SIGINT
# (Ctrl-C), SIGHUP (the terminal or ssh session went away) and SIGUSR1 (what SLURM's
# --signal=USR1@T and other schedulers send some time before a job's limit); left to their
# default action they would end the process without a checkpoint
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP",
                                                        "SIGUSR1") if hasattr(signal, name))


class RunFailed(RuntimeError):
    """A run stopped with an error; its dataset (status 'failed') records why when
    `recorded` is true (it is false when the dataset itself could not be written)."""

    def __init__(self, message: str, recorded: bool = True):
        super().__init__(message)
        self.recorded = recorded


@dataclass(frozen=True)
class RunResult:
    """How a run ended: status 'done' or 'unsteady' (finished without a steady state:
    reason says why), its dataset, and the steady means and errors {name: (mean, err)}."""

    path: Path
    status: str
    reason: str
    steady: dict[str, tuple[float, float]]
    note: str = ""  # why the dataset of this attempt did not replace a finished one


@dataclass
class StopFlag:
    """Set asynchronously (signal handler) to ask a running shear to checkpoint and stop."""

    requested: bool = False


class ShearRun:
    """The shear phase of one run: a Simulation, its Recorder and the next sample mark;
    resumable from a checkpoint (engine state + recorded samples)."""

    def __init__(self, spec: RunSpec, packing: packings.Packing):
        out = spec.output
        self.spec = spec
        self.packing = packing
        self.sim = build_simulation(spec, packing.state(spec.density))
        self.recorder = Recorder(
            viscosity=spec.viscosity, density=spec.density, mean_diameter=spec.mean_diameter,
            band=out.bulk_band, bins=out.profile_bins, micro_bins=out.microstructure_bins,
        )
        self.next_mark = 0.0
        self.final_state: dict[str, np.ndarray] | None = None  # checkpoint before the end
        self.vtk_dir: Path | None = None  # VTK snapshots go here when set
        self.n_snapshots = 0
        self.next_snapshot = 0.0
        self.last_snapshot_strain = -math.inf
        self.finished = False  # the shear reached spec.strain (kept in checkpoints)
        self.needs_forces = False  # restored at its end: forces not evaluated since
        self.wall_time_before = 0.0  # s of shear wall time of the earlier invocations
        self.warn: Callable[[str], None] = lambda msg: None  # non-fatal problems go here
        self.threads_before = 0  # numba threads of the part restored from (0: none, unknown)
        self.started_at: float | None = None  # time.monotonic() when this one began

    def warn_threads(self, log: Callable[[str], None]) -> None:
        """Warn when the part restored from ran on another thread count than this one:
        the results are then not bit-identical to a run made on one thread count."""
        now = kernel_threads()
        if self.threads_before and self.threads_before != now:
            log(f"{self.spec.run_id}: warning: resumed on {now} thread(s), its earlier part ran "
                f"on {self.threads_before}: the results are bit-identical only for one thread "
                f"count (use --threads {self.threads_before} to keep them so)")

    def wall_time(self) -> float:
        """Wall time [s] of the shear so far, over every invocation (checkpoints keep it)."""
        now = 0.0 if self.started_at is None else time.monotonic() - self.started_at
        return self.wall_time_before + now

    def write_snapshot(self) -> None:
        """VTK files of the spheres, the interaction network (contacts, lubrication) with
        the forces of the current positions and the cell box with its plates, numbered
        n_snapshots; vtk.write_snapshot then lists 0..n_snapshots in the folder's .pvd
        collections (so a resumed run drops the snapshots after its checkpoint)."""
        sim, s = self.sim, self.sim.state
        pairs = {name: (p.i, p.j, p.total) for name, p in sim.pair_forces().items()}
        vtk.write_snapshot(
            self.vtk_dir, self.n_snapshots, x=s.x, v=s.v, omega=s.omega,
            radius=s.radius, group=s.group, force=sim.force, torque=sim.torque,
            length=s.length, width=s.width, height=s.height, pairs=pairs, time=s.strain,
            simulated_time=s.time,
        )
        self.n_snapshots += 1
        self.last_snapshot_strain = s.strain

    def _try_snapshot(self) -> None:
        """write_snapshot, a failure of which (a full disk, a read-only folder) is a
        warning: the VTK files are pictures of the run, not its result."""
        try:
            self.write_snapshot()
        except Exception as exc:  # noqa: BLE001 - whatever the VTK layer raises
            self.warn(f"{self.spec.run_id}: warning: VTK snapshot {self.n_snapshots} at "
                      f"strain {self.sim.state.strain:.4g} not written ({_reason(exc)}); "
                      "the shear goes on")

    def run(
        self, progress: Progress | None = None, stop: StopFlag | None = None,
        checkpoint: Callable[[ShearRun], None] | None = None, checkpoint_every: float = 300.0,
    ) -> None:
        """Shear to spec.strain. Every `checkpoint_every` s of wall time, and when `stop` is
        requested, calls `checkpoint(self)`; on a stop request then raises Interrupted.
        Raises DivergenceError when a sample fails the sanity checks. Returns at once when
        the shear has finished (restored from the final checkpoint)."""
        if self.started_at is None:
            self.started_at = time.monotonic()
        if self.finished:
            return
        sim, state, rec = self.sim, self.sim.state, self.recorder
        interval, target = self.spec.output.record_interval, self.spec.strain
        every = self.spec.output.snapshot_interval
        stop = stop or StopFlag()
        last_checkpoint = time.monotonic()
        due = False
        while True:
            # checkpoints are taken here, before the force evaluation, because evaluating
            # forces advances the pair histories (tangential springs, Maxwell forces)
            if stop.requested or due:
                if checkpoint is not None:
                    checkpoint(self)
                    last_checkpoint = time.monotonic()
                if stop.requested:
                    raise Interrupted(f"stopped at strain {state.strain:.4g}")
                due = False
            if (state.strain >= target - 1e-12 and state.strain >= self.next_mark - 1e-12):
                # the state before the last sample: what a run to a longer strain is in
                # here, so that extending this run continues it bit for bit
                self.final_state = self.checkpoint()
            sim.compute_forces()
            if state.strain >= self.next_mark - 1e-12:
                rec.sample(sim)
                check_sanity(sim, self.spec.max_overlap)
                self.next_mark += interval
                if (self.vtk_dir is not None and every is not None
                        and state.strain >= self.next_snapshot - 1e-12):
                    self._try_snapshot()
                    self.next_snapshot += every
                if progress is not None:
                    progress.update(state.strain, sim.n_steps)
                if state.strain >= target - 1e-12:
                    self.finished = True
                    return
                due = time.monotonic() - last_checkpoint > checkpoint_every
            sim.advance()

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Everything to continue bit for bit (engine state, sample mark, snapshots,
        samples), with the run's identity (files.identity_entries: its run id and
        files.CHECKPOINT_FORMAT) and the shear wall time so far."""
        snap = self.sim.checkpoint()
        snap.update(files.identity_entries(self.spec.run_id, files.CHECKPOINT_FORMAT))
        snap["run/wall_time_shear"] = np.asarray(self.wall_time())
        snap["run/threads"] = np.asarray(kernel_threads())  # what the samples so far ran on
        snap["run/next_mark"] = np.asarray(self.next_mark)
        snap["run/n_snapshots"] = np.asarray(self.n_snapshots)
        snap["run/next_snapshot"] = np.asarray(self.next_snapshot)
        snap["run/last_snapshot_strain"] = np.asarray(self.last_snapshot_strain)
        snap["run/finished"] = np.asarray(self.finished)
        for name, values in self.recorder.data.items():
            snap[f"rec/{name}"] = np.asarray(values)
        return snap

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self.sim.restore({k: v for k, v in snap.items() if not k.startswith(("run/", "rec/"))})
        self.next_mark = float(snap["run/next_mark"])
        self.n_snapshots = int(snap.get("run/n_snapshots", 0))
        self.next_snapshot = float(snap.get("run/next_snapshot", 0.0))
        self.last_snapshot_strain = float(snap.get("run/last_snapshot_strain", -math.inf))
        self.finished = bool(snap.get("run/finished", False))
        self.needs_forces = self.finished
        # unknown in checkpoints of an earlier format: this invocation's part only
        self.wall_time_before = float(snap.get("run/wall_time_shear", 0.0))
        self.threads_before = int(snap.get("run/threads", 0))  # 0: not recorded
        self.started_at = None
        self.recorder.data = {
            k[4:]: list(v) for k, v in snap.items() if k.startswith("rec/")
        }

    def check(self, snap: dict[str, np.ndarray], path: Path) -> None:
        """files.ForeignFile (naming `path`) unless the checkpoint `snap` is this run's: its
        identity entries, or, for one written before checkpoints carried them, its spheres
        (the radii of this run's packing, in its order)."""
        if files.check_identity(snap, path, self.spec.run_id, files.CHECKPOINT_FORMAT, "run"):
            return
        radius = snap.get("state/radius")
        if radius is None or not np.array_equal(radius, self.packing.radius):
            raise files.ForeignFile(path, "is a checkpoint of another packing than this run's "
                                 "(its spheres differ)")


def shear(spec: RunSpec, packing: packings.Packing, progress: Progress | None = None,
          ) -> tuple[dict[str, np.ndarray], Simulation]:
    """Shear the packing to spec.strain; returns the samples and the simulation."""
    run = ShearRun(spec, packing)
    run.run(progress)
    return run.recorder.arrays(), run.sim


def check_sanity(sim: Simulation, max_overlap: float) -> None:
    """Raise DivergenceError for non-finite values, a sphere through a plate, or an
    overlap beyond max_overlap times the smaller radius of a pair."""
    s = sim.state
    if not (np.isfinite(s.height) and np.isfinite(s.x).all() and np.isfinite(s.v).all()):
        raise DivergenceError(f"non-finite positions or velocities at strain {s.strain:.4g}")
    free = s.group == FREE
    y = s.x[free, 1]
    if free.any() and (y.min() < 0.0 or y.max() > s.height):
        raise DivergenceError(f"a sphere left the cell through a plate at strain {s.strain:.4g}")
    worst = sim.contacts.max_overlap(s)
    if worst > max_overlap:
        raise DivergenceError(
            f"overlap of {worst:.3g} times the smaller radius at strain {s.strain:.4g} "
            f"(numerics.max_overlap = {max_overlap:g}): the time step is too large or the "
            "spheres too soft for this load (a stiffer contact, material.stiffness or "
            "material.stiffness_per_pressure, keeps the force chains shallower; the recorded "
            "overlap_max shows how the overlap grew)"
        )


def steady_state(spec: RunSpec, samples: dict[str, np.ndarray]) -> SteadyResult:
    """The steady window of mu and phi after output.steady_min_strain, the means, errors
    and effective sample counts of every steady field and stress share over it, and
    whether the run reached a steady state (steady.assess says why not)."""
    return assess(samples["strain"], {k: samples[k] for k in steady_names(samples)},
                  spec.output.steady_min_strain, tested=("mu", "phi"))


@contextmanager
def stop_on_signals(flag: StopFlag, restore: bool = True):
    """Within the block, the STOP_SIGNALS set `flag` instead of ending the process (in
    the main thread only; elsewhere signals keep their handlers). restore false: the
    handlers stay after the block (a command line that stops on request: a second signal
    while it exits must not kill it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(signum, frame):
        flag.requested = True

    for sig in STOP_SIGNALS:
        previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in previous.items():
            if restore:
                signal.signal(sig, h)


def execute(
    spec: RunSpec, out_dir: Path, campaign: str = "", log: Callable[[str], None] | None = None,
    progress_label: str | None = "", checkpoint_every: float = 300.0,
    labels: dict | None = None, task: int = -1,
    on_progress: Callable[[dict], None] | None = None,
) -> RunResult:
    """Prepare (or reuse) the packing, shear (from the run's checkpoint if there is one),
    and write the run dataset atomically (file layout: layout.RunPaths).

    Checkpoints are written every `checkpoint_every` s of wall time, on STOP_SIGNALS
    (then Interrupted is raised) and at the end of the shear; the checkpoint is removed
    once the dataset of a finished run is written, so a failed final write loses nothing
    (the next attempt resumes from the final checkpoint and only writes). A signal during
    the preparation stops it within a time step (Interrupted; it is redone next time).
    While it shears, the run's status file tells its strain, and `on_progress` (if given)
    receives the same figures at every sample (progress.Progress). progress_label None: no
    progress line on the terminal; labels, task: campaign labels for the dataset. A run
    that fails, in the preparation or in the shear (a divergence, a full disk, ...), writes
    a dataset with status 'failed', the reason and the samples up to the failure, keeps
    its last checkpoint for the retry, and raises RunFailed. An unreadable checkpoint is
    moved aside (.corrupt) and the shear starts again. A run without a steady state (too short, still
    drifting, too few effective samples) ends with status 'unsteady' and the reason."""
    log = log or (lambda msg: None)
    paths = RunPaths(Path(out_dir), spec.run_id)
    flag = StopFlag()
    # a finished dataset of this run (an extension or re-analysis is under way): it is
    # never replaced by a failed attempt nor by one that reached less strain
    kept = finished_strain(paths.dataset)
    meta = {"campaign": campaign, "labels": labels, "task": task}
    # signals are caught from the preparation to the final write: one during the
    # preparation stops it; one during the shear checkpoints and stops; one after the
    # shear lets the dataset be written, then stops the campaign
    with stop_on_signals(flag):
        t0 = time.monotonic()
        started = provenance.now()
        try:
            packing = packings.prepare(spec, paths.packings, log=_tagged(log, spec, task),
                                    stop=lambda: flag.requested)
            run, started = _start(spec, packing, paths, log, started)
        except packings.Stopped as exc:
            raise Interrupted(f"{spec.run_id}: {exc} during the preparation, which is redone "
                              "next time") from None
        except Exception as exc:  # noqa: BLE001 - every failure is recorded, not raised raw
            error = f"preparation failed: {_reason(exc)}"
            timing = {"wall_time_preparation": time.monotonic() - t0, "wall_time_shear": 0.0,
                      "start_time": started}
            recorded, note = _write_failure(spec, paths, error, timing, meta, log, kept)
            raise RunFailed(f"{spec.run_id}: {error}{note}", recorded) from None
        run.warn = log
        t1 = time.monotonic()
        progress = Progress(spec.strain, label=progress_label or "", live=paths.status,
                            show=progress_label is not None, on_update=on_progress)
        error = None
        try:
            run.run(progress, stop=flag, checkpoint_every=checkpoint_every,
                    checkpoint=lambda r: files.write_checkpoint(
                        {**r.checkpoint(), START_KEY: np.asarray(started)}, paths.checkpoint))
        except DivergenceError as exc:
            error = str(exc)
        except Interrupted:
            raise  # checkpointed: not a failure
        except Exception as exc:  # noqa: BLE001 - a full disk, a solver failure, ...
            error = f"shear failed at strain {run.sim.state.strain:.4g}: {_reason(exc)}"
        finally:
            progress.close()
        timing = {"wall_time_preparation": t1 - t0, "wall_time_shear": run.wall_time(),
                  "start_time": started}
        if error is None:
            shorter = kept is not None and run.sim.state.strain < kept - 1e-9
            _finish(run, paths, log, started, keep_final=not shorter)
        try:
            result = _write_dataset(spec, run, packing, paths, error, timing, meta, kept)
        except files.WriteError as exc:
            kept = (f"; its checkpoint {paths.checkpoint} is kept: run again to "
                    + ("write the dataset" if error is None else "retry")
                    if paths.checkpoint.exists() else "")
            raise RunFailed(f"{spec.run_id}: {exc}{kept}", recorded=False) from None
    if error is not None:
        raise RunFailed(f"{spec.run_id}: {error}{result.note}")
    if result.note:
        log(f"{spec.run_id}: warning: {result.note.lstrip('; ')}")
    if flag.requested:
        raise Interrupted(f"stopped on request after {spec.run_id} was written")
    return result


START_KEY = "run/start_time"  # checkpoint entry: when the run's first part started
FINISHED = ("done", "unsteady")  # statuses of a finished run's dataset


def finished_strain(path: Path) -> float | None:
    """The loading.strain of the finished ('done' or 'unsteady') run dataset at `path`, or
    None when there is none (absent, unreadable, failed, of another run)."""
    try:
        attrs = io.read_attrs(path)
        io.check_run_dataset(attrs, path)
    except (OSError, files.CorruptFile):
        return None
    return io.stored_strain(attrs) if attrs.get("status") in FINISHED else None


def _kept_note(paths: RunPaths, kept: float, why: str) -> str:
    return (f"; its finished dataset {paths.dataset} (to strain {kept:g}) is kept, {why}; "
            f"this attempt's dataset is {paths.attempt}")


def _kept_result(paths: RunPaths, note: str) -> RunResult:
    """The RunResult of the finished dataset kept in place of an attempt (note: why)."""
    ds = io.read_run(paths.dataset)
    steady = {str(v)[: -len("_steady")]: (float(ds[v]), float(ds[f"{v}_err"]))
              for v in ds.data_vars if str(v).endswith("_steady") and f"{v}_err" in ds}
    return RunResult(paths.dataset, str(ds.attrs["status"]),
                     str(ds.attrs.get("steady_reason", "")), steady, note)


def profile_errors(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Standard errors [bins] of the gap profiles of obs.steady_profiles, from the
    per-sample rows [samples, len(PROFILE_SUMS), bins] of the steady window: the error of
    the window mean of each bin's per-sample value (velocities: the sample's Σ m v / Σ m;
    samples without a sphere centre in the bin left out), sqrt(var g / n) with g the
    statistical inefficiency (steady.series_stats); NaN with fewer than two samples."""
    out = {}
    for name, series in _per_sample_profiles(rows).items():
        out[f"{name}_err"] = np.array([
            series_stats(series[:, b]).error if np.count_nonzero(np.isfinite(series[:, b])) > 1
            else np.nan for b in range(series.shape[1])])
    return out


def _per_sample_profiles(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Each sample's own profiles [samples, bins] by schema.PROFILES name, from the rows
    [samples, len(PROFILE_SUMS), bins]: velocities the sample's Σ m v / Σ m (NaN in a bin
    without a sphere centre), the solid fraction and the stress shares as recorded."""
    k = {name: j for j, name in enumerate(PROFILE_SUMS)}
    rows = np.asarray(rows, dtype=float)
    mass = np.where(rows[:, k["mass"]] > 0, rows[:, k["mass"]], np.nan)
    return {
        "profile_velocity": rows[:, k["momentum_x"]] / mass,
        "profile_velocity_scaled": rows[:, k["momentum_x_scaled"]] / mass,
        "profile_phi": rows[:, k["phi"]],
        **{f"profile_tau_{t}": rows[:, k[f"tau_{t}"]] for t in PROFILE_TAU_SHARES},
    }


def _bulk_slope(rows: np.ndarray, band: float) -> tuple[float, float] | None:
    """(mean, standard error) of the central slope of each sample's scaled velocity
    profile over the steady window (analysis.bulk.sample_slopes; rows as profile_errors
    takes them), the error from their time series (steady.series_stats); None with fewer
    than two samples that have a slope."""
    u = _per_sample_profiles(rows)["profile_velocity_scaled"]
    slopes = bulk.sample_slopes(bulk.profile_centres(u.shape[1]), u, bulk.band_window(band))
    slopes = slopes[np.isfinite(slopes)]
    if slopes.size < 2:
        return None
    stats = series_stats(slopes)
    return float(stats.mean), float(stats.error)


def _tagged(log: Callable[[str], None], spec: RunSpec, task: int) -> Callable[[str], None]:
    """`log` with each message prefixed by the time and the run it is about: the
    preparation's lines of several workers interleave."""
    who = f"task {task} ({spec.run_id})" if task >= 0 else spec.run_id
    return lambda msg: log(f"[{time.strftime('%H:%M:%S')}] {who}: {msg}")


def _reason(exc: BaseException) -> str:
    """An exception in one line: its message, prefixed by its type unless it is one of the
    run's own (whose messages are written to be read as they are)."""
    if isinstance(exc, (files.WriteError, files.CorruptFile, packings.PreparationError)):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def _new_run(spec: RunSpec, packing: packings.Packing, paths: RunPaths) -> ShearRun:
    """A ShearRun from the packing, writing its VTK files to paths.vtk if asked to."""
    run = ShearRun(spec, packing)
    if spec.output.snapshots:
        run.vtk_dir = paths.vtk
    return run


def _start(spec: RunSpec, packing: packings.Packing, paths: RunPaths, log, started: str,
           ) -> tuple[ShearRun, str]:
    """The run's ShearRun, restored from its checkpoint when there is a readable one (and
    the run's first start time: a resumed run started when its first part did); an
    unreadable one is moved aside (.corrupt) and the shear starts from the packing."""
    run = _new_run(spec, packing, paths)
    if not paths.checkpoint.exists():
        return _continued(run, paths, log), started
    try:
        snap = files.read_checkpoint(paths.checkpoint)
        run.check(snap, paths.checkpoint)
        run.restore(snap)
        started = str(snap.get(START_KEY, started))
    except PermissionError:
        raise  # another user's file: not ours to move aside
    except Exception as exc:  # noqa: BLE001 - unreadable, or not a checkpoint of this run
        reason = str(exc) if isinstance(exc, files.CorruptFile) else (
            f"{paths.checkpoint} does not fit this run ({type(exc).__name__}: {exc})")
        moved = files.quarantine(paths.checkpoint, exc)
        log(f"{spec.run_id}: {reason}: moved aside to {moved}; the shear starts again")
        return _new_run(spec, packing, paths), started  # a half-restored run is no start
    log(f"{spec.run_id}: resumed from its checkpoint at strain {run.sim.state.strain:.4g}"
        + (" (shear finished: writing its dataset)" if run.finished else ""))
    if not run.finished:
        run.warn_threads(log)
    return run, started


def _continued(run: ShearRun, paths: RunPaths, log) -> ShearRun:
    """A run whose earlier, shorter version finished: continued from that one's final
    state (the state before its last sample), which gives the samples of a run made
    straight to the longer strain, bit for bit; unchanged when there is none."""
    if not (paths.final_state.exists() and paths.dataset.exists()):
        return run
    try:
        snap = files.read_checkpoint(paths.final_state)
        run.check(snap, paths.final_state)
        run.restore(snap)
    except PermissionError:
        raise  # another user's file: not ours to move aside
    except Exception as exc:  # noqa: BLE001 - unreadable, or from another version
        moved = files.quarantine(paths.final_state, exc)
        log(f"{run.spec.run_id}: its final state cannot be used ({_reason(exc)}): moved "
            f"aside to {moved}; the shear starts again")
        return _new_run(run.spec, run.packing, paths)
    log(f"{run.spec.run_id}: continues from its final state at strain "
        f"{run.sim.state.strain:.4g}")
    run.warn_threads(log)
    return run


def _finish(run: ShearRun, paths: RunPaths, log, started: str, keep_final: bool = True,
            ) -> None:
    """After the shear: the final VTK snapshot (the final state, which the report
    pictures), the final state an extension continues from (unless keep_final is false:
    a finished run of more strain keeps its own), then the final checkpoint, which stays
    until the dataset is written. The final state goes before that checkpoint: a kill
    while it is written leaves the previous checkpoint, whose resumption makes it again
    (a finished checkpoint no longer has it to give). Each failing is logged, not fatal:
    the dataset matters most (a final state not written is tried again with it)."""
    if run.vtk_dir is not None and run.last_snapshot_strain < run.sim.state.strain:
        try:
            if run.needs_forces:
                run.sim.compute_forces()  # restored from a final checkpoint: no forces yet
            run.write_snapshot()
        except Exception as exc:  # noqa: BLE001
            log(f"{run.spec.run_id}: warning: final VTK snapshot not written: {_reason(exc)}")
    if run.final_state is not None and keep_final:
        try:
            files.write_checkpoint(run.final_state, paths.final_state, compressed=True)
            run.final_state = None  # written
        except files.WriteError as exc:
            log(f"{run.spec.run_id}: warning: final state not written yet: {exc}")
    try:
        files.write_checkpoint({**run.checkpoint(), START_KEY: np.asarray(started)},
                            paths.checkpoint)
    except files.WriteError as exc:
        log(f"{run.spec.run_id}: warning: final checkpoint not written: {exc}")


def _write_failure(spec: RunSpec, paths: RunPaths, error: str, timing: dict, meta: dict,
                   log, kept: float | None = None) -> tuple[bool, str]:
    """The dataset of a run that failed before its shear: status 'failed', the reason, no
    samples; to paths.attempt when a finished dataset is kept (`kept`: its strain).
    Returns whether it could be written (the failure may be the disk's) and the note to
    add to the error when a finished dataset was kept."""
    # the attributes of _write_dataset that exist without a simulation
    attrs = {
        **_run_attrs(spec, meta, "failed", error, ""),
        "n_particles": spec.config.geometry.n_particles, **timing, **_model_attrs(spec),
        "n_snapshots": 0, "end_time": provenance.now(),
    }
    out = spec.output
    empty = {"time": np.zeros(0), "strain": np.zeros(0)}
    note = "" if kept is None else _kept_note(paths, kept, "not replaced by a failure")
    try:
        io.write_atomic(io.run_dataset(empty, {}, None, attrs, labels=meta["labels"],
                                       record_interval=out.record_interval,
                                       micro_bins=out.microstructure_bins,
                                       profile_bins=out.profile_bins),
                        paths.dataset if kept is None else paths.attempt)
    except files.WriteError as exc:
        log(f"{spec.run_id}: {exc}")
        return False, note
    return True, note


def _run_attrs(spec: RunSpec, meta: dict, status: str, error: str, steady_reason: str,
               ) -> dict:
    """The attributes that say which run this is and how it ended (meta: campaign, labels,
    task)."""
    cfg = spec.config
    return {
        "run_id": spec.run_id, "campaign": meta["campaign"], "config": cfg.model_dump_json(),
        "labels": json.dumps(meta["labels"] or {}), "task": meta["task"], "seed": cfg.seed,
        "status": status, "error": error, "steady_reason": steady_reason,
        "packing_id": cfg.packing_id, "format_version": io.RUN_FORMAT,
        "threads": kernel_threads(),
    }


def _model_attrs(spec: RunSpec) -> dict:
    """The attributes of the model the run resolved to."""
    return {
        "hydrodynamic_terms": spec.hydrodynamic_terms(), "wet": int(spec.wet),
        "viscosity": spec.viscosity, "pressure": spec.pressure,
        "imposed_shear_rate": spec.shear_rate, "roughness": spec.config.material.roughness,
    }


def _write_dataset(spec: RunSpec, run: ShearRun, packing: packings.Packing, paths: RunPaths,
                   error: str | None, timing: dict, meta: dict, kept: float | None = None,
                   ) -> RunResult:
    """The steady state and the run dataset (raises files.WriteError naming the file); then
    the checkpoint of a finished run goes (it is kept until the dataset is written, so a
    failed write loses nothing; a failed run keeps it, so that a retry resumes). kept: the
    strain of a finished dataset of this run already there, which a failed attempt or one
    to less strain does not replace: that attempt's dataset goes to paths.attempt (and
    its final state nowhere), and the result is the kept dataset's, with a note."""
    samples, sim = run.recorder.arrays(), run.sim
    sums = samples.pop(MICRO_FIELD, None)
    heights = samples.pop(PROFILE_FIELD, None)
    result = steady_state(spec, samples) if error is None else None
    window = result.window if result else None
    status = "failed" if error else ("done" if result.steady else "unsteady")
    profiles = None
    if window is not None and sums is not None:
        profiles = micro.steady_profiles(sums[window.start:window.stop], sim.state.n,
                                         spec.pressure)
    gap_profiles, bulk_slope = None, None
    # a checkpoint written before the profiles were recorded has fewer rows: no profiles
    if (window is not None and heights is not None
            and len(heights) == len(samples["strain"])):
        rows = heights[window.start:window.stop]
        gap_profiles = {**obs.steady_profiles(rows), **profile_errors(rows)}
        bulk_slope = _bulk_slope(rows, spec.output.bulk_band)
    stats = sim.statistics()
    attrs = {
        **_run_attrs(spec, meta, status, error or "", result.reason if result else ""),
        "steady_strain_needed": result.strain_needed if result else float("nan"),
        "n_particles": sim.state.n,
        "n_glued_bottom": int((sim.state.group == BOTTOM).sum()),
        "n_glued_top": int((sim.state.group == TOP).sum()), "cell_length": sim.state.length,
        "cell_width": sim.state.width, "steps": int(stats.pop("steps")),
        "neighbour_rebuilds": int(stats.pop("neighbour_rebuilds")),
        "compaction_steps": packing.compaction_steps, **timing, **_model_attrs(spec),
        "n_snapshots": run.n_snapshots, **stats, "end_time": provenance.now(),
    }
    steady = result.stats if result else {}
    out = spec.output
    ds = io.run_dataset(samples, steady, window, attrs, profiles, gap_profiles,
                        labels=meta["labels"], record_interval=out.record_interval,
                        micro_bins=out.microstructure_bins, profile_bins=out.profile_bins,
                        bulk_slope=bulk_slope)
    note = ""
    if kept is not None and error is not None:
        note = _kept_note(paths, kept, "not replaced by a failure")
    elif kept is not None and len(samples["strain"]) and samples["strain"][-1] < kept - 1e-9:
        note = _kept_note(paths, kept, "not replaced by this run to strain "
                          f"{samples['strain'][-1]:.4g}")
    if note:
        io.write_atomic(ds, paths.attempt)
        if error is None:
            paths.checkpoint.unlink(missing_ok=True)
        return (RunResult(paths.attempt, status, error, {}, note) if error
                else _kept_result(paths, note))
    if run.final_state is not None:
        files.write_checkpoint(run.final_state, paths.final_state, compressed=True)
    io.write_atomic(ds, paths.dataset)
    paths.attempt.unlink(missing_ok=True)  # superseded by this dataset
    if error is None:
        paths.checkpoint.unlink(missing_ok=True)
    if result is None:
        return RunResult(paths.dataset, status, error or "", {})
    return RunResult(paths.dataset, status, result.reason, result.values())
