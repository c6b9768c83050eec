"""DEM-PFV per-step products (MODEL.md §5) without sparse matrices: the pore volume rates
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
