"""Implicit integration of the lubrication dashpots: shear force and its torques, rolling
and twist torques (the visco-elastic normal force keeps its own per-pair scheme). Two
updates: backward Euler of the dashpots (lubrication_integration 'implicit') and a cheaper
per-sphere block update ('implicit_block'), whose blocks also precondition the first.

Notation. u = (v_k, ω_k) for the free spheres (6 per sphere), M = diag(m_k I₃, J_k I₃). For
frozen positions the dashpot forces and torques of the lubrication kernel are exactly −D u,
D = Σ_p D_p symmetric positive semi-definite, each D_p coupling the two spheres of pair p:
  shear   D_p = (c_s/s) Gᵀ G, G u = v_t the objective tangential velocity (s = A/d), i.e.
          G_i = [−s P_t, a_i [n]×], G_j = [s P_t, a_j [n]×] on (v, ω) of i and j
          (P_t = I − n nᵀ, [n]× w = n × w);
  rolling c_r P_t and twist c_t n nᵀ on (ω_i − ω_j).
Self block of sphere k in pair p (σ = −1 for i, +1 for j):
  D_p,kk = [[c_s s P_t, σ c_s a_k [n]×], [−σ c_s a_k [n]×, (c_s a_k²/s) P_t + c_r P_t + c_t n nᵀ]].
The top plate's y velocity is one more unknown (rigid body with its glued spheres: a
top-glued sphere moves with (V/2, u_plate, 0) and does not rotate); bottom-glued spheres
are fixed. The lubrication kernel hands each pair's (n, s, c_s, c_r, c_t) over in `table`,
so that D is exactly the matrix of the forces it computed.

Time levels. The leapfrog of this code keeps positions x^n at whole steps and velocities at
half steps: when the forces of step n are computed at x^n, the stored velocities are
u^{n−½}. The explicit dashpot force is therefore −D(x^n) u^{n−½}; "D u^n" means exactly
that (the lubrication kernel's dashpot forces, lagged by half a step). F^n is the total
force of step n: contacts, Maxwell forces, dashpots at u^{n−½}, fluid, plate load − P S.
Both updates solve P Δu = dt F^n, Δu = u^{n+½} − u^{n−½}, then x^{n+1} = x^n + dt v^{n+½};
the engine applies them as the plain leapfrog under the effective force M Δu/dt. Fixed
point: Δu = 0 iff F^n = 0, whatever P, so steady and quasi-static states (F_e = D u) are
those of the explicit scheme.

Stability (linearised: frozen geometry, springs K ≥ 0 for contacts and Maxwell k_n). With
ū = (u^{n+½} + u^{n−½})/2 and D u^{n−½} = D ū − (dt/2) D Δu/dt the update reads
Q Δu = dt (−K x^n − D ū),  Q = P − (dt/2) D.
For this leapfrog E^{n+½} = ½ u^{n+½}ᵀ (Q − dt² K/4) u^{n+½} + ½ x̄ᵀ K x̄, x̄ = (x^n + x^{n+1})/2,
satisfies exactly E^{n+½} − E^{n−½} = −dt ūᵀ D ū ≤ 0 (expand both sides; P, D, K
symmetric). E bounds the state when Q − dt² K/4 > 0.

Backward Euler, P = M + dt D (solve_backward_euler: conjugate gradients preconditioned with
M + dt B, B below). Q = M + (dt/2) D ≥ M: stable for dt < 2/√λmax(M⁻¹K), the undamped
elastic limit, whatever η, h_min or the rolling coefficient. Dashpots alone: in the
M-metric the step is I − dt (I + dt Ď)⁻¹ Ď, Ď = M^-½ D M^-½, with eigenvalues
1/(1 + dt λ) ∈ (0, 1]: the kinetic energy never increases and no mode changes sign. The
correction −D Δu is a sum of pair forces: momentum is conserved, a rigid motion (D u = 0)
gets no added mass, and pair p exerts exactly its dashpot force at u^{n+½},
−D_p u^{n+½} (pair_shear_forces records it). Up to the solver's residual (relative
tolerance on the preconditioned norm of dt F^n).

Blocks. For any f_k, f_k' > 0 with 1/f_k + 1/f_k' = 1, |y + z|² ≤ f_k |y|² + f_k' |z|² (Young),
so D_p ≤ f_k D_p,kk ⊕ f_k' D_p,k'k' and D ≤ B := blockdiag(B_k), B_k = Σ_p f_k^p D_p,kk
(damping_blocks). A free sphere facing a glued one keeps its own part with f = 1, except
for the shear slip against a top-glued sphere, which involves the plate: f = 2 on each
side, the plate's block being Σ 2 c_s s (1 − n_y²). For two free spheres, f = 2 and 2
(EQUAL) or the mobility weights (MOBILITY, default) f_k = 1 + μ_k'/μ_k,
μ_k = G_k M_k⁻¹ G_kᵀ = s²/m_k + a_k²/J_k (shear) or 1/J_k (rolling, twist): f_k μ_k = μ_k + μ_k'
on both sides. (Unweighted self blocks give D ≤ 2 blockdiag(D_kk): a uniform θ = 1 on
them is stable but lets relative modes ring with a factor near −1 once dt c/m ≫ 1; θ = 2
on them is EQUAL with θ_k = 1 below.)

Block update, P = M + dt Θ B (implicit_forces), Θ = diag(θ_k), θ_k = max(0, 1 − 1/(dt g_k)),
g_k ≥ λmax(M_k⁻¹ B_k) the Gershgorin bound of M_k^-½ B_k M_k^-½ (THETA = 1): spheres whose
own dashpots are slow (dt g_k ≤ 1) keep the explicit update. Block by block (both cases of
the max): (i) (1 − θ_k) dt B_k ≤ M_k, hence dt D ≤ dt B ≤ P; (ii) M_k + (θ_k − ½) dt B_k ≥
½ M_k, hence Q ≥ M + dt (Θ − ½) B ≥ ½ M: stable for dt < √2/√λmax(M⁻¹K), and with dashpots
alone every factor 1 − dt μ, μ ∈ eig(P⁻¹ D), is in [0, 1] by (i). An isolated free pair with
MOBILITY weights and θ_k = θ_k' gets equal and opposite impulses, slip factor
1 − dt c μ/(1 + θ_k dt c μ), c = c_s/s, μ = μ_k + μ_k': backward Euler for θ_k = 1.
Its price: the correction −Θ B Δu is not a pair force once a sphere has several
neighbours. Momentum is not conserved within a step, the kinetic energy of dashpots alone
can grow in a step (the E above still decreases), and motions that D does not resist but
B does (a cluster accelerating as a rigid body, surfaces rolling without slip) respond as
if sphere k had the mass M_k + θ_k dt B_k. Steady states are not affected (fixed point).
Its stress share: pair p's part of the correction on k is −θ_k f_k D_p,kk Δu_k
(pair_corrections); the balanced part (on i − on j)/2 is recorded, the rest acts like the
inertia of the added mass.

Neither update needs a viscous time-step limit: the elastic limit c_dt √(m/Σk),
√(J/Σ k_s λ²), c_dt = 0.2, Σk over the contacts and the Maxwell springs of every
lubrication pair, is well inside both stability limits.

Maxwell normal force. It stays backward Euler per pair (lubrication kernel),
F⁺ = (F + k_n v dt)/(1 + β), β = k_n dt/ν_n. For one degree of freedom (mass m on this
element) the amplification z solves (1 + β) z² − (2 + β − q) z + 1 = 0, q = k_n dt²/m: the
product of the roots is 1/(1 + β) ≤ 1, p(1) = q > 0 and p(−1) = 4 + 2β − q, so |z| ≤ 1 iff
q ≤ 4 + 2β. The spring limit q ≤ 4 is enough for every ν_n: the element enters the time
step as a spring k_n and needs no viscous limit (its effective dashpot is below k_n dt).
With many degrees of freedom this is checked numerically (tests/test_implicit.py).
"""

