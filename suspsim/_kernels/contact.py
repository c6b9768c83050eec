"""Soft frictional contacts (docs/model.md §3): sphere pairs and free spheres on the plates.

Sign conventions: for a pair (i, j), n points from i to j; the force computed is the one
on i (j gets its opposite). Pair stresses are summed from the stored pair forces when a
sample is recorded (_kernels/stress.py); plate contacts accumulate theirs directly.
"""

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from .neighbours import (
    add_pair_force,
    add_pair_torque,
    chunk_bounds,
    ordered_sum,
    pair_branch,
    pair_gap,
)

# The contact law's parameters, one record (physics.contact builds it once: ContactLaw.kernel).
# Names as in the configuration: stiffness κ = k_n / a [Pa]; stiffness_ratio k_s / k_n;
# friction: the Coulomb coefficient tan φ; roughness ε_r = ε / a; offset_mode: False = contact
# while h < ε (δ = ε − h), True = while h < 0 (δ = −h); restitution: e in (0, 1], 1 = no
# damping.
ContactKernel = namedtuple("ContactKernel", (
    "stiffness", "stiffness_ratio", "friction", "roughness", "offset_mode", "restitution"))


@njit(cache=True, inline="always")
def contact_reach(big_a, eps_r, offset_mode):
    """Centre distance [m] below which two spheres whose radii sum to big_a [m] are in
    contact: big_a in offset mode; big_a (1 + ε_r/2) in threshold mode, the contact
    forming at h < ε with ε = ε_r times their mean radius. Works on arrays too."""
    return big_a if offset_mode else big_a * (1.0 + 0.5 * eps_r)


@njit(cache=True, inline="always")
def plate_reach(a, eps_r, offset_mode):
    """Distance [m] from the centre of a sphere of radius a [m] to a plate below which they
    are in contact: a (offset), a (1 + ε_r) (threshold: a plate is the limit of a sphere
    of infinite radius, its roughness that of the sphere, ε = ε_r a)."""
    return a if offset_mode else a * (1.0 + eps_r)


@njit(cache=True, inline="always")
def _shear_update(f0, f1, f2, n0, n1, n2, u0, u1, u2, spin_n, ks, dt, fn, tan_phi):
    """Advance one tangential spring force (f0, f1, f2) [N]; returns the new, capped force.

    The stored force is first carried into the new contact frame n (projected on the new
    tangent plane with its magnitude kept, then turned with the pair's mean spin spin_n
    about n), then loaded by k_s times the slip (u0, u1, u2) · dt at the contact point,
    then capped by Coulomb at tan_phi · fn.
    """
    mag = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if mag > 0.0:
        fn_dot = f0 * n0 + f1 * n1 + f2 * n2
        f0 -= fn_dot * n0
        f1 -= fn_dot * n1
        f2 -= fn_dot * n2
        m2 = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if m2 > 0.0:
            s = mag / m2
            f0 *= s
            f1 *= s
            f2 *= s
        # rotation about n by the mean spin: f += (Ω × f) dt with Ω = spin_n n
        t = spin_n * dt
        g0 = f0 + t * (n1 * f2 - n2 * f1)
        g1 = f1 + t * (n2 * f0 - n0 * f2)
        g2 = f2 + t * (n0 * f1 - n1 * f0)
        f0, f1, f2 = g0, g1, g2
    f0 += ks * u0 * dt
    f1 += ks * u1 * dt
    f2 += ks * u2 * dt
    cap = tan_phi * fn
    mag = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if mag > cap:
        s = cap / mag if mag > 0.0 else 0.0
        f0 *= s
        f1 *= s
        f2 *= s
    return f0, f1, f2


@njit(cache=True, inline="always")
def _damping_coefficient(restitution, m_eff, kn):
    """Normal dashpot c_n [N s/m] giving the restitution coefficient e (0 when e = 1)."""
    if restitution >= 1.0:
        return 0.0
    le = math.log(restitution)
    zeta = -le / math.sqrt(math.pi * math.pi + le * le)
    return 2.0 * zeta * math.sqrt(m_eff * kn)


@njit(cache=True)
def pair_contacts(
    x, v, omega, radius, mass, pi, pj, fs, fc, length, width,
    law, dt, force, torque, n_contacts,
):
    """Add contact forces and torques of the pair list; update tangential springs.

    x, v, omega: [n, 3] positions [m], velocities [m/s], angular velocities [rad/s];
    radius, mass: [n] [m], [kg]; pi, pj: [p] pair indices; fs: [p, 3] tangential spring
    force on pi [N], history, reset when a contact opens; length, width: periodic lengths [m];
    law: ContactKernel; dt [s].
    Accumulates into force, torque [n, 3] and n_contacts [n]; writes the contact force on
    pi into fc [p, 3] [N] (zero for open pairs). Returns the number of contacts.
    """
    return _pair_contacts(
        x, v, omega, radius, mass, pi, pj, fs, fc, length, width, law, dt, 0, pi.shape[0],
        force, torque, n_contacts,
    )


