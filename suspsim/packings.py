"""Preparation of a packing: random gas, dry compaction to P between flat plates, gluing.

The prepared packing depends only on RunConfig.packing_id (seed, geometry, material,
pressure, compaction settings), so it is cached on disk under that id and a series of
runs that differ in shear rate, friction or fluid reuses it.

The preparation stops within a time step when asked to (a `stop` callable, set by the
run's SIGTERM / SIGINT handler): nothing is saved and the next attempt starts again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import files
from ._kernels.packing import random_sequential_addition
from .config import PLATE_SPEED, SERVO_STIFFNESS
from .engine import PlateControl, Simulation
from .lease import Lease
from .physics.contact import Contacts
from .spec import RunSpec
from .state import BOTTOM, FREE, TOP, State

WAIT_POLL = 0.5  # s between looks while another process makes a packing


class PreparationError(RuntimeError):
    """The packing could not be prepared with the given settings."""


class Stopped(Exception):
    """The preparation was asked to stop (a signal); nothing was saved."""


def _never() -> bool:
    return False


@dataclass
class Packing:
    """A compacted packing with its glued plate layers.

    x: [n, 3] positions [m]; radius: [n] [m]; group: [n] int8; length, width, height: [m];
    compaction_steps: steps the compaction took.
    """

    x: np.ndarray
    radius: np.ndarray
    group: np.ndarray
    length: float
    width: float
    height: float
    compaction_steps: int

    def state(self, density: float) -> State:
        return State.from_spheres(
            self.x, self.radius, density, self.length, self.width, self.height, self.group
        )

    def save(self, path: Path, packing_id: str = "") -> None:
        """Write atomically (temporary file in the same folder, then rename), with its
        identity (the packing id and files.PACKING_FORMAT) when packing_id is given."""
        ident = files.identity_entries(packing_id, files.PACKING_FORMAT) if packing_id else {}
        with files.atomic_file(path) as tmp, open(tmp, "wb") as fh:
            np.savez(
                fh, x=self.x, radius=self.radius, group=self.group,
                cell=np.array([self.length, self.width, self.height]),
                compaction_steps=self.compaction_steps, **ident,
            )

    @classmethod
    def load(cls, path: Path, spec: RunSpec | None = None) -> Packing:
        """Read a saved packing; files.CorruptFile if it is unreadable or incomplete, and,
        given the run `spec`, files.ForeignFile unless it is the packing of that run: its
        identity entries (the packing id) and its spheres (the run's radii, drawn with its
        seed) must agree."""
        f = files.read_checkpoint(path)
        if spec is not None:
            files.check_identity(f, path, spec.config.packing_id, files.PACKING_FORMAT, "packing")
        try:
            length, width, height = f["cell"]
            packing = cls(f["x"], f["radius"], f["group"], float(length), float(width),
                          float(height), int(f["compaction_steps"]))
        except (KeyError, ValueError, TypeError) as exc:
            raise files.CorruptFile(path, f"not a packing: {exc}") from None
        n = len(packing.radius)
        if packing.x.shape != (n, 3) or packing.group.shape != (n,):
            raise files.CorruptFile(path, "arrays of inconsistent sizes")
        if spec is not None:
            # also for a file written before packings carried their id: the radii are the
            # first draws of the run's seed, sorted (make_packing only reorders them)
            want = np.sort(draw_radii(spec, np.random.default_rng(spec.config.seed)))
            if n != len(want):
                raise files.ForeignFile(path, f"is not the packing of this run: {n} spheres, "
                                     f"not geometry.n_particles = {len(want)}")
            if not np.array_equal(np.sort(packing.radius), want):
                raise files.ForeignFile(path, "is not the packing of this run: its radii are "
                                     "not those its seed and material draw")
        return packing


def draw_radii(spec: RunSpec, rng: np.random.Generator) -> np.ndarray:
    """Radii [n] uniform in [a − w, a + w] [m]."""
    cfg = spec.config
    m = cfg.material
    return rng.uniform(
        m.radius_mean - m.radius_halfwidth, m.radius_mean + m.radius_halfwidth,
        cfg.geometry.n_particles,
    )


def cell_size(spec: RunSpec, radius: np.ndarray) -> tuple[float, float]:
    """L and W [m] such that the compacted packing is height_ratio · a high (docs/model.md §7)."""
    g = spec.config.geometry
    solid = 4.0 / 3.0 * math.pi * float(np.sum(radius**3))
    height = g.height_ratio * spec.radius_mean
    area = solid / (g.phi_estimate * height)
    width = math.sqrt(area / g.aspect_ratio)
    return g.aspect_ratio * width, width


def cell_problem(spec: RunSpec) -> str:
    """Why the cell of this run cannot be built, or '': the check make_packing does, on the
    same radii (drawn with the run's seed), so that `validate` and the run agree."""
    # sorted as make_packing sorts them: the sums below then round alike
    radius = np.sort(draw_radii(spec, np.random.default_rng(spec.config.seed)))[::-1]
    return _cell_problem(spec, radius, *cell_size(spec, radius))


def _cell_problem(spec: RunSpec, radius: np.ndarray, length: float, width: float) -> str:
    g = spec.config.geometry
    if not (math.isfinite(length) and math.isfinite(width)) or min(length, width) <= 0:
        return (f"the cell size ({length:.3g} m x {width:.3g} m) is not a finite positive "
                "length: check material.radius_mean and geometry")
    need = 3.0 * (2.0 * radius.max())  # the cell spans at least 3 largest diameters
    short = min(length, width)
    if short >= need:
        return ""
    # L, W ∝ sqrt(N / height_ratio): what would fit, at the same radii
    n_min = math.ceil(g.n_particles * (need / short) ** 2)
    h_max = g.height_ratio * (short / need) ** 2
    # a lower height ratio is advice only where it is allowed (Geometry.height_ratio >= 4)
    lowest = next(m.ge for m in type(g).model_fields["height_ratio"].metadata if hasattr(m, "ge"))
    lower = (f", or geometry.height_ratio {h_max:.3g} or less" if h_max >= lowest else
             f" (a lower geometry.height_ratio would have to be {h_max:.3g}, below its "
             f"minimum {lowest:g})")
    return (f"geometry.n_particles = {g.n_particles} gives a cell of {length:.3g} m x "
            f"{width:.3g} m, narrower than 3 diameters of the largest sphere ({need:.3g} m) "
            f"at geometry.height_ratio = {g.height_ratio:g}: use about {n_min} particles or "
            f"more{lower}")


def prepare(spec: RunSpec, cache_dir: Path | None = None, log=None,
            stop: Callable[[], bool] | None = None) -> Packing:
    """The packing of a run: loaded from cache_dir/<packing_id>.npz, or made and cached.

    Processes sharing the cache (a pool, job-array tasks, other hosts) make each packing
    once: the maker holds a lease.Lease on cache_dir/<packing_id>.lock, the others wait for
    the file, looking every WAIT_POLL s whether they should stop (raise Stopped) or take
    the claim over from a dead maker. An unreadable cached packing is moved aside
    (<name>.corrupt) and made again."""
    stop = stop or _never
    if cache_dir is None:
        return make_packing(spec, log, stop=stop)
    path = Path(cache_dir) / f"{spec.config.packing_id}.npz"
    lease = Lease(path.with_suffix(".lock"))
    waiting = False
    while True:
        if path.exists():
            try:
                return Packing.load(path, spec)
            except files.CorruptFile:
                pass  # moved aside below, under the claim: it may be being replaced
        holder = lease.try_acquire()
        if holder is None:
            try:
                if lease.took_over is not None and log:
                    log(f"packing {path.name}: taking over from "
                        f"{lease.took_over.describe()}, which stopped")
                files.remove_temporaries([path])  # of killed writes: none is under way
                if path.exists():
                    try:
                        return Packing.load(path, spec)  # made meanwhile
                    except files.CorruptFile as exc:
                        moved = files.quarantine(path, exc)
                        if log:
                            log(f"{exc}: moved aside to {moved.name}; making it again")
                make_packing(spec, log, stop=stop).save(path, spec.config.packing_id)
            finally:
                lease.release()
            continue  # loaded like every other user of the cache
        if not waiting and log:
            log(f"packing {path.name} is being made by {holder.describe()}: waiting")
        waiting = True
        if stop():
            raise Stopped(f"stopped while waiting for packing {path.name}")
        time.sleep(WAIT_POLL)


def make_packing(spec: RunSpec, log=None, stop: Callable[[], bool] | None = None) -> Packing:
    """Random gas, compaction to P at reduced friction (Cundall damping), then gluing;
    raises Stopped as soon as stop() says so."""
    stop = stop or _never
    cfg = spec.config
    rng = np.random.default_rng(cfg.seed)
    radius = np.sort(draw_radii(spec, rng))[::-1].copy()  # large first: RSA packs better
    length, width = cell_size(spec, radius)
    problem = _cell_problem(spec, radius, length, width)
    if problem:
        raise PreparationError(problem)
    solid = 4.0 / 3.0 * math.pi * float(np.sum(radius**3))
    height = solid / (length * width * cfg.compaction.initial_phi)
    seed = int(rng.integers(2**31))
    x, placed = random_sequential_addition(radius, length, height, width, seed, 10_000)
    if placed < len(radius):
        raise PreparationError(
            f"random placement stalled at {placed}/{len(radius)} spheres: lower "
            "compaction.initial_phi"
        )
    # number the spheres layer by layer in y (then z, x): neighbours in the pair list are
    # then close in memory, and shear keeps layers together (2x faster kernels at N = 8000)
    d = 2.0 * radius.max()
    order = np.lexsort((x[:, 0], np.floor(x[:, 2] / d), np.floor(x[:, 1] / d)))
    state = State.from_spheres(x[order], radius[order], spec.density, length, width, height)
    if stop():
        raise Stopped("stopped before the compaction")
    steps = compact(state, spec, log, stop=stop)
    glue(state, cfg.material.roughness)
    return Packing(state.x, state.radius, state.group, length, width, state.height, steps)


def compact(state: State, spec: RunSpec, log=None, check_every: int = 200,
            stop: Callable[[], bool] | None = None) -> int:
    """Push the top plate down by a velocity servo until T_y = P in a balanced packing.

    The servo speed is compaction.plate_speed · a √(κ a / m) (impact overlaps ≈ that
    fraction of a; unset: RunConfig.plate_speed(), scaled down for stiff grains). Converged
    when, averaged over `check_every` steps, |T_y − P| / P and the unbalanced force (mean
    |net force| on spheres over P d̄²) are both below compaction.tolerance. Returns the
    number of steps. Raises Stopped, within one step, when stop() is true (the compaction
    can take hours at large N: a batch system's grace period after SIGTERM is far
    shorter).
    """
    stop = stop or _never
    c = spec.config.compaction
    law = replace(spec.law, friction=math.tan(math.radians(c.friction_angle)))
    a = spec.radius_mean
    mass = spec.density * 4.0 / 3.0 * math.pi * a**3
    speed = spec.config.plate_speed() * a * math.sqrt(law.stiffness * a / mass)
    p = spec.pressure
    plates = PlateControl(pressure=p, servo_speed=speed)
    sim = Simulation(state, Contacts(law, spec.skin), plates, dt_factor=spec.dt_factor,
                     damping=c.damping)
    force_scale = p * (2 * a) ** 2
    ok_checks = 0
    while sim.n_steps < c.max_steps:
        load = 0.0
        for _ in range(check_every):
            sim.step()
            load += sim.top_load()[1]
            if stop():  # one attribute read per step: nothing next to a step
                raise Stopped(f"compaction stopped at step {sim.n_steps}")
        stress = load / check_every / state.area
        unbalanced = float(np.mean(np.linalg.norm(sim.force[state.group == FREE], axis=1)))
        unbalanced /= force_scale
        if log is not None and sim.n_steps % (20 * check_every) == 0:
            log(f"compaction: step {sim.n_steps}, T_y/P = {stress / p:.3f}, "
                f"unbalanced = {unbalanced:.3g}, H = {state.height:.4g} m")
        if abs(stress - p) < c.tolerance * p and unbalanced < c.tolerance:
            ok_checks += 1
            if ok_checks == 2:
                return sim.n_steps
        else:
            ok_checks = 0
    advice = "raise max_steps or compaction.tolerance"
    ratio = law.stiffness / p
    if c.plate_speed is not None and c.plate_speed * ratio > PLATE_SPEED * SERVO_STIFFNESS:
        # stiff grains: the plate servo may ring, the spheres never settling. Its gain (plate
        # motion per step per stress error, over the overlap that carries P) grows like
        # plate_speed κ/P: the servo speed goes like √κ, the step like 1/√κ
        advice = (f"at κ/P = {ratio:.4g} lower compaction.plate_speed first, or leave it "
                  f"unset: the servo's gain grows like plate_speed κ/P, and the unset value, "
                  f"{spec.config.plate_speed():.2g} here, keeps the gain of {PLATE_SPEED:g} "
                  f"at κ/P = {SERVO_STIFFNESS:g}, which settles; or " + advice)
    raise PreparationError(
        f"compaction did not converge in compaction.max_steps = {c.max_steps} steps "
        f"(T_y/P = {stress / p:.3f}, unbalanced force {unbalanced:.3g}); {advice}"
    )


def glue(state: State, roughness: float) -> None:
    """Glue to each plate the spheres whose gap to it is below ε = ε_r a (docs/model.md §1)."""
    gap_bottom = state.x[:, 1] - state.radius
    gap_top = state.height - state.x[:, 1] - state.radius
    eps = roughness * state.radius
    state.group[:] = FREE
    state.group[gap_bottom < eps] = BOTTOM
    state.group[gap_top < eps] = TOP
    state.v[:] = 0.0
    state.omega[:] = 0.0
