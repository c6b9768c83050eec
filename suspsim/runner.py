"""One run: prepared packing → shear at constant normal stress → samples → run dataset."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import io, setup
from . import observables as obs
from .config import RunConfig
from .engine import PlateControl, Simulation
from .physics.contact import ContactLaw
from .physics.lubrication import Lubrication, LubricationParams
from .state import FREE, TOP
from .steady import detect_window, steady_stats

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


@dataclass
class Recorder:
    """Samples of the observables: one list per SAMPLE_FIELDS name, and the stress tensors
    [3, 3] [Pa] of TENSOR_TERMS (compression-positive)."""

    viscosity: float
    density: float
    mean_diameter: float
    band: float
    bins: int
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
            "pore_pressure": 0.0,
            "coordination": obs.coordination(s, sim.n_contacts),
            "dt": sim.dt,
        }
        for term, sig in sigma.items():
            row[f"tau_{term}"], row[f"sigma_yy_{term}"] = obs.shear_and_normal(sig)
        for name in SAMPLE_FIELDS:
            self.data.setdefault(name, []).append(float(row[name]))
        for term in TENSOR_TERMS:
            self.data.setdefault(f"sigma_{term}", []).append(sigma[term])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.data.items()}


class Progress:
    """One self-overwriting status line on a terminal (strain, steps/s, time left); silent
    when the stream is not a terminal, so logs from cron and job arrays stay clean."""

    def __init__(self, target: float, label: str = "", stream=None, every: float = 1.0):
        self.stream = sys.stderr if stream is None else stream
        self.active = self.stream.isatty()
        self.target, self.label, self.every = target, label, every
        self.t0 = self.t_last = time.monotonic()
        self.steps0 = 0

    def update(self, strain: float, steps: int) -> None:
        if not self.active:
            return
        now = time.monotonic()
        if now - self.t_last < self.every:
            return
        self.t_last = now
        elapsed = now - self.t0
        rate = steps / elapsed if elapsed > 0 else 0.0
        left = elapsed * (self.target - strain) / strain if strain > 0 else math.inf
        self.stream.write(
            f"\r{self.label} strain {strain:7.3f}/{self.target:g}  {rate:8.0f} steps/s  "
            f"{_duration(left)} left   "
        )
        self.stream.flush()

    def close(self) -> None:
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
    """The simulation left the physically meaningful range (NaN, spheres out of the cell)."""


def shear(
    cfg: RunConfig, packing: setup.Packing, progress: Progress | None = None,
    on_sample: Callable[[Simulation], None] | None = None,
) -> tuple[dict[str, np.ndarray], Simulation]:
    """Shear the packing to cfg.loading.strain; returns the samples and the simulation."""
    m, load = cfg.material, cfg.loading
    rates = cfg.rates()
    state = packing.state(m.density)
    plate_mass = load.plate_mass or float(state.mass[state.group == TOP].sum())
    if plate_mass <= 0:
        raise setup.PreparationError("no sphere is glued to the top plate")
    plates = PlateControl(
        pressure=rates.pressure, shear_rate=rates.shear_rate,
        constant_velocity=load.velocity_control == "constant_velocity", plate_mass=plate_mass,
    )
    law = ContactLaw.from_material(m)
    sim = Simulation(
        state, law, plates, dt_factor=cfg.numerics.dt_factor,
        skin=cfg.numerics.skin * m.radius_mean, terms=force_terms(cfg, law),
    )
    rec = Recorder(
        viscosity=rates.viscosity, density=m.density, mean_diameter=2 * m.radius_mean,
        band=cfg.output.bulk_band, bins=cfg.output.profile_bins,
    )
    interval = cfg.output.record_interval
    next_mark = 0.0
    while True:
        sim.compute_forces()
        if state.strain >= next_mark - 1e-12:
            rec.sample(sim)
            _check(sim)
            if on_sample is not None:
                on_sample(sim)
            next_mark += interval
            if progress is not None:
                progress.update(state.strain, sim.n_steps)
            if state.strain >= load.strain - 1e-12:
                break
        sim.advance()
    return rec.arrays(), sim


def force_terms(cfg: RunConfig, law: ContactLaw) -> tuple:
    """The extra force terms of a run: lubrication when η > 0 and any of its terms is on."""
    hydro, eta = cfg.hydrodynamics, cfg.rates().viscosity
    if eta > 0 and (hydro.normal or hydro.shear or hydro.rolling or hydro.twist):
        return (Lubrication(LubricationParams.from_config(hydro, eta), law),)
    return ()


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
    return ", ".join(on) + f" lubrication; pairs: {hydro.pairs}" if on else "none"


def _check(sim: Simulation) -> None:
    s = sim.state
    free = s.group == FREE
    if not (np.isfinite(s.height) and np.isfinite(s.x).all()):
        raise DivergenceError(f"non-finite positions at strain {s.strain:.4g}")
    y = s.x[free, 1]
    if free.any() and (y.min() < -s.radius.max() or y.max() > s.height + s.radius.max()):
        raise DivergenceError(f"a sphere left the cell through a plate at strain {s.strain:.4g}")


def run_directory_paths(out_dir: Path, run_id: str) -> tuple[Path, Path]:
    """(dataset path, packing cache folder) of a run in a campaign output folder."""
    return out_dir / "runs" / f"{run_id}.nc", out_dir / "packings"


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


def execute(
    cfg: RunConfig, out_dir: Path, campaign: str = "", log: Callable[[str], None] | None = None,
    progress_label: str = "",
) -> tuple[Path, dict[str, tuple[float, float]]]:
    """Prepare (or reuse) the packing, shear, and write DIR/runs/<run_id>.nc atomically.

    Returns the dataset path and the steady-state means and errors."""
    path, packings = run_directory_paths(Path(out_dir), cfg.run_id)
    t0 = time.monotonic()
    packing = setup.prepare(cfg, packings, log=log)
    t1 = time.monotonic()
    progress = Progress(cfg.loading.strain, label=progress_label)
    try:
        samples, sim = shear(cfg, packing, progress)
    finally:
        progress.close()
    t2 = time.monotonic()
    window, steady = steady_state(cfg, samples)
    attrs = {
        "run_id": cfg.run_id, "campaign": campaign, "config": cfg.model_dump_json(),
        "seed": cfg.seed, "status": "done", "packing_id": cfg.packing_id,
        "n_particles": cfg.geometry.n_particles, "n_glued_bottom": int((sim.state.group == 1).sum()),
        "n_glued_top": int((sim.state.group == 2).sum()), "cell_length": sim.state.length,
        "cell_width": sim.state.width, "steps": sim.n_steps, "neighbour_rebuilds": sim.n_rebuilds,
        "compaction_steps": packing.compaction_steps,
        "wall_time_preparation": t1 - t0, "wall_time_shear": t2 - t1,
        "hydrodynamic_terms": hydrodynamic_terms(cfg), "viscosity": cfg.rates().viscosity,
        **term_statistics(sim),
        "pressure": cfg.rates().pressure, "imposed_shear_rate": cfg.rates().shear_rate,
    }
    io.write_atomic(io.run_dataset(samples, steady, window, attrs), path)
    return path, steady
