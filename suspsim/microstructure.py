"""Angular microstructure of the interactions in the xy-plane (docs/model.md §7, Fig. 13).

Each interaction (pair i < j) is binned by the angle θ ∈ [0, π) of its branch vector
l = x_j − x_i (minimum image) projected on the xy-plane, measured from x: θ = atan2(l_y,
l_x) mod π (a pair and its reverse are the same direction). Under the imposed shear
(u_x = γ̇ y) the extensional axis is at π/4 and the compressional one at 3π/4.

One sample (`sample_bins`) gives per-bin sums; `steady_profiles` averages the samples of
the steady window into the dataset variables of docs/datasets.md (dimension `theta`):

- contact_density: P(θ) = N_c(θ) / (dθ N_s) [1/rad], contacts (the contact law's h < ε, or
  h < 0 in offset mode) between spheres, N_s the number of spheres; ∫ P dθ = contacts per
  sphere (half the sphere–sphere coordination).
- gap_mean: mean h / (a_i + a_j) of the interactions (the lubrication pairs when there is
  lubrication, else the contact pairs).
- vn_mean: mean (v_j − v_i)·n / ((a_i + a_j) γ̇), n = l/|l|: > 0 for separating pairs.
- vs_mean: mean in-plane shear velocity of the surfaces, (v_j − v_i − (a_i ω_i + a_j ω_j)
  × n)·t / ((a_i + a_j) γ̇) with t = e_z × n_xy / |n_xy| (θ + π/2 direction in the plane).
- tau_<term>_density: density of the share of τ = −σ_xy carried by the pairs of each term,
  normalised by P: (1/(V P dθ)) Σ_bin f_x l_y, f the force on i, so that ∫ dθ = τ_term / P
  (pair interactions only: the plate contacts carry a few % of τ_contact).
"""

from __future__ import annotations

import math

import numpy as np

from .physics.term import PairForces
from .schema import MICRO_SUMS
from .state import State, branch_vectors


def bin_centres(bins: int) -> np.ndarray:
    """Centres [rad] of `bins` equal bins on [0, π)."""
    return (np.arange(bins) + 0.5) * math.pi / bins


def angle_bins(l: np.ndarray, bins: int) -> np.ndarray:
    """Bin index [p] of θ = atan2(l_y, l_x) mod π for branch vectors l [p, 3]."""
    theta = np.mod(np.arctan2(l[:, 1], l[:, 0]), math.pi)
    return np.minimum((theta * bins / math.pi).astype(np.int64), bins - 1)


def sample_bins(
    state: State, shear_rate: float, bins: int, contacts: PairForces,
    lubrication: PairForces | None = None,
) -> np.ndarray:
    """Per-bin sums [len(MICRO_SUMS), bins] of one configuration.

    contacts: the contact term's pairs (part 'contact': the contact force on i [N];
    in_contact: the pairs within the contact reach); lubrication: the lubrication pairs
    (parts 'lub_normal', 'lub_shear': the force on i [N]), or None without lubrication
    (then the interactions are the contacts).
    """
    s = state
    out = np.zeros((len(MICRO_SUMS), bins))
    row = {name: k for k, name in enumerate(MICRO_SUMS)}
    pi, pj, fc = contacts.i, contacts.j, contacts.parts["contact"]
    l = branch_vectors(s.x, pi, pj, s.length, s.width)
    touching = contacts.in_contact
    b = angle_bins(l[touching], bins)
    out[row["n_contact"]] = np.bincount(b, minlength=bins)
    out[row["tau_contact"]] = np.bincount(
        b, weights=fc[touching, 0] * l[touching, 1], minlength=bins) / s.volume
    if lubrication is not None:
        ii, jj = lubrication.i, lubrication.j
        lub = branch_vectors(s.x, ii, jj, s.length, s.width)
        b_lub = angle_bins(lub, bins)
        for name in ("tau_lub_normal", "tau_lub_shear"):
            f = lubrication.parts[name[4:]]
            out[row[name]] = np.bincount(
                b_lub, weights=f[:, 0] * lub[:, 1], minlength=bins) / s.volume
    else:
        ii, jj, lub, b_lub = pi[touching], pj[touching], l[touching], b
    d = np.linalg.norm(lub, axis=1)
    big_a = s.radius[ii] + s.radius[jj]
    n = lub / d[:, None]
    dv = s.v[jj] - s.v[ii]
    surface = dv - np.cross(s.radius[ii, None] * s.omega[ii] + s.radius[jj, None] * s.omega[jj], n)
    in_plane = np.hypot(n[:, 0], n[:, 1])
    t = np.column_stack([-n[:, 1], n[:, 0]]) / np.maximum(in_plane, 1e-300)[:, None]
    scale = big_a * shear_rate if shear_rate > 0 else big_a
    out[row["n_pairs"]] = np.bincount(b_lub, minlength=bins)
    out[row["gap"]] = np.bincount(b_lub, weights=(d - big_a) / big_a, minlength=bins)
    out[row["vn"]] = np.bincount(b_lub, weights=np.einsum("ij,ij->i", dv, n) / scale,
                                 minlength=bins)
    out[row["vs"]] = np.bincount(
        b_lub, weights=np.einsum("ij,ij->i", surface[:, :2], t) / scale, minlength=bins)
    return out


def steady_profiles(sums: np.ndarray, n_spheres: int, pressure: float
                    ) -> dict[str, np.ndarray]:
    """The MICRO_PROFILES [bins] from the per-sample sums [samples, len(MICRO_SUMS), bins] of the
    steady window; n_spheres: N_s; pressure: P [Pa] that normalises the stress densities."""
    row = {name: k for k, name in enumerate(MICRO_SUMS)}
    bins = sums.shape[2]
    width = math.pi / bins
    mean = sums.mean(axis=0)
    total = sums.sum(axis=0)
    pairs = np.where(total[row["n_pairs"]] > 0, total[row["n_pairs"]], np.nan)
    density = {name: mean[row[name]] / (width * pressure)
               for name in ("tau_lub_normal", "tau_lub_shear", "tau_contact")}
    return {
        "contact_density": mean[row["n_contact"]] / (width * n_spheres),
        "gap_mean": total[row["gap"]] / pairs,
        "vn_mean": total[row["vn"]] / pairs,
        "vs_mean": total[row["vs"]] / pairs,
        "tau_lub_density": density["tau_lub_normal"] + density["tau_lub_shear"],
        "tau_lub_normal_density": density["tau_lub_normal"],
        "tau_lub_shear_density": density["tau_lub_shear"],
        "tau_contact_density": density["tau_contact"],
    }
