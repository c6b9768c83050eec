"""DEM-PFV pore-pressure coupling as an engine force term (docs/model.md §5).

At every re-mesh: the periodic regular triangulation, the pore geometry, the conductances
K = α S R_h²/(2 η l), the entries of the volume-rate matrix E, the factorised pressure
system and the entries of the force matrix G (E and G are applied by the kernels of
_kernels/pfv.py, never assembled). Every step: V̇ = E ẋ from the sphere velocities and the plates' velocities
given to their plate points, p from L p = −V̇ + b (drained top plate p = 0, no flux
through the bottom), then the fluid forces G p on the spheres and on the plates (their
load enters T).

**Decision** (docs/model.md §5 says only a plate's normal velocity enters): the plate points
take their plate's full velocity, tangential part included. The glued layer slides with
its plate at ±V/2; with the plate points held still, the wall pores spanned by glued
spheres and plate points would be sheared and exchange fluid (spurious pressure dipoles
at every plate), while the plate and its glued layer are one rigid body (docs/model.md §1),
whose motion changes no pore volume when its points move with it.

Fluid stress share (compression-positive, like the Love–Weber sums): the fluid forces on
the solids F_v (spheres and plate points) give σ^fluid_{iy} = (1/V) Σ_v F_v,i y_v, whose
xy and yy components are τ_fluid = −σ_xy and σ_yy^fluid. This follows from the equilibrium
of every sphere in the Love–Weber identity; only the y column is defined (x and z are
periodic), which is all the τ and yy shares need. Under uniform p it gives σ_yy = p.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import outputs
from .._kernels import pfv as kp
from ..state import FREE, TOP, checkpoint_attributes, restore_attributes
from .pfv.coupling import force_weights, mean_pressure, plate_forces
from .pfv.geometry import conductances, pore_geometry, volume_gradients
from .pfv.solver import PressureSolver, extrapolate
from .pfv.triangulation import TOP_PLATE
from .term import TermBase

# CG tolerance of the drag-rate solves: λ moves by 5e-6 to 7e-4 relative (N = 1000 to
# 64 000), at half the cost
DRAG_RTOL = 1e-3
# The drag-rate power iteration: DRAG_ITERATIONS from a random start (a run's first mesh);
# afterwards it starts from the last mesh's dominant mode, which a re-mesh barely changes,
# and stops once its estimate changes by less than DRAG_STOP relative between two
# iterations. N = 1000, α = 100: 2 iterations a re-mesh instead of 20, and the estimate is
# 0.2-4 % above the 20 iterations from a random start (a growth ratio approaches λ from
# below, so closer; benchmarks/drag_rate.py).
DRAG_STOP = 1e-3
DRAG_ITERATIONS = 20


@dataclass(frozen=True)
class PoreFlowParams:
    """η [Pa s] and the permeability factor α of the conductances."""

    viscosity: float
    alpha: float = 1.0
    solver: str = "auto"  # PressureSolver method: "auto" (by size), "direct" or "cg"

    @classmethod
    def from_config(cls, cfg, rates) -> PoreFlowParams | None:
        """From the run configuration and its resolved rates (η [Pa s]); None when the
        term is off (dry, or no pore pressure)."""
        hydro = cfg.hydrodynamics
        if rates.viscosity <= 0 or not hydro.pore_pressure:
            return None
        return cls(viscosity=rates.viscosity, alpha=hydro.permeability_factor,
                   solver=hydro.pressure_solver)

    def make_term(self, law) -> PoreFlow:  # the fluid does not depend on the contact law
        return PoreFlow(self)

    def describe(self) -> str:
        return f"pore pressure (DEM-PFV, alpha = {self.alpha:g})"


class PoreFlow(TermBase):
    """The pore-pressure force term of a Simulation (see physics.term.ForceTerm)."""

    name = "pore_flow"
    records = outputs.PORE_FLOW  # what it records: its declaration in suspsim.outputs
    uses_remesh = True

    def __init__(self, params: PoreFlowParams):
        self.p = params
        self.n_remesh = 0
        self.pressure = np.zeros(0)  # pore pressures of the last step [Pa]
        self.forces = np.zeros((0, 3))  # fluid force on every vertex, last step [N]
        self.plate_force = np.zeros((2, 3))  # fluid force on the bottom / top plate [N]
        self._stale = False
        # the last drag-rate estimate's dominant mode (free-sphere velocities, then the
        # plate's), where the next one starts; drag_iterations: their total count
        self._drag_mode = np.zeros(0)
        self.drag_estimates = 0
        self.drag_iterations = 0

    def attach(self, sim, mesh) -> None:
        self.on_remesh(sim, mesh)

    def prepare(self, sim) -> None:
        if self._stale:  # restored from a checkpoint: the same mesh as before, rebuilt
            self._build(sim, sim.remesh.current(sim.state))
            self._stale = False

    def on_remesh(self, sim, mesh) -> None:
        self._build(sim, mesh)
        self._history = np.zeros((0, self.geom.n_pores))  # this mesh's last pressures (CG)
        self.n_remesh += 1
        sim.dt_stale = True

    def _build(self, sim, mesh) -> None:
        """Geometry, factorisation and the factors of E and G of the mesh."""
        tri = mesh.triangulation
        geom = pore_geometry(tri)
        k = conductances(geom, self.p.viscosity, self.p.alpha)
        self.tri, self.geom = tri, geom
        self.solver = PressureSolver(
            tri, geom, k, {"top": ("pressure", 0.0), "bottom": ("no_flux", None)},
            method=self.p.solver,
        )
        # V̇ = E ẋ and forces = G p, applied by kernels from their entries (no matrices)
        self._grad = volume_gradients(tri)
        self._weights, self._load = force_weights(geom)
        self._lambda = None  # drag rate of this mesh, estimated when the time step needs it

    def volume_rates(self, xdot: np.ndarray) -> np.ndarray:
        """V̇ = E ẋ [t] [m³/s] for vertex velocities xdot [n + m, 3] [m/s]."""
        out = np.empty(self.geom.n_pores)
        kp.volume_rates(self.tri.tets, self._grad, xdot, out)
        return out

    def vertex_forces(self, p: np.ndarray) -> np.ndarray:
        """G p [n + m, 3] [N]: the fluid forces on every vertex for pore pressures p [Pa]."""
        g = self.geom
        out = np.empty((len(self.tri.plate), 3))
        kp.fluid_forces(g.throat_i, g.throat_j, g.facet_vertices, self._weights,
                        g.boundary_facet_pore, g.boundary_facet_vertices, self._load, p, out)
        return out

    def add_forces(self, sim) -> None:
        s, n = sim.state, sim.state.n
        xdot = np.empty((len(self.tri.plate), 3))
        xdot[:n] = s.v
        # plate points move with their plate, like the glued spheres: the plate and its
        # glued layer are one rigid body, whose tangential motion changes no pore volume
        xdot[n:] = sim.v_bottom
        xdot[self.tri.plate_points(TOP_PLATE)] = sim.v_top
        # CG starts from the extrapolated last pressures of this mesh (the direct path ignores it)
        self.pressure = self.solver.solve(self.volume_rates(xdot),
                                          guess=extrapolate(self._history))
        self._history = np.concatenate([self._history[-2:], self.pressure[None]])
        self.forces = self.vertex_forces(self.pressure)
        sim.force += self.forces[:n]
        self.plate_force[:] = plate_forces(self.forces, self.tri)

    def plate_load(self) -> np.ndarray:
        return self.plate_force

    def sample(self, sim) -> dict[str, float]:
        """pore_pressure: fluid-volume-weighted mean pore pressure of the last step [Pa]."""
        return {"pore_pressure": mean_pressure(self.pressure, self.geom)
                if len(self.pressure) else 0.0}

    def statistics(self) -> dict[str, float | int]:
        return {"pore_flow_remeshes": self.n_remesh,
                "drag_iterations_per_estimate": self.drag_iterations
                / max(1, self.drag_estimates)}

    def glued_forces(self, sim) -> dict[str, np.ndarray]:
        return {"fluid": self.forces[: sim.state.n]}

    def stress_parts(self, sim) -> dict[str, np.ndarray]:
        s = sim.state
        y = np.empty(len(self.tri.plate))
        y[: s.n] = s.x[:, 1]
        y[s.n:] = np.where(self.tri.plate[s.n:] == TOP_PLATE, s.height, 0.0)
        sigma = np.zeros((3, 3))
        sigma[:, 1] = self.forces.T @ y
        return {"fluid": sigma}

    def drag_operator(self, sim, v_free: np.ndarray, plate_vy: float = 0.0
                      ) -> tuple[np.ndarray, float]:
        """M⁻¹ D (v, u): the fluid's deceleration [k, 3] of the free spheres moving at v
        [k, 3] and [scalar] of the top plate (with its glued spheres) moving at u = plate_vy
        in y, everything else at rest, D = −G L⁻¹ E [1/s · m/s]. The plate term is 0 when
        the plate is servo-driven (its velocity is then imposed, not integrated)."""
        s, n = sim.state, sim.state.n
        free = s.group == FREE
        dynamic = sim.plates.rigid_body
        body = np.r_[np.flatnonzero(s.group == TOP), self.tri.plate_points(TOP_PLATE)]
        xdot = np.zeros((len(self.tri.plate), 3))
        xdot[:n][free] = v_free
        if dynamic:
            xdot[body, 1] = plate_vy
        # CG: the estimate needs far less than the forces' accuracy (ignored by the direct path)
        force = self.vertex_forces(self.solver.solve(self.volume_rates(xdot), rtol=DRAG_RTOL))
        accel_plate = -force[body, 1].sum() / sim.plates.plate_mass if dynamic else 0.0
        return -force[:n][free] / s.mass[free, None], float(accel_plate)

    def drag_rate(self, sim, cold: bool = False) -> float:
        """Spectral radius of M⁻¹ D [1/s] by power iteration (docs/model.md §2): the explicit
        update of the fluid drag is stable for dt < 2/λ (real dominant eigenvalue). D is not
        symmetric (the force formula's drag share is not exactly the adjoint of E), so the
        estimate is the growth ratio of the iterate in the mass norm. It starts from the
        dominant mode of the last estimate and stops once the ratio changes by less than
        DRAG_STOP relative (at least two iterations); the first time, or with cold=True,
        from a random vector, it makes DRAG_ITERATIONS.

        The degrees of freedom are the free spheres' velocities and, when the top plate is
        a rigid body, its y velocity (mass: the plate mass): a plate lighter than its glued
        layer has a drag rate of its own above the spheres' (benchmarks/pfv_stability.py),
        which the time step must honour too."""
        free = sim.state.group == FREE
        k = int(free.sum())
        mass = sim.state.mass[free, None]
        plate_mass = sim.plates.plate_mass
        dynamic = sim.plates.rigid_body
        warm = not cold and len(self._drag_mode) == 3 * k + 1
        if warm:
            v, u = self._drag_mode[:-1].reshape(k, 3), float(self._drag_mode[-1])
        else:
            rng = np.random.default_rng(0)
            v = rng.normal(size=(k, 3))
            u = float(rng.normal())
        u = u if dynamic else 0.0
        norm = np.sqrt(np.sum(mass * v * v) + plate_mass * u * u)
        v, u = v / norm, u / norm
        lam = last = 0.0
        for it in range(DRAG_ITERATIONS):
            w, wu = self.drag_operator(sim, v, u)
            lam = float(np.sqrt(np.sum(mass * w * w) + plate_mass * wu * wu))
            v, u = w / max(lam, 1e-300), wu / max(lam, 1e-300)
            if warm and it >= 1 and abs(lam - last) <= DRAG_STOP * lam:
                break
            last = lam
        self._drag_mode = np.append(v.ravel(), u)
        self.drag_estimates += 1
        self.drag_iterations += it + 1
        return lam

    def add_limits(self, sim, limits) -> None:
        """The drag limit enters as a viscous coefficient m λ on every free sphere, so that
        m/Σc ≤ 1/λ (non-local, so it is estimated once per mesh)."""
        if self._lambda is None:
            self._lambda = self.drag_rate(sim)
        free = sim.state.group == FREE
        limits.c_trans[free] += sim.state.mass[free] * self._lambda

    _CHECKPOINT = ("n_remesh", "_history")
    _DRAG = ("_drag_mode", "drag_estimates", "drag_iterations")  # absent before 16 Dec

    def checkpoint(self) -> dict[str, np.ndarray]:
        return checkpoint_attributes(self, self._CHECKPOINT + self._DRAG)

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        restore_attributes(self, snap, self._CHECKPOINT)
        if all(k in snap for k in self._DRAG):
            restore_attributes(self, snap, self._DRAG)
        self._stale = True  # rebuilt from the schedule's last mesh at the next step
