"""Observables of one step: boundary stress, decomposed bulk stress, solid fractions, rates.

Stress sign convention (MODEL.md §6): the Love–Weber sums (1/V) Σ f ⊗ l are
compression-positive (they equal −Cauchy), so T_y ≈ σ_yy and the resisting shear stress is
τ = −σ_xy. Boundary stress: T_x = −F_x/S, T_y = +F_y/S with F the load of the sample on
the top plate and its glued spheres (both positive in a compressed sample resisting the
imposed shear; MODEL.md §1 writes T = −F/S, which would make T_y negative in compression).
"""

from __future__ import annotations

import math

import numpy as np

from .state import BOTTOM, FREE, TOP, State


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
    force that holds a glued sphere to its plate (MODEL.md §6), this is the glued layers'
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


def branch_vectors(
    x: np.ndarray, pi: np.ndarray, pj: np.ndarray, length: float, width: float
) -> np.ndarray:
    """Minimum-image branch vectors x_j − x_i [m], ndarray [p, 3], for x [n, 3] and pairs
    pi, pj [p]; the array version of _kernels.neighbours.pair_branch (same shift rule)."""
    b = x[pj] - x[pi]
    for axis, period in ((0, length), (2, width)):
        d = b[:, axis]
        b[:, axis] = np.where(
            d >= 0.5 * period, d - period, np.where(d < -0.5 * period, d + period, d)
        )
    return b


def shear_and_normal(sigma: np.ndarray) -> tuple[float, float]:
    """(τ, σ_yy) = (−σ_xy, σ_yy) of a compression-positive stress tensor [Pa]."""
    return float(-sigma[0, 1]), float(sigma[1, 1])


def coordination(state: State, n_contacts: np.ndarray) -> float:
    """Mean number of contacts (spheres and plates) per free sphere."""
    free = state.group == FREE
    return float(n_contacts[free].mean()) if free.any() else 0.0
