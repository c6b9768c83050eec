"""The bookkeeping of the periodic regular triangulation around its Qhull run
(physics/pfv/triangulation.py): which hull facets are kept tetrahedra, their base ids and
shifts, the sphere pairs of their edges. Integer work and exact comparisons only, so that
each kernel returns exactly what the numpy expressions it replaces return.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def lower_facets(simplices, equations, n_ext, lower_tol):
    """Indices [T] of the hull facets (simplices [F, 4] point indices, equations [F, 5]
    plane equations) that are lower facets (normal·e4 < −lower_tol) of the extended points
    alone (no vertex index ≥ n_ext, i.e. no sentinel), in facet order."""
    out = np.empty(simplices.shape[0], np.int64)
    k = 0
    for f in range(simplices.shape[0]):
        if equations[f, 3] < -lower_tol:
            top = max(max(simplices[f, 0], simplices[f, 1]),
                      max(simplices[f, 2], simplices[f, 3]))
            if top < n_ext:
                out[k] = f
                k += 1
    return out[:k]


@njit(cache=True)
def keep_unmerged(points, pos, base, shifts, simp, length, width, tol):
    """Mask [T] of the lower facets simp [T, 4] (indices into the extended set: positions
    pos [N, 3], base ids base [N], shifts [N, 2] int8 of the base points points [n, 3])
    whose centroid is in [0, L) × [0, W), by the exact test of triangulation._keep_once
    (no merged facet).

    The float prefilter (the centroid of the shifted positions within tol of the cell) only
    skips the exact test where it would fail: a centroid that passes the exact test is
    within round-off of the cell, ~1e-16 L against tol = 1e-9."""
    t = simp.shape[0]
    keep = np.zeros(t, np.bool_)
    code = np.empty(4, np.int64)
    for f in range(t):
        cx = 0.0
        cz = 0.0
        for v in range(4):
            cx += pos[simp[f, v], 0]
            cz += pos[simp[f, v], 2]
        cx *= 0.25
        cz *= 0.25
        if not (cx > -tol * length and cx < (1.0 + tol) * length
                and cz > -tol * width and cz < (1.0 + tol) * width):
            continue
        # the vertex set in a fixed order: sorted by (base id, shift), whatever the image
        sx = 0
        sz = 0
        for v in range(4):
            e = simp[f, v]
            kx = np.int64(shifts[e, 0])
            kz = np.int64(shifts[e, 1])
            sx += kx
            sz += kz
            c = base[e] * 9 + (kx + 1) * 3 + (kz + 1)
            w = v
            while w > 0 and code[w - 1] > c:  # insertion sort of the four codes
                code[w] = code[w - 1]
                w -= 1
            code[w] = c
        keep[f] = (_inside(points, code, 0, np.float64(sx), length)
                   and _inside(points, code, 2, np.float64(sz), width))
    return keep


@njit(cache=True, inline="always")
def _inside(points, code, axis, ssum, size):
    """The exact test of one axis: the coordinates of the vertices (base ids code // 9, in
    the order of code) summed in that order to u, their shift sum ssum; −S·size ≤ u <
    (4 − S)·size."""
    u = ((points[code[0] // 9, axis] + points[code[1] // 9, axis])
         + points[code[2] // 9, axis]) + points[code[3] // 9, axis]
    return -ssum * size <= u < (4.0 - ssum) * size


@njit(cache=True)
def orient_and_gather(simp, neg, base, shifts):
    """Swaps vertices 2 and 3 of the facets simp [t, 4] where neg [t] (in place: the
    positive orientation), and returns their base ids [t, 4] int64 and shifts [t, 4, 2]
    int8 (base [N], shifts [N, 2] of the extended set)."""
    t = simp.shape[0]
    vb = np.empty((t, 4), np.int64)
    vk = np.empty((t, 4, 2), np.int8)
    for f in range(t):
        if neg[f]:
            simp[f, 2], simp[f, 3] = simp[f, 3], simp[f, 2]
        for v in range(4):
            e = simp[f, v]
            vb[f, v] = base[e]
            vk[f, v, 0] = shifts[e, 0]
            vk[f, v, 1] = shifts[e, 1]
    return vb, vk


@njit(cache=True)
def sphere_pairs(tets, n_spheres):
    """Distinct sphere pairs (i [p], j [p]), i < j < n_spheres, of the edges of the
    tetrahedra tets [t, 4] (base ids), sorted by (i, j): one entry per pair whatever the
    periodic shifts of its edges; edges between a point and its own image are left out.

    Each edge goes to the bucket of its smaller id; a bucket's distinct partners are sorted.
    """
    count = np.zeros(n_spheres + 1, np.int64)
    t = tets.shape[0]
    for f in range(t):
        for a in range(3):
            for b in range(a + 1, 4):
                i, j = tets[f, a], tets[f, b]
                if i != j and i < n_spheres and j < n_spheres:
                    count[min(i, j) + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    other = np.empty(start[-1], np.int64)
    for f in range(t):
        for a in range(3):
            for b in range(a + 1, 4):
                i, j = tets[f, a], tets[f, b]
                if i != j and i < n_spheres and j < n_spheres:
                    lo = min(i, j)
                    other[fill[lo]] = max(i, j)
                    fill[lo] += 1
    pi = np.empty(start[-1], np.int64)
    pj = np.empty(start[-1], np.int64)
    seen = np.full(n_spheres, -1, np.int64)  # seen[j] == i: pair (i, j) already out
    k = 0
    for i in range(n_spheres):
        first = k
        for q in range(start[i], start[i + 1]):
            j = other[q]
            if seen[j] != i:
                seen[j] = i
                w = k  # insertion into the sorted run pj[first:k]: about ten partners
                while w > first and pj[w - 1] > j:
                    pj[w] = pj[w - 1]
                    w -= 1
                pj[w] = j
                pi[k] = i
                k += 1
    return pi[:k].copy(), pj[:k].copy()


@njit(cache=True)
def power_sphere_checks(hint, pos, first, w_first, w_max, sentinels, margin, bx, bz, length,
                        width):
    """For tetrahedra with power centres hint [t, 3] and first vertices pos[first] (pos
    [N, 3], first [t]) of weights w_first [t]: the power radius grown by √w_max, rho [t]
    (√(max(R², 0) + w_max), R² = |c − p_0|² − w_0), whether that sphere lies within the
    band (bx, bz) around the cell, certified [t], and whether a sentinel (sentinels [s, 3],
    weight 0) is within R² + margin of c, reached [t].

    Squares summed x, y, z in order and the other operations as triangulation's numpy
    expressions do them, so that the decisions are the same to the last bit."""
    t = hint.shape[0]
    rho = np.empty(t)
    certified = np.empty(t, np.bool_)
    reached = np.zeros(t, np.bool_)
    for f in range(t):
        p = first[f]
        d0 = hint[f, 0] - pos[p, 0]
        d1 = hint[f, 1] - pos[p, 1]
        d2 = hint[f, 2] - pos[p, 2]
        r2 = ((d0 * d0 + d1 * d1) + d2 * d2) - w_first[f]
        m = r2 if (r2 > 0.0 or np.isnan(r2)) else 0.0  # np.maximum(r2, 0): NaN stays NaN
        rf = np.sqrt(m + w_max)
        rho[f] = rf
        certified[f] = ((hint[f, 0] - rf >= -bx) and (hint[f, 0] + rf <= length + bx)
                        and (hint[f, 2] - rf >= -bz) and (hint[f, 2] + rf <= width + bz))
        for s in range(sentinels.shape[0]):
            e0 = hint[f, 0] - sentinels[s, 0]
            e1 = hint[f, 1] - sentinels[s, 1]
            e2 = hint[f, 2] - sentinels[s, 2]
            if ((e0 * e0 + e1 * e1) + e2 * e2) < r2 + margin:
                reached[f] = True
    return rho, certified, reached
