"""One run: prepared packing → shear at constant normal stress → samples → run dataset."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import io, setup, snapshot
from . import microstructure as micro
from . import observables as obs
from .config import RunConfig
from .engine import PlateControl, Simulation
from .physics.contact import ContactLaw
from .physics.lubrication import Lubrication, LubricationParams
from .physics.pfv.triangulation import SharedMesh
from .physics.pore_flow import PoreFlow, PoreFlowParams
from .state import FREE, TOP
from .steady import detect_window, steady_stats
from ._kernels.contact import max_overlap_ratio

# recorded per sample, in this order; stress shares of terms that are not in the model
# (lubrication, fluid) are recorded as exact zeros so that sums over shares stay defined
STRESS_TERMS = ("contact", "lub_normal", "lub_shear", "fluid", "inertial")
SAMPLE_FIELDS = (
    "time", "strain", "shear_rate", "height", "T_x", "T_y", "mu", "phi", "phi_contact",
    "phi_bulk", "I", "I_v", "pore_pressure",
    *(f"tau_{t}" for t in STRESS_TERMS), *(f"sigma_yy_{t}" for t in STRESS_TERMS),
    "coordination", "dt",
)
# full tensors recorded as sigma_<term> [time, 3, 3]
TENSOR_TERMS = ("contact", "lub_normal", "lub_shear", "inertial")
# per-sample angular sums [time, len(micro.SUMS), bins], reduced over the steady window
MICRO_FIELD = "microstructure_sums"


def find_term(sim: Simulation, kind: type):
    """The simulation's force term of that class, or None."""
    return next((t for t in sim.terms if isinstance(t, kind)), None)


@dataclass
class Recorder:
    """Samples of the observables: one list per SAMPLE_FIELDS name, the stress tensors
    [3, 3] [Pa] of TENSOR_TERMS (compression-positive), and the angular sums of the
    microstructure (MICRO_FIELD, micro_bins bins)."""

    viscosity: float
    density: float
    mean_diameter: float
    band: float
    bins: int
    micro_bins: int = 18
    data: dict[str, list] = field(default_factory=dict)

    def sample(self, sim: Simulation) -> None:
        """Record one sample; forces of the current positions must have been computed."""
        s = sim.state
        load = sim.top_load()
        t_x, t_y = -load[0] / s.area, load[1] / s.area
        rate = sim.shear_rate
        sigma = {t: np.zeros((3, 3)) for t in STRESS_TERMS}
        sigma["contact"] = (
            sim.contact_stress_sum() + obs.glued_constraint_stress(s, sim.force, sim.plate_accel)
        ) / s.volume
        sigma["inertial"] = obs.inertial_stress(s, self.bins)
        for term in sim.terms:
            for name, sig in term.stress(sim).items():
                sigma[name] = sig / s.volume
        contact_radius = s.radius * (1.0 + 0.5 * sim.law.roughness)
        row = {
            "time": s.time, "strain": s.strain, "shear_rate": rate, "height": s.height,
            "T_x": t_x, "T_y": t_y, "mu": t_x / t_y if t_y > 0 else math.nan,
            "phi": obs.solid_fraction(s),
            "phi_contact": obs.solid_fraction(s, radius=contact_radius),
            "phi_bulk": obs.solid_fraction(s, band=self.band),
            "I": rate * self.mean_diameter * math.sqrt(self.density / t_y) if t_y > 0 else math.nan,
            "I_v": self.viscosity * rate / t_y if t_y > 0 else math.nan,
            "pore_pressure": pfv.mean_pressure() if (pfv := find_term(sim, PoreFlow)) else 0.0,
            "coordination": obs.coordination(s, sim.n_contacts),
            "dt": sim.dt,
        }
        for term, sig in sigma.items():
            row[f"tau_{term}"], row[f"sigma_yy_{term}"] = obs.shear_and_normal(sig)
        for name in SAMPLE_FIELDS:
            self.data.setdefault(name, []).append(float(row[name]))
        for term in TENSOR_TERMS:
            self.data.setdefault(f"sigma_{term}", []).append(sigma[term])
        self.data.setdefault(MICRO_FIELD, []).append(self.microstructure(sim))

    def microstructure(self, sim: Simulation) -> np.ndarray:
        """Angular sums [len(micro.SUMS), micro_bins] of the current configuration."""
        s, law = sim.state, sim.law
        big_a = s.radius[sim.pi] + s.radius[sim.pj]
        reach = big_a if law.offset_mode else big_a * (1.0 + 0.5 * law.roughness)
        lub = find_term(sim, Lubrication)
        return micro.sample_bins(
            s, sim.shear_rate, self.micro_bins, (sim.pi, sim.pj, sim.fc), reach,
            None if lub is None else (lub.li, lub.lj, lub.f_pair),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.data.items()}


