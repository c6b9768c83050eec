"""Observables of one step: boundary stress, decomposed bulk stress, solid fractions, rates.

Stress sign convention (docs/model.md §6): the Love–Weber sums (1/V) Σ f ⊗ l are
compression-positive (they equal −Cauchy), so T_y ≈ σ_yy and the resisting shear stress is
τ = −σ_xy. Boundary stress: T_x = −F_x/S, T_y = +F_y/S with F the load of the sample on
the top plate and its glued spheres (both positive in a compressed sample resisting the
imposed shear; docs/model.md §1 writes T = −F/S, which would make T_y negative in compression).
"""

from __future__ import annotations

import math

import numpy as np

from .schema import PROFILE_SUMS, PROFILE_TAU_SHARES
from .state import BOTTOM, FREE, TOP, State, branch_vectors


def solid_volume_in_band(y: np.ndarray, radius: np.ndarray, y0: float, y1: float) -> float:
    """Volume [m³] of the parts of spheres (centres y [n], radii [n]) with y0 ≤ y ≤ y1."""

    def below(t):  # volume of each sphere below the plane y = centre + t, t in [-a, a]
        t = np.clip(t, -radius, radius)
        return math.pi * (radius + t) ** 2 * (2 * radius - t) / 3.0

    return float(np.sum(below(y1 - y) - below(y0 - y)))


def solid_fraction(state: State, radius: np.ndarray | None = None, band: float = 1.0) -> float:
    """Solid fraction of the central `band` fraction of the height (1: Σ(4/3)π a³ / (L W H))."""
    r = state.radius if radius is None else radius
    h = state.height
    if band >= 1.0:
        return float(4.0 / 3.0 * math.pi * np.sum(r**3) / state.volume)
    y0, y1 = 0.5 * h * (1 - band), 0.5 * h * (1 + band)
    return solid_volume_in_band(state.x[:, 1], r, y0, y1) / (state.area * (y1 - y0))


def inertial_stress(state: State, bins: int) -> np.ndarray:
    """σ^I = (1/V) Σ m v' ⊗ v' [3, 3] [Pa] over free spheres, v' relative to the mass-weighted
    mean velocity of the height bin (of `bins` equal bins) the sphere is in."""
    free = state.group == FREE
    if not free.any():
        return np.zeros((3, 3))
    y, v, m = state.x[free, 1], state.v[free], state.mass[free]
    b = np.clip((y / state.height * bins).astype(np.int64), 0, bins - 1)
    mass_bin = np.bincount(b, weights=m, minlength=bins)
    mean = np.stack([np.bincount(b, weights=m * v[:, c], minlength=bins) for c in range(3)], 1)
    mean /= np.maximum(mass_bin, 1e-300)[:, None]
    dv = v - mean[b]
    return np.einsum("k,ki,kj->ij", m, dv, dv) / state.volume


def glued_moment(state: State, force: np.ndarray) -> np.ndarray:
    """Σ f_k ⊗ l_k [3, 3] [N m] over the spheres glued to a plate, l_k from the sphere's
    foot on its plate to its centre (along y: only the y column is non-zero).

    force: [n, 3] forces [N] (the rows of free spheres are ignored). With f = m a − F, the
    force that holds a glued sphere to its plate (docs/model.md §6), this is the glued layers'
    share of the Love–Weber sum; split F by the terms it comes from, it splits the share.
    """
    out = np.zeros((3, 3))
    for group, foot in ((BOTTOM, 0.0), (TOP, state.height)):
        sel = state.group == group
        if sel.any():
            out[:, 1] += force[sel].T @ (state.x[sel, 1] - foot)
    return out


def glued_inertia(state: State) -> np.ndarray:
    """m a [n, 3] [N] of every sphere moving with a plate (zero rows for free spheres): the
    top plate accelerates at state.plate_accel, the bottom one at minus its x part."""
    out = np.zeros((state.n, 3))
    a = state.plate_accel
    top, bottom = state.group == TOP, state.group == BOTTOM
    out[top] = state.mass[top, None] * np.array([a[0], a[1], 0.0])
    out[bottom] = state.mass[bottom, None] * np.array([-a[0], 0.0, 0.0])
    return out


def shear_and_normal(sigma: np.ndarray) -> tuple[float, float]:
    """(τ, σ_yy) = (−σ_xy, σ_yy) of a compression-positive stress tensor [Pa]."""
    return float(-sigma[0, 1]), float(sigma[1, 1])


