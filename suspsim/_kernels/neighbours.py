"""Verlet pair list from a cell list, periodic in x and z, bounded in y.

Group codes (see state.py): 0 free sphere, 1 glued to the bottom plate, 2 glued to the top
plate. Pairs of two spheres glued to the same plate never interact and are left out.
"""

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def minimum_image(d, length):
    """Shift one coordinate difference into [-length/2, length/2)."""
    if d >= 0.5 * length:
        return d - length
    if d < -0.5 * length:
        return d + length
    return d


@njit(cache=True)
def _cell_offsets(nc, periodic):
    """Distinct neighbour-cell offsets in {-1, 0, 1} along one axis of nc cells."""
    if periodic and nc < 3:
        # with one or two cells the offsets -1 and +1 reach the same cells: keep each once
        return np.arange(0, nc)
    return np.arange(-1, 2)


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
    order = np.argsort(cell)
    ncell = nx * ny * nz
    start = np.zeros(ncell + 1, np.int64)
    for k in range(n):
        start[cell[k] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    ox = _cell_offsets(nx, True)
    oz = _cell_offsets(nz, True)
    cap = 16 * n
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    m = 0
    for i in range(n):
        c = cell[i]
        iz = c % nz
        iy = (c // nz) % ny
        ix = c // (nz * ny)
        for dxc in ox:
            jx = (ix + dxc) % nx
            for dyc in range(-1, 2):
                jy = iy + dyc
                if jy < 0 or jy >= ny:
                    continue
                for dzc in oz:
                    jz = (iz + dzc) % nz
                    cc = (jx * ny + jy) * nz + jz
                    for q in range(start[cc], start[cc + 1]):
                        j = order[q]
                        if j <= i:
                            continue
                        if group[i] != 0 and group[i] == group[j]:
                            continue
                        dx = minimum_image(x[j, 0] - x[i, 0], length)
                        dy = x[j, 1] - x[i, 1]
                        dz = minimum_image(x[j, 2] - x[i, 2], width)
                        reach = radius[i] + radius[j] + margin
                        if dx * dx + dy * dy + dz * dz < reach * reach:
                            if m == cap:
                                cap *= 2
                                pi = _grow(pi, cap)
                                pj = _grow(pj, cap)
                            pi[m] = i
                            pj[m] = j
                            m += 1
    keys = pi[:m] * n + pj[:m]
    s = np.argsort(keys)
    return pi[:m][s], pj[:m][s]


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