class Progress:
    """Progress of a run: one self-overwriting status line on a terminal (strain, steps/s,
    time left), silent when the stream is not a terminal (cron, job arrays); and, if
    `live` is given, a JSON status file refreshed every few seconds for other processes."""

    def __init__(self, target: float, label: str = "", stream=None, every: float = 1.0,
                 live: Path | None = None, show: bool = True):
        self.stream = sys.stderr if stream is None else stream
        self.active = show and self.stream.isatty()
        self.target, self.label, self.every = target, label, every
        self.live = live
        self.t0 = self.t_last = time.monotonic()
        self.t_live = -math.inf
        self.start = None  # (strain, steps) at the first update: a resumed run starts late

    def update(self, strain: float, steps: int) -> None:
        now = time.monotonic()
        if self.start is None:
            self.start = (strain, steps)
        elapsed = now - self.t0
        done = strain - self.start[0]
        rate = (steps - self.start[1]) / elapsed if elapsed > 0 else 0.0
        left = elapsed * (self.target - strain) / done if done > 0 else math.inf
        if self.live is not None and now - self.t_live > 2.0:
            self.t_live = now
            io.write_json_atomic({"strain": float(strain), "target": self.target,
                                  "steps": int(steps), "steps_per_s": float(rate),
                                  "pid": os.getpid()}, self.live)
        if not self.active or now - self.t_last < self.every:
            return
        self.t_last = now
        self.stream.write(
            f"\r{self.label} strain {strain:7.3f}/{self.target:g}  {rate:8.0f} steps/s  "
            f"{_duration(left)} left   "
        )
        self.stream.flush()

    def close(self) -> None:
        if self.live is not None:
            self.live.unlink(missing_ok=True)
        if self.active:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h:d}:{m:02d}:{s:02d}"


class DivergenceError(RuntimeError):
    """The simulation left the physically meaningful range (NaN, deep overlaps, spheres
    out of the cell)."""


class Interrupted(Exception):
    """The run was asked to stop (SIGTERM, SIGINT); its checkpoint has been written."""


@dataclass
class StopFlag:
    """Set asynchronously (signal handler) to ask a running shear to checkpoint and stop."""

    requested: bool = False