def coordination(state: State, n_contacts: np.ndarray) -> float:
    """Mean number of contacts (spheres and plates) per free sphere."""
    free = state.group == FREE
    return float(n_contacts[free].mean()) if free.any() else 0.0


# -- gap profiles ----------------------------------------------------------------------
def profile_centres(bins: int) -> np.ndarray:
    """Centres y/H [bins] of `bins` equal height bins on [0, 1]."""
    return (np.arange(bins) + 0.5) / bins


def height_bin(y: np.ndarray, height: float, bins: int) -> np.ndarray:
    """Index [n] of the equal height bin of [0, H] that each height y [n] [m] is in (points
    outside [0, H] go to the first or last bin)."""
    return np.clip((y / height * bins).astype(np.int64), 0, bins - 1)


def profile_sums(state: State, shear_rate: float, bins: int, pairs: dict) -> np.ndarray:
    """Height profiles of one configuration: [len(PROFILE_SUMS), bins], rows in the order
    of schema.PROFILE_SUMS.

    mass [kg], momentum_x [kg m/s] and momentum_x_scaled (m v_x / (shear_rate H)) [kg]:
    sums over every sphere (glued ones too: they carry the plate velocity into the first
    and last bins) whose centre is in the bin; phi: solid volume of the sphere slices
    within the bin (smooth radii, exact) over the bin volume L W H / bins; tau_<share> [Pa]:
    (1/V_bin) Σ f_x l_y over the pairs whose midpoint height is in the bin, f the force on
    i, l = x_j − x_i (minimum image): the pair part of the compression-positive share
    τ = −σ_xy, so that the mean over the bins is (1/V) Σ f_x l_y over all pairs.

    pairs: term name -> PairForces (Simulation.pair_forces()); their parts named in
    schema.PROFILE_TAU_SHARES are binned, other parts are ignored.
    """
    s = state
    out = np.zeros((len(PROFILE_SUMS), bins))
    row = {name: k for k, name in enumerate(PROFILE_SUMS)}
    y = s.x[:, 1]
    b = height_bin(y, s.height, bins)
    vx = s.v[:, 0]
    out[row["mass"]] = np.bincount(b, weights=s.mass, minlength=bins)
    out[row["momentum_x"]] = np.bincount(b, weights=s.mass * vx, minlength=bins)
    scale = shear_rate * s.height
    if scale > 0:
        out[row["momentum_x_scaled"]] = out[row["momentum_x"]] / scale
    else:  # no shear (compaction): the scaled velocity is undefined
        out[row["momentum_x_scaled"]] = np.nan
    edges = np.linspace(0.0, s.height, bins + 1)
    band_volume = s.area * s.height / bins
    out[row["phi"]] = [solid_volume_in_band(y, s.radius, edges[k], edges[k + 1])
                       for k in range(bins)]
    out[row["phi"]] /= band_volume
    for p in pairs.values():
        shares = [t for t in PROFILE_TAU_SHARES if t in p.parts]
        if not shares or len(p.i) == 0:
            continue
        l = branch_vectors(s.x, p.i, p.j, s.length, s.width)
        mid = height_bin(y[p.i] + 0.5 * l[:, 1], s.height, bins)
        for t in shares:
            out[row[f"tau_{t}"]] += np.bincount(
                mid, weights=p.parts[t][:, 0] * l[:, 1], minlength=bins) / band_volume
    return out


def steady_profiles(sums: np.ndarray) -> dict[str, np.ndarray]:
    """The schema.PROFILES [bins] from the per-sample rows [samples, len(PROFILE_SUMS),
    bins] of the steady window: velocities mass-weighted over the window (Σ m v / Σ m;
    NaN in a bin no sphere centre visited), phi and the tau shares the window means."""
    row = {name: k for k, name in enumerate(PROFILE_SUMS)}
    total = sums.sum(axis=0)
    mass = np.where(total[row["mass"]] > 0, total[row["mass"]], np.nan)
    mean = sums.mean(axis=0)
    return {
        "profile_velocity": total[row["momentum_x"]] / mass,
        "profile_velocity_scaled": total[row["momentum_x_scaled"]] / mass,
        "profile_phi": mean[row["phi"]],
        **{f"profile_tau_{t}": mean[row[f"tau_{t}"]] for t in PROFILE_TAU_SHARES},
    }
