"""The stiffness operator of the linearised springs, for the spectral time step
(numerics.time_step = "spectral", timestep.TimeStep.spectral_time).

Each spring p joins spheres i and j with a normal stiffness k_n and a tangential one k_s
[N/m]; frozen geometry, branch unit vector n from i to j, u = (v, ω) per sphere. Its energy
is ½ k_n (n·Δv)² + ½ k_s |G u|², Δv = v_j − v_i, G u = P_t Δv + n × (a_i ω_i + a_j ω_j)
the tangential displacement rate at the contact point (P_t = I − n nᵀ, lever arms the
radii a_i, a_j: the contact point's distances are a little shorter, so the operator is an
upper bound). Ground springs join a sphere to the fixed frame: g_t [N/m] on v, g_r
[N m/rad] on ω, isotropic. A top-glued sphere moves with (0, u_p, 0) and does not rotate
(u_p the top plate's y velocity, an unknown of its own); a bottom-glued one is fixed.
"""

import numpy as np
from numba import njit

from .contact import contact_reach, plate_reach
from .dashpots import system_pair_force, system_velocity
from .neighbours import pair_branch


@njit(cache=True)
def spring_product(x, radius, group, si, sj, kn, ks, g_t, g_r, length, width, u, up, out):
    """out [n, 6] = (K u) over the free spheres (zero rows for glued ones); returns the
    top plate's row (K u)_plate [N/m · m/s]. si, sj [p]: spring ends; kn, ks [p] [N/m];
    g_t, g_r [n]: ground springs; u [n, 6] (glued rows ignored); up: plate y velocity."""
    out[:] = 0.0
    plate = 0.0
    for p in range(si.shape[0]):
        i = si[p]
        j = sj[p]
        gi = group[i]
        gj = group[j]
        dx, dy, dz = pair_branch(x, i, j, length, width)
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        n0, n1, n2 = dx / d, dy / d, dz / d
        ai = radius[i]
        aj = radius[j]
        vi0, vi1, vi2, wi0, wi1, wi2 = system_velocity(u, up, gi, i)
        vj0, vj1, vj2, wj0, wj1, wj2 = system_velocity(u, up, gj, j)
        d0 = vj0 - vi0
        d1 = vj1 - vi1
        d2 = vj2 - vi2
        dn = d0 * n0 + d1 * n1 + d2 * n2
        q0 = ai * wi0 + aj * wj0
        q1 = ai * wi1 + aj * wj1
        q2 = ai * wi2 + aj * wj2
        # force on j: k_n (n·Δv) n + k_s G u (minus that on i); torques −a_k n × (k_s G u)
        t0 = ks[p] * (d0 - dn * n0 + n1 * q2 - n2 * q1)
        t1 = ks[p] * (d1 - dn * n1 + n2 * q0 - n0 * q2)
        t2 = ks[p] * (d2 - dn * n2 + n0 * q1 - n1 * q0)
        f0 = kn[p] * dn * n0 + t0
        f1 = kn[p] * dn * n1 + t1
        f2 = kn[p] * dn * n2 + t2
        m0 = n1 * t2 - n2 * t1
        m1 = n2 * t0 - n0 * t2
        m2 = n0 * t1 - n1 * t0
        plate = system_pair_force(out, plate, i, j, gi, gj, ai, aj, f0, f1, f2, m0, m1, m2)
    for k in range(u.shape[0]):
        if group[k] == 0:
            for c in range(3):
                out[k, c] += g_t[k] * u[k, c]
                out[k, 3 + c] += g_r[k] * u[k, 3 + c]
    return plate


@njit(cache=True)
def contact_springs(x, radius, group, pi, pj, length, width, height, law):
    """The springs of the current contacts, as contact_stiffness counts them: (mask [p] of
    the Verlet pairs in contact, k_n [p] [N/m], ground g_t [n] [N/m], g_r [n] [N m/rad]).

    Ground springs: each plate contact of a free sphere (k_n = 2κa: translation bounded by
    max(k_n, k_s), rotation k_s a²), and on every free sphere one contact with an equal
    sphere (k_n = κa), the floor of contact_stiffness: a sphere in free flight still gets a
    step for its first collision, and a contact that forms before the next estimate is
    covered.
    """
    n = x.shape[0]
    mask = np.zeros(pi.shape[0], np.bool_)
    kn = np.zeros(pi.shape[0])
    g_t = np.zeros(n)
    g_r = np.zeros(n)
    hard = max(1.0, law.stiffness_ratio)
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        dx, dy, dz = pair_branch(x, i, j, length, width)
        reach = contact_reach(radius[i] + radius[j], law.roughness, law.offset_mode)
        if dx * dx + dy * dy + dz * dz < reach * reach:
            mask[p] = True
            kn[p] = law.stiffness * 2.0 * radius[i] * radius[j] / (radius[i] + radius[j])
    for k in range(n):
        if group[k] != 0:
            continue
        a = radius[k]
        g_t[k] = law.stiffness * a * hard
        g_r[k] = law.stiffness_ratio * law.stiffness * a * a * a
        reach = plate_reach(a, law.roughness, law.offset_mode)
        for wall in (x[k, 1], height - x[k, 1]):
            if wall < reach:
                g_t[k] += 2.0 * law.stiffness * a * hard
                g_r[k] += law.stiffness_ratio * 2.0 * law.stiffness * a * a * a
    return mask, kn, g_t, g_r