class ShearRun:
    """The shear phase of one run: a Simulation, its Recorder and the next sample mark;
    resumable from a snapshot (engine state + recorded samples)."""

    def __init__(self, cfg: RunConfig, packing: setup.Packing):
        m, load = cfg.material, cfg.loading
        rates = cfg.rates()
        state = packing.state(m.density)
        plate_mass = load.plate_mass or float(state.mass[state.group == TOP].sum())
        if plate_mass <= 0:
            raise setup.PreparationError("no sphere is glued to the top plate")
        plates = PlateControl(
            pressure=rates.pressure, shear_rate=rates.shear_rate,
            constant_velocity=load.velocity_control == "constant_velocity",
            plate_mass=plate_mass,
        )
        law = ContactLaw.from_material(m)
        self.cfg = cfg
        self.sim = Simulation(
            state, law, plates, dt_factor=cfg.numerics.dt_factor,
            skin=cfg.numerics.skin * m.radius_mean, terms=force_terms(cfg, law),
        )
        self.recorder = Recorder(
            viscosity=rates.viscosity, density=m.density, mean_diameter=2 * m.radius_mean,
            band=cfg.output.bulk_band, bins=cfg.output.profile_bins,
            micro_bins=cfg.output.microstructure_bins,
        )
        self.next_mark = 0.0
        self.snapshot_dir: Path | None = None  # VTK snapshots go here when set
        self.n_snapshots = 0
        self.next_snapshot = 0.0
        self.last_snapshot_strain = -math.inf

    def write_snapshot(self) -> None:
        """VTK files of the spheres and the interaction network (contacts, lubrication)
        with the forces of the current positions, numbered n_snapshots."""
        sim, s = self.sim, self.sim.state
        pairs = {"contact": (sim.pi, sim.pj, sim.fc)}
        lub = find_term(sim, Lubrication)
        if lub is not None:
            pairs["lubrication"] = (lub.li, lub.lj, lub.f_pair.sum(axis=1))
        snapshot.write_snapshot(
            self.snapshot_dir, self.n_snapshots, x=s.x, v=s.v, omega=s.omega,
            radius=s.radius, group=s.group, force=sim.force, torque=sim.torque,
            length=s.length, width=s.width, height=s.height, pairs=pairs, time=s.time,
        )
        self.n_snapshots += 1
        self.last_snapshot_strain = s.strain

    def run(
        self, progress: Progress | None = None, stop: StopFlag | None = None,
        checkpoint: Callable[[ShearRun], None] | None = None, checkpoint_every: float = 300.0,
    ) -> None:
        """Shear to cfg.loading.strain. Every `checkpoint_every` s of wall time, and when
        `stop` is requested, calls `checkpoint(self)`; on a stop request then raises
        Interrupted. Raises DivergenceError when a sample fails the sanity checks."""
        sim, state, rec = self.sim, self.sim.state, self.recorder
        interval, target = self.cfg.output.record_interval, self.cfg.loading.strain
        max_overlap = self.cfg.numerics.max_overlap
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
            sim.compute_forces()
            if state.strain >= self.next_mark - 1e-12:
                rec.sample(sim)
                check_sanity(sim, max_overlap)
                self.next_mark += interval
                every = self.cfg.output.snapshot_interval
                if (self.snapshot_dir is not None and every is not None
                        and state.strain >= self.next_snapshot - 1e-12):
                    self.write_snapshot()
                    self.next_snapshot += every
                if progress is not None:
                    progress.update(state.strain, sim.n_steps)
                if state.strain >= target - 1e-12:
                    return
                due = time.monotonic() - last_checkpoint > checkpoint_every
            sim.advance()

    def snapshot(self) -> dict[str, np.ndarray]:
        snap = self.sim.snapshot()
        snap["run/next_mark"] = np.asarray(self.next_mark)
        snap["run/n_snapshots"] = np.asarray(self.n_snapshots)
        snap["run/next_snapshot"] = np.asarray(self.next_snapshot)
        for name, values in self.recorder.data.items():
            snap[f"rec/{name}"] = np.asarray(values)
        return snap

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self.sim.restore({k: v for k, v in snap.items() if not k.startswith(("run/", "rec/"))})
        self.next_mark = float(snap["run/next_mark"])
        self.n_snapshots = int(snap.get("run/n_snapshots", 0))
        self.next_snapshot = float(snap.get("run/next_snapshot", 0.0))
        self.recorder.data = {
            k[4:]: list(v) for k, v in snap.items() if k.startswith("rec/")
        }


def shear(cfg: RunConfig, packing: setup.Packing, progress: Progress | None = None,
          ) -> tuple[dict[str, np.ndarray], Simulation]:
    """Shear the packing to cfg.loading.strain; returns the samples and the simulation."""
    run = ShearRun(cfg, packing)
    run.run(progress)
    return run.recorder.arrays(), run.sim


def force_terms(cfg: RunConfig, law: ContactLaw) -> tuple:
    """The extra force terms of a run: lubrication when η > 0 and any of its terms is on;
    the pore-pressure coupling when η > 0 and hydrodynamics.pore_pressure."""
    hydro, eta = cfg.hydrodynamics, cfg.rates().viscosity
    mesh = SharedMesh()  # both terms re-mesh on the same schedule: one Qhull call
    terms = []
    if eta > 0 and (hydro.normal or hydro.shear or hydro.rolling or hydro.twist):
        terms.append(Lubrication(LubricationParams.from_config(hydro, eta), law, mesh))
    if eta > 0 and hydro.pore_pressure:
        terms.append(PoreFlow(PoreFlowParams(
            viscosity=eta, alpha=hydro.permeability_factor,
            remesh_interval=hydro.remesh_interval,
            remesh_displacement=hydro.remesh_displacement,
        ), mesh))
    return tuple(terms)


