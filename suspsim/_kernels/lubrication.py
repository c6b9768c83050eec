"""Pairwise lubrication forces and torques (docs/model.md §4).

Pair (i, j): n from i to j, Δv = v_j − v_i, forces computed on i (j gets the opposite),
A = a_i + a_j, a = A/2. Stress accumulators receive the Love–Weber terms f ⊗ l with f the
force on j from i and l = x_j − x_i (compression-positive); the caller divides by V.
"""

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from . import resistance as rs
from .dashpots import ARM as ARM_COLUMN
from .dashpots import NORMAL as NORMAL_COLUMN
from .neighbours import add_pair_force, add_pair_torque, chunk_bounds, ordered_sum, pair_gap

FRANKEL_ACRIVOS = 0
JEFFREY_ONISHI = 1

# The pair law (hydrodynamics.resistance, docs/model.md §4.2): the leading-order law of §4,
# a step of the two-sphere correction of resistance.py, whose step code is pair_law − 1, or
# the leading law joined to 0 at h = a with the steps' window (LEADING_CUT: the law the
# steps' coefficients are read against, on the same pairs and the same range of gaps).
LEADING_LAW = 0
REDUCED_RADIUS = 1  # step (a), resistance.LEADING
LOGARITHMIC = 2  # step (b), resistance.LOGS
FULL = 3  # step (c), resistance.CONSTANTS
LEADING_CUT = 4

# Dashpot table columns beyond the first seven, as _kernels/dashpots.py reads them: c_n in
# column NORMAL_COLUMN of a table of width 8 or 10; the arm shift β of a correction law in
# column ARM_COLUMN of a table of width 9 or 10 (width 9: column 7 stays 0, the normal
# element is not in the solve).

# The parameters of the lubrication kernels, one record (physics.lubrication builds it once
# from the run spec: LubricationParams.kernel). Names and units as in the configuration:
# stiffness κ = k_n / a of the Maxwell spring [Pa]; viscosity η [Pa s]; roughness ε_r = ε/a;
# offset_mode: the gap convention (effective_gap); min_gap: h_min / ε; cutoff: pairs with
# h ≥ cutoff·a get nothing (and F reset; inf for the triangulation's pairs); normal, shear,
# rolling, twist: the switches; shear_model: FRANKEL_ACRIVOS or JEFFREY_ONISHI;
# rolling_coefficient: the leading coefficient of c_r; deflected_gap: ν_n at h − F/k_n
# instead of h; pair_law: LEADING_LAW (default), a step of the correction law or LEADING_CUT.
LubricationKernel = namedtuple("LubricationKernel", (
    "stiffness", "viscosity", "roughness", "offset_mode", "min_gap", "cutoff", "normal",
    "shear", "rolling", "twist", "shear_model", "rolling_coefficient", "deflected_gap",
    "pair_law"), defaults=(LEADING_LAW,))


@njit(cache=True, inline="always")
def effective_gap(h, eps, h_min, offset_mode):
    """Regularised gap h_e [m]: max(h, h_min) (threshold), max(h, 0) + 2ε (offset)."""
    if offset_mode:
        return max(h, 0.0) + 2.0 * eps
    return max(h, h_min)


@njit(cache=True, inline="always")
def normal_coefficient(eta, a, he):
    """ν_n = (3/2) π η a² / h_e [N s/m]."""
    return 1.5 * math.pi * eta * a * a / he


@njit(cache=True, inline="always")
def shear_coefficient(eta, a, he, model):
    """c_s [N s/m]: Frankel–Acrivos (π η/2)[−2a + (2a + h) ln((2a + h)/h)] or
    Jeffrey–Onishi π η a ln(a/h) (zero beyond h = a, where its logarithm changes sign)."""
    if model == JEFFREY_ONISHI:
        return math.pi * eta * a * math.log(a / he) if he < a else 0.0
    return 0.5 * math.pi * eta * (-2.0 * a + (2.0 * a + he) * math.log((2.0 * a + he) / he))


@njit(cache=True, inline="always")
def rolling_coefficient(eta, a, he, lead):
    """c_r = π η a³ (lead ln(a/h) + (63/500)(h/a) ln(a/h)) [N m s], 0 for h ≥ a."""
    if he >= a:
        return 0.0
    lg = math.log(a / he)
    return math.pi * eta * a**3 * (lead * lg + 0.126 * (he / a) * lg)


@njit(cache=True, inline="always")
def twist_coefficient(eta, a, he):
    """c_t = π η a² h ln(a/h) [N m s], 0 for h ≥ a."""
    if he >= a:
        return 0.0
    return math.pi * eta * a * a * he * math.log(a / he)