import math

import numpy as np
from numba import njit, prange

from .neighbours import add_chunks, chunk_bounds, ordered_sum

THETA = 1.0  # θ of θ_k = max(0, θ − 1/(dt g_k)) on the weighted blocks; 1: no sign change
EQUAL, MOBILITY = 0, 1  # weights f of the two spheres of a pair (module docstring)


@njit(cache=True, inline="always")
def _pair_weights(mass, inertia, radius, gi, gj, i, j, s, weighting):
    """Weights (shear on i, shear on j, rotation on i, rotation on j, plate) of pair (i, j)
    of groups gi, gj, with 1/f_i + 1/f_j = 1 over the degrees of freedom the pair moves
    (module docstring): a free sphere facing a glued one takes 1 (for the shear force
    against the top plate, whose y velocity is a degree of freedom, 2 and 2); two free
    spheres take 2 and 2 (EQUAL) or 1 + μ_j/μ_i and 1 + μ_i/μ_j (MOBILITY), μ_k = s²/m_k +
    a_k²/J_k for the shear slip and 1/J_k for rolling and twist."""
    wsi = 0.0
    wsj = 0.0
    wri = 0.0
    wrj = 0.0
    wp = 0.0
    if gi == 0 and gj == 0:
        if weighting == EQUAL:
            wsi = wsj = wri = wrj = 2.0
        else:
            ri = s * s / mass[i] + radius[i] * radius[i] / inertia[i]
            rj = s * s / mass[j] + radius[j] * radius[j] / inertia[j]
            wsi = 1.0 + rj / ri
            wsj = 1.0 + ri / rj
            wri = 1.0 + inertia[i] / inertia[j]
            wrj = 1.0 + inertia[j] / inertia[i]
    elif gi == 0:
        wri = 1.0
        wsi = 2.0 if gj == 2 else 1.0
        wp = 2.0 if gj == 2 else 0.0
    elif gj == 0:
        wrj = 1.0
        wsj = 2.0 if gi == 2 else 1.0
        wp = 2.0 if gi == 2 else 0.0
    else:  # two glued spheres of different plates: only the top plate moves
        wp = 1.0
    return wsi, wsj, wri, wrj, wp


NSUM = 17  # per-sphere sums that make a 6×6 block (_add_block, block_matrix)


