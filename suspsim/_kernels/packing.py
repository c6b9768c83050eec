"""Random sequential addition of non-overlapping spheres in a box periodic in x and z."""

import numpy as np
from numba import njit

from .neighbours import minimum_image


@njit(cache=True)
def random_sequential_addition(radius, length, height, width, seed, max_tries):
    """Positions [n, 3] of spheres placed one by one at random without overlap.

    Spheres (radius [n] [m], placed in the given order) lie in [0, length) × [a, height − a]
    × [0, width), periodic in x and z. A cell grid of size 2·max(radius) makes each trial
    O(1). Returns (x, n_placed); n_placed < n if some sphere found no room in max_tries.
    """
    np.random.seed(seed)
    n = radius.shape[0]
    x = np.zeros((n, 3))
    cs = 2.0 * radius.max()
    nx = max(1, int(length / cs))
    ny = max(1, int(height / cs))
    nz = max(1, int(width / cs))
    cx, cy, cz = length / nx, height / ny, width / nz
    head = -np.ones(nx * ny * nz, np.int64)
    nxt = -np.ones(n, np.int64)
    for k in range(n):
        a = radius[k]
        placed = False
        for _ in range(max_tries):
            px = np.random.random() * length
            py = a + np.random.random() * (height - 2.0 * a)
            pz = np.random.random() * width
            ix = min(int(px / cx), nx - 1)
            iy = min(int(py / cy), ny - 1)
            iz = min(int(pz / cz), nz - 1)
            ok = True
            for ddx in range(-1, 2):
                if not ok:
                    break
                jx = (ix + ddx) % nx
                for ddy in range(-1, 2):
                    jy = iy + ddy
                    if jy < 0 or jy >= ny or not ok:
                        continue
                    for ddz in range(-1, 2):
                        jz = (iz + ddz) % nz
                        q = head[(jx * ny + jy) * nz + jz]
                        while q >= 0:
                            dx = minimum_image(x[q, 0] - px, length)
                            dy = x[q, 1] - py
                            dz = minimum_image(x[q, 2] - pz, width)
                            r = radius[q] + a
                            if dx * dx + dy * dy + dz * dz < r * r:
                                ok = False
                                break
                            q = nxt[q]
                        if not ok:
                            break
            if ok:
                x[k, 0] = px
                x[k, 1] = py
                x[k, 2] = pz
                c = (ix * ny + iy) * nz + iz
                nxt[k] = head[c]
                head[c] = k
                placed = True
                break
        if not placed:
            return x, k
    return x, n