@njit(cache=True, inline="always")
def leading_window(prm, a, he):
    """The factor on the leading law's coefficients at the gap he [m]: 1, or with LEADING_CUT
    the steps' window w(h_e/a) (resistance.window between ENGINE_XI_JOIN and ENGINE_XI_CUT)."""
    if prm.pair_law == LEADING_CUT:
        return rs.window(he / a, rs.ENGINE_XI_JOIN, rs.ENGINE_XI_CUT)
    return 1.0


@njit(cache=True, inline="always")
def is_correction(prm):
    """Whether prm.pair_law is a step of the two-sphere correction law."""
    return prm.pair_law != LEADING_LAW and prm.pair_law != LEADING_CUT


@njit(cache=True, inline="always")
def correction_dashpots(prm, a, he, s, k11, k12, k22, kt):
    """(c_s [N s/m], β [m], c_r, c_t [N m s]) of a correction law (is_correction(prm))
    from its block (K11, K12, K22) and twist k_t at the gap he (resistance.pair_law), in
    the leading law's form: the shear dashpot c_s = s K11 on v_t with the lever arms
    a_i − β, a_j + β (β = K12/K11: the sliding–rolling coupling), the rolling dashpot
    c_r = K22 − K12²/K11 (the Schur complement, ≥ 0 as K is positive semi-definite; floored
    at 0 against rounding), the twist k_t at step (c) and the leading law's c_t before it
    (the correction has no twist term below O(1)). Switched-off terms give 0; without the
    shear or the rolling there is no coupling (β = 0, c_r = K22). s = A/d."""
    cs = s * k11 if prm.shear else 0.0
    beta = 0.0
    if prm.shear and prm.rolling and k11 > 0.0:
        beta = k12 / k11
    cr = max(k22 - beta * k12, 0.0) if prm.rolling else 0.0
    ct = 0.0
    if prm.twist:
        ct = kt if prm.pair_law == FULL else twist_coefficient(prm.viscosity, a, he)
    return cs, beta, cr, ct


@njit(cache=True)
def lubrication(
    x, v, omega, radius, li, lj, f_normal, f_pair, length, width,
    prm, dt, force, torque, table=None,
):
    """Add the lubrication forces and torques of the pairs (li, lj); update the Maxwell forces.

    x, v, omega: [n, 3] [m], [m/s], [rad/s]; radius: [n] [m]; li, lj: [p] pair indices;
    f_normal: [p] Maxwell normal force F [N] (history; force on i is F n, F > 0 when the
    pair separates); f_pair: [p, 2, 3] receives the normal (0) and shear (1) force on i [N]
    (for the stress sums); length, width: periodic lengths [m]; prm: LubricationKernel;
    dt [s]. Accumulates into force, torque [n, 3].
    table: optional [p, 7] or [p, 8], receives each pair's dashpots (n0, n1, n2, A/d, c_s,
    c_r, c_t) and, with an eighth column, the normal element's velocity coefficient
    c_n = k_n dt/(2 (1 + k_n dt/ν_n)); zeros for a pair beyond the cutoff (the implicit
    update's dashpot matrix, _kernels/dashpots.py). A correction law (prm.pair_law) takes
    [p, 9] or, with c_n, [p, 10]: the arm shift β in column 8 (ARM_COLUMN). LEADING_CUT
    takes the leading law's table, its coefficients times the window.
    Returns the number of pairs whose gap was floored at h_min.
    """
    return _lubrication(
        x, v, omega, radius, li, lj, f_normal, f_pair, length, width, prm, dt, 0, li.shape[0],
        force, torque, table,
    )


@njit(cache=True, parallel=True)
def lubrication_threaded(
    x, v, omega, radius, li, lj, f_normal, f_pair, length, width,
    prm, dt, force, torque, table, chunks,
):
    """lubrication over `chunks` ranges of the pairs, one per thread (the chunking of
    neighbours.py: deterministic for a given `chunks`, equal to lubrication for 1); table
    is an array or None."""
    n = x.shape[0]
    npair = li.shape[0]
    sf = np.empty((chunks - 1, n, 3))
    st = np.empty((chunks - 1, n, 3))
    counts = np.zeros(chunks, np.int64)
    for c in prange(chunks):
        lo, hi = chunk_bounds(npair, chunks, c)
        if c == 0:
            counts[c] = _lubrication(
                x, v, omega, radius, li, lj, f_normal, f_pair, length, width, prm, dt, lo, hi,
                force, torque, table,
            )
        else:
            sf[c - 1] = 0.0
            st[c - 1] = 0.0
            counts[c] = _lubrication(
                x, v, omega, radius, li, lj, f_normal, f_pair, length, width, prm, dt, lo, hi,
                sf[c - 1], st[c - 1], table,
            )
    # the buffers, sphere by sphere in chunk order (neighbours.add_chunks, in one pass)
    for q in prange(n):
        for b in range(chunks - 1):
            for c in range(3):
                force[q, c] += sf[b, q, c]
                torque[q, c] += st[b, q, c]
    return ordered_sum(counts)