@njit(cache=True, inline="always")
def _add_block(sums, k, sigma, ak, n0, n1, n2, s, cs, cr, ct):
    """Add the self block D_p,kk (module docstring) of shear coefficient cs, rolling cr and
    twist ct to sphere k's sums [NSUM]: α_v, S_v (xx, yy, zz, xy, xz, yz), α_ω, S_ω, c with
    vv = α_v I − S_v, ωω = α_ω I − S_ω, vω = [c]×, ωv = −[c]× (block_matrix): 17 numbers
    instead of 36, since P_t = I − n nᵀ and the coupling is a cross product."""
    tt = cs * s
    rr = cs * ak * ak / s + cr
    st = rr - ct
    tr = sigma * cs * ak
    sums[k, 0] += tt
    sums[k, 1] += tt * n0 * n0
    sums[k, 2] += tt * n1 * n1
    sums[k, 3] += tt * n2 * n2
    sums[k, 4] += tt * n0 * n1
    sums[k, 5] += tt * n0 * n2
    sums[k, 6] += tt * n1 * n2
    sums[k, 7] += rr
    sums[k, 8] += st * n0 * n0
    sums[k, 9] += st * n1 * n1
    sums[k, 10] += st * n2 * n2
    sums[k, 11] += st * n0 * n1
    sums[k, 12] += st * n0 * n2
    sums[k, 13] += st * n1 * n2
    sums[k, 14] += tr * n0
    sums[k, 15] += tr * n1
    sums[k, 16] += tr * n2


@njit(cache=True, inline="always")
def _expand(sums, k, scale, a):
    """a [6, 6] = scale × sphere k's block from its sums (_add_block)."""
    for o, base in ((0, 0), (3, 7)):
        al = sums[k, base]
        a[o, o] = scale * (al - sums[k, base + 1])
        a[o + 1, o + 1] = scale * (al - sums[k, base + 2])
        a[o + 2, o + 2] = scale * (al - sums[k, base + 3])
        a[o, o + 1] = a[o + 1, o] = -scale * sums[k, base + 4]
        a[o, o + 2] = a[o + 2, o] = -scale * sums[k, base + 5]
        a[o + 1, o + 2] = a[o + 2, o + 1] = -scale * sums[k, base + 6]
    c0 = scale * sums[k, 14]
    c1 = scale * sums[k, 15]
    c2 = scale * sums[k, 16]
    # vω = [c]× = [[0, −c2, c1], [c2, 0, −c0], [−c1, c0, 0]], ωv its transpose
    a[0, 3] = a[1, 4] = a[2, 5] = 0.0
    a[3, 0] = a[4, 1] = a[5, 2] = 0.0
    a[0, 4] = a[4, 0] = -c2
    a[0, 5] = a[5, 0] = c1
    a[1, 3] = a[3, 1] = c2
    a[1, 5] = a[5, 1] = -c0
    a[2, 3] = a[3, 2] = -c1
    a[2, 4] = a[4, 2] = c0


@njit(cache=True)
def block_matrix(sums):
    """The blocks [n, 6, 6] [N s/m, N s, N m s] from the sums [n, NSUM] of damping_blocks."""
    out = np.empty((sums.shape[0], 6, 6))
    a = np.empty((6, 6))
    for k in range(sums.shape[0]):
        _expand(sums, k, 1.0, a)
        out[k] = a
    return out


@njit(cache=True)
def damping_blocks(table, li, lj, radius, mass, inertia, group, weighting, sums):
    """Weighted self blocks B_k = Σ_p f_k^p D_p,kk of the dashpot matrix D (module docstring).

    table: [p, 7] each pair's (n0, n1, n2, A/d, c_s, c_r, c_t) from the lubrication kernel
    (which computed this step's forces with them); radius, mass, inertia: [n] [m], [kg],
    [kg m²]; group: [n]; weighting: EQUAL or MOBILITY (_pair_weights). sums [n, NSUM] is
    zeroed and receives B_k of every free sphere on (v_k, ω_k) in the compact form of
    _add_block (block_matrix expands it; zero for glued spheres). Returns the weighted
    damping [N s/m] of the top plate's y velocity, Σ f c_s s (1 − n_y²) over the pairs with
    one sphere glued to the top plate (group 2).
    """
    sums[:] = 0.0
    return _damping_blocks(table, li, lj, radius, mass, inertia, group, weighting, 0,
                           li.shape[0], sums)


@njit(cache=True, parallel=True)
def damping_blocks_threaded(table, li, lj, radius, mass, inertia, group, weighting, sums,
                            chunks):
    """damping_blocks over `chunks` ranges of the pairs (the chunking of neighbours.py:
    deterministic for a given `chunks`, equal to damping_blocks for 1)."""
    scratch = np.empty((chunks - 1, sums.shape[0], sums.shape[1]))
    plates = np.zeros(chunks)
    for c in prange(chunks):
        lo, hi = chunk_bounds(li.shape[0], chunks, c)
        if c == 0:
            sums[:] = 0.0
            plates[c] = _damping_blocks(table, li, lj, radius, mass, inertia, group,
                                        weighting, lo, hi, sums)
        else:
            scratch[c - 1] = 0.0
            plates[c] = _damping_blocks(table, li, lj, radius, mass, inertia, group,
                                        weighting, lo, hi, scratch[c - 1])
    add_chunks(sums, scratch)
    return ordered_sum(plates)


