"""The per-sphere block update of the lubrication dashpots, (M_k + θ_k dt B_k) Δu_k = dt F_k
(docs/model.md §2, "Implicit lubrication dashpots"; B: dashpots.py): cheaper than backward
Euler, not momentum-conserving within a step at large viscosity."""

import math

import numpy as np
from numba import njit, prange

from .dashpots import _expand, _pair_weights, arm_shift
from .neighbours import chunk_bounds

THETA = 1.0  # θ of θ_k = max(0, θ − 1/(dt g_k)) on the weighted blocks; 1: no sign change


@njit(cache=True, inline="always")
def _solve6(a, b, out):
    """Solve a out = b for a symmetric positive-definite a [6, 6] (Cholesky, a overwritten
    by its factor)."""
    for c in range(6):
        acc = a[c, c]
        for k in range(c):
            acc -= a[c, k] * a[c, k]
        d = math.sqrt(acc)
        a[c, c] = d
        for r in range(c + 1, 6):
            acc = a[r, c]
            for k in range(c):
                acc -= a[r, k] * a[c, k]
            a[r, c] = acc / d
    for r in range(6):
        acc = b[r]
        for k in range(r):
            acc -= a[r, k] * out[k]
        out[r] = acc / a[r, r]
    for r in range(5, -1, -1):
        acc = out[r]
        for k in range(r + 1, 6):
            acc -= a[k, r] * out[k]
        out[r] = acc / a[r, r]


@njit(cache=True, inline="always")
def added_mass_weight(theta, rate_dt):
    """θ_k = max(0, θ − 1/(dt g_k)) for a bound g_k ≥ λmax(M_k⁻¹ B_k) [1/s], rate_dt = dt g_k:
    the smallest weight with (θ − θ_k) dt B_k ≤ M_k (docs/model.md §2)."""
    if rate_dt * theta <= 1.0:
        return 0.0
    return theta - 1.0 / rate_dt


@njit(cache=True)
def implicit_forces(
    force, torque, mass, inertia, group, blocks, theta, dt, f_out, t_out, du, weights,
):
    """Increments and effective forces of the update (M_k + θ_k dt B_k) Δu_k = dt (F_k, T_k).

    force, torque: [n, 3] total forces [N] and torques [N m] of the step; mass, inertia: [n];
    group: [n]; blocks: [n, NSUM] from damping_blocks; theta: θ; dt [s]. θ_k =
    added_mass_weight(θ, dt g_k) with g_k the Gershgorin bound of M_k^-½ B_k M_k^-½ (0 where
    the explicit update is already monotone). Writes du [n, 6] (Δv [m/s], Δω [rad/s]; zero
    for glued spheres), weights [n] (θ_k; 0 for glued spheres) and f_out, t_out [n, 3]: the
    effective force M Δu/dt = F − θ_k B Δu that gives the plain leapfrog this increment
    (the glued spheres' entries are copies of force, torque, which the leapfrog ignores).
    """
    _implicit_forces(force, torque, mass, inertia, group, blocks, theta, dt, f_out, t_out,
                     du, weights, 0, force.shape[0])


@njit(cache=True, parallel=True)
def implicit_forces_threaded(
    force, torque, mass, inertia, group, blocks, theta, dt, f_out, t_out, du, weights, chunks,
):
    """implicit_forces over `chunks` ranges of spheres (each sphere's update is its own:
    the same numbers as implicit_forces whatever `chunks`)."""
    for c in prange(chunks):
        lo, hi = chunk_bounds(force.shape[0], chunks, c)
        _implicit_forces(force, torque, mass, inertia, group, blocks, theta, dt, f_out, t_out,
                         du, weights, lo, hi)


