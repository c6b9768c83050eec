"""The dashpot matrix D of the lubrication pairs (docs/model.md §2, "Implicit lubrication
dashpots"), shared by the implicit integrators: the weighted self blocks B that bound it,
its product D u over the free spheres and the top plate, and each pair's dashpot force at
given velocities.

Table. The lubrication kernel hands each pair's dashpots over in `table` [p, 7] or [p, 8]:
(n0, n1, n2, s = A/d, c_s, c_r, c_t[, c_n]), with n the unit vector from i to j, c_s the
shear coefficient [N s/m], c_r and c_t the rolling and twist coefficients [N m s] and, in
an eighth column when the visco-elastic normal element joins the solve, its effective
coefficient c_n = k_n dt/(2 (1 + k_n dt/ν_n)) [N s/m] along n; for frozen positions the
kernel's dashpot forces and torques (the Maxwell force's velocity part for c_n) are exactly
−D u, D = Σ_p D_p symmetric positive semi-definite. A correction pair law (docs/model.md
§4.2) adds the arm shift β [m] in column 8 (tables of width 9, whose column 7 stays 0, or
10 with c_n): its shear dashpot acts on v_t with the lever arms a_i − β and a_j + β, the
sliding–rolling coupling K12 = β K11 of its shear–rolling block.

Unknowns. u = (v_k, ω_k) for the free spheres (6 per sphere) and the top plate's y velocity:
a top-glued sphere (group 2) moves with (0, u_plate, 0) and does not rotate, a bottom-glued
one (group 1) is fixed.
"""

import numpy as np
from numba import njit, prange

from .neighbours import add_chunks, chunk_bounds, ordered_sum

EQUAL, MOBILITY = 0, 1  # weights f of the two spheres of a pair (docs/model.md §2)
NORMAL = 7  # the column of c_n, when the table has it
ARM = 8  # the column of the arm shift β, when the table has it


@njit(cache=True, inline="always")
def normal_coefficient(table, p):
    """c_n of pair p [N s/m], 0 when the table has no normal column."""
    return table[p, NORMAL] if table.shape[1] > NORMAL else 0.0


@njit(cache=True, inline="always")
def arm_shift(table, p):
    """β of pair p [m]: its shear dashpot's lever arms are a_i − β and a_j + β (0, the
    radii, when the table has no arm column)."""
    return table[p, ARM] if table.shape[1] > ARM else 0.0


@njit(cache=True, inline="always")
def _normal_weights(mass, gi, gj, i, j, weighting):
    """Weights (on i, on j, plate) of the normal element of pair (i, j), 1/f_i + 1/f_j = 1
    over the degrees of freedom it moves, as _pair_weights with the mobility 1/m_k of a
    sphere's translation along n: two free spheres 2 and 2 (EQUAL) or 1 + m_i/m_j and
    1 + m_j/m_i (MOBILITY); a free sphere facing a glued one 1, or 2 and 2 with the top
    plate, whose y velocity is a degree of freedom; two glued spheres: the plate alone."""
    if gi == 0 and gj == 0:
        if weighting == EQUAL:
            return 2.0, 2.0, 0.0
        return 1.0 + mass[i] / mass[j], 1.0 + mass[j] / mass[i], 0.0
    if gi == 0:
        return (2.0, 0.0, 2.0) if gj == 2 else (1.0, 0.0, 0.0)
    if gj == 0:
        return (0.0, 2.0, 2.0) if gi == 2 else (0.0, 1.0, 0.0)
    return 0.0, 0.0, 1.0


@njit(cache=True, inline="always")
def _add_normal_block(sums, k, n0, n1, n2, cn):
    """Add the self block c_n n nᵀ of a normal element on sphere k's translation to its
    sums [NSUM] (_add_block's form: vv = α_v I − S_v)."""
    sums[k, 1] -= cn * n0 * n0
    sums[k, 2] -= cn * n1 * n1
    sums[k, 3] -= cn * n2 * n2
    sums[k, 4] -= cn * n0 * n1
    sums[k, 5] -= cn * n0 * n2
    sums[k, 6] -= cn * n1 * n2