@njit(cache=True)
def _damping_blocks(table, li, lj, radius, mass, inertia, group, weighting, lo, hi, sums):
    """The body of damping_blocks for the pairs lo ≤ p < hi (sums accumulated, not zeroed);
    returns their plate damping."""
    plate = 0.0
    for p in range(lo, hi):
        cs = table[p, 4]
        cr = table[p, 5]
        ct = table[p, 6]
        if cs == 0.0 and cr == 0.0 and ct == 0.0:
            continue
        i = li[p]
        j = lj[p]
        n0, n1, n2, s = table[p, 0], table[p, 1], table[p, 2], table[p, 3]
        gi = group[i]
        gj = group[j]
        wsi, wsj, wri, wrj, wp = _pair_weights(mass, inertia, radius, gi, gj, i, j, s, weighting)
        if gi == 0:
            _add_block(sums, i, -1.0, radius[i], n0, n1, n2, s, wsi * cs, wri * cr, wri * ct)
        if gj == 0:
            _add_block(sums, j, 1.0, radius[j], n0, n1, n2, s, wsj * cs, wrj * cr, wrj * ct)
        plate += wp * cs * s * (1.0 - n1 * n1)
    return plate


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
    the smallest weight with (θ − θ_k) dt B_k ≤ M_k (module docstring)."""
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
        ci = _force_share(du, i, group[i], -1.0, radius[i], n0, n1, n2, s, wsi * cs, weights[i])
        cj = _force_share(du, j, group[j], 1.0, radius[j], n0, n1, n2, s, wsj * cs, weights[j])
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


# -- backward Euler of the dashpots: (M + dt D) Δu = dt F, solved by conjugate gradients ----


@njit(cache=True, inline="always")
def system_velocity(u, up, g, k):
    """(v, ω) of sphere k in a linear system over the free spheres' u [n, 6] and the top
    plate's y velocity up: a top-glued sphere moves with (0, up, 0) and does not rotate, a
    bottom-glued one is fixed."""
    if g == 0:
        return u[k, 0], u[k, 1], u[k, 2], u[k, 3], u[k, 4], u[k, 5]
    if g == 2:
        return 0.0, up, 0.0, 0.0, 0.0, 0.0
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def system_pair_force(out, plate, i, j, gi, gj, ai, aj, f0, f1, f2, m0, m1, m2):
    """Add a pair's product term to the rows of a linear system over the free spheres
    (system_velocity): −f and −a_i m on i, +f and −a_j m on j; a top-glued end adds ∓f_y
    to the top plate's row `plate`, which is returned; a bottom-glued end has no row."""
    if gi == 0:
        out[i, 0] -= f0
        out[i, 1] -= f1
        out[i, 2] -= f2
        out[i, 3] -= ai * m0
        out[i, 4] -= ai * m1
        out[i, 5] -= ai * m2
    elif gi == 2:
        plate -= f1
    if gj == 0:
        out[j, 0] += f0
        out[j, 1] += f1
        out[j, 2] += f2
        out[j, 3] -= aj * m0
        out[j, 4] -= aj * m1
        out[j, 5] -= aj * m2
    elif gj == 2:
        plate += f1
    return plate


@njit(cache=True)
def dashpot_product(table, li, lj, radius, group, u, up, out):
    """out [n, 6] = D u over the free spheres (zero rows for glued ones); returns the top
    plate's row (D u)_plate [N]. table: [p, 7] from the lubrication kernel; u: [n, 6] (v [m/s], ω
    [rad/s]; glued rows ignored); up: top plate y velocity [m/s]. Minus out is the force and
    torque the dashpots exert at these velocities (the lubrication kernel's, normal force
    aside)."""
    out[:] = 0.0
    return _dashpot_product(table, li, lj, radius, group, u, up, 0, li.shape[0], out)


@njit(cache=True)
def dashpot_product_threaded(table, li, lj, radius, group, u, up, out, chunks, scratch):
    """dashpot_product over `chunks` ranges of the pairs (the chunking of neighbours.py:
    deterministic for a given `chunks`, equal to dashpot_product for 1); scratch:
    [chunks − 1, n, 6] work space."""
    plate = _dashpot_pairs(table, li, lj, radius, group, u, up, out, chunks, scratch)
    add_chunks(out, scratch)
    return plate


