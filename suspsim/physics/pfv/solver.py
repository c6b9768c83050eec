"""Pore-pressure system of the DEM-PFV method (docs/model.md §5): L p = −V̇ + b.

Mass balance of every pore i: V̇_i = Σ_j K_ij (p_j − p_i) + Σ_b K_b (p_b − p_i), the second
sum over its boundary facets on plates with an imposed pressure. Hence L p = −V̇ + b with
L_ii = Σ_j K_ij + Σ_b K_b, L_ij = −K_ij, b_i = Σ_b K_b p_b (+ the mean-gradient terms).
L depends only on the geometry, so everything costly is done once per triangulation:
either a sparse Cholesky/LU factorisation reused by every solve (the direct path), or a
preconditioner for conjugate gradients (the iterative path, `method="cg"`), which skips the
factorisation and starts each solve from the caller's guess (see `extrapolate`).

Accuracy of the iterative path. The fluid forces are G p: on every facet the pressure
difference across it times an area, so a force error is a pressure-difference error, which
the energy norm ‖e‖_L = (Σ_throats K Δe² + Σ_reservoirs K_b e²)^½ (twice the dissipation
of the error flow) weighs alike. CG therefore stops on the estimated relative energy-norm
error of the free pores, √(rᵀ M⁻¹ r) ≤ rtol √(pᵀ b) (r = b − L p the residual, M⁻¹ the
preconditioner: rᵀ L⁻¹ r = ‖e‖²_L, and pᵀ b → ‖p‖²_L), criterion "energy". Measured
against the direct solve on the test packing and on sheared packings of 1000, 8000 and
64 000 spheres (benchmarks/bench_pfv_solver.py): with "amg" the estimate is within ~20 %
of the true energy error, and the relative force error ‖G δp‖₂ / ‖G p‖₂ over all vertices
is 1-1.6x the energy error in shear (1.2-1.6e-7 at rtol = 1e-7, warm-started), up to 7x
with large imposed pressure differences; so rtol = 1e-7 keeps it below 1e-6. (The worst
single sphere's error, over the rms sphere force, is 6-50x larger, growing with N: pores
with tiny conductances.) With "ic0" and "jacobi" the estimate is optimistic (M⁻¹ is far from L⁻¹ on
smooth errors): their force errors were 20-70x rtol, hence their default rtol = 1e-8
(DEFAULT_RTOL). The usual rule ‖r‖₂ ≤ rtol ‖b‖₂ (criterion "residual") is blind to smooth
errors, whose residual is small: at the same rtol its force errors were 1-100x rtol.

Boundary conditions (`boundary` dict):
- "top", "bottom": ("pressure", p) — **decision** (docs/model.md §5 leaves it open): each
  boundary facet on that plate is a throat from its pore to a reservoir at p behind the
  plate, with conductance K_b = α S_b R_b² / (2 η l_b) (geometry.boundary_conductances:
  R_b the pore's hydraulic radius, l_b the distance from its centroid to the plate).
  ("dirichlet", p): every pore with a boundary facet on that plate is held at p
  (eliminated from the system) — the YADE practice for its boundary cells; offered to
  compare. ("no_flux", None) or absent: nothing is added.
- "mean_gradient": (g_x, g_z) [Pa/m] or None: imposed mean pressure gradient across the
  periodic faces. The pressure is p = p' + g·x with p' periodic: an image of pore j
  translated by (T_x L, 0, T_z W) has pressure p_j + g_x T_x L + g_z T_z W (the jump of p
  across the x face, going from x = L back to x = 0, is −g_x L). Mean flow is along −g.
  With a gradient, an imposed plate pressure is the periodic part p': the reservoir
  behind a boundary facet is at p + g·x_f (x_f its centroid, in its pore's frame).
- "reference": p_ref or None: with no imposed pressure anywhere (both plates no-flux,
  e.g. flow driven by the mean gradient alone) the system is singular up to a constant;
  "reference" fixes the volume-weighted mean pore pressure to p_ref. Then Σ_i V̇_i must
  vanish (a closed cell cannot change volume): solve raises otherwise.
With no imposed pressure and no reference the system is singular: ValueError.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import csgraph

from ..._kernels import pfv as kp
from .geometry import FACES, PoreGeometry
from .triangulation import BOTTOM_PLATE, TOP_PLATE, Triangulation

try:  # CHOLMOD's supernodal Cholesky through cholespy (a dependency; SuperLU if missing)
    import cholespy as _cholespy
except ImportError:  # pragma: no cover - depends on the environment
    _cholespy = None

try:  # pyamg's algebraic multigrid, the CG preconditioner "amg" (optional)
    import pyamg as _pyamg
except ImportError:  # pragma: no cover - depends on the environment
    _pyamg = None

try:  # METIS's nested dissection (a dependency; the geometric ordering if it is missing)
    import pymetis as _pymetis
except ImportError:  # pragma: no cover - depends on the environment
    _pymetis = None

METHODS = ("auto", "direct", "splu", "cholmod", "cg")
ORDERINGS = ("auto", "metis", "geometric")
PRECONDITIONERS = ("auto", "amg", "ic0", "jacobi")
# CG tolerance per preconditioner (rtol=None): on the estimated relative energy-norm error of
# the pressure, for a relative force error below 1e-6 (module docstring); ic0's and jacobi's
# estimates are optimistic, hence their tighter tolerance
DEFAULT_RTOL = {"amg": 1e-7, "ic0": 1e-8, "jacobi": 1e-8}
CRITERIA = ("energy", "residual")
DEFAULT_MAXITER = 10_000
# method "auto": direct below this many free pores, CG (+ AMG) from it on. Measured with a
# re-mesh every 100 steps (benchmarks/bench_pfv_solver.py; CPU time per step, set-up and
# drag-rate estimate amortised): direct 49 against CG 66 ms at N = 8000 (54 500 pores),
# 669 against 408 ms at N = 64 000 (437 000 pores; there the factorisation alone takes 40 s
# and its 138 million nonzeros ~1.7 GB); the crossover is near N = 17 000, ~6.8 pores per
# sphere. With rarer re-meshes the direct path gains (its per-step solve is cheaper:
# 23 against 39 ms at N = 8000, 230 against 273 ms at N = 64 000).
AUTO_CG_PORES = 120_000
# method "direct" (and "auto" below AUTO_CG_PORES): CHOLMOD below this many free pores,
# SuperLU with METIS from it on. CHOLMOD (cholespy, reference BLAS) solves twice as fast,
# but its factorisation grows faster with N. CPU ms of one set-up and one solve, sheared
# coupled packings (benchmarks/bench_direct_solvers.py; SuperLU / CHOLMOD): N = 1000 (6900
# free pores) 115 / 146 and 2.08 / 0.96; N = 3000 (20 500) 574 / 1351 and 9.6 / 4.7;
# N = 8000 (54 800) 3249 / 8385 and 35 / 17. Over a re-mesh interval of 100 steps CHOLMOD
# costs 0.75 of SuperLU at N = 1000 and 1.19 at N = 3000: the crossover is near N = 2000.
CHOLMOD_MAX_PORES = 12_000
# pyamg's Ruge-Stüben set-up for "amg". The second coarsening pass (every strong F-F pair
# shares a C point) makes the interpolation good enough on these pore networks, whose
# conductances span six decades: CG needs 11 instead of 76 iterations (N = 8000, rtol 1e-7,
# from zero). θ = 0.5 (strong: ≥ half the largest coupling of the row) keeps the operator
# complexity at 3.3 instead of 4.7 for the same count; one forward Gauss-Seidel sweep before
# and one backward after (a symmetric V-cycle, as CG needs) costs 8.6 instead of 14 ms per
# cycle (two symmetric sweeps) for 12 instead of 11 iterations.
AMG_OPTIONS = {"CF": ("RS", {"second_pass": True}), "strength": ("classical", {"theta": 0.5}),
               "presmoother": ("gauss_seidel", {"sweep": "forward"}),
               "postsmoother": ("gauss_seidel", {"sweep": "backward"})}
# preconditioner "auto" (measured, see there); "ic0" if pyamg is not importable
AUTO_PRECONDITIONER = "amg"
_PLATES = {"bottom": BOTTOM_PLATE, "top": TOP_PLATE}
# relative tolerance of the compatibility check Σ rhs = 0 of a closed cell
CLOSED_TOLERANCE = 1e-9


def cholmod_available() -> bool:
    return _cholespy is not None


def metis_available() -> bool:
    return _pymetis is not None


def amg_available() -> bool:
    return _pyamg is not None


class ConvergenceError(RuntimeError):
    """Conjugate gradients did not reach the tolerance within maxiter iterations."""


class PressureSolver:
    """L p = rhs with L_ii = Σ_j K_ij (+ reservoir conductances), L_ij = −K_ij, Dirichlet
    pores (imposed pressure) eliminated; factorised (or preconditioned) once, reused by
    every `solve`.

    tri, geom: the triangulation and its pore geometry; K [f]: throat conductances
    (geometry.conductances); boundary: see the module docstring;
    method: "direct" (CHOLMOD below CHOLMOD_MAX_PORES free pores if importable, else
    SuperLU), "splu" (SuperLU with a nested-dissection ordering and diagonal pivots),
    "cholmod" (CHOLMOD's supernodal Cholesky through cholespy, with its own ordering),
    "cg" (preconditioned conjugate gradients, no factorisation) or "auto" (direct below
    AUTO_CG_PORES free pores, else CG);
    ordering (SuperLU's fill-reducing ordering): "metis" (METIS's nested dissection,
    pymetis), "geometric" (`nested_dissection`) or "auto" (METIS if importable);
    preconditioner (CG only): "amg" (pyamg's classical Ruge-Stüben multigrid, one V-cycle),
    "ic0" (zero-fill incomplete Cholesky), "jacobi" (the diagonal) or "auto" (AUTO_PRECONDITIONER);
    rtol, maxiter (CG only): the tolerance on the estimated relative energy-norm error of
    the pressure (None: DEFAULT_RTOL of the preconditioner, module docstring) and the
    iteration limit (ConvergenceError beyond it);
    K_boundary [b]: reservoir conductances of the boundary facets; by default derived from
    K with the same α/η (K must then be proportional to geom.conductance_factor(), as
    geometry.conductances gives).

    Attributes after construction: method, ordering (None for CG, "cholmod" for CHOLMOD's
    own), preconditioner (None for the direct path), setup_seconds (ordering +
    factorisation, or preconditioner set-up; also as factor_seconds); after each CG solve: last_iterations, last_residual (relative
    residual), last_error (estimated relative energy-norm error).
    """

    def __init__(self, tri: Triangulation, geom: PoreGeometry, K, boundary: dict,
                 method: str = "auto", K_boundary=None, ordering: str = "auto",
                 preconditioner: str = "auto", rtol: float | None = None,
                 maxiter: int = DEFAULT_MAXITER):
        t, f = geom.n_pores, geom.n_throats
        if tri.n_tets != t:
            raise ValueError(f"geometry has {t} pores, the triangulation {tri.n_tets}")
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (f,):
            raise ValueError(f"K must have one value per throat ({f}), got {K.shape}")
        if not np.all(np.isfinite(K)) or np.any(K < 0):
            raise ValueError("conductances must be finite and non-negative")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if ordering not in ORDERINGS:
            raise ValueError(f"ordering must be one of {ORDERINGS}, got {ordering!r}")
        if ordering == "metis" and _pymetis is None:
            raise ValueError("ordering 'metis' needs pymetis, which is not importable")
        if method == "cholmod" and _cholespy is None:
            raise ValueError("method 'cholmod' needs cholespy, which is not importable")
        if preconditioner not in PRECONDITIONERS:
            raise ValueError(f"preconditioner must be one of {PRECONDITIONERS}, got "
                             f"{preconditioner!r}")
        if preconditioner == "amg" and _pyamg is None:
            raise ValueError("preconditioner 'amg' needs pyamg, which is not importable")
        if (rtol is not None and not 0 < rtol < 1) or maxiter < 1:
            raise ValueError(f"rtol must be in (0, 1) and maxiter ≥ 1, got {rtol}, {maxiter}")
        unknown = set(boundary) - {"top", "bottom", "mean_gradient", "reference"}
        if unknown:
            raise ValueError(f"unknown boundary keys {sorted(unknown)}")
        self.tri, self.geom, self.K = tri, geom, K
        self.boundary = dict(boundary)

        # -- plates ----------------------------------------------------------------------
        kinds = {}
        for name, code in _PLATES.items():
            spec = boundary.get(name, ("no_flux", None))
            if spec is None:
                spec = ("no_flux", None)
            kind, value = spec
            if kind not in ("pressure", "dirichlet", "no_flux"):
                raise ValueError(f"boundary[{name!r}]: kind must be 'pressure', 'dirichlet' "
                                 f"or 'no_flux', got {kind!r}")
            if kind != "no_flux" and not np.isfinite(float(value)):
                raise ValueError(f"boundary[{name!r}]: pressure must be a finite number")
            kinds[code] = (kind, None if kind == "no_flux" else float(value))
        self._kinds = kinds

        g = boundary.get("mean_gradient")
        self.mean_gradient = np.zeros(2) if g is None else np.asarray(g, float).reshape(2)
        ref = boundary.get("reference")
        imposed = any(k != "no_flux" for k, _ in kinds.values())
        if imposed and ref is not None:
            raise ValueError("'reference' is only for cells with no imposed pressure "
                             "(both plates no-flux)")
        if not imposed and ref is None:
            raise ValueError(
                "no imposed pressure anywhere: the incompressible pressure system is "
                "singular (defined up to a constant, and solvable only if the total volume "
                "is conserved). Impose a pressure on a plate, e.g. boundary['top'] = "
                "('pressure', 0.0), or fix the mean pressure with boundary['reference'] = "
                "p_ref")
        self.reference = None if ref is None else float(ref)

        # -- reservoir conductances of the boundary facets ---------------------------------
        bplate = geom.boundary_facet_plate
        res = np.array([kinds[int(c)][0] == "pressure" for c in bplate], dtype=bool)
        if K_boundary is None:
            kb = self._default_boundary_conductances() if np.any(res) else np.zeros(
                len(bplate))
        else:
            kb = np.asarray(K_boundary, dtype=np.float64)
            if kb.shape != bplate.shape or np.any(kb < 0) or not np.all(np.isfinite(kb)):
                raise ValueError(f"K_boundary must have one finite value ≥ 0 per boundary "
                                 f"facet ({len(bplate)})")
        self.K_boundary = np.where(res, kb, 0.0)
        # reservoir pressure behind each boundary facet (periodic part + g·x_f)
        pres = np.array([kinds[int(c)][1] if kinds[int(c)][1] is not None else 0.0
                         for c in bplate])
        self._reservoir = pres + self._gradient_at_boundary_facets()

        # -- Dirichlet pores ---------------------------------------------------------------
        fixed = np.full(t, np.nan)
        for code, (kind, value) in kinds.items():
            if kind == "dirichlet":
                pores = geom.boundary_facet_pore[bplate == code]
                if np.any(np.isfinite(fixed[pores]) & (fixed[pores] != value)):
                    raise ValueError("a pore touches both plates with different imposed "
                                     "pressures")
                fixed[pores] = value
        centroids = tri.vertex_positions().mean(axis=1)
        if np.any(self.mean_gradient != 0):
            # with a gradient a held pore holds the periodic part: p = p_b + g·x (centroid)
            held = np.isfinite(fixed)
            fixed[held] += centroids[held][:, [0, 2]] @ self.mean_gradient
        if self.reference is not None:
            fixed[0] = 0.0  # gauge; shifted to the reference mean after each solve
        self.dirichlet = np.isfinite(fixed)
        self.free = np.flatnonzero(~self.dirichlet)

        # -- the matrix, the constant right-hand side, the factorisation -------------------
        i, j = geom.throat_i, geom.throat_j
        diag = np.bincount(i, K, t) + np.bincount(j, K, t)
        np.add.at(diag, geom.boundary_facet_pore, self.K_boundary)
        lap = sp.coo_matrix((np.r_[-K, -K], (np.r_[i, j], np.r_[j, i])), shape=(t, t)).tocsr()
        lap = (lap + sp.diags(diag)).tocsr()
        self.matrix = lap
        # b: reservoirs, and the mean-gradient jumps: flux i→j = K (p_i − p_j − Δ_ij)
        b = np.zeros(t)
        np.add.at(b, geom.boundary_facet_pore, self.K_boundary * self._reservoir)
        self._delta = self._gradient_jumps()
        b += np.bincount(i, K * self._delta, t) - np.bincount(j, K * self._delta, t)
        self._b = b
        p_fixed = np.where(self.dirichlet, fixed, 0.0)
        self._p_fixed = p_fixed
        self._b_free = b[self.free] - lap[self.free][:, self.dirichlet] @ p_fixed[
            self.dirichlet]
        a = lap[self.free][:, self.free].tocsc()
        if method == "auto":
            method = "cg" if len(self.free) >= AUTO_CG_PORES else "direct"
        if method == "direct":
            small = len(self.free) < CHOLMOD_MAX_PORES
            method = "cholmod" if _cholespy is not None and small else "splu"
        self.method = method
        t0 = time.perf_counter()
        if method == "cg":
            self.ordering = None
            self.preconditioner = (AUTO_PRECONDITIONER if _pyamg is not None else "ic0") if (
                preconditioner == "auto") else preconditioner
            self._cg = ConjugateGradients(a.tocsr(), self.preconditioner, rtol, maxiter)
            self._solve = None
        else:
            self.preconditioner = None
            self.ordering = "cholmod" if method == "cholmod" else (
                ("metis" if _pymetis is not None else "geometric") if ordering == "auto"
                else ordering)
            self._solve = _factorise(a, self.method, centroids[self.free], self.ordering)
        self.setup_seconds = self.factor_seconds = time.perf_counter() - t0
        self.last_iterations = 0
        self.last_residual = self.last_error = 0.0

    # -- public ---------------------------------------------------------------------------

    def solve(self, volume_rate, guess=None, rtol: float | None = None) -> np.ndarray:
        """Pressures p [t] [Pa] given the pore volume rates V̇ [t] [m³/s] (= E ẋ):
        Σ_j K_ij (p_j − p_i) (+ reservoir inflow) = V̇_i in every free pore.

        guess [t] [Pa] (CG only; ignored by the direct path): the starting pressure, e.g.
        the previous step's on this mesh or `extrapolate` of the last ones; None starts
        from zero. rtol (CG only): this solve's tolerance instead of the solver's."""
        vr = np.asarray(volume_rate, dtype=np.float64)
        if vr.shape != (self.geom.n_pores,):
            raise ValueError(f"volume_rate must have one value per pore "
                             f"({self.geom.n_pores}), got {vr.shape}")
        if self.reference is not None:
            total = float(np.sum(self._b - vr))
            scale = float(np.sum(np.abs(vr)) + np.sum(np.abs(self._b)))
            if abs(total) > CLOSED_TOLERANCE * scale + 1e-300:
                raise ValueError(f"closed cell (no imposed pressure): the pore volume "
                                 f"rates must sum to 0 (incompressible fluid), got "
                                 f"Σ V̇ = {float(np.sum(vr)):.6g} m³/s")
        p = self._p_fixed.copy()
        rhs = self._b_free - vr[self.free]
        if self._solve is not None:
            p[self.free] = self._solve(rhs)
        else:
            x0 = None
            if guess is not None:
                g = np.asarray(guess, dtype=np.float64)
                if g.shape != (self.geom.n_pores,):
                    raise ValueError(f"guess must have one value per pore "
                                     f"({self.geom.n_pores}), got {g.shape}")
                # with a reference the unknowns are the pressures less the gauge pore's
                x0 = g[self.free] - (g[0] if self.reference is not None else 0.0)
            p[self.free] = self._cg.solve(rhs, x0, self._cg.rtol if rtol is None else rtol)
            self.last_iterations = self._cg.last_iterations
            self.last_residual = self._cg.last_residual
            self.last_error = self._cg.last_error
        if self.reference is not None:
            v = self.geom.volume
            p += self.reference - float(np.dot(v, p) / v.sum())
        return p

    def fluxes(self, p) -> np.ndarray:
        """Throat fluxes q_ij = K_ij (p_i − p_j − Δ_ij) [f] [m³/s] from pore i to pore j
        (Δ_ij the mean-gradient jump of pore j's adjacent image)."""
        p = np.asarray(p, dtype=np.float64)
        g = self.geom
        return self.K * (p[g.throat_i] - p[g.throat_j] - self._delta)

    def boundary_fluxes(self, p, volume_rate=None) -> np.ndarray:
        """Flux [b] [m³/s] out of each boundary facet's pore through the plate into the
        reservoir behind it: K_b (p_i − p_b) on "pressure" plates, 0 on no-flux plates; on
        "dirichlet" plates the flux the held pore must shed to the plate (needs
        volume_rate; split among a pore's boundary facets by area)."""
        p = np.asarray(p, dtype=np.float64)
        g = self.geom
        out = self.K_boundary * (p[g.boundary_facet_pore] - self._reservoir)
        dmask = np.array([self._kinds[int(c)][0] == "dirichlet"
                          for c in g.boundary_facet_plate], dtype=bool)
        if np.any(dmask):
            if volume_rate is None:
                raise ValueError("boundary fluxes on a 'dirichlet' plate need volume_rate")
            vr = np.asarray(volume_rate, dtype=np.float64)
            q = self.fluxes(p)
            t = g.n_pores
            # outflow to neighbours, then the balance: shed = −outflow − V̇
            outflow = np.bincount(g.throat_i, q, t) - np.bincount(g.throat_j, q, t)
            outflow += np.bincount(g.boundary_facet_pore, np.where(dmask, 0.0, out), t)
            shed = -outflow - vr
            pore = g.boundary_facet_pore[dmask]
            area = g.boundary_facet_area[dmask]
            total_area = np.bincount(pore, area, t)
            out[dmask] = shed[pore] * area / total_area[pore]
        return out

    def plate_flux(self, p, plate: str, volume_rate=None) -> float:
        """Total flux [m³/s] out of the sample through a plate ("bottom" or "top")."""
        code = _PLATES[plate]
        q = self.boundary_fluxes(p, volume_rate)
        return float(np.sum(q[self.geom.boundary_facet_plate == code]))

    def periodic_flux(self, p) -> np.ndarray:
        """Total flux [2] [m³/s] through the periodic x face (x = L) in +x and the z face in
        +z: Σ_f q_f T_f over the throats that cross them."""
        q = self.fluxes(p)
        return q @ self.geom.throat_shift.astype(np.float64)

    # -- internals ------------------------------------------------------------------------

    def _default_boundary_conductances(self) -> np.ndarray:
        g = self.geom
        factor = g.conductance_factor()
        ok = factor > 0
        ratio = self.K[ok] / factor[ok]
        if len(ratio) == 0 or not np.all(np.abs(ratio - ratio[0]) <= 1e-9 * abs(ratio[0])):
            raise ValueError("K is not α/η × geometry.conductance_factor(): give the "
                             "reservoir conductances K_boundary explicitly")
        return ratio[0] * g.boundary_conductance_factor()

    def _gradient_jumps(self) -> np.ndarray:
        gx, gz = self.mean_gradient
        s = self.geom.throat_shift
        return gx * s[:, 0] * self.tri.length + gz * s[:, 1] * self.tri.width

    def _gradient_at_boundary_facets(self) -> np.ndarray:
        gx, gz = self.mean_gradient
        g = self.geom
        if gx == 0 and gz == 0:
            return np.zeros(len(g.boundary_facet_pore))
        pos = self.tri.vertex_positions()
        pb = pos[g.boundary_facet_pore[:, None], FACES[g.boundary_facet_face]]
        cen = pb.mean(axis=1)
        return gx * cen[:, 0] + gz * cen[:, 2]


def extrapolate(history) -> np.ndarray | None:
    """Starting pressure [t] for the next CG solve on the same mesh from the solutions of
    the last steps, history [k, t] (oldest first, k ≥ 0): None (start from zero) if k = 0,
    the last one if k = 1, linear extrapolation if k = 2, quadratic if k ≥ 3 (its last 3).

    Why: between re-meshes L is fixed and V̇ = E ẋ drifts smoothly with the velocities, so
    successive solutions lie nearly on a polynomial in time. On sheared packings (N = 1000,
    8000) the relative residual of the start is 5e-3 from the last solution, 6e-5 from the
    linear and 2e-6 from the quadratic extrapolation (a floor: the non-smooth part of the
    contact forces; projecting on more past solutions does no better)."""
    h = np.asarray(history, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"history must be [k, t], got shape {h.shape}")
    k = len(h)
    if k == 0:
        return None
    if k == 1:
        return h[-1].copy()
    if k == 2:
        return 2.0 * h[-1] - h[-2]
    return 3.0 * h[-1] - 3.0 * h[-2] + h[-3]


class ConjugateGradients:
    """Preconditioned conjugate gradients for the SPD matrix a [k, k] (CSR) of the free
    pores, the preconditioner built once (per mesh).

    preconditioner: "amg" (pyamg's classical Ruge-Stüben hierarchy with AMG_OPTIONS, one
    V-cycle: forward Gauss-Seidel down, backward up, R = Pᵀ, so the preconditioner is SPD), "ic0"
    (zero-fill incomplete Cholesky, _kernels.pfv.ic0_factor: it exists for the pore
    Laplacian, an M-matrix) or "jacobi" (the inverse diagonal). criterion: "energy" stops
    when rᵀ M⁻¹ r ≤ rtol² xᵀ b (estimated relative energy-norm error, module docstring),
    "residual" when ‖r‖₂ ≤ rtol ‖b‖₂ (r the recursively updated residual b − a x).
    After each solve: last_iterations, last_residual (‖r‖₂/‖b‖₂), last_error (the
    estimate √(rᵀ M⁻¹ r / xᵀ b), nan for "residual").

    Raises ValueError at construction if a is singular (a group of pores connected to no
    imposed pressure, e.g. through zero conductances), and ConvergenceError if a solve
    does not converge in maxiter iterations.
    """

    def __init__(self, a, preconditioner: str, rtol: float | None = None,
                 maxiter: int = DEFAULT_MAXITER, criterion: str = "energy"):
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
        self.criterion = criterion
        a = sp.csr_matrix(a, dtype=np.float64)
        a.sum_duplicates()
        a.sort_indices()
        if preconditioner not in DEFAULT_RTOL:
            raise ValueError(f"preconditioner must be one of {tuple(DEFAULT_RTOL)}, got "
                             f"{preconditioner!r}")
        rtol = DEFAULT_RTOL[preconditioner] if rtol is None else float(rtol)
        self.a, self.rtol, self.maxiter = a, rtol, int(maxiter)
        self.kind = preconditioner
        self.last_iterations, self.last_residual, self.last_error = 0, 0.0, 0.0
        k = a.shape[0]
        self._indptr = a.indptr.astype(np.int64)
        self._indices = a.indices.astype(np.int64)
        if k:
            _check_anchored(a)
        if preconditioner == "jacobi":
            inv = 1.0 / a.diagonal()
            self._apply = lambda r, out: np.multiply(inv, r, out=out)
        elif preconditioner == "ic0":
            lp, li, lv = kp.ic0_factor(self._indptr, self._indices, a.data)
            if k and lp[0] < 0:
                raise ValueError("incomplete Cholesky broke down: the matrix is not a "
                                 "positive-definite M-matrix")
            self._apply = lambda r, out: kp.ic0_solve(lp, li, lv, r, out)
        elif preconditioner == "amg":
            if _pyamg is None:
                raise ValueError("preconditioner 'amg' needs pyamg, which is not importable")
            ml = _pyamg.ruge_stuben_solver(a, **AMG_OPTIONS) if k > 1 else None
            self.hierarchy = ml
            if ml is None:
                self._apply = lambda r, out: np.divide(r, a.diagonal(), out=out)
            else:
                self._apply = _v_cycle(ml)
        else:
            raise ValueError(f"preconditioner must be one of {PRECONDITIONERS[1:]}, got "
                             f"{preconditioner!r}")

    def solve(self, b, x0=None, rtol: float | None = None) -> np.ndarray:
        """x [k] with a x = b [k] to the tolerance, starting from x0 [k] (zero if None)."""
        rtol = self.rtol if rtol is None else float(rtol)
        energy = self.criterion == "energy"
        b = np.ascontiguousarray(b, dtype=np.float64)
        k = len(b)
        bb = kp.dot(b, b)
        self.last_iterations = 0
        if bb == 0.0:  # a is non-singular: the solution is zero
            self.last_residual = self.last_error = 0.0
            return np.zeros(k)
        x = np.zeros(k) if x0 is None else np.array(x0, dtype=np.float64)
        ip, ix, data = self._indptr, self._indices, self.a.data
        q = np.empty(k)
        kp.csr_matvec(ip, ix, data, x, q)
        r = b - q
        rr = kp.dot(r, r)
        z = np.empty(k)
        p = None
        it, rz, tol2 = 0, 0.0, rtol * rtol
        while True:
            if not energy and rr <= tol2 * bb:
                break
            self._apply(r, z)
            rz_new = kp.dot(r, z)
            if rz_new < 0.0:
                raise ValueError("the preconditioner is not positive definite")
            # relative energy-norm error: ‖e‖²_a = rᵀ a⁻¹ r ≈ rᵀ M⁻¹ r, ‖x‖²_a ≈ xᵀ b
            if energy and rz_new <= tol2 * kp.dot(x, b):
                break
            if it >= self.maxiter:
                self._record(it, rr, bb, rz_new, x, b)
                raise ConvergenceError(
                    f"conjugate gradients ({self.kind}) did not converge in {it} iterations "
                    f"(relative residual {self.last_residual:.3g}, estimated relative "
                    f"error {self.last_error:.3g}, tolerance {rtol:.3g})")
            if p is None:
                p = z.copy()
            else:
                kp.cg_direction(p, z, rz_new / rz)
            rz = rz_new
            kp.csr_matvec(ip, ix, data, p, q)
            pq = kp.dot(p, q)
            if not pq > 0.0:
                raise ValueError("conjugate gradients broke down (pᵀ L p ≤ 0): the "
                                 "pressure system is singular or not positive definite")
            rr = kp.cg_update(x, r, p, q, rz / pq)
            it += 1
        self._record(it, rr, bb, rz_new if energy else float("nan"), x, b)
        return x

    def _record(self, it, rr, bb, rz, x, b):
        self.last_iterations = it
        self.last_residual = float(np.sqrt(rr / bb))
        xb = kp.dot(x, b)
        self.last_error = float(np.sqrt(rz / xb)) if xb > 0 else float("inf")


def _v_cycle(ml):
    """apply(r, out): out = one V-cycle of pyamg's hierarchy ml on r from zero, the same
    operations as ml.aspreconditioner(cycle="V") without its residual norms, whose numpy
    dot products (OpenBLAS, threaded) made a cycle ~3x slower on the shared machine."""
    levels, coarse = ml.levels, ml.coarse_solver

    def apply(r, out):
        rhs, xs = [r], []
        for lvl in levels[:-1]:
            b = rhs[-1]
            x = np.zeros_like(b)
            lvl.presmoother(lvl.A, x, b)
            xs.append(x)
            rhs.append(lvl.R @ (b - lvl.A @ x))
        xc = coarse(levels[-1].A, rhs[-1])
        for lvl, x, b in zip(levels[-2::-1], xs[::-1], rhs[-2::-1]):
            x += lvl.P @ xc
            lvl.postsmoother(lvl.A, x, b)
            xc = x
        out[:] = xc

    return apply


def _check_anchored(a) -> None:
    """ValueError unless every connected group of free pores exchanges fluid with an
    imposed pressure: a row whose diagonal exceeds the sum of its off-diagonal magnitudes
    (a reservoir or a held neighbour) anchors its group; a group without one makes the
    matrix singular (pressure defined up to a constant there)."""
    k = a.shape[0]
    diag = a.diagonal()
    if np.any(~(diag > 0)):
        raise ValueError("singular pressure system: a free pore has no conductance at all "
                         "(zero diagonal)")
    absrow = np.abs(a) @ np.ones(k)
    # the Laplacian's row sums cancel to round-off unless the row is anchored
    anchored = (2.0 * diag - absrow) > 1e-12 * diag
    graph = a.copy()
    graph.eliminate_zeros()  # a zero conductance joins nothing
    n_groups, label = csgraph.connected_components(graph, directed=False)
    ok = np.zeros(n_groups, bool)
    ok[label[anchored]] = True
    if not np.all(ok):
        bad = int(np.sum(~ok[label]))
        raise ValueError(f"singular pressure system: {int(np.sum(~ok))} group(s) of "
                         f"{bad} pore(s) connected to no imposed pressure (their pressure "
                         "is defined only up to a constant)")


def _factorise(a, method, coords, ordering="geometric"):
    """A solve function for the SPD matrix a (csc), coords [k, 3] the positions of its
    unknowns (for the geometric nested-dissection ordering of the SuperLU path)."""
    if a.shape[0] == 0:
        return lambda rhs: np.zeros(0)
    if method == "cholmod":
        # CHOLMOD picks its own fill-reducing ordering (a METIS ordering given to it
        # first changes nothing); costs against SuperLU: CHOLMOD_MAX_PORES
        csc = a.tocsc()
        factor = _cholespy.CholeskySolverD(
            a.shape[0], csc.indptr.astype(np.int32), csc.indices.astype(np.int32),
            csc.data.astype(np.float64), _cholespy.MatrixType.CSC)

        def solve(rhs):
            x = np.empty(a.shape[0])
            factor.solve(np.ascontiguousarray(rhs, dtype=np.float64), x)
            return x

        solve.factor = factor
        return solve
    # SuperLU's own orderings fill badly on these 3-D pore graphs (N = 8000: COLAMD 20 s,
    # MMD_AT_PLUS_A ~ 10 min); a nested dissection, kept by a natural column order and
    # diagonal pivots (L is SPD), factorises in ~1-2 s. METIS's separators fill about
    # half as much as the geometric ones (N = 1000, 6800 pores: 0.37 against 0.66 million
    # nonzeros in L), which halves the factorisation and cuts every solve by ~40 %.
    coo = a.tocoo()
    off = coo.row != coo.col
    if ordering == "metis":
        perm = metis_ordering(coo.row[off], coo.col[off], a.shape[0])
    else:
        perm = nested_dissection(coo.row[off], coo.col[off], coords)
    ap = a[perm][:, perm].tocsc()
    lu = spla.splu(ap, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))

    def solve(rhs):
        return lu.solve(np.asarray(rhs, dtype=np.float64)[perm])[inv]

    solve.factor = lu
    return solve


def metis_ordering(rows, cols, n: int) -> np.ndarray:
    """METIS's nested-dissection ordering [n] (METIS_NodeND through pymetis, deterministic)
    of a sparse symmetric matrix with off-diagonal pattern (rows, cols), both directions."""
    order = np.argsort(rows, kind="stable")
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    perm, _ = _pymetis.nested_dissection(_pymetis.CSRAdjacency(indptr, cols[order]))
    return np.asarray(perm, dtype=np.int64)


def nested_dissection(rows, cols, coords, leaf: int = 64) -> np.ndarray:
    """Fill-reducing ordering [k] of a sparse symmetric matrix with off-diagonal pattern
    (rows, cols) (both directions) whose unknowns sit at coords [k, 3].

    Geometric nested dissection, all parts of a level at once: each part with more than
    `leaf` nodes is split at the median of its widest coordinate, and the nodes of the
    lower half with a neighbour in the upper half (across the cut or across a periodic
    face: the graph knows) form its separator. Order: the leaves by part, then the
    separators, deepest level first (every separator after both of its halves).
    """
    n = len(coords)
    part = np.zeros(n, np.int64)
    active = np.ones(n, bool)
    sep_level = np.full(n, -1, np.int64)
    level = 0
    while True:
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        big = np.bincount(part[idx])[part[idx]] > leaf
        if not np.any(big):
            break
        idx = idx[big]
        pi = part[idx]
        n_parts = int(pi.max()) + 1
        ext = np.empty((n_parts, 3))
        for ax in range(3):
            hi = np.full(n_parts, -np.inf)
            lo = np.full(n_parts, np.inf)
            np.maximum.at(hi, pi, coords[idx, ax])
            np.minimum.at(lo, pi, coords[idx, ax])
            ext[:, ax] = hi - lo
        axis = np.argmax(np.where(np.isfinite(ext), ext, -1.0), axis=1)[pi]
        order = np.lexsort((coords[idx, axis], pi))
        ps = pi[order]
        rank = np.arange(len(order)) - np.searchsorted(ps, ps, side="left")
        side = np.zeros(n, np.int64)
        side[idx[order]] = rank >= np.bincount(ps)[ps] // 2
        inside = np.zeros(n, bool)
        inside[idx] = True
        cut = (inside[rows] & inside[cols] & (part[rows] == part[cols]) & (side[rows] == 0)
               & (side[cols] == 1))
        sep = np.zeros(n, bool)
        sep[rows[cut]] = True
        sep_level[sep] = level
        active[sep] = False
        # every active part gets a fresh id (small ones keep theirs doubled): no clash
        part[active] *= 2
        part[idx] += side[idx]
        level += 1
    leaves = np.flatnonzero(active)
    seps = np.flatnonzero(~active)
    return np.r_[leaves[np.argsort(part[leaves], kind="stable")],
                 seps[np.lexsort((part[seps], -sep_level[seps]))]]