@njit(cache=True)
def _lubrication(
    x, v, omega, radius, li, lj, f_normal, f_pair, length, width,
    prm, dt, lo, hi, force, torque, table,
):
    """The body of lubrication for the pairs lo ≤ p < hi."""
    floored = 0
    for p in range(lo, hi):
        i = li[p]
        j = lj[p]
        dx, dy, dz, d, h = pair_gap(x, radius, i, j, length, width)
        ai = radius[i]
        aj = radius[j]
        big_a = ai + aj
        a = 0.5 * big_a
        f_pair[p, :, :] = 0.0
        if table is not None:
            table[p, :] = 0.0
        if h >= prm.cutoff * a:
            f_normal[p] = 0.0
            continue
        n0 = dx / d
        n1 = dy / d
        n2 = dz / d
        eps = prm.roughness * a
        h_min = prm.min_gap * eps
        he = effective_gap(h, eps, h_min, prm.offset_mode)
        if not prm.offset_mode and h < h_min:
            floored += 1
        dv0 = v[j, 0] - v[i, 0]
        dv1 = v[j, 1] - v[i, 1]
        dv2 = v[j, 2] - v[i, 2]
        vn = dv0 * n0 + dv1 * n1 + dv2 * n2
        k_sq = k11 = k12 = k22 = kt = 0.0
        correction = is_correction(prm)
        if correction:  # the correction law's coefficients at h_e
            k_sq, k11, k12, k22, kt = rs.pair_law(he, ai, aj, prm.viscosity, prm.pair_law - 1)
        if prm.normal:
            kn = prm.stiffness * 2.0 * ai * aj / big_a
            h_nu = he
            if prm.deflected_gap:
                h_nu = effective_gap(h - f_normal[p] / kn, eps, h_min, prm.offset_mode)
            if not correction:
                nu = normal_coefficient(prm.viscosity, a, h_nu) * leading_window(prm, a, h_nu)
            elif prm.deflected_gap:
                nu = rs.squeeze(h_nu, ai, aj, prm.viscosity, prm.pair_law - 1)
            else:
                nu = k_sq
            fn = 0.0  # no dashpot (a joined law beyond h = a): the force relaxes at once
            if nu > 0.0:
                # backward Euler of dF/dt = k_n (v − F/ν): stable for any k_n dt/ν
                fn = (f_normal[p] + kn * vn * dt) / (1.0 + kn * dt / nu)
                if table is not None and (table.shape[1] == 8 or table.shape[1] == 10):
                    # its velocity part for the implicit solve, at the mean of the old and the
                    # new velocity: dF/dΔv = k_n dt/(2 (1 + k_n dt/ν)) (docs/model.md §2)
                    table[p, NORMAL_COLUMN] = 0.5 * kn * dt / (1.0 + kn * dt / nu)
            f_normal[p] = fn
            add_pair_force(force, i, j, fn * n0, fn * n1, fn * n2)
            f_pair[p, 0, 0] = fn * n0
            f_pair[p, 0, 1] = fn * n1
            f_pair[p, 0, 2] = fn * n2
        s = big_a / d
        cs = 0.0
        cr = 0.0
        ct = 0.0
        beta = 0.0
        w = leading_window(prm, a, he)
        if correction:
            cs, beta, cr, ct = correction_dashpots(prm, a, he, s, k11, k12, k22, kt)
            if table is not None and table.shape[1] > ARM_COLUMN:
                table[p, ARM_COLUMN] = beta
        if table is not None:
            table[p, 0] = n0
            table[p, 1] = n1
            table[p, 2] = n2
            table[p, 3] = big_a / d
        if prm.shear:
            if not correction:
                cs = shear_coefficient(prm.viscosity, a, he, prm.shear_model) * w
            if table is not None:
                table[p, 4] = cs
            # objective tangential velocity: A/(A + h) Δv_t − (a_i ω_i + a_j ω_j) × n, with
            # the arms a_i − β, a_j + β of a correction law's coupling (β = 0: the law of §4)
            arm_i = ai - beta
            arm_j = aj + beta
            w0 = arm_i * omega[i, 0] + arm_j * omega[j, 0]
            w1 = arm_i * omega[i, 1] + arm_j * omega[j, 1]
            w2 = arm_i * omega[i, 2] + arm_j * omega[j, 2]
            f0 = cs * (s * (dv0 - vn * n0) - (w1 * n2 - w2 * n1))
            f1 = cs * (s * (dv1 - vn * n1) - (w2 * n0 - w0 * n2))
            f2 = cs * (s * (dv2 - vn * n2) - (w0 * n1 - w1 * n0))
            add_pair_force(force, i, j, f0, f1, f2)
            f_pair[p, 1, 0] = f0
            f_pair[p, 1, 1] = f1
            f_pair[p, 1, 2] = f2
            # torques λ n × F_s, λ_i = a_i d/A, λ_j = a_j d/A (they sum to d)
            c0 = (n1 * f2 - n2 * f1) / s
            c1 = (n2 * f0 - n0 * f2) / s
            c2 = (n0 * f1 - n1 * f0) / s
            add_pair_torque(torque, i, j, arm_i, arm_j, c0, c1, c2)
        if (prm.rolling or prm.twist) and he < a:
            dw0 = omega[i, 0] - omega[j, 0]
            dw1 = omega[i, 1] - omega[j, 1]
            dw2 = omega[i, 2] - omega[j, 2]
            wn = dw0 * n0 + dw1 * n1 + dw2 * n2
            if not correction:
                cr = (rolling_coefficient(prm.viscosity, a, he, prm.rolling_coefficient) * w
                      if prm.rolling else 0.0)
                ct = twist_coefficient(prm.viscosity, a, he) * w if prm.twist else 0.0
            if table is not None:
                table[p, 5] = cr
                table[p, 6] = ct
            # torque on i: −c_r Δω_⊥ − c_t Δω_∥; on j the opposite
            t0 = -cr * (dw0 - wn * n0) - ct * wn * n0
            t1 = -cr * (dw1 - wn * n1) - ct * wn * n1
            t2 = -cr * (dw2 - wn * n2) - ct * wn * n2
            torque[i, 0] += t0
            torque[i, 1] += t1
            torque[i, 2] += t2
            torque[j, 0] -= t0
            torque[j, 1] -= t1
            torque[j, 2] -= t2
    return floored


