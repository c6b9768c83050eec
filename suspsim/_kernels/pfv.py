"""DEM-PFV per-step products (docs/model.md §5) without sparse matrices: the pore volume rates
V̇ = E ẋ and the fluid forces G p, from the per-mesh factors that define E and G.

They replace the sparse products: E has 12 entries per pore and G 18 per throat, so a
loop over pores and throats does the same flops without assembling (sorting) the
matrices at every re-mesh. Round-off differs from the matrix products only in the order
of the sums."""

import numpy as np
from numba import njit


@njit(cache=True)
def volume_rates(tets, grad, xdot, out):
    """out[i] = V̇_i = Σ_v grad[i, v]·xdot[tets[i, v]] [m³/s]: tets [t, 4] vertex ids,
    grad [t, 4, 3] ∂V_i/∂x_v [m²], xdot [n + m, 3] vertex velocities [m/s], out [t]."""
    for i in range(tets.shape[0]):
        s = 0.0
        for v in range(4):
            k = tets[i, v]
            s += grad[i, v, 0] * xdot[k, 0] + grad[i, v, 1] * xdot[k, 1] + (
                grad[i, v, 2] * xdot[k, 2])
        out[i] = s


@njit(cache=True)
def fluid_forces(throat_i, throat_j, facet_vertices, weights, boundary_pore,
                 boundary_vertices, boundary_load, p, out):
    """out [n + m, 3] = G p [N]: on each vertex k of throat f, (p_i − p_j) weights[f, k]
    (weights [f, 3, 3] = w_k,f n_{i→j} [m²]); on each plate point of boundary facet b,
    p_i boundary_load[b] along y (boundary_load [b] = ± S_b/3 [m²], the sign of the
    fluid's outward normal). p [t] pore pressures [Pa]."""
    out[:] = 0.0
    for f in range(throat_i.shape[0]):
        dp = p[throat_i[f]] - p[throat_j[f]]
        for k in range(3):
            v = facet_vertices[f, k]
            out[v, 0] += dp * weights[f, k, 0]
            out[v, 1] += dp * weights[f, k, 1]
            out[v, 2] += dp * weights[f, k, 2]
    for b in range(boundary_pore.shape[0]):
        q = p[boundary_pore[b]] * boundary_load[b]
        for k in range(3):
            out[boundary_vertices[b, k], 1] += q


@njit(cache=True)
def solid_angles(a, b, c, unsigned, out):
    """Solid angles out[k] of the trihedral angles (a, b, c) [k, 3] (Van Oosterom &
    Strackee), signed like det(a, b, c) unless unsigned; |Ω| < 2π."""
    for k in range(a.shape[0]):
        ax, ay, az = a[k, 0], a[k, 1], a[k, 2]
        bx, by, bz = b[k, 0], b[k, 1], b[k, 2]
        cx, cy, cz = c[k, 0], c[k, 1], c[k, 2]
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        if unsigned:
            det = abs(det)
        den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
               + (ax * cx + ay * cy + az * cz) * lb + (bx * cx + by * cy + bz * cz) * la)
        out[k] = 2.0 * np.arctan2(det, den)


# -- conjugate gradients (PressureSolver's iterative path) -----------------------------------
# Vector operations as kernels, not numpy's `@`: numpy's dot products go through OpenBLAS,
# whose threads made each one ~50x slower on the shared 2-core machine (0.3 ms instead of
# 6 µs for 54 000 pores); these loops are single-threaded and predictable.


@njit(cache=True)
def csr_matvec(indptr, indices, data, x, out):
    """out = A x for A [k, k] in CSR form (indptr [k + 1], indices, data [nnz])."""
    for i in range(indptr.shape[0] - 1):
        s = 0.0
        for q in range(indptr[i], indptr[i + 1]):
            s += data[q] * x[indices[q]]
        out[i] = s


