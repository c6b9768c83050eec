"""Leapfrog integration of translation and rotation, glued spheres moved with their plate."""

import numpy as np
from numba import njit, prange

from .neighbours import chunk_bounds


@njit(cache=True)
def group_force(force, group, g):
    """Sum [3] of the forces [N] on the spheres of one group (1 bottom, 2 top glued)."""
    out = np.zeros(3)
    for k in range(force.shape[0]):
        if group[k] == g:
            out[0] += force[k, 0]
            out[1] += force[k, 1]
            out[2] += force[k, 2]
    return out


@njit(cache=True)
def leapfrog(
    x, v, omega, force, torque, mass, inertia, group, dt, length, width, v_bottom, v_top,
    damping,
):
    """Advance velocities (at half steps) and positions by dt [s].

    Free spheres (group 0) follow Newton's laws; `damping` is Cundall's local damping
    coefficient (each force component reduced by damping·|F| against the velocity), used
    only during compaction. Glued spheres take their plate's velocity v_bottom / v_top [3]
    and do not rotate. Positions are wrapped into [0, length) × [0, width) in x and z.
    x, v, omega, force, torque: [n, 3]; mass, inertia: [n]; group: [n] int8.
    """
    _leapfrog(x, v, omega, force, torque, mass, inertia, group, dt, length, width, v_bottom,
              v_top, damping, 0, x.shape[0])


@njit(cache=True, parallel=True)
def leapfrog_threaded(
    x, v, omega, force, torque, mass, inertia, group, dt, length, width, v_bottom, v_top,
    damping, chunks,
):
    """leapfrog over `chunks` ranges of spheres (each sphere's update is its own: the same
    numbers as leapfrog whatever `chunks`)."""
    for c in prange(chunks):
        lo, hi = chunk_bounds(x.shape[0], chunks, c)
        _leapfrog(x, v, omega, force, torque, mass, inertia, group, dt, length, width,
                  v_bottom, v_top, damping, lo, hi)


@njit(cache=True)
def _leapfrog(
    x, v, omega, force, torque, mass, inertia, group, dt, length, width, v_bottom, v_top,
    damping, lo, hi,
):
    for k in range(lo, hi):
        g = group[k]
        if g == 0:
            for c in range(3):
                f = force[k, c]
                t = torque[k, c]
                if damping > 0.0:
                    f -= damping * abs(f) * np.sign(v[k, c])
                    t -= damping * abs(t) * np.sign(omega[k, c])
                v[k, c] += f / mass[k] * dt
                omega[k, c] += t / inertia[k] * dt
        else:
            vp = v_bottom if g == 1 else v_top
            for c in range(3):
                v[k, c] = vp[c]
                omega[k, c] = 0.0
        for c in range(3):
            x[k, c] += v[k, c] * dt
        if x[k, 0] >= length:
            x[k, 0] -= length
        elif x[k, 0] < 0.0:
            x[k, 0] += length
        if x[k, 2] >= width:
            x[k, 2] -= width
        elif x[k, 2] < 0.0:
            x[k, 2] += width