def term_statistics(sim: Simulation) -> dict[str, float | int]:
    """Counters of the extra force terms for the dataset attributes."""
    out: dict[str, float | int] = {}
    for term in sim.terms:
        if isinstance(term, Lubrication):
            out["lubrication_remeshes"] = term.n_remesh
            out["lubrication_pairs_last"] = len(term.li)
            out["lubrication_floor_fraction"] = term.floor_hits / max(1, term.pair_steps)
    return out


def hydrodynamic_terms(cfg: RunConfig) -> str:
    """Which hydrodynamic terms are on, for the dataset attributes."""
    hydro = cfg.hydrodynamics
    if cfg.rates().viscosity <= 0:
        return "none (dry)"
    on = [t for t in ("normal", "shear", "rolling", "twist") if getattr(hydro, t)]
    text = ", ".join(on) + f" lubrication; pairs: {hydro.pairs}" if on else "no lubrication"
    if hydro.pore_pressure:
        text += f"; pore pressure (DEM-PFV, alpha = {hydro.permeability_factor:g})"
    return text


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
    worst = max_overlap_ratio(s.x, s.radius, sim.pi, sim.pj, s.length, s.width)
    if worst > max_overlap:
        raise DivergenceError(
            f"overlap of {worst:.3g} times the smaller radius at strain {s.strain:.4g} "
            f"(numerics.max_overlap = {max_overlap:g}): the time step is too large or the "
            "spheres too soft for this load"
        )


def run_directory_paths(out_dir: Path, run_id: str) -> tuple[Path, Path]:
    """(dataset path, packing cache folder) of a run in a campaign output folder."""
    return out_dir / "runs" / f"{run_id}.nc", out_dir / "packings"


def checkpoint_path(out_dir: Path, run_id: str) -> Path:
    return Path(out_dir) / "checkpoints" / f"{run_id}.npz"


def snapshot_directory(out_dir: Path, run_id: str) -> Path:
    """Folder of a run's VTK snapshots (particles_NNNN.vtu, network_NNNN.vtu)."""
    return Path(out_dir) / "snapshots" / run_id


