"""Backward Euler of the lubrication dashpots, (M + dt D) Δu = dt F over the free spheres
and the top plate, solved by conjugate gradients preconditioned with the blocks M + dt B
(docs/model.md §2, "Implicit lubrication dashpots"; D and B: dashpots.py)."""

import math

import numpy as np
from numba import njit, prange

from .dashpots import _dashpot_pairs, _expand, dashpot_product
from .neighbours import chunk_bounds, ordered_sum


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