@njit(cache=True)
def _dashpot_product(table, li, lj, radius, group, u, up, lo, hi, out):
    """The body of dashpot_product for the pairs lo ≤ p < hi (out accumulated, not
    zeroed); returns their plate row."""
    plate = 0.0
    for p in range(lo, hi):
        cs = table[p, 4]
        cr = table[p, 5]
        ct = table[p, 6]
        if cs == 0.0 and cr == 0.0 and ct == 0.0:
            continue
        i = li[p]
        j = lj[p]
        gi = group[i]
        gj = group[j]
        n0, n1, n2, s = table[p, 0], table[p, 1], table[p, 2], table[p, 3]
        ai = radius[i]
        aj = radius[j]
        vi0, vi1, vi2, wi0, wi1, wi2 = system_velocity(u, up, gi, i)
        vj0, vj1, vj2, wj0, wj1, wj2 = system_velocity(u, up, gj, j)
        if cs != 0.0:
            # G u = v_t = s P_t Δv + n × (a_i ω_i + a_j ω_j)
            d0 = vj0 - vi0
            d1 = vj1 - vi1
            d2 = vj2 - vi2
            dn = d0 * n0 + d1 * n1 + d2 * n2
            q0 = ai * wi0 + aj * wj0
            q1 = ai * wi1 + aj * wj1
            q2 = ai * wi2 + aj * wj2
            t0 = s * (d0 - dn * n0) + n1 * q2 - n2 * q1
            t1 = s * (d1 - dn * n1) + n2 * q0 - n0 * q2
            t2 = s * (d2 - dn * n2) + n0 * q1 - n1 * q0
            # (c_s/s) Gᵀ v_t: −c_s v_t on v_i, +c_s v_t on v_j, −(c_s a_k/s) n × v_t on ω_k
            f0 = cs * t0
            f1 = cs * t1
            f2 = cs * t2
            m0 = (n1 * f2 - n2 * f1) / s
            m1 = (n2 * f0 - n0 * f2) / s
            m2 = (n0 * f1 - n1 * f0) / s
            plate = system_pair_force(out, plate, i, j, gi, gj, ai, aj, f0, f1, f2, m0, m1, m2)
        if cr != 0.0 or ct != 0.0:
            e0 = wi0 - wj0
            e1 = wi1 - wj1
            e2 = wi2 - wj2
            en = e0 * n0 + e1 * n1 + e2 * n2
            r0 = cr * (e0 - en * n0) + ct * en * n0
            r1 = cr * (e1 - en * n1) + ct * en * n1
            r2 = cr * (e2 - en * n2) + ct * en * n2
            if gi == 0:
                out[i, 3] += r0
                out[i, 4] += r1
                out[i, 5] += r2
            if gj == 0:
                out[j, 3] -= r0
                out[j, 4] -= r1
                out[j, 5] -= r2
    return plate


@njit(cache=True)
def factor_blocks(blocks, mass, inertia, group, dt, factors):
    """factors [n, 6, 6]: Cholesky factors (lower) of M_k + dt B_k for the free spheres
    (identity for glued ones), the preconditioner of solve_backward_euler; blocks: [n, NSUM]
    from damping_blocks."""
    _factor_blocks(blocks, mass, inertia, group, dt, factors, 0, mass.shape[0])


@njit(cache=True, parallel=True)
def factor_blocks_threaded(blocks, mass, inertia, group, dt, factors, chunks):
    """factor_blocks over `chunks` ranges of spheres (the same numbers whatever `chunks`)."""
    for c in prange(chunks):
        lo, hi = chunk_bounds(mass.shape[0], chunks, c)
        _factor_blocks(blocks, mass, inertia, group, dt, factors, lo, hi)


@njit(cache=True)
def _factor_blocks(blocks, mass, inertia, group, dt, factors, lo, hi):
    a = np.empty((6, 6))
    for k in range(lo, hi):
        _expand(blocks, k, dt if group[k] == 0 else 0.0, a)
        factors[k] = a
        for c in range(3):
            factors[k, c, c] += mass[k] if group[k] == 0 else 1.0
            factors[k, 3 + c, 3 + c] += inertia[k] if group[k] == 0 else 1.0
        _cholesky6(factors, k)


@njit(cache=True, inline="always")
def _cholesky6(a, k):
    for c in range(6):
        acc = a[k, c, c]
        for m in range(c):
            acc -= a[k, c, m] * a[k, c, m]
        d = math.sqrt(acc)
        a[k, c, c] = d
        for r in range(c + 1, 6):
            acc = a[k, r, c]
            for m in range(c):
                acc -= a[k, r, m] * a[k, c, m]
            a[k, r, c] = acc / d
        for r in range(c):
            a[k, r, c] = 0.0


@njit(cache=True, inline="always")
def _precondition(factors, group, r, z):
    """z = (M_k + dt B_k)⁻¹ r per free sphere (zero rows for glued ones)."""
    for k in range(r.shape[0]):
        _precondition_one(factors, group, r, z, k)


@njit(cache=True, inline="always")
def _precondition_one(factors, group, r, z, k):
    """Row k of _precondition."""
    if group[k] != 0:
        for c in range(6):
            z[k, c] = 0.0
        return
    for c in range(6):
        acc = r[k, c]
        for m in range(c):
            acc -= factors[k, c, m] * z[k, m]
        z[k, c] = acc / factors[k, c, c]
    for c in range(5, -1, -1):
        acc = z[k, c]
        for m in range(c + 1, 6):
            acc -= factors[k, m, c] * z[k, m]
        z[k, c] = acc / factors[k, c, c]


@njit(cache=True, inline="always")
def _apply(table, li, lj, radius, group, mass, inertia, plate_mass, dt, x, xp, y):
    """y = (M + dt D) x; returns the plate row."""
    yp = dashpot_product(table, li, lj, radius, group, x, xp, y)
    for k in range(x.shape[0]):
        if group[k] != 0:
            continue
        for c in range(3):
            y[k, c] = mass[k] * x[k, c] + dt * y[k, c]
            y[k, 3 + c] = inertia[k] * x[k, 3 + c] + dt * y[k, 3 + c]
    return plate_mass * xp + dt * yp