def status_path(out_dir: Path, run_id: str) -> Path:
    """Small JSON file a shearing run refreshes with its strain (read by `suspsim list`
    and the campaign display); removed when the run ends."""
    return Path(out_dir) / "status" / f"{run_id}.json"


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel of a run, on a tiny system, so
    that processes forked afterwards do not each compile them."""
    from .testing import random_cluster

    s = random_cluster(40, 0, spread=0.1)
    law = ContactLaw.from_material(RunConfig().material)
    with warnings.catch_warnings():  # a cluster in a big box: triangulation fallbacks
        warnings.simplefilter("ignore")
        _warm_up_steps(s, law)


def _warm_up_steps(s, law) -> None:
    for pairs in ("cutoff", "delaunay"):
        lub = Lubrication(LubricationParams(viscosity=1.0, pairs=pairs), law)
        sim = Simulation(s, law, PlateControl(pressure=1.0, servo_speed=0.0), terms=(lub,))
        sim.step()
        lub.stress(sim)
        sim.contact_stress_sum()


def steady_state(cfg: RunConfig, samples: dict[str, np.ndarray]):
    """(window, {name: (mean, err)}) over the steady window of mu and phi; (None, NaNs)
    when the run is too short for a window."""
    names = [*io.STEADY_FIELDS, *(k for k in samples if k.startswith(("tau_", "sigma_yy_")))]
    try:
        window = detect_window(
            samples["strain"], {"mu": samples["mu"], "phi": samples["phi"]},
            min_strain=cfg.output.steady_min_strain,
        )
    except ValueError:
        return None, {k: (math.nan, math.nan) for k in names}
    return window, steady_stats({k: samples[k] for k in names}, window)


class RunFailed(RuntimeError):
    """A run stopped with an error; its dataset (status 'failed') records why."""


@contextmanager
def stop_on_signals(flag: StopFlag):
    """Within the block, SIGTERM and SIGINT set `flag` instead of killing the process (in
    the main thread only; elsewhere signals keep their handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(signum, frame):
        flag.requested = True

    for sig in (signal.SIGTERM, signal.SIGINT):
        previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def execute(
    cfg: RunConfig, out_dir: Path, campaign: str = "", log: Callable[[str], None] | None = None,
    progress_label: str | None = "", checkpoint_every: float = 300.0,
    labels: dict | None = None, task: int = -1,
) -> tuple[Path, dict[str, tuple[float, float]]]:
    """Prepare (or reuse) the packing, shear (from the run's checkpoint if there is one),
    and write DIR/runs/<run_id>.nc atomically.

    Checkpoints go to DIR/checkpoints/<run_id>.npz every `checkpoint_every` s of wall time
    and on SIGTERM / SIGINT (then Interrupted is raised); the checkpoint is removed once the
    dataset is written. While it shears, DIR/status/<run_id>.json tells its strain.
    progress_label None: no progress line; labels, task: campaign labels for the dataset. A diverging run writes a dataset with status 'failed' and the
    samples up to the failure, then raises RunFailed. Returns the dataset path and the
    steady-state means and errors."""
    out_dir = Path(out_dir)
    path, packings = run_directory_paths(out_dir, cfg.run_id)
    ckpt = checkpoint_path(out_dir, cfg.run_id)
    flag = StopFlag()
    error = None
    # a signal during the preparation is honoured as soon as the shear starts (at
    # strain 0, with a checkpoint), so that a stopped campaign never runs on
    with stop_on_signals(flag):
        t0 = time.monotonic()
        packing = setup.prepare(cfg, packings, log=log)
        t1 = time.monotonic()
        run = ShearRun(cfg, packing)
        if cfg.output.snapshots:
            run.snapshot_dir = snapshot_directory(out_dir, cfg.run_id)
        if ckpt.exists():
            run.restore(io.read_checkpoint(ckpt))
            if log:
                log(f"{cfg.run_id}: resumed from its checkpoint at strain "
                    f"{run.sim.state.strain:.4g}")
        progress = Progress(cfg.loading.strain, label=progress_label or "",
                            live=status_path(out_dir, cfg.run_id),
                            show=progress_label is not None)
        try:
            run.run(progress, stop=flag, checkpoint_every=checkpoint_every,
                    checkpoint=lambda r: io.write_checkpoint(r.snapshot(), ckpt))
        except DivergenceError as exc:
            error = str(exc)
        finally:
            progress.close()
    t2 = time.monotonic()
    if (error is None and run.snapshot_dir is not None
            and run.last_snapshot_strain < run.sim.state.strain):
        run.write_snapshot()  # the final state, which the report pictures
    samples, sim = run.recorder.arrays(), run.sim
    sums = samples.pop(MICRO_FIELD, None)
    window, steady = steady_state(cfg, samples) if error is None else (None, {})
    rates = cfg.rates()
    profiles = None
    if window is not None and sums is not None:
        profiles = micro.steady_profiles(sums[window.start:window.stop], sim.state.n,
                                         rates.pressure)
    attrs = {
        "run_id": cfg.run_id, "campaign": campaign, "config": cfg.model_dump_json(),
        "labels": json.dumps(labels or {}), "task": task,
        "seed": cfg.seed, "status": "done" if error is None else "failed",
        "error": error or "", "packing_id": cfg.packing_id,
        "n_particles": cfg.geometry.n_particles,
        "n_glued_bottom": int((sim.state.group == 1).sum()),
        "n_glued_top": int((sim.state.group == 2).sum()), "cell_length": sim.state.length,
        "cell_width": sim.state.width, "steps": int(sim.n_steps),
        "neighbour_rebuilds": int(sim.n_rebuilds), "compaction_steps": packing.compaction_steps,
        "wall_time_preparation": t1 - t0, "wall_time_shear": t2 - t1,
        "hydrodynamic_terms": hydrodynamic_terms(cfg), "viscosity": rates.viscosity,
        "pressure": rates.pressure, "imposed_shear_rate": rates.shear_rate,
        "n_snapshots": run.n_snapshots, **term_statistics(sim),
    }
    io.write_atomic(io.run_dataset(samples, steady, window, attrs, profiles), path)
    ckpt.unlink(missing_ok=True)
    if error is not None:
        raise RunFailed(f"{cfg.run_id}: {error}")
    return path, steady
