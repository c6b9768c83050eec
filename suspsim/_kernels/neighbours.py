"""Verlet pair list from a cell list, periodic in x and z, bounded in y; the helpers every
pair kernel shares, among them the chunking of the threaded kernels.

Group codes (see state.py): 0 free sphere, 1 glued to the bottom plate, 2 glued to the top
plate. Pairs of two spheres glued to the same plate never interact and are left out.

Threaded pair kernels (the `*_threaded` variants in contact.py, lubrication.py,
dashpots.py, backward_euler.py) split their pairs into `chunks` contiguous ranges
(chunk_bounds), one per thread. Chunk 0 accumulates into the output arrays themselves, exactly as the serial
kernel does; chunk c ≥ 1 into its own zeroed buffer [chunks − 1, n, k], and the buffers are
added to the output afterwards sphere by sphere in chunk order (add_chunks). Which thread
runs which chunk does not matter: the result depends only on `chunks`, so that a run is
bit-identical to itself for a given thread count, and with chunks = 1 the threaded kernel
computes exactly what the serial one does.
"""

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def minimum_image(d, length):
    """Shift one coordinate difference into [-length/2, length/2)."""
    if d >= 0.5 * length:
        return d - length
    if d < -0.5 * length:
        return d + length
    return d


@njit(cache=True, inline="always")
def pair_branch(x, i, j, length, width):
    """Branch vector x_j − x_i [m] of x [n, 3], minimum image in x and z."""
    return (
        minimum_image(x[j, 0] - x[i, 0], length),
        x[j, 1] - x[i, 1],
        minimum_image(x[j, 2] - x[i, 2], width),
    )


@njit(cache=True, inline="always")
def pair_gap(x, radius, i, j, length, width):
    """(dx, dy, dz, d, h): branch x_j − x_i [m] (minimum image), centre distance d and
    surface gap h = d − a_i − a_j [m] of spheres i, j."""
    dx, dy, dz = pair_branch(x, i, j, length, width)
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    return dx, dy, dz, d, d - radius[i] - radius[j]


@njit(cache=True, inline="always")
def add_pair_force(force, i, j, f0, f1, f2):
    """Add the force (f0, f1, f2) [N] to sphere i and its opposite to sphere j."""
    force[i, 0] += f0
    force[i, 1] += f1
    force[i, 2] += f2
    force[j, 0] -= f0
    force[j, 1] -= f1
    force[j, 2] -= f2


@njit(cache=True, inline="always")
def add_pair_torque(torque, i, j, li, lj, c0, c1, c2):
    """Add li·c to the torque of i and lj·c to that of j [N m] (c = n × f, lever arms)."""
    torque[i, 0] += li * c0
    torque[i, 1] += li * c1
    torque[i, 2] += li * c2
    torque[j, 0] += lj * c0
    torque[j, 1] += lj * c1
    torque[j, 2] += lj * c2


@njit(cache=True, inline="always")
def chunk_bounds(count, chunks, c):
    """[lo, hi) of chunk c of `chunks` contiguous, near-equal ranges of range(count)."""
    return (c * count) // chunks, ((c + 1) * count) // chunks


@njit(cache=True, inline="always")
def ordered_sum(parts):
    """parts[0] + parts[1] + ..., in that order (the per-chunk partial sums of a threaded
    kernel: a fixed order, hence deterministic for a given chunk count)."""
    total = parts[0]
    for c in range(1, parts.shape[0]):
        total += parts[c]
    return total


@njit(cache=True, parallel=True)
def add_chunks(out, scratch):
    """out [n, k] += scratch[0] + scratch[1] + ... ([chunks − 1, n, k]), in that order for
    every entry (a fixed order whatever the threads: deterministic)."""
    for q in prange(out.shape[0]):
        for b in range(scratch.shape[0]):
            for c in range(out.shape[1]):
                out[q, c] += scratch[b, q, c]


@njit(cache=True, inline="always")
def displacement_sq(x, x_ref, k, length, width):
    """Squared displacement [m²] of sphere k since x_ref, through periodic wraps."""
    d0 = minimum_image(x[k, 0] - x_ref[k, 0], length)
    d1 = x[k, 1] - x_ref[k, 1]
    d2 = minimum_image(x[k, 2] - x_ref[k, 2], width)
    return d0 * d0 + d1 * d1 + d2 * d2


@njit(cache=True)
def _axis_neighbours(nc, periodic):
    """[nc, 3] neighbour cells of each cell along one axis, -1 where there is none; with
    one or two periodic cells the same cell would come twice and is listed once."""
    out = -np.ones((nc, 3), np.int64)
    for c in range(nc):
        m = 0
        for d in range(-1, 2):
            cc = c + d
            if periodic:
                cc %= nc
            elif cc < 0 or cc >= nc:
                continue
            dup = False
            for q in range(m):
                if out[c, q] == cc:
                    dup = True
            if not dup:
                out[c, m] = cc
                m += 1
    return out