@njit(cache=True, parallel=True)
def pair_contacts_threaded(
    x, v, omega, radius, mass, pi, pj, fs, fc, length, width,
    law, dt, force, torque, n_contacts, chunks,
):
    """pair_contacts over `chunks` ranges of the pair list, one per thread (the chunking
    of neighbours.py: deterministic for a given `chunks`, equal to pair_contacts for 1)."""
    n = x.shape[0]
    np_ = pi.shape[0]
    sf = np.empty((chunks - 1, n, 3))
    st = np.empty((chunks - 1, n, 3))
    sn = np.empty((chunks - 1, n), np.int64)
    counts = np.zeros(chunks, np.int64)
    for c in prange(chunks):
        lo, hi = chunk_bounds(np_, chunks, c)
        if c == 0:
            counts[c] = _pair_contacts(
                x, v, omega, radius, mass, pi, pj, fs, fc, length, width, law, dt, lo, hi,
                force, torque, n_contacts,
            )
        else:
            sf[c - 1] = 0.0
            st[c - 1] = 0.0
            sn[c - 1] = 0
            counts[c] = _pair_contacts(
                x, v, omega, radius, mass, pi, pj, fs, fc, length, width, law, dt, lo, hi,
                sf[c - 1], st[c - 1],
                sn[c - 1],
            )
    # the buffers, sphere by sphere in chunk order (neighbours.add_chunks, in one pass)
    for q in prange(n):
        for b in range(chunks - 1):
            for c in range(3):
                force[q, c] += sf[b, q, c]
                torque[q, c] += st[b, q, c]
            n_contacts[q] += sn[b, q]
    return ordered_sum(counts)


@njit(cache=True)
def _pair_contacts(
    x, v, omega, radius, mass, pi, pj, fs, fc, length, width,
    law, dt, lo, hi, force, torque, n_contacts,
):
    """The body of pair_contacts for the pairs lo ≤ p < hi."""
    count = 0
    for p in range(lo, hi):
        i = pi[p]
        j = pj[p]
        dx, dy, dz = pair_branch(x, i, j, length, width)
        ai = radius[i]
        aj = radius[j]
        big_a = ai + aj
        eps = law.roughness * 0.5 * big_a
        reach = contact_reach(big_a, law.roughness, law.offset_mode)
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= reach * reach:
            fs[p, 0] = 0.0
            fs[p, 1] = 0.0
            fs[p, 2] = 0.0
            fc[p, 0] = 0.0
            fc[p, 1] = 0.0
            fc[p, 2] = 0.0
            continue
        d = math.sqrt(d2)
        n0 = dx / d
        n1 = dy / d
        n2 = dz / d
        h = d - big_a
        delta = -h if law.offset_mode else eps - h
        kn = law.stiffness * 2.0 * ai * aj / big_a
        dv0 = v[j, 0] - v[i, 0]
        dv1 = v[j, 1] - v[i, 1]
        dv2 = v[j, 2] - v[i, 2]
        vn = dv0 * n0 + dv1 * n1 + dv2 * n2
        # The spring stores the slip of the material points at the contact point,
        # (A + h)/A v_t with v_t the objective velocity of docs/model.md §4:
        # (A + h)/A v_t = Δv_t − (λ_i ω_i + λ_j ω_j) × n, λ = a (A + h)/A.
        g = d / big_a
        w0 = g * (ai * omega[i, 0] + aj * omega[j, 0])
        w1 = g * (ai * omega[i, 1] + aj * omega[j, 1])
        w2 = g * (ai * omega[i, 2] + aj * omega[j, 2])
        u0 = dv0 - vn * n0 - (w1 * n2 - w2 * n1)
        u1 = dv1 - vn * n1 - (w2 * n0 - w0 * n2)
        u2 = dv2 - vn * n2 - (w0 * n1 - w1 * n0)
        fn = kn * delta
        if law.restitution < 1.0:
            m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
            fn -= _damping_coefficient(law.restitution, m_eff, kn) * vn
            fn = max(fn, 0.0)
        spin_n = 0.5 * (
            (omega[i, 0] + omega[j, 0]) * n0
            + (omega[i, 1] + omega[j, 1]) * n1
            + (omega[i, 2] + omega[j, 2]) * n2
        )
        t0, t1, t2 = _shear_update(
            fs[p, 0], fs[p, 1], fs[p, 2], n0, n1, n2, u0, u1, u2, spin_n,
            law.stiffness_ratio * kn, dt, fn, law.friction,
        )
        fs[p, 0] = t0
        fs[p, 1] = t1
        fs[p, 2] = t2
        f0 = -fn * n0 + t0
        f1 = -fn * n1 + t1
        f2 = -fn * n2 + t2
        add_pair_force(force, i, j, f0, f1, f2)
        # torque λ n × f_s on both spheres, λ_i = a_i (A + h)/A, λ_j = a_j (A + h)/A
        c0 = g * (n1 * t2 - n2 * t1)
        c1 = g * (n2 * t0 - n0 * t2)
        c2 = g * (n0 * t1 - n1 * t0)
        add_pair_torque(torque, i, j, ai, aj, c0, c1, c2)
        fc[p, 0] = f0
        fc[p, 1] = f1
        fc[p, 2] = f2
        n_contacts[i] += 1
        n_contacts[j] += 1
        count += 1
    return count