@njit(cache=True)
def dot(a, b):
    """Σ a_i b_i."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def cg_update(x, r, p, q, alpha):
    """x += α p, r −= α q; returns r·r (the CG step and its residual norm², one pass)."""
    s = 0.0
    for i in range(x.shape[0]):
        x[i] += alpha * p[i]
        r[i] -= alpha * q[i]
        s += r[i] * r[i]
    return s


@njit(cache=True)
def cg_direction(p, z, beta):
    """p = z + β p."""
    for i in range(p.shape[0]):
        p[i] = z[i] + beta * p[i]


@njit(cache=True)
def ic0_factor(indptr, indices, data):
    """Zero-fill incomplete Cholesky factor of a symmetric matrix A [k, k] (CSR, both
    triangles): L with the sparsity of A's lower triangle and (L Lᵀ)_ij = A_ij on it.
    Returns L in CSR form (lp [k + 1], li, lv), each row's columns ascending, its diagonal
    last. For an M-matrix (positive diagonal, non-positive off-diagonal, diagonally
    dominant: a pore Laplacian) the pivots stay positive (Meijerink & van der Vorst
    1977); a non-positive pivot (not an M-matrix) returns lp[0] = -1."""
    k = indptr.shape[0] - 1
    lp = np.zeros(k + 1, np.int64)
    for i in range(k):
        c = 0
        for q in range(indptr[i], indptr[i + 1]):
            if indices[q] <= i:
                c += 1
        lp[i + 1] = lp[i] + c
    li = np.empty(lp[k], np.int64)
    lv = np.empty(lp[k])
    for i in range(k):
        pos = lp[i]
        for q in range(indptr[i], indptr[i + 1]):
            if indices[q] <= i:
                li[pos] = indices[q]
                lv[pos] = data[q]
                pos += 1
        # insertion sort of the row by column (a few entries)
        for a in range(lp[i] + 1, lp[i + 1]):
            cj, cv = li[a], lv[a]
            b = a - 1
            while b >= lp[i] and li[b] > cj:
                li[b + 1] = li[b]
                lv[b + 1] = lv[b]
                b -= 1
            li[b + 1] = cj
            lv[b + 1] = cv
    for i in range(k):
        s, e = lp[i], lp[i + 1]
        if e == s or li[e - 1] != i:
            lp[0] = -1  # no diagonal entry
            return lp, li, lv
        for a in range(s, e - 1):
            j = li[a]
            # l_ij = (a_ij − Σ_{m<j} l_im l_jm) / l_jj over the common columns m < j
            acc = lv[a]
            pa, pb, eb = s, lp[j], lp[j + 1] - 1
            while pa < a and pb < eb:
                if li[pa] == li[pb]:
                    acc -= lv[pa] * lv[pb]
                    pa += 1
                    pb += 1
                elif li[pa] < li[pb]:
                    pa += 1
                else:
                    pb += 1
            lv[a] = acc / lv[lp[j + 1] - 1]
        d = lv[e - 1]
        for a in range(s, e - 1):
            d -= lv[a] * lv[a]
        if not d > 0.0:
            lp[0] = -1
            return lp, li, lv
        lv[e - 1] = np.sqrt(d)
    return lp, li, lv


@njit(cache=True)
def ic0_solve(lp, li, lv, r, out):
    """out = (L Lᵀ)⁻¹ r for the factor of ic0_factor (a forward and a backward sweep)."""
    k = r.shape[0]
    for i in range(k):
        acc = r[i]
        for a in range(lp[i], lp[i + 1] - 1):
            acc -= lv[a] * out[li[a]]
        out[i] = acc / lv[lp[i + 1] - 1]
    for i in range(k - 1, -1, -1):
        xi = out[i] / lv[lp[i + 1] - 1]
        out[i] = xi
        for a in range(lp[i], lp[i + 1] - 1):
            out[li[a]] -= lv[a] * xi


@njit(cache=True)
def face_keys(tets, shifts, faces, n, key, first_shift):
    """Translation-independent keys of the 4 faces of every tetrahedron (geometry's facet
    matching): the face's 3 vertices ordered by code = id · 9 + (s_x + 1) · 3 + (s_z + 1)
    (s their periodic shifts), key = ((id_0 n + id_1) n + id_2) · 625 + rc_1 · 25 + rc_2
    with rc_k = (s_k,x − s_0,x + 2) · 5 + (s_k,z − s_0,z + 2) the shifts relative to the
    first vertex. tets [t, 4], shifts [t, 4, 2] (int), faces [4, 3] slots; n the number of
    points; out: key [4t] (int64) and first_shift [4t, 2] the first vertex's shift."""
    for i in range(tets.shape[0]):
        for f in range(4):
            row = 4 * i + f
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            ca = tets[i, a] * 9 + (shifts[i, a, 0] + 1) * 3 + (shifts[i, a, 1] + 1)
            cb = tets[i, b] * 9 + (shifts[i, b, 0] + 1) * 3 + (shifts[i, b, 1] + 1)
            cc = tets[i, c] * 9 + (shifts[i, c, 0] + 1) * 3 + (shifts[i, c, 1] + 1)
            # sort the three slots by code (distinct: three distinct points)
            if ca > cb:
                a, b, ca, cb = b, a, cb, ca
            if cb > cc:
                b, c, cb, cc = c, b, cc, cb
            if ca > cb:
                a, b, ca, cb = b, a, cb, ca
            s0x, s0z = shifts[i, a, 0], shifts[i, a, 1]
            r1 = (shifts[i, b, 0] - s0x + 2) * 5 + (shifts[i, b, 1] - s0z + 2)
            r2 = (shifts[i, c, 0] - s0x + 2) * 5 + (shifts[i, c, 1] - s0z + 2)
            key[row] = ((tets[i, a] * n + tets[i, b]) * n + tets[i, c]) * 625 + r1 * 25 + r2
            first_shift[row, 0] = s0x
            first_shift[row, 1] = s0z
