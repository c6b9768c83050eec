"""Love–Weber stress sums of pair forces (docs/model.md §6)."""

import numpy as np
from numba import njit

from .neighbours import pair_branch


@njit(cache=True)
def pair_stress(x, pi, pj, length, width, force_on_i):
    """Σ f ⊗ l [3, 3] [N m] over pairs, f = −force_on_i [p, 3] (the force on j from i) and
    l = x_j − x_i (minimum image): compression-positive. The caller divides by V."""
    out = np.zeros((3, 3))
    for p in range(pi.shape[0]):
        f0 = force_on_i[p, 0]
        f1 = force_on_i[p, 1]
        f2 = force_on_i[p, 2]
        if f0 == 0.0 and f1 == 0.0 and f2 == 0.0:
            continue
        i = pi[p]
        j = pj[p]
        l0, l1, l2 = pair_branch(x, i, j, length, width)
        out[0, 0] -= f0 * l0
        out[0, 1] -= f0 * l1
        out[0, 2] -= f0 * l2
        out[1, 0] -= f1 * l0
        out[1, 1] -= f1 * l1
        out[1, 2] -= f1 * l2
        out[2, 0] -= f2 * l0
        out[2, 1] -= f2 * l1
        out[2, 2] -= f2 * l2
    return out