@njit(cache=True)
def solve_backward_euler(
    table, li, lj, radius, group, mass, inertia, plate_mass, plate_moving, factors,
    plate_pre, dt, b, bp, x, tol, max_iter,
):
    """Solve (M + dt D) Δu = b by conjugate gradients preconditioned with the blocks.

    b: [n, 6] right-hand side dt (F, T) [kg m/s, kg m²/s] (glued rows ignored); bp: the top
    plate's dt × net force [kg m/s]; plate_mass [kg]; plate_moving: whether the plate's y
    velocity is an unknown (False: servo-driven, held); factors: from factor_blocks;
    plate_pre: M_p + dt B_plate; x: [n, 6] initial guess, overwritten by Δu. Stops when
    the preconditioned residual norm has dropped by tol or after max_iter iterations.
    Returns (Δu_plate [m/s], iterations, final relative residual).
    """
    n = b.shape[0]
    r = np.empty((n, 6))
    z = np.empty((n, 6))
    d = np.empty((n, 6))
    q = np.empty((n, 6))
    for k in range(n):
        if group[k] != 0:
            for c in range(6):
                x[k, c] = 0.0
    xp = bp / plate_pre if plate_moving else 0.0
    yp = _apply(table, li, lj, radius, group, mass, inertia, plate_mass, dt, x, xp, q)
    for k in range(n):
        for c in range(6):
            r[k, c] = b[k, c] - q[k, c] if group[k] == 0 else 0.0
    rp = bp - yp if plate_moving else 0.0
    _precondition(factors, group, r, z)
    zp = rp / plate_pre
    rz = zp * rp
    for k in range(n):
        for c in range(6):
            rz += r[k, c] * z[k, c]
            d[k, c] = z[k, c]
    dp = zp
    # reference: the preconditioned norm of the right-hand side
    _precondition(factors, group, b, q)
    ref = bp * bp / plate_pre if plate_moving else 0.0
    for k in range(n):
        if group[k] == 0:
            for c in range(6):
                ref += b[k, c] * q[k, c]
    if ref <= 0.0:  # no force: no increment, whatever the guess
        x[:] = 0.0
        return 0.0, 0, 0.0
    it = 0
    while it < max_iter and rz > tol * tol * ref:
        qp = _apply(table, li, lj, radius, group, mass, inertia, plate_mass, dt, d, dp, q)
        if not plate_moving:
            qp = 0.0
        dq = dp * qp
        for k in range(n):
            for c in range(6):
                dq += d[k, c] * q[k, c]
        alpha = rz / dq
        xp += alpha * dp
        rp -= alpha * qp
        for k in range(n):
            for c in range(6):
                x[k, c] += alpha * d[k, c]
                r[k, c] -= alpha * q[k, c]
        _precondition(factors, group, r, z)
        zp = rp / plate_pre
        rz_new = zp * rp
        for k in range(n):
            for c in range(6):
                rz_new += r[k, c] * z[k, c]
        beta = rz_new / rz
        rz = rz_new
        dp = zp + beta * dp
        for k in range(n):
            for c in range(6):
                d[k, c] = z[k, c] + beta * d[k, c]
        it += 1
    return xp, it, math.sqrt(max(rz, 0.0) / ref)


@njit(cache=True)
def solve_backward_euler_threaded(
    table, li, lj, radius, group, mass, inertia, plate_mass, plate_moving, factors,
    plate_pre, dt, b, bp, x, tol, max_iter, chunks,
):
    """solve_backward_euler with its loops split into `chunks` ranges, one per thread: the
    dashpot product by pairs (as dashpot_product_threaded), the rest by spheres, each
    scalar product as partial sums per range of spheres added in range order, range 0
    starting from the plate's term as the serial loop does. Four parallel regions per
    iteration (pairs; mass rows and d·q; x, r, z and r·z; d), the per-sphere steps of a
    region fused. Deterministic for a given `chunks`; for chunks = 1 the same operations
    in the same order as solve_backward_euler, hence the same numbers."""
    n = b.shape[0]
    r = np.empty((n, 6))
    z = np.empty((n, 6))
    d = np.empty((n, 6))
    q = np.empty((n, 6))
    scratch = np.empty((chunks - 1, n, 6))
    for k in range(n):
        if group[k] != 0:
            for c in range(6):
                x[k, c] = 0.0
    xp = bp / plate_pre if plate_moving else 0.0
    yp = plate_mass * xp + dt * _dashpot_pairs(table, li, lj, radius, group, x, xp, q,
                                               chunks, scratch)
    rp = bp - yp if plate_moving else 0.0
    zp = rp / plate_pre
    rz, ref = _cg_start(mass, inertia, group, dt, factors, b, x, q, r, z, d, scratch,
                        zp * rp, bp * bp / plate_pre if plate_moving else 0.0, chunks)
    dp = zp
    if ref <= 0.0:  # no force: no increment, whatever the guess
        x[:] = 0.0
        return 0.0, 0, 0.0
    it = 0
    while it < max_iter and rz > tol * tol * ref:
        yp = _dashpot_pairs(table, li, lj, radius, group, d, dp, q, chunks, scratch)
        qp = plate_mass * dp + dt * yp if plate_moving else 0.0
        dq = _cg_product(mass, inertia, group, dt, d, q, scratch, dp * qp, chunks)
        alpha = rz / dq
        xp += alpha * dp
        rp -= alpha * qp
        zp = rp / plate_pre
        rz_new = _cg_update(x, r, d, q, z, alpha, factors, group, zp * rp, chunks)
        beta = rz_new / rz
        rz = rz_new
        dp = zp + beta * dp
        _cg_direction(d, z, beta, chunks)
        it += 1
    return xp, it, math.sqrt(max(rz, 0.0) / ref)