@njit(cache=True)
def build_pairs(x, radius, group, length, width, margin):
    """All pairs (i < j) with centre distance below r_i + r_j + margin.

    x: ndarray [n, 3] positions [m], x in [0, length), z in [0, width); radius: [n] [m];
    group: [n] int8; length, width: periodic lengths in x and z [m]; margin: [m], at least
    the largest contact reach beyond touching plus the skin.
    Returns (pi, pj): int64 arrays [n_pairs], sorted by (pi, pj); periodic shifts are not
    stored (they are recomputed as minimum images, unique because length, width > 2 cutoff).
    """
    n = x.shape[0]
    cutoff = 2.0 * radius.max() + margin
    nx = max(1, int(length / cutoff))
    nz = max(1, int(width / cutoff))
    ymin = x[:, 1].min()
    ny = max(1, int((x[:, 1].max() - ymin) / cutoff) + 1)
    cx = length / nx
    cz = width / nz
    cell = np.empty(n, np.int64)
    for k in range(n):
        ix = min(int(x[k, 0] / cx), nx - 1)
        iy = min(int((x[k, 1] - ymin) / cutoff), ny - 1)
        iz = min(int(x[k, 2] / cz), nz - 1)
        cell[k] = (ix * ny + iy) * nz + iz
    # counting sort of the spheres by cell; positions copied in that order for locality
    ncell = nx * ny * nz
    start = np.zeros(ncell + 1, np.int64)
    for k in range(n):
        start[cell[k] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for k in range(n):
        order[fill[cell[k]]] = k
        fill[cell[k]] += 1
    xs = np.empty((n, 3))
    for q in range(n):
        xs[q] = x[order[q]]
    nbx = _axis_neighbours(nx, True)
    nby = _axis_neighbours(ny, False)
    nbz = _axis_neighbours(nz, True)
    cap = 12 * n
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    buf = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        c = cell[i]
        iz = c % nz
        iy = (c // nz) % ny
        ix = c // (nz * ny)
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        ri = radius[i] + margin
        gi = group[i]
        nb = 0
        for a in range(3):
            jx = nbx[ix, a]
            if jx < 0:
                continue
            for b in range(3):
                jy = nby[iy, b]
                if jy < 0:
                    continue
                for e in range(3):
                    jz = nbz[iz, e]
                    if jz < 0:
                        continue
                    cc = (jx * ny + jy) * nz + jz
                    for q in range(start[cc], start[cc + 1]):
                        j = order[q]
                        if j <= i or (gi != 0 and gi == group[j]):
                            continue
                        dx = minimum_image(xs[q, 0] - xi0, length)
                        dy = xs[q, 1] - xi1
                        dz = minimum_image(xs[q, 2] - xi2, width)
                        reach = ri + radius[j]
                        if dx * dx + dy * dy + dz * dz < reach * reach:
                            # insertion into the sorted partners of i
                            t = nb
                            while t > 0 and buf[t - 1] > j:
                                buf[t] = buf[t - 1]
                                t -= 1
                            buf[t] = j
                            nb += 1
        if m + nb > cap:
            cap = 2 * cap + nb
            pi = _grow(pi, cap)
            pj = _grow(pj, cap)
        for t in range(nb):
            pi[m] = i
            pj[m] = buf[t]
            m += 1
    return pi[:m].copy(), pj[:m].copy()


@njit(cache=True)
def _grow(a, cap):
    b = np.empty(cap, a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def carry_history(old_i, old_j, old_hist, new_i, new_j, n):
    """History [n_new, k] of the new pair list, taken from the old one where a pair persists.

    Both lists are sorted by key i*n + j; pairs that are new start from zero.
    """
    new_hist = np.zeros((new_i.shape[0], old_hist.shape[1]))
    q = 0
    n_old = old_i.shape[0]
    for p in range(new_i.shape[0]):
        key = new_i[p] * n + new_j[p]
        while q < n_old and old_i[q] * n + old_j[q] < key:
            q += 1
        if q < n_old and old_i[q] * n + old_j[q] == key:
            new_hist[p, :] = old_hist[q, :]
    return new_hist


@njit(cache=True)
def max_displacement_sq(x, x_ref, length, width):
    """Largest squared displacement [m²] of x [n, 3] since x_ref [n, 3], through wraps."""
    worst = 0.0
    for k in range(x.shape[0]):
        worst = max(worst, displacement_sq(x, x_ref, k, length, width))
    return worst