@njit(cache=True)
def plate_contacts(
    x, v, omega, radius, mass, group, fs_plate, height, v_bottom, v_top,
    law, dt, force, torque, stress, n_contacts, plate_force,
):
    """Add the contacts of free spheres with the bottom (y = 0) and top (y = height) plates.

    A plate is the limit of a sphere of infinite radius: k_n = 2 κ a_k, ε = ε_r a_k, lever
    arm a_k, no spin. fs_plate: [n, 2, 3] tangential spring force on the sphere [N] (history,
    index 0 bottom, 1 top); v_bottom, v_top: [3] plate velocities [m/s]; plate_force: [2, 3],
    receives the force on each plate [N]. Stress: f ⊗ l with f the force on the sphere and l
    from its foot on the plate to its centre. Other arguments as in pair_contacts.
    """
    return _plate_contacts(
        x, v, omega, radius, mass, group, fs_plate, height, v_bottom, v_top, law, dt, 0,
        x.shape[0], force, torque, stress,
        n_contacts, plate_force,
    )


@njit(cache=True, parallel=True)
def plate_contacts_threaded(
    x, v, omega, radius, mass, group, fs_plate, height, v_bottom, v_top,
    law, dt, force, torque, stress, n_contacts, plate_force, chunks,
):
    """plate_contacts over `chunks` ranges of spheres. A sphere's own rows are written by
    its chunk only; the sums over spheres (stress, plate_force, the count) are kept per
    chunk, chunk 0 in the outputs, and added in chunk order."""
    n = x.shape[0]
    s_stress = np.zeros((chunks, 3, 3))
    s_plate = np.zeros((chunks, 2, 3))
    counts = np.zeros(chunks, np.int64)
    for c in prange(chunks):
        lo, hi = chunk_bounds(n, chunks, c)
        if c == 0:
            counts[c] = _plate_contacts(
                x, v, omega, radius, mass, group, fs_plate, height, v_bottom, v_top, law, dt, lo,
                hi, force, torque, stress, n_contacts, plate_force,
            )
        else:
            counts[c] = _plate_contacts(
                x, v, omega, radius, mass, group, fs_plate, height, v_bottom, v_top, law, dt, lo,
                hi, force, torque, s_stress[c], n_contacts, s_plate[c],
            )
    for c in range(1, chunks):
        for a in range(3):
            for b in range(3):
                stress[a, b] += s_stress[c, a, b]
        for a in range(2):
            for b in range(3):
                plate_force[a, b] += s_plate[c, a, b]
    return ordered_sum(counts)