@njit(cache=True, parallel=True)
def _dashpot_pairs(table, li, lj, radius, group, u, up, out, chunks, scratch):
    """The pair loop of dashpot_product_threaded: chunk 0 into out (zeroed), chunk c ≥ 1
    into scratch[c − 1] (zeroed), the buffers left to be added; returns the plate row."""
    plates = np.zeros(chunks)
    for c in prange(chunks):
        lo, hi = chunk_bounds(li.shape[0], chunks, c)
        if c == 0:
            out[:] = 0.0
            plates[c] = _dashpot_product(table, li, lj, radius, group, u, up, lo, hi, out)
        else:
            scratch[c - 1] = 0.0
            plates[c] = _dashpot_product(table, li, lj, radius, group, u, up, lo, hi,
                                         scratch[c - 1])
    return ordered_sum(plates)


@njit(cache=True, inline="always")
def _mass_row(mass, inertia, group, dt, x, y, scratch, k):
    """Row k of y = M x + dt D x once _dashpot_pairs left D x in y and scratch: the
    buffers added in chunk order (neighbours.add_chunks), then the mass (free spheres)."""
    for b in range(scratch.shape[0]):
        for c in range(6):
            y[k, c] += scratch[b, k, c]
    if group[k] == 0:
        for c in range(3):
            y[k, c] = mass[k] * x[k, c] + dt * y[k, c]
            y[k, 3 + c] = inertia[k] * x[k, 3 + c] + dt * y[k, 3 + c]


@njit(cache=True, parallel=True)
def _cg_start(mass, inertia, group, dt, factors, b, x, q, r, z, d, scratch, rz_start,
              ref_start, chunks):
    """The start of the solve, sphere by sphere: q = (M + dt D) x, r = b − q (zero for glued
    spheres), z = P⁻¹ r, d = z, then q = P⁻¹ b; returns (rz_start + r·z, ref_start + b·P⁻¹b
    over the free spheres), partial sums per range added in range order."""
    part_rz = np.empty(chunks)
    part_ref = np.empty(chunks)
    for ch in prange(chunks):
        lo, hi = chunk_bounds(b.shape[0], chunks, ch)
        acc_rz = rz_start if ch == 0 else 0.0
        acc_ref = ref_start if ch == 0 else 0.0
        for k in range(lo, hi):
            _mass_row(mass, inertia, group, dt, x, q, scratch, k)
            for c in range(6):
                r[k, c] = b[k, c] - q[k, c] if group[k] == 0 else 0.0
            _precondition_one(factors, group, r, z, k)
            for c in range(6):
                acc_rz += r[k, c] * z[k, c]
                d[k, c] = z[k, c]
            _precondition_one(factors, group, b, q, k)
            if group[k] == 0:
                for c in range(6):
                    acc_ref += b[k, c] * q[k, c]
        part_rz[ch] = acc_rz
        part_ref[ch] = acc_ref
    return ordered_sum(part_rz), ordered_sum(part_ref)


@njit(cache=True, parallel=True)
def _cg_product(mass, inertia, group, dt, d, q, scratch, start, chunks):
    """q = (M + dt D) d sphere by sphere (after _dashpot_pairs); returns start + d·q,
    partial sums per range added in range order."""
    part = np.empty(chunks)
    for ch in prange(chunks):
        lo, hi = chunk_bounds(d.shape[0], chunks, ch)
        acc = start if ch == 0 else 0.0
        for k in range(lo, hi):
            _mass_row(mass, inertia, group, dt, d, q, scratch, k)
            for c in range(6):
                acc += d[k, c] * q[k, c]
        part[ch] = acc
    return ordered_sum(part)


@njit(cache=True, parallel=True)
def _cg_update(x, r, d, q, z, alpha, factors, group, start, chunks):
    """x += α d, r −= α q, z = P⁻¹ r sphere by sphere; returns start + r·z (as _dot_threaded)."""
    part = np.empty(chunks)
    for ch in prange(chunks):
        lo, hi = chunk_bounds(x.shape[0], chunks, ch)
        for k in range(lo, hi):
            for c in range(6):
                x[k, c] += alpha * d[k, c]
                r[k, c] -= alpha * q[k, c]
            _precondition_one(factors, group, r, z, k)
        acc = start if ch == 0 else 0.0
        for k in range(lo, hi):
            for c in range(6):
                acc += r[k, c] * z[k, c]
        part[ch] = acc
    return ordered_sum(part)