@njit(cache=True)
def _implicit_forces(
    force, torque, mass, inertia, group, blocks, theta, dt, f_out, t_out, du, weights, lo, hi,
):
    a = np.empty((6, 6))
    b = np.empty(6)
    sol = np.empty(6)
    scale = np.empty(6)
    for k in range(lo, hi):
        if group[k] != 0:
            for c in range(3):
                f_out[k, c] = force[k, c]
                t_out[k, c] = torque[k, c]
            for c in range(6):
                du[k, c] = 0.0
            weights[k] = 0.0
            continue
        for c in range(3):
            scale[c] = 1.0 / math.sqrt(mass[k])
            scale[3 + c] = 1.0 / math.sqrt(inertia[k])
        _expand(blocks, k, 1.0, a)
        g = 0.0
        for r in range(6):
            row = 0.0
            for c in range(6):
                row += abs(a[r, c]) * scale[r] * scale[c]
            g = max(g, row)
        w = added_mass_weight(theta, dt * g)
        weights[k] = w
        for r in range(6):
            for c in range(6):
                a[r, c] *= w * dt
        for c in range(3):
            a[c, c] += mass[k]
            a[3 + c, 3 + c] += inertia[k]
            b[c] = dt * force[k, c]
            b[3 + c] = dt * torque[k, c]
        _solve6(a, b, sol)
        for c in range(3):
            du[k, c] = sol[c]
            du[k, 3 + c] = sol[3 + c]
            f_out[k, c] = mass[k] * sol[c] / dt
            t_out[k, c] = inertia[k] * sol[3 + c] / dt


@njit(cache=True)
def pair_corrections(
    table, li, lj, radius, mass, inertia, group, weighting, du, weights, balanced, net,
):
    """Each pair's share of the block update's correction −θ_k (B Δu)_k on its two spheres
    (translation only: torques enter no stress sum).

    table, radius, mass, inertia, group, weighting: as damping_blocks; du, weights: [n, 6]
    increments and [n] weights θ_k from implicit_forces. Writes balanced [p, 3]:
    (C_i − C_j)/2, the part that acts as a pair force (force on i, j gets the opposite), and
    net [p, 3]: C_i + C_j, the part that does not [N]; C_k = −θ_k f_k D_p,kk Δu_k restricted
    to the force rows (zero for a glued sphere).
    """
    _pair_corrections(table, li, lj, radius, mass, inertia, group, weighting, du, weights,
                      balanced, net, 0, li.shape[0])


@njit(cache=True, parallel=True)
def pair_corrections_threaded(
    table, li, lj, radius, mass, inertia, group, weighting, du, weights, balanced, net, chunks,
):
    """pair_corrections over `chunks` ranges of pairs (each pair's rows are its own)."""
    for c in prange(chunks):
        lo, hi = chunk_bounds(li.shape[0], chunks, c)
        _pair_corrections(table, li, lj, radius, mass, inertia, group, weighting, du, weights,
                          balanced, net, lo, hi)


@njit(cache=True)
def _pair_corrections(
    table, li, lj, radius, mass, inertia, group, weighting, du, weights, balanced, net, lo, hi,
):
    for p in range(lo, hi):
        i = li[p]
        j = lj[p]
        for c in range(3):
            balanced[p, c] = 0.0
            net[p, c] = 0.0
        cs = table[p, 4]
        if cs == 0.0:
            continue
        n0, n1, n2, s = table[p, 0], table[p, 1], table[p, 2], table[p, 3]
        wsi, wsj, _, _, _ = _pair_weights(mass, inertia, radius, group[i], group[j], i, j, s,
                                          weighting)
        beta = arm_shift(table, p)  # the shear dashpot's lever arms a_i − β, a_j + β
        ci = _force_share(du, i, group[i], -1.0, radius[i] - beta, n0, n1, n2, s, wsi * cs,
                          weights[i])
        cj = _force_share(du, j, group[j], 1.0, radius[j] + beta, n0, n1, n2, s, wsj * cs,
                          weights[j])
        for c in range(3):
            balanced[p, c] = 0.5 * (ci[c] - cj[c])
            net[p, c] = ci[c] + cj[c]


@njit(cache=True, inline="always")
def _force_share(du, k, g, sigma, ak, n0, n1, n2, s, cs, theta):
    """Force rows of −θ_k D_p,kk Δu_k [N] for the shear coefficient cs (zero when glued)."""
    if g != 0:
        return (0.0, 0.0, 0.0)
    v0, v1, v2 = du[k, 0], du[k, 1], du[k, 2]
    w0, w1, w2 = du[k, 3], du[k, 4], du[k, 5]
    vn = v0 * n0 + v1 * n1 + v2 * n2
    # c_s s P_t Δv + σ c_s a_k n × Δω
    t0 = cs * s * (v0 - vn * n0) + sigma * cs * ak * (n1 * w2 - n2 * w1)
    t1 = cs * s * (v1 - vn * n1) + sigma * cs * ak * (n2 * w0 - n0 * w2)
    t2 = cs * s * (v2 - vn * n2) + sigma * cs * ak * (n0 * w1 - n1 * w0)
    return (-theta * t0, -theta * t1, -theta * t2)