@njit(cache=True)
def _plate_contacts(
    x, v, omega, radius, mass, group, fs_plate, height, v_bottom, v_top,
    law, dt, lo, hi, force, torque, stress, n_contacts, plate_force,
):
    """The body of plate_contacts for the spheres lo ≤ k < hi."""
    count = 0
    for k in range(lo, hi):
        if group[k] != 0:
            continue
        a = radius[k]
        eps = law.roughness * a
        reach = plate_reach(a, law.roughness, law.offset_mode)
        for side in range(2):
            if side == 0:  # n from the sphere to the plate
                dist = x[k, 1]
                n1 = -1.0
                vp = v_bottom
                foot_y = 0.0
            else:
                dist = height - x[k, 1]
                n1 = 1.0
                vp = v_top
                foot_y = height
            h = dist - a
            if dist >= reach:
                fs_plate[k, side, 0] = 0.0
                fs_plate[k, side, 1] = 0.0
                fs_plate[k, side, 2] = 0.0
                continue
            delta = -h if law.offset_mode else eps - h
            kn = 2.0 * law.stiffness * a
            vn = (vp[1] - v[k, 1]) * n1
            # slip Δv_t − a ω × n with n = (0, n1, 0)
            u0 = vp[0] - v[k, 0] + a * omega[k, 2] * n1
            u2 = vp[2] - v[k, 2] - a * omega[k, 0] * n1
            fn = kn * delta
            if law.restitution < 1.0:
                fn -= _damping_coefficient(law.restitution, mass[k], kn) * vn
                fn = max(fn, 0.0)
            t0, t1, t2 = _shear_update(
                fs_plate[k, side, 0], fs_plate[k, side, 1], fs_plate[k, side, 2],
                0.0, n1, 0.0, u0, 0.0, u2, 0.5 * omega[k, 1] * n1, law.stiffness_ratio * kn, dt, fn,
                law.friction,
            )
            fs_plate[k, side, 0] = t0
            fs_plate[k, side, 1] = t1
            fs_plate[k, side, 2] = t2
            f1 = -fn * n1 + t1
            force[k, 0] += t0
            force[k, 1] += f1
            force[k, 2] += t2
            plate_force[side, 0] -= t0
            plate_force[side, 1] -= f1
            plate_force[side, 2] -= t2
            # torque a n × f_s
            torque[k, 0] += a * n1 * t2
            torque[k, 2] -= a * n1 * t0
            ly = x[k, 1] - foot_y
            stress[0, 1] += t0 * ly
            stress[1, 1] += f1 * ly
            stress[2, 1] += t2 * ly
            n_contacts[k] += 1
            count += 1
    return count


@njit(cache=True)
def contact_stiffness(x, radius, group, pi, pj, length, width, height, law):
    """Per-sphere sums of contact stiffness for the critical time step (docs/model.md §2).

    Returns (k_trans [n] = Σ (k_n + k_s) [N/m], k_rot [n] = Σ k_s λ² [N m]) over the current
    contacts, floored at one contact with an equal sphere so that a sphere in free flight
    still gets a step small enough for its first collision.
    """
    nsph = x.shape[0]
    kt = np.empty(nsph)
    kr = np.empty(nsph)
    for k in range(nsph):
        kn = law.stiffness * radius[k]
        kt[k] = kn * (1.0 + law.stiffness_ratio)
        kr[k] = law.stiffness_ratio * kn * radius[k] ** 2
    st = np.zeros(nsph)
    sr = np.zeros(nsph)
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        dx, dy, dz = pair_branch(x, i, j, length, width)
        reach = contact_reach(radius[i] + radius[j], law.roughness, law.offset_mode)
        big_a = radius[i] + radius[j]
        if dx * dx + dy * dy + dz * dz >= reach * reach:
            continue
        kn = law.stiffness * 2.0 * radius[i] * radius[j] / big_a
        st[i] += kn * (1.0 + law.stiffness_ratio)
        st[j] += kn * (1.0 + law.stiffness_ratio)
        sr[i] += law.stiffness_ratio * kn * radius[i] ** 2
        sr[j] += law.stiffness_ratio * kn * radius[j] ** 2
    for k in range(nsph):
        if group[k] != 0:
            continue
        a = radius[k]
        reach = plate_reach(a, law.roughness, law.offset_mode)
        kn = 2.0 * law.stiffness * a
        if x[k, 1] < reach:
            st[k] += kn * (1.0 + law.stiffness_ratio)
            sr[k] += law.stiffness_ratio * kn * a * a
        if height - x[k, 1] < reach:
            st[k] += kn * (1.0 + law.stiffness_ratio)
            sr[k] += law.stiffness_ratio * kn * a * a
    for k in range(nsph):
        kt[k] = max(kt[k], st[k])
        kr[k] = max(kr[k], sr[k])
    return kt, kr


@njit(cache=True)
def max_overlap_ratio(x, radius, pi, pj, length, width):
    """Largest overlap −h of the smooth surfaces of a pair, over its smaller radius."""
    return _max_overlap_ratio(x, radius, pi, pj, length, width, 0, pi.shape[0])


@njit(cache=True, parallel=True)
def max_overlap_ratio_threaded(x, radius, pi, pj, length, width, chunks):
    """max_overlap_ratio over `chunks` ranges of pairs (a maximum: exact in any order)."""
    part = np.zeros(chunks)
    for c in prange(chunks):
        lo, hi = chunk_bounds(pi.shape[0], chunks, c)
        part[c] = _max_overlap_ratio(x, radius, pi, pj, length, width, lo, hi)
    worst = part[0]
    for c in range(1, chunks):
        worst = max(worst, part[c])
    return worst


@njit(cache=True)
def _max_overlap_ratio(x, radius, pi, pj, length, width, lo, hi):
    worst = 0.0
    for p in range(lo, hi):
        i = pi[p]
        j = pj[p]
        h = pair_gap(x, radius, i, j, length, width)[4]
        ratio = -h / min(radius[i], radius[j])
        worst = max(worst, ratio)
    return worst