@njit(cache=True, parallel=True)
def _cg_direction(d, z, beta, chunks):
    """d = z + β d."""
    for ch in prange(chunks):
        lo, hi = chunk_bounds(d.shape[0], chunks, ch)
        for k in range(lo, hi):
            for c in range(6):
                d[k, c] = z[k, c] + beta * d[k, c]


@njit(cache=True)
def pair_shear_forces(table, li, lj, radius, group, u, up, out):
    """out [p, 3]: the shear dashpot force c_s v_t [N] on i of each pair at the velocities u
    [n, 6] of the free spheres and up of the top plate (as dashpot_product): with u = Δu of
    the backward Euler step, each pair's exact share of the implicit correction."""
    _pair_shear_forces(table, li, lj, radius, group, u, up, out, 0, li.shape[0])


@njit(cache=True, parallel=True)
def pair_shear_forces_threaded(table, li, lj, radius, group, u, up, out, chunks):
    """pair_shear_forces over `chunks` ranges of pairs (each pair's row is its own)."""
    for c in prange(chunks):
        lo, hi = chunk_bounds(li.shape[0], chunks, c)
        _pair_shear_forces(table, li, lj, radius, group, u, up, out, lo, hi)


@njit(cache=True)
def _pair_shear_forces(table, li, lj, radius, group, u, up, out, lo, hi):
    for p in range(lo, hi):
        cs = table[p, 4]
        out[p, 0] = 0.0
        out[p, 1] = 0.0
        out[p, 2] = 0.0
        if cs == 0.0:
            continue
        i = li[p]
        j = lj[p]
        n0, n1, n2, s = table[p, 0], table[p, 1], table[p, 2], table[p, 3]
        vi0, vi1, vi2, wi0, wi1, wi2 = system_velocity(u, up, group[i], i)
        vj0, vj1, vj2, wj0, wj1, wj2 = system_velocity(u, up, group[j], j)
        d0 = vj0 - vi0
        d1 = vj1 - vi1
        d2 = vj2 - vi2
        dn = d0 * n0 + d1 * n1 + d2 * n2
        q0 = radius[i] * wi0 + radius[j] * wj0
        q1 = radius[i] * wi1 + radius[j] * wj1
        q2 = radius[i] * wi2 + radius[j] * wj2
        out[p, 0] = cs * (s * (d0 - dn * n0) + n1 * q2 - n2 * q1)
        out[p, 1] = cs * (s * (d1 - dn * n1) + n2 * q0 - n0 * q2)
        out[p, 2] = cs * (s * (d2 - dn * n2) + n0 * q1 - n1 * q0)


@njit(cache=True)
def backward_euler_start(force, torque, dt, last, before, rhs, du):
    """rhs [n, 6] = dt (F, T) [kg m/s, kg m²/s] and du [n, 6], the conjugate gradients'
    start: the linear extrapolation 2 last − before of the last two increments, last alone
    when before is missing, zero when both are (a missing one has another length than n,
    as after a restart or a change of N)."""
    n = force.shape[0]
    for k in range(n):
        for c in range(3):
            rhs[k, c] = dt * force[k, c]
            rhs[k, 3 + c] = dt * torque[k, c]
    if last.shape[0] != n:
        du[:] = 0.0
    elif before.shape[0] == n:
        for k in range(n):
            for c in range(6):
                du[k, c] = 2.0 * last[k, c] - before[k, c]
    else:
        du[:] = last


@njit(cache=True)
def backward_euler_forces(du, mass, inertia, group, dt, force, torque, f_eff, t_eff):
    """f_eff, t_eff [n, 3]: the forces under which the plain leapfrog makes the increments
    du [n, 6], M Δu/dt; the glued spheres keep their explicit force and torque."""
    for k in range(du.shape[0]):
        for c in range(3):
            if group[k] == 0:
                f_eff[k, c] = mass[k] * du[k, c] / dt
                t_eff[k, c] = inertia[k] * du[k, 3 + c] / dt
            else:
                f_eff[k, c] = force[k, c]
                t_eff[k, c] = torque[k, c]


@njit(cache=True)
def book_corrections(correction, li, lj, touch, group, f_pair, force):
    """Add each pair's implicit correction correction [p, 3] [N] (on i; −on j) to its shear
    force f_pair [p, 2, 3], and the corrections of the pairs `touch` (the few that reach a
    glued sphere) to the force [n, 3] on the glued spheres, so that the plate load and the
    glued layers' shares agree with the recorded pair forces. Each glued sphere's sum is
    taken as (Σ over its pairs as i) − (Σ as j), each in pair order."""
    for p in range(li.shape[0]):
        for c in range(3):
            f_pair[p, 1, c] += correction[p, c]
    on_i = np.zeros((force.shape[0], 3))
    on_j = np.zeros((force.shape[0], 3))
    for p in touch:
        for c in range(3):
            on_i[li[p], c] += correction[p, c]
            on_j[lj[p], c] += correction[p, c]
    for k in range(force.shape[0]):
        if group[k] != 0:
            for c in range(3):
                force[k, c] += on_i[k, c] - on_j[k, c]