@njit(cache=True, inline="always")
def _pair_weights(mass, inertia, radius, gi, gj, i, j, s, weighting):
    """Weights (shear on i, shear on j, rotation on i, rotation on j, plate) of pair (i, j)
    of groups gi, gj, with 1/f_i + 1/f_j = 1 over the degrees of freedom the pair moves
    (docs/model.md §2): a free sphere facing a glued one takes 1 (for the shear force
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
    """Add the self block D_p,kk (docs/model.md §2) of shear coefficient cs, rolling cr and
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
    """Weighted self blocks B_k = Σ_p f_k^p D_p,kk of the dashpot matrix D (docs/model.md §2).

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
        cn = normal_coefficient(table, p)
        if cs == 0.0 and cr == 0.0 and ct == 0.0 and cn == 0.0:
            continue
        i = li[p]
        j = lj[p]
        n0, n1, n2, s = table[p, 0], table[p, 1], table[p, 2], table[p, 3]
        gi = group[i]
        gj = group[j]
        wsi, wsj, wri, wrj, wp = _pair_weights(mass, inertia, radius, gi, gj, i, j, s, weighting)
        beta = arm_shift(table, p)
        if gi == 0:
            _add_block(sums, i, -1.0, radius[i] - beta, n0, n1, n2, s, wsi * cs, wri * cr,
                       wri * ct)
        if gj == 0:
            _add_block(sums, j, 1.0, radius[j] + beta, n0, n1, n2, s, wsj * cs, wrj * cr,
                       wrj * ct)
        plate += wp * cs * s * (1.0 - n1 * n1)
        if cn != 0.0:
            wni, wnj, wnp = _normal_weights(mass, gi, gj, i, j, weighting)
            if gi == 0:
                _add_normal_block(sums, i, n0, n1, n2, wni * cn)
            if gj == 0:
                _add_normal_block(sums, j, n0, n1, n2, wnj * cn)
            plate += wnp * cn * n1 * n1
    return plate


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
        cn = normal_coefficient(table, p)
        if cs == 0.0 and cr == 0.0 and ct == 0.0 and cn == 0.0:
            continue
        i = li[p]
        j = lj[p]
        gi = group[i]
        gj = group[j]
        n0, n1, n2, s = table[p, 0], table[p, 1], table[p, 2], table[p, 3]
        beta = arm_shift(table, p)
        ai = radius[i] - beta  # the shear dashpot's lever arms
        aj = radius[j] + beta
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
        if cn != 0.0:  # c_n n nᵀ on the relative velocity: −f on v_i, +f on v_j
            dn = ((vj0 - vi0) * n0 + (vj1 - vi1) * n1 + (vj2 - vi2) * n2) * cn
            plate = system_pair_force(out, plate, i, j, gi, gj, ai, aj, dn * n0, dn * n1,
                                      dn * n2, 0.0, 0.0, 0.0)
    return plate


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


@njit(cache=True)
def pair_dashpot_forces(table, li, lj, radius, group, u, up, out):
    """out [p, 3]: each pair's dashpot force [N] on i at the velocities u [n, 6] of the free
    spheres and up of the top plate (as dashpot_product): the shear force c_s v_t, plus
    c_n (n·Δv) n when the table has the normal element. With u = Δu of the backward Euler
    step, each pair's exact share of the implicit correction."""
    _pair_dashpot_forces(table, li, lj, radius, group, u, up, out, 0, li.shape[0])


@njit(cache=True, parallel=True)
def pair_dashpot_forces_threaded(table, li, lj, radius, group, u, up, out, chunks):
    """pair_dashpot_forces over `chunks` ranges of pairs (each pair's row is its own)."""
    for c in prange(chunks):
        lo, hi = chunk_bounds(li.shape[0], chunks, c)
        _pair_dashpot_forces(table, li, lj, radius, group, u, up, out, lo, hi)


@njit(cache=True)
def _pair_dashpot_forces(table, li, lj, radius, group, u, up, out, lo, hi):
    for p in range(lo, hi):
        cs = table[p, 4]
        cn = normal_coefficient(table, p)
        out[p, 0] = 0.0
        out[p, 1] = 0.0
        out[p, 2] = 0.0
        if cs == 0.0 and cn == 0.0:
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
        if cs != 0.0:
            beta = arm_shift(table, p)
            ai = radius[i] - beta
            aj = radius[j] + beta
            q0 = ai * wi0 + aj * wj0
            q1 = ai * wi1 + aj * wj1
            q2 = ai * wi2 + aj * wj2
            out[p, 0] = cs * (s * (d0 - dn * n0) + n1 * q2 - n2 * q1)
            out[p, 1] = cs * (s * (d1 - dn * n1) + n2 * q0 - n0 * q2)
            out[p, 2] = cs * (s * (d2 - dn * n2) + n0 * q1 - n1 * q0)
        if cn != 0.0:
            out[p, 0] += cn * dn * n0
            out[p, 1] += cn * dn * n1
            out[p, 2] += cn * dn * n2


@njit(cache=True)
def add_pair_corrections(correction, table, f_pair, f_normal, normal):
    """Add each pair's implicit correction [p, 3] [N] (force on i) to its recorded forces
    f_pair [p, 2, 3]: to the shear force, or, with the normal element in the solve
    (`normal`), its part along n (the table's n; the shear dashpots act across n) to the
    normal force and to the Maxwell history f_normal [p] [N], the rest to the shear force."""
    for p in range(correction.shape[0]):
        if normal:
            along = (correction[p, 0] * table[p, 0] + correction[p, 1] * table[p, 1]
                     + correction[p, 2] * table[p, 2])
            f_normal[p] += along
            for c in range(3):
                f_pair[p, 0, c] += along * table[p, c]
                f_pair[p, 1, c] += correction[p, c] - along * table[p, c]
        else:
            for c in range(3):
                f_pair[p, 1, c] += correction[p, c]


@njit(cache=True)
def book_glued_corrections(correction, li, lj, touch, group, force):
    """Add the implicit corrections correction [p, 3] [N] (on i; −on j) of the pairs `touch`
    (the few that reach a glued sphere) to the force [n, 3] on the glued spheres, so that
    the plate load and the glued layers' shares agree with the recorded pair forces. Each
    glued sphere's sum is taken as (Σ over its pairs as i) − (Σ as j), each in pair order."""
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
