"""Preparation of a packing: random gas, dry compaction to P between flat plates, gluing.

The prepared packing depends only on RunConfig.packing_id (seed, geometry, material,
pressure, compaction settings), so it is cached on disk under that id and a series of
runs that differ in shear rate, friction or fluid reuses it.
"""

from __future__ import annotations

import math
import os
import socket
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import io
from ._kernels.packing import random_sequential_addition
from .engine import PlateControl, Simulation
from .model import RunSpec
from .physics.contact import Contacts
from .state import BOTTOM, FREE, TOP, State


class PreparationError(RuntimeError):
    """The packing could not be prepared with the given settings."""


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

    def save(self, path: Path) -> None:
        """Write atomically (temporary file in the same folder, then rename)."""
        with io.atomic_file(path) as tmp, open(tmp, "wb") as fh:
            np.savez(
                fh, x=self.x, radius=self.radius, group=self.group,
                cell=np.array([self.length, self.width, self.height]),
                compaction_steps=self.compaction_steps,
            )

    @classmethod
    def load(cls, path: Path) -> Packing:
        with np.load(path) as f:
            length, width, height = f["cell"]
            return cls(
                f["x"], f["radius"], f["group"], float(length), float(width), float(height),
                int(f["compaction_steps"]),
            )


def draw_radii(spec: RunSpec, rng: np.random.Generator) -> np.ndarray:
    """Radii [n] uniform in [a − w, a + w] [m]."""
    cfg = spec.config
    m = cfg.material
    return rng.uniform(
        m.radius_mean - m.radius_halfwidth, m.radius_mean + m.radius_halfwidth,
        cfg.geometry.n_particles,
    )


def cell_size(spec: RunSpec, radius: np.ndarray) -> tuple[float, float]:
    """L and W [m] such that the compacted packing is height_ratio · a high (MODEL.md §7)."""
    g = spec.config.geometry
    solid = 4.0 / 3.0 * math.pi * float(np.sum(radius**3))
    height = g.height_ratio * spec.radius_mean
    area = solid / (g.phi_estimate * height)
    width = math.sqrt(area / g.aspect_ratio)
    return g.aspect_ratio * width, width


def prepare(spec: RunSpec, cache_dir: Path | None = None, log=None) -> Packing:
    """The packing of a run: loaded from cache_dir/<packing_id>.npz, or made and cached.

    Processes sharing the cache (a pool, job-array tasks) make each packing once: the
    maker holds cache_dir/<packing_id>.lock, the others wait for the file."""
    if cache_dir is None:
        return make_packing(spec, log)
    path = Path(cache_dir) / f"{spec.config.packing_id}.npz"
    lock = path.with_suffix(".lock")
    path.parent.mkdir(parents=True, exist_ok=True)
    while not path.exists():
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            if _stale(lock):
                lock.unlink(missing_ok=True)
            else:
                time.sleep(0.5)
            continue
        try:
            os.write(fd, f"{socket.gethostname()} {os.getpid()}".encode())
            os.close(fd)
            if not path.exists():  # made by another process meanwhile
                make_packing(spec, log).save(path)
        finally:
            lock.unlink(missing_ok=True)
    return Packing.load(path)


def _stale(lock: Path, max_age: float = 3600.0) -> bool:
    """A lock is stale if its maker (same host) is dead, or if it is older than max_age s."""
    try:
        host, pid = lock.read_text().split()
        age = time.time() - lock.stat().st_mtime
    except (OSError, ValueError):
        return False  # being written, or gone: look again
    if host == socket.gethostname():
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            pass
    return age > max_age


def make_packing(spec: RunSpec, log=None) -> Packing:
    """Random gas, compaction to P at reduced friction (Cundall damping), then gluing."""
    cfg = spec.config
    rng = np.random.default_rng(cfg.seed)
    radius = np.sort(draw_radii(spec, rng))[::-1].copy()  # large first: RSA packs better
    length, width = cell_size(spec, radius)
    if min(length, width) < 3.0 * (2.0 * radius.max()):
        raise PreparationError(
            f"cell {length:.3g} m x {width:.3g} m is too small for the largest sphere: "
            "use more particles (geometry.n_particles) or a lower geometry.height_ratio"
        )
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
    steps = compact(state, spec, log)
    glue(state, cfg.material.roughness)
    return Packing(state.x, state.radius, state.group, length, width, state.height, steps)


def compact(state: State, spec: RunSpec, log=None, check_every: int = 200) -> int:
    """Push the top plate down by a velocity servo until T_y = P in a balanced packing.

    The servo speed is compaction.plate_speed · a √(κ a / m) (impact overlaps ≈ that
    fraction of a). Converged when, averaged over `check_every` steps, |T_y − P| / P and
    the unbalanced force (mean |net force| on spheres over P d̄²) are both below
    compaction.tolerance. Returns the number of steps.
    """
    c = spec.config.compaction
    law = replace(spec.law, friction=math.tan(math.radians(c.friction_angle)))
    a = spec.radius_mean
    mass = spec.density * 4.0 / 3.0 * math.pi * a**3
    speed = c.plate_speed * a * math.sqrt(law.stiffness * a / mass)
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
    raise PreparationError(
        f"compaction did not converge in compaction.max_steps = {c.max_steps} steps "
        f"(T_y/P = {stress / p:.3f}, unbalanced force {unbalanced:.3g}); raise max_steps or "
        "compaction.tolerance"
    )


def glue(state: State, roughness: float) -> None:
    """Glue to each plate the spheres whose gap to it is below ε = ε_r a (MODEL.md §1)."""
    gap_bottom = state.x[:, 1] - state.radius
    gap_top = state.height - state.x[:, 1] - state.radius
    eps = roughness * state.radius
    state.group[:] = FREE
    state.group[gap_bottom < eps] = BOTTOM
    state.group[gap_top < eps] = TOP
    state.v[:] = 0.0
    state.omega[:] = 0.0