@njit(cache=True)
def lubrication_limits(x, radius, li, lj, length, width, prm, dt, k_film, c_trans, c_rot):
    """Add each pair's contribution to the per-sphere stiffness and viscous sums of the
    critical time step (docs/model.md §2; prm: LubricationKernel, the force kernel's
    record): the Maxwell spring k_n to k_film [n] [N/m]; the
    Maxwell dashpot bounded by k_n dt (in series with the spring) and c_s to c_trans [n]
    [N s/m]; c_s λ² + c_r + c_t to c_rot [n] [N m s]. Coefficients are evaluated at the
    current regularised gap: re-evaluated at every re-mesh, within which gaps change by
    less than ε, so that c grows by a factor well inside the margin c_dt leaves."""
    for p in range(li.shape[0]):
        i = li[p]
        j = lj[p]
        _, _, _, d, h = pair_gap(x, radius, i, j, length, width)
        ai = radius[i]
        aj = radius[j]
        big_a = ai + aj
        a = 0.5 * big_a
        if h >= prm.cutoff * a:
            continue
        eps = prm.roughness * a
        he = effective_gap(h, eps, prm.min_gap * eps, prm.offset_mode)
        ct = 0.0
        cr = 0.0
        k_sq = k11 = k12 = k22 = kt = 0.0
        correction = is_correction(prm)
        if correction:
            k_sq, k11, k12, k22, kt = rs.pair_law(he, ai, aj, prm.viscosity, prm.pair_law - 1)
        w = leading_window(prm, a, he)
        if prm.normal:
            kn = prm.stiffness * 2.0 * ai * aj / big_a
            k_film[i] += kn
            k_film[j] += kn
            nu = k_sq if correction else normal_coefficient(prm.viscosity, a, he) * w
            ct += min(nu, kn * dt)
        cs = 0.0
        beta = 0.0
        if not correction:
            cs = shear_coefficient(prm.viscosity, a, he, prm.shear_model) * w if prm.shear else 0.0
            if prm.rolling:
                cr += rolling_coefficient(prm.viscosity, a, he, prm.rolling_coefficient) * w
            if prm.twist:
                cr += twist_coefficient(prm.viscosity, a, he) * w
        else:
            cs, beta, c_roll, c_twist = correction_dashpots(prm, a, he, big_a / d, k11, k12,
                                                            k22, kt)
            cr += c_roll + c_twist
        ct += cs
        c_trans[i] += ct
        c_trans[j] += ct
        g = d / big_a
        c_rot[i] += cs * ((ai - beta) * g) ** 2 + cr
        c_rot[j] += cs * ((aj + beta) * g) ** 2 + cr
