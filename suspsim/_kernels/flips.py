"""A periodic regular triangulation updated by flips (physics/pfv/flips.py): its face
adjacency, the 2-3 and 3-2 flips that make every interior face regular again after the
points moved, and the canonical form of the result.

Vertex v of tetrahedron t is the image (shifts[t, v] = (kx, kz)) of base point tets[t, v]:
at pos[id] + (kx L, 0, kz W). Each periodic tetrahedron is stored once, in a frame of its
own; nbr[t, k] is the tetrahedron across the face opposite vertex k (−1: a plate face), and
the translation between two neighbours' frames is read off a vertex id they share, so the
vertex ids of one tetrahedron must be distinct (checked when the adjacency is built).

Every decision is a sign of a determinant; one whose magnitude is within AMBIGUOUS of
round-off (relative) makes the update fail, and the caller rebuilds with Qhull: the update
returns the regular triangulation or nothing.
"""

import numpy as np
from numba import njit

# |det| below this fraction of its scale is undecided: the update gives up (Qhull decides)
AMBIGUOUS = 1e-10
OK, FAIL_INVERTED, FAIL_AMBIGUOUS, FAIL_STUCK, FAIL_CAPACITY = 0, 1, 2, 3, 4


@njit(cache=True)
def face_adjacency(tets, shifts, plate):
    """Neighbours nbr [t, 4] (−1: boundary) of tetrahedra tets [t, 4], shifts [t, 4, 2],
    matched by their faces' vertex ids and relative shifts; and whether the structure is one
    the flips can work on: distinct ids in every tetrahedron, every face shared by two
    tetrahedra or a boundary face of three points of one plate (plate [P] codes, 0 sphere),
    and few enough points for one int64 key per face."""
    t = tets.shape[0]
    n_pts = plate.shape[0]
    nbr = np.full((t, 4), -1, np.int64)
    if float(n_pts) ** 3 * 625.0 >= 9.0e18:
        return nbr, False  # the face keys would overflow int64 (beyond ~245 000 points)
    for f in range(t):
        for a in range(3):
            for b in range(a + 1, 4):
                if tets[f, a] == tets[f, b]:
                    return nbr, False
    key = np.empty(4 * t, np.int64)
    ids = np.empty(3, np.int64)
    sx = np.empty(3, np.int64)
    sz = np.empty(3, np.int64)
    for f in range(t):
        for k in range(4):
            m = 0
            for v in range(4):
                if v != k:
                    ids[m] = tets[f, v]
                    sx[m] = shifts[f, v, 0]
                    sz[m] = shifts[f, v, 1]
                    m += 1
            # sort the three by id
            for i in range(1, 3):
                j = i
                while j > 0 and ids[j - 1] > ids[j]:
                    ids[j - 1], ids[j] = ids[j], ids[j - 1]
                    sx[j - 1], sx[j] = sx[j], sx[j - 1]
                    sz[j - 1], sz[j] = sz[j], sz[j - 1]
                    j -= 1
            rel = (((sx[1] - sx[0] + 2) * 5 + sz[1] - sz[0] + 2) * 5
                   + sx[2] - sx[0] + 2) * 5 + sz[2] - sz[0] + 2
            key[4 * f + k] = ((ids[0] * n_pts + ids[1]) * n_pts + ids[2]) * 625 + rel
    order = np.argsort(key, kind="mergesort")
    i = 0
    while i < 4 * t:
        e = order[i]
        if i + 1 < 4 * t and key[order[i + 1]] == key[e]:
            if i + 2 < 4 * t and key[order[i + 2]] == key[e]:
                return nbr, False
            g = order[i + 1]
            nbr[e // 4, e % 4] = g // 4
            nbr[g // 4, g % 4] = e // 4
            i += 2
            continue
        f, k = e // 4, e % 4  # a boundary face: three points of one plate
        code = -1
        for v in range(4):
            if v != k:
                c = plate[tets[f, v]]
                if c == 0 or (code >= 0 and c != code):
                    return nbr, False
                code = c
        i += 1
    return nbr, True


@njit(cache=True, inline="always")
def _position(pos, tets, shifts, t, v, off_x, off_z, length, width, out):
    """out [3] = the position of vertex v of tetrahedron t, translated by (off_x, off_z)
    cells (the same float formula as triangulation._shifted)."""
    b = tets[t, v]
    out[0] = pos[b, 0] + np.float64(shifts[t, v, 0] + off_x) * length
    out[1] = pos[b, 1]
    out[2] = pos[b, 2] + np.float64(shifts[t, v, 1] + off_z) * width


@njit(cache=True, inline="always")
def _orient(p, q, r, s):
    """det[q − p, r − p, s − p] (6 × the signed volume) and its scale (the product of the
    edge lengths), for the ambiguity test."""
    ax, ay, az = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    bx, by, bz = r[0] - p[0], r[1] - p[1], r[2] - p[2]
    cx, cy, cz = s[0] - p[0], s[1] - p[1], s[2] - p[2]
    det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    scale = np.sqrt((ax * ax + ay * ay + az * az) * (bx * bx + by * by + bz * bz)
                    * (cx * cx + cy * cy + cz * cz))
    return det, scale


@njit(cache=True)
def _power_test(p, w, q, wq, m):
    """Sign of q's conflict with the positively oriented tetrahedron p [4, 3] (lifted
    weights w [4]): +1 if the weighted point (q, wq) is closer in power than the vertices to
    their orthocentre (the face between them is not regular), −1 if not, 0 if undecided.
    m: scratch [4, 4].

    det [u_k, |u_k|² − w_k + wq], u_k = p_k − q: the lifted points' orientation in 4-D."""
    scale = 0.0
    for k in range(4):
        ux, uy, uz = p[k, 0] - q[0], p[k, 1] - q[1], p[k, 2] - q[2]
        r2 = ux * ux + uy * uy + uz * uz
        m[k, 0], m[k, 1], m[k, 2], m[k, 3] = ux, uy, uz, r2 - w[k] + wq
        scale = max(scale, r2)
    # 4 × 4 determinant by cofactors along the last column
    det = 0.0
    for k in range(4):
        r0, r1, r2_ = (k + 1) % 4, (k + 2) % 4, (k + 3) % 4
        minor = (m[r0, 0] * (m[r1, 1] * m[r2_, 2] - m[r1, 2] * m[r2_, 1])
                 - m[r0, 1] * (m[r1, 0] * m[r2_, 2] - m[r1, 2] * m[r2_, 0])
                 + m[r0, 2] * (m[r1, 0] * m[r2_, 1] - m[r1, 1] * m[r2_, 0]))
        # rows (k + 1, k + 2, k + 3) mod 4 are an even permutation of the minor's rows in
        # order, so the cofactor's sign is (−1)^(k + 3)
        det += m[k, 3] * minor * (1.0 if k % 2 == 1 else -1.0)
    if abs(det) <= AMBIGUOUS * scale ** 2.5:
        return 0
    return 1 if det < 0.0 else -1


@njit(cache=True, inline="always")
def _slot(tets, t, vid):
    """The slot of vertex id vid in tetrahedron t (−1 if absent)."""
    for v in range(4):
        if tets[t, v] == vid:
            return v
    return -1


@njit(cache=True)
def _offset(tets, shifts, t, u, vid):
    """The translation (dx, dz) [cells] that brings u's frame onto t's, from vertex id vid
    which both contain."""
    a = _slot(tets, t, vid)
    b = _slot(tets, u, vid)
    return shifts[t, a, 0] - shifts[u, b, 0], shifts[t, a, 1] - shifts[u, b, 1]


@njit(cache=True)
def _across(tets, nbr, t, k):
    """(u, slot in u of the vertex opposite the face k of t), u = −1 at a boundary."""
    u = nbr[t, k]
    if u < 0:
        return -1, -1
    for j in range(4):
        vid = tets[u, j]
        inside = False
        for v in range(4):
            if v != k and tets[t, v] == vid:
                inside = True
        if not inside:
            return u, j
    return -1, -1


@njit(cache=True)
def _relink(tets, nbr, w, old, new, a, b, c):
    """In w (if any), the face of vertex ids a, b, c that pointed to old now points to new."""
    if w < 0:
        return
    for j in range(4):
        vid = tets[w, j]
        if nbr[w, j] == old and vid != a and vid != b and vid != c:
            nbr[w, j] = new
            return


@njit(cache=True, inline="always")
def _replaced(tets, shifts, alive, t, x, vid, sx, sz, nt):
    """Tetrahedron nt (a new slot, made alive) = t with its vertex x replaced by vertex vid
    at shift (sx, sz) in t's frame."""
    for v in range(4):
        tets[nt, v] = tets[t, v]
        shifts[nt, v, 0] = shifts[t, v, 0]
        shifts[nt, v, 1] = shifts[t, v, 1]
    tets[nt, x] = vid
    shifts[nt, x, 0] = sx
    shifts[nt, x, 1] = sz
    alive[nt] = True


@njit(cache=True)
def _tet_state(pos, lw, tets, shifts, t, length, width, p, w):
    """p [4, 3], w [4] = the positions (in t's frame) and lifted weights of t's vertices."""
    for v in range(4):
        _position(pos, tets, shifts, t, v, 0, 0, length, width, p[v])
        w[v] = lw[tets[t, v]]


@njit(cache=True)
def flip_to_regular(pos, lw, tets_in, shifts_in, nbr_in, length, width, max_flips):
    """Flips the triangulation (tets_in [t, 4], shifts_in [t, 4, 2], nbr_in [t, 4]) of the
    moved points (base positions pos [P, 3] [m], lifted weights lw [P] [m²]) until every
    interior face is regular.

    Returns (status, tets [t', 4], shifts [t', 4, 2] int64, nbr [t', 4], flips): status OK
    with the live tetrahedra (each in its own frame, positively oriented), or one of the
    FAIL codes (a tetrahedron inverted by the motion, an undecided sign, a face no flip
    mends, more than max_flips flips)."""
    t0 = tets_in.shape[0]
    cap = t0 + 3 * max_flips + 8  # a flip makes at most three tetrahedra (slots not reused)
    tets = np.empty((cap, 4), np.int64)
    shifts = np.empty((cap, 4, 2), np.int64)
    nbr = np.full((cap, 4), -1, np.int64)
    tets[:t0] = tets_in
    shifts[:t0] = shifts_in
    nbr[:t0] = nbr_in
    alive = np.zeros(cap, np.bool_)
    alive[:t0] = True
    n_t = t0
    p = np.empty((4, 3))
    w = np.empty(4)
    q = np.empty(3)
    empty = (np.zeros((0, 4), np.int64), np.zeros((0, 4, 2), np.int64),
             np.zeros((0, 4), np.int64))
    for t in range(t0):
        _tet_state(pos, lw, tets, shifts, t, length, width, p, w)
        det, scale = _orient(p[0], p[1], p[2], p[3])
        if det <= AMBIGUOUS * scale:
            return FAIL_INVERTED, empty[0], empty[1], empty[2], 0
    # every interior face once on the stack to start with
    stack = np.empty(4 * cap + 16 * max_flips, np.int64)
    top = 0
    for t in range(t0):
        for k in range(4):
            if nbr[t, k] > t:
                stack[top] = 4 * t + k
                top += 1
    flips = 0
    r = np.empty((4, 3))  # scratch positions for the orientations of the flip test
    m4 = np.empty((4, 4))  # scratch of the power test
    new = np.empty(4, np.int64)
    others = np.empty(3, np.int64)
    # faces found not regular and not flippable when popped: tried again once the stack is
    # empty, for as long as flips go on (another flip can make them flippable)
    skipped = np.empty(stack.shape[0], np.int64)
    n_skipped = 0
    flips_at_pass = -1
    while True:
        if top == 0:
            if n_skipped == 0:
                break
            if flips == flips_at_pass:
                return FAIL_STUCK, empty[0], empty[1], empty[2], flips
            flips_at_pass = flips
            stack[:n_skipped] = skipped[:n_skipped]
            top = n_skipped
            n_skipped = 0
        if top + 12 > stack.shape[0] or n_skipped == skipped.shape[0]:
            return FAIL_CAPACITY, empty[0], empty[1], empty[2], flips  # an iteration adds ≤ 12
        top -= 1
        t, k = stack[top] // 4, stack[top] % 4
        if not alive[t]:
            continue
        u, ku = _across(tets, nbr, t, k)
        if u < 0:
            continue
        _tet_state(pos, lw, tets, shifts, t, length, width, p, w)
        ox, oz = _offset(tets, shifts, t, u, tets[t, (k + 1) % 4])
        _position(pos, tets, shifts, u, ku, ox, oz, length, width, q)
        e_id = tets[u, ku]
        sign = _power_test(p, w, q, lw[e_id], m4)
        if sign == 0:
            return FAIL_AMBIGUOUS, empty[0], empty[1], empty[2], flips
        if sign < 0:
            continue
        # not regular: the three tetrahedra made by replacing one face vertex x by e; the
        # 2-3 flip needs all three positively oriented, the 3-2 flip two, with the third
        # tetrahedron around the edge that the negative one would have spanned
        neg = -1
        n_neg = 0
        for x in range(4):
            if x == k:
                continue
            for v in range(4):
                for c in range(3):
                    r[v, c] = q[c] if v == x else p[v, c]
            det, scale = _orient(r[0], r[1], r[2], r[3])
            if abs(det) <= AMBIGUOUS * scale:
                n_neg = 9  # e on a plane of the face's edges: a 4-4 flip (not made)
                break
            if det < 0.0:
                neg = x
                n_neg += 1
        if n_neg > 1:
            skipped[n_skipped] = 4 * t + k  # not flippable now; another flip may make it so
            n_skipped += 1
            continue
        if flips >= max_flips or n_t + 3 > cap:
            return FAIL_CAPACITY, empty[0], empty[1], empty[2], flips
        if n_neg == 0:
            # 2-3: T, U → one new tetrahedron per face vertex x (T with x replaced by e)
            for x in range(4):
                if x != k:
                    new[x] = n_t
                    _replaced(tets, shifts, alive, t, x, e_id, shifts[u, ku, 0] + ox,
                              shifts[u, ku, 1] + oz, n_t)
                    n_t += 1
            for x in range(4):
                if x == k:
                    continue
                nt = new[x]
                # the face opposite e: T's face opposite x
                wt = nbr[t, x]
                nbr[nt, x] = wt
                _relink(tets, nbr, wt, t, nt, tets[nt, (x + 1) % 4], tets[nt, (x + 2) % 4],
                        tets[nt, (x + 3) % 4])
                # the face opposite d (slot k): U's face opposite x
                ux = _slot(tets, u, tets[t, x])
                wu = nbr[u, ux]
                nbr[nt, k] = wu
                m = 0
                for v in range(4):
                    if v != k:
                        others[m] = tets[nt, v]
                        m += 1
                _relink(tets, nbr, wu, u, nt, others[0], others[1], others[2])
                # the face opposite another face vertex y: the new tetrahedron of y
                for y in range(4):
                    if y != k and y != x:
                        nbr[nt, y] = new[y]
            alive[t] = False
            alive[u] = False
            for x in range(4):
                if x == k:
                    continue
                for v in range(4):
                    stack[top] = 4 * new[x] + v
                    top += 1
        else:
            # 3-2: e lies beyond the plane of d and the face's edge (y1, y2) opposite
            # z = neg; if the edge has exactly three tetrahedra, T, U and V = (y1, y2, d,
            # e) across T's face opposite z, they become T with y1, and with y2, replaced
            # by e (both positive)
            z = neg
            v_t = nbr[t, z]
            # V must hold e, be the tetrahedron across U's face opposite z as well (the edge
            # has three tetrahedra), and its e must be U's image of e (in T's frame)
            e_slot_v = -1 if v_t < 0 else _slot(tets, v_t, e_id)
            ok = e_slot_v >= 0 and nbr[u, _slot(tets, u, tets[t, z])] == v_t
            if ok:
                vx, vz = _offset(tets, shifts, t, v_t, tets[t, k])
                ok = (shifts[v_t, e_slot_v, 0] + vx == shifts[u, ku, 0] + ox
                      and shifts[v_t, e_slot_v, 1] + vz == shifts[u, ku, 1] + oz)
            if not ok:
                skipped[n_skipped] = 4 * t + k
                n_skipped += 1
                continue
            for x in range(4):
                if x != k and x != z:
                    new[x] = n_t
                    _replaced(tets, shifts, alive, t, x, e_id, shifts[u, ku, 0] + ox,
                              shifts[u, ku, 1] + oz, n_t)
                    n_t += 1
            for x in range(4):
                if x == k or x == z:
                    continue
                nt = new[x]
                y = -1
                for v in range(4):
                    if v != k and v != z and v != x:
                        y = v
                # opposite e (slot x): T's face opposite x
                wt = nbr[t, x]
                nbr[nt, x] = wt
                _relink(tets, nbr, wt, t, nt, tets[t, y], tets[t, z], tets[t, k])
                # opposite y: the other new tetrahedron
                nbr[nt, y] = new[y]
                # opposite z (slot z, still z's vertex): V's face opposite x (e, y, d)
                vxs = _slot(tets, v_t, tets[t, x])
                wv = nbr[v_t, vxs]
                nbr[nt, z] = wv
                _relink(tets, nbr, wv, v_t, nt, e_id, tets[t, y], tets[t, k])
                # opposite d (slot k): U's face opposite x (e, y, z)
                uxs = _slot(tets, u, tets[t, x])
                wu = nbr[u, uxs]
                nbr[nt, k] = wu
                _relink(tets, nbr, wu, u, nt, e_id, tets[t, y], tets[t, z])
            alive[t] = False
            alive[u] = False
            alive[v_t] = False
            for x in range(4):
                if x == k or x == z:
                    continue
                for v in range(4):
                    stack[top] = 4 * new[x] + v
                    top += 1
        flips += 1
    # every face was checked regular after its last change (a face is pushed whenever one of
    # its tetrahedra is made), and every tetrahedron is positive (the original ones checked
    # above, each new one by the flip test)
    live = np.flatnonzero(alive[:n_t])
    remap = np.full(n_t, -1, np.int64)
    for i in range(live.shape[0]):
        remap[live[i]] = i
    out_t = tets[live].copy()
    out_s = shifts[live].copy()
    out_n = np.empty((live.shape[0], 4), np.int64)
    for i in range(live.shape[0]):
        for k in range(4):
            g = nbr[live[i], k]
            out_n[i, k] = -1 if g < 0 else remap[g]
            if g >= 0 and remap[g] < 0:
                return FAIL_STUCK, empty[0], empty[1], empty[2], flips  # a broken link
    return OK, out_t, out_s, out_n, flips


@njit(cache=True)
def canonical(points, tets, shifts, length, width):
    """The canonical form of periodic tetrahedra (tets [t, 4] distinct base ids, shifts
    [t, 4, 2] of base points points [P, 3] [m]), the same whichever way they were made:
    each translated to the image whose centroid is in [0, L) × [0, W) by the exact test of
    triangulation._keep_once (vertex coordinates summed in base-id order), its vertices in
    increasing id order with the last two swapped where that orientation is negative.

    Returns (tets [t, 4] int64, shifts [t, 4, 2] int64, perm [t, 4]: new slot j holds old
    slot perm[t, j], ok: every tetrahedron had one such image)."""
    t = tets.shape[0]
    out_t = np.empty((t, 4), np.int64)
    out_s = np.empty((t, 4, 2), np.int64)
    perm = np.empty((t, 4), np.int64)
    p = np.empty((4, 3))
    for f in range(t):
        for v in range(4):
            perm[f, v] = v
        for i in range(1, 4):  # insertion sort of the slots by id
            j = i
            while j > 0 and tets[f, perm[f, j - 1]] > tets[f, perm[f, j]]:
                perm[f, j - 1], perm[f, j] = perm[f, j], perm[f, j - 1]
                j -= 1
        for axis, col, size in ((0, 0, length), (2, 1, width)):
            u = ((points[tets[f, perm[f, 0]], axis] + points[tets[f, perm[f, 1]], axis])
                 + points[tets[f, perm[f, 2]], axis]) + points[tets[f, perm[f, 3]], axis]
            s = 0
            for v in range(4):
                s += shifts[f, v, col]
            # the translation m (whole cells) with −(S + 4m) L ≤ u < (4 − S − 4m) L: one
            # of the integers next to the float estimate
            m0 = np.int64(np.floor((-u / size - s) / 4.0))
            found = False
            for m in (m0, m0 + 1, m0 - 1, m0 + 2):
                ss = np.float64(s + 4 * m)
                if -ss * size <= u < (4.0 - ss) * size:
                    for v in range(4):
                        out_s[f, v, col] = shifts[f, perm[f, v], col] + m
                    found = True
                    break
            if not found:
                return out_t, out_s, perm, False
        for v in range(4):
            out_t[f, v] = tets[f, perm[f, v]]
            b = out_t[f, v]
            p[v, 0] = points[b, 0] + np.float64(out_s[f, v, 0]) * length
            p[v, 1] = points[b, 1]
            p[v, 2] = points[b, 2] + np.float64(out_s[f, v, 1]) * width
        det, _ = _orient(p[0], p[1], p[2], p[3])
        if det < 0.0:
            perm[f, 2], perm[f, 3] = perm[f, 3], perm[f, 2]
            for c in range(2):
                out_s[f, 2, c], out_s[f, 3, c] = out_s[f, 3, c], out_s[f, 2, c]
            out_t[f, 2], out_t[f, 3] = out_t[f, 3], out_t[f, 2]
    return out_t, out_s, perm, True


@njit(cache=True)
def permute_adjacency(nbr, order, perm):
    """The neighbours [t, 4] of the tetrahedra reordered (new tetrahedron i is old order[i])
    with their slots permuted (perm [t, 4] per old tetrahedron: new slot j is old slot
    perm[old, j]) from nbr [t, 4] of the old ones."""
    t = nbr.shape[0]
    inv = np.empty(t, np.int64)
    for i in range(t):
        inv[order[i]] = i
    out = np.empty_like(nbr)
    for i in range(t):
        o = order[i]
        for j in range(4):
            g = nbr[o, perm[o, j]]
            out[i, j] = -1 if g < 0 else inv[g]
    return out


@njit(cache=True)
def tet_order(tets, shifts, n_points):
    """The order [t] that sorts tetrahedra (tets [t, 4] ids < n_points, shifts [t, 4, 2])
    by their ids, slot by slot, then by their shifts: a bucket per first id (about six
    tetrahedra each), insertion-sorted."""
    t = tets.shape[0]
    count = np.zeros(n_points + 1, np.int64)
    for f in range(t):
        count[tets[f, 0] + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    order = np.empty(t, np.int64)
    for f in range(t):
        order[fill[tets[f, 0]]] = f
        fill[tets[f, 0]] += 1
    for b in range(n_points):
        for i in range(start[b] + 1, start[b + 1]):
            j = i
            while j > start[b] and _after(tets, shifts, order[j - 1], order[j]):
                order[j - 1], order[j] = order[j], order[j - 1]
                j -= 1
    return order


@njit(cache=True, inline="always")
def _after(tets, shifts, f, g):
    """Whether tetrahedron f sorts after g (ids slot by slot, then shifts)."""
    for v in range(4):
        if tets[f, v] != tets[g, v]:
            return tets[f, v] > tets[g, v]
    for v in range(4):
        for c in range(2):
            if shifts[f, v, c] != shifts[g, v, c]:
                return shifts[f, v, c] > shifts[g, v, c]
    return False


@njit(cache=True)
def power_spheres(points, weights, tets, shifts, length, width, flat_tol):
    """For canonical tetrahedra (tets [t, 4], shifts [t, 4, 2] of points [P, 3] [m],
    weights [P] [m²]): their power centres [t, 3] [m] (docs/model.md §5; Cramer's rule as
    triangulation._power_centres), the band [m] that certifies all of them (how far their
    power spheres, grown by the root of the largest weight, reach beyond the x and z faces)
    and whether any is flat (|6 V| ≤ flat_tol × the product of its edges from vertex 0),
    whose centre is then undefined."""
    t = tets.shape[0]
    w_max = weights.max()
    centres = np.empty((t, 3))
    p = np.empty((4, 3))
    d = np.empty((3, 3))  # scratch of Cramer's rule, allocated once
    rhs = np.empty(3)
    m = np.empty((3, 3))
    band = 0.0
    for f in range(t):
        for v in range(4):
            b = tets[f, v]
            p[v, 0] = points[b, 0] + np.float64(shifts[f, v, 0]) * length
            p[v, 1] = points[b, 1]
            p[v, 2] = points[b, 2] + np.float64(shifts[f, v, 1]) * width
        det, scale = _orient(p[0], p[1], p[2], p[3])
        if abs(det) <= flat_tol * scale:
            return centres, band, True
        # 2 (p_k − p_0)·c' = |p_k − p_0|² − w_k + w_0 for c' = c − p_0, by Cramer's rule
        for k in range(3):
            for c in range(3):
                d[k, c] = p[k + 1, c] - p[0, c]
            rhs[k] = (d[k, 0] ** 2 + d[k, 1] ** 2 + d[k, 2] ** 2
                      - weights[tets[f, k + 1]] + weights[tets[f, 0]])
        for c in range(3):
            m[:] = d
            for k in range(3):
                m[k, c] = rhs[k]
            num = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                   - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                   + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))
            centres[f, c] = p[0, c] + num / (2.0 * det)
        r2 = ((centres[f, 0] - p[0, 0]) ** 2 + (centres[f, 1] - p[0, 1]) ** 2
              + (centres[f, 2] - p[0, 2]) ** 2) - weights[tets[f, 0]]
        rho = np.sqrt(max(r2, 0.0) + w_max)
        band = max(band, rho - centres[f, 0], centres[f, 0] + rho - length,
                   rho - centres[f, 2], centres[f, 2] + rho - width)
    return centres, band, False


@njit(cache=True)
def morton_keys(points, tets, shifts, length, width, height):
    """Z-order keys [t] of the tetrahedra's centroids (tets [t, 4], shifts [t, 4, 2] of
    points [P, 3] [m], centroids in [0, L) × [0, H] × [0, W)) on a 1024³ grid: sorted by
    them, tetrahedra near in space are near in memory (the pore network's per-step passes
    and its factorisation's fill depend on it)."""
    t = tets.shape[0]
    keys = np.empty(t, np.int64)
    c = np.empty(3)
    for f in range(t):
        c[:] = 0.0
        for v in range(4):
            b = tets[f, v]
            c[0] += points[b, 0] + np.float64(shifts[f, v, 0]) * length
            c[1] += points[b, 1]
            c[2] += points[b, 2] + np.float64(shifts[f, v, 1]) * width
        key = 0
        for axis, size in ((0, length), (1, height), (2, width)):
            q = np.int64(0.25 * c[axis] / size * 1024.0)
            q = min(max(q, 0), 1023)
            for bit in range(10):
                key |= ((q >> bit) & 1) << (3 * bit + axis)
        keys[f] = key
    return keys
