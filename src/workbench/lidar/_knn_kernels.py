"""The numba kernels of :mod:`workbench.lidar.knn` (imported on first use: numba compiles).

Every kernel takes a range of leaves ``[b0, b1)`` and the tree ``X, box, off, ls`` of
:class:`workbench.lidar.knn._Tree` and writes its results in place; none holds the GIL.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_LEAF = 32  # points per leaf at most (and queries per block)
_FAN = 8  # children per node above the leaves

_jit = nb.njit(nogil=True, cache=True, error_model="numpy")
_inline = nb.njit(nogil=True, cache=True, error_model="numpy", inline="always")
_GROW = 1.25**2  # a block's guessed squared radius: this times the previous block's largest
_GROW1 = 1.1**2  # a query's first guess: this times the previous query's
_SLACK = 1 - 1e-6  # box distances prune only beyond float32 rounding of the point distances


@_inline
def _box_d2(box, node, qx, qy, qz):
    """Squared distance (double, exact differences) from (qx, qy, qz) to node's box.

    Branch-free (max), as the traversal's cost is in these tests.
    """
    gx = max(max(box[node, 0] - qx, qx - box[node, 3]), 0.0)
    gy = max(max(box[node, 1] - qy, qy - box[node, 4]), 0.0)
    gz = max(max(box[node, 2] - qz, qz - box[node, 5]), 0.0)
    return gx * gx + gy * gy + gz * gz


@_inline
def _select(a, iv, n, k):
    """Reorder a[:n] (iv alongside) so that a[:k] are its k smallest; returns the k-th.

    Quickselect with a branch-free Lomuto partition (the comparisons are unpredictable).
    """
    lo = 0
    hi = n - 1
    t = k - 1
    while hi > lo:
        x = a[lo]
        y = a[(lo + hi) >> 1]
        z = a[hi]
        p = max(min(x, y), min(max(x, y), z))  # median of three
        # [lo, hi] -> [< p | >= p]; then [>= p] -> [== p | > p]
        st = lo
        for i in range(lo, hi + 1):
            v = a[i]
            w = iv[i]
            a[i] = a[st]
            iv[i] = iv[st]
            a[st] = v
            iv[st] = w
            st += v < p
        eq = st
        for i in range(st, hi + 1):
            v = a[i]
            w = iv[i]
            a[i] = a[eq]
            iv[i] = iv[eq]
            a[eq] = v
            iv[eq] = w
            eq += v == p
        if t < st:
            hi = st - 1
        elif t >= eq:
            lo = eq
        else:
            return p
    return a[t]


@_inline
def _leaf(qx, qy, qz, X, ls, i, tq, a, iv, c):
    """Append leaf i's points below tq to the candidates a[:c] / iv[:c] (branch-free).

    The selections around it stay in the callers: returning (c, tq, full) from one inlined
    routine made numba's code 25 % slower.
    """
    for j in range(ls[i], ls[i + 1]):
        dx = qx - X[0, j]
        dy = qy - X[1, j]
        dz = qz - X[2, j]
        d = (dx * dx + dy * dy) + dz * dz  # FLANN's L2_Simple, float32
        a[c] = d  # kept when below the bound
        iv[c] = j
        c += d < tq
    return c


@_inline
def _search(qx, qy, qz, X, box, off, ls, K, tq, a, iv, stack, stack_d):
    """Candidates below tq of (qx, qy, qz): squared distances a[:c], points iv[:c]; returns c.

    When c >= K, a[:K] are the K smallest squared distances below tq (in no order); fewer
    only when fewer points lie below tq. Exhaustive within the bound, nearest node first;
    ``a`` holds up to 4 K candidates between selections.
    """
    cap = a.shape[0]
    nlev = off.shape[0] - 1
    c = 0
    full = False
    top = 0
    for i in range(off[nlev] - off[nlev - 1]):
        stack[top, 0] = nlev - 1
        stack[top, 1] = i
        stack_d[top] = 0.0
        top += 1
    while top > 0:
        top -= 1
        if stack_d[top] * _SLACK > tq:
            continue
        lv = stack[top, 0]
        i = stack[top, 1]
        if lv == 0:
            if c + _LEAF > cap:
                tq = _select(a, iv, c, K)
                c = K
                full = True
            c = _leaf(qx, qy, qz, X, ls, i, tq, a, iv, c)
            if c >= K and not full:
                tq = _select(a, iv, c, K)
                c = K
                full = True
        else:
            first = off[lv - 1]
            c0 = i * _FAN
            c1 = min(c0 + _FAN, off[lv] - first)
            base = top  # children sorted farthest first: the nearest is popped first
            for ch in range(c0, c1):
                dch = _box_d2(box, first + ch, qx, qy, qz)
                if dch * _SLACK > tq:
                    continue
                pos = top
                while pos > base and stack_d[pos - 1] < dch:
                    stack[pos, 0] = stack[pos - 1, 0]
                    stack[pos, 1] = stack[pos - 1, 1]
                    stack_d[pos] = stack_d[pos - 1]
                    pos -= 1
                stack[pos, 0] = lv - 1
                stack[pos, 1] = ch
                stack_d[pos] = dch
                top += 1
    if c > K:
        _select(a, iv, c, K)
    return c


@_inline
def _block_leaves(b, box, off, R2, leaves, stack):
    """Leaves whose box lies within sqrt(R2) of leaf b's box (every query of block b is in
    it): leaves[:nl] in tree order; returns nl."""
    nlev = off.shape[0] - 1
    node = off[0] + b
    a0, a1, a2 = box[node, 0], box[node, 1], box[node, 2]
    b0, b1, b2 = box[node, 3], box[node, 4], box[node, 5]
    top = 0
    for i in range(off[nlev] - off[nlev - 1] - 1, -1, -1):
        stack[top, 0] = nlev - 1
        stack[top, 1] = i
        top += 1
    nl = 0
    while top > 0:
        top -= 1
        lv = stack[top, 0]
        i = stack[top, 1]
        nd = off[lv] + i
        gx = max(max(box[nd, 0] - b0, a0 - box[nd, 3]), 0.0)
        gy = max(max(box[nd, 1] - b1, a1 - box[nd, 4]), 0.0)
        gz = max(max(box[nd, 2] - b2, a2 - box[nd, 5]), 0.0)
        if (gx * gx + gy * gy + gz * gz) * _SLACK > R2:
            continue
        if lv == 0:
            leaves[nl] = i
            nl += 1
        else:
            c0 = i * _FAN
            for ch in range(min(c0 + _FAN, off[lv] - off[lv - 1]) - 1, c0 - 1, -1):
                stack[top, 0] = lv - 1
                stack[top, 1] = ch
                top += 1
    return nl


@_inline
def _scan(qx, qy, qz, X, box, off0, ls, leaves, nl, K, tq, a, iv):
    """:func:`_search` over a block's leaf list instead of the tree (same contract)."""
    cap = a.shape[0]
    c = 0
    full = tq < np.inf  # a finite bound needs no early selection, only a full buffer
    for t in range(nl):
        i = leaves[t]
        if _box_d2(box, off0 + i, qx, qy, qz) * _SLACK > tq:
            continue
        if c + _LEAF > cap:
            tq = _select(a, iv, c, K)
            c = K
            full = True
        c = _leaf(qx, qy, qz, X, ls, i, tq, a, iv, c)
        if c >= K and not full:
            tq = _select(a, iv, c, K)
            c = K
            full = True
    if c > K:
        _select(a, iv, c, K)
    return c


@_inline
def _kth(a, K):
    t = np.float32(0)
    for j in range(K):
        t = max(t, a[j])
    return t


@_jit
def _buffers(off, K):
    m = 4 * K + _LEAF
    return (np.empty(m, np.float32), np.empty(m, np.int64),
            np.empty(((off.shape[0] + 1) * _FAN, 2), np.int64),
            np.empty((off.shape[0] + 1) * _FAN, np.float64),
            np.empty(off[1] - off[0], np.int64))


@_inline
def _query(s, X, box, off, ls, K, r2, R2, t1, nl, a, iv, stack, stack_d, leaves):
    """The K nearest below r2 of query s of a block: a[:c] (K smallest first), iv; returns c.

    The block's leaves within sqrt(R2) of its box are ``leaves[:nl]`` (R2 a guess from the
    previous block: 0 for none), ``t1 <= R2`` a tighter guess for this query (from the
    previous query). A scan of them with a bound is exhaustive below it, so it is exact when
    it finds K, or when the bound is r2 itself: first with t1, then with R2, then the query
    is searched in the whole tree with r2.
    """
    if R2 > 0:
        if t1 < R2:
            tq = np.float32(t1)
            c = _scan(X[0, s], X[1, s], X[2, s], X, box, off[0], ls, leaves, nl, K, tq, a, iv)
            if c >= K:
                return c
        tq = np.float32(R2)
        c = _scan(X[0, s], X[1, s], X[2, s], X, box, off[0], ls, leaves, nl, K, tq, a, iv)
        if c >= K or not tq < r2:
            return c
    return _search(X[0, s], X[1, s], X[2, s], X, box, off, ls, K, r2, a, iv, stack, stack_d)


@_jit
def mean_distances(b0, b1, X, box, off, ls, K, mean):
    """PCL's mean distance of each query to its K - 1 nearest others (float32, exact)."""
    a, iv, stack, stack_d, leaves = _buffers(off, K)
    k = K - 1
    delta = (2.0 * k + 8.0) * 2.0**-53  # order of the double sum: < 2 (k - 1) ulp, + rounding
    inf = np.float32(np.inf)
    g = 0.0
    for b in range(b0, b1):
        s0 = ls[b]
        nl = _block_leaves(b, box, off, g, leaves, stack) if g > 0 else 0
        gmax = 0.0
        t1 = g
        for s in range(s0, ls[b + 1]):
            _query(s, X, box, off, ls, K, inf, g, t1, nl, a, iv, stack, stack_d, leaves)
            kth = np.float64(_kth(a, K))
            gmax = max(gmax, kth)
            t1 = kth * _GROW1
            total = 0.0
            for j in range(K):
                total += np.sqrt(np.float64(a[j]))
            mu = total / k
            f = np.float32(mu)
            if np.float32(mu * (1 - delta)) != f or np.float32(mu * (1 + delta)) != f:
                srt = np.sort(a[:K])  # near a float32 boundary: PCL's order, j = 1..k
                total = 0.0
                for j in range(1, K):
                    total += np.sqrt(np.float64(srt[j]))
                f = np.float32(total / k)
            mean[s] = f
        g = gmax * _GROW


@_inline
def _smallest_eigenvector(a, b, c, d, e, f):
    """Unit eigenvector of the smallest eigenvalue of [[a, b, c], [b, d, e], [c, e, f]]."""
    scale = max(abs(a), abs(b), abs(c), abs(d), abs(e), abs(f))
    if not scale > 0:
        return 0.0, 0.0, 1.0
    a /= scale
    b /= scale
    c /= scale
    d /= scale
    e /= scale
    f /= scale
    q = (a + d + f) / 3.0
    p1 = b * b + c * c + e * e
    aq, dq, fq = a - q, d - q, f - q
    p2 = aq * aq + dq * dq + fq * fq + 2.0 * p1
    if not p2 > 0:  # isotropic: every direction is an eigenvector
        return 0.0, 0.0, 1.0
    p = np.sqrt(p2 / 6.0)
    det = (aq * (dq * fq - e * e) - b * (b * fq - e * c) + c * (b * e - dq * c)) / (p * p * p)
    r = min(1.0, max(-1.0, det / 2.0))
    lam = q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0)
    r0 = (a - lam, b, c)
    r1 = (b, d - lam, e)
    r2 = (c, e, f - lam)
    best = -1.0
    vx = vy = vz = 0.0
    for u, v in ((r0, r1), (r0, r2), (r1, r2)):
        x = u[1] * v[2] - u[2] * v[1]
        y = u[2] * v[0] - u[0] * v[2]
        z = u[0] * v[1] - u[1] * v[0]
        nn = x * x + y * y + z * z
        if nn > best:
            best, vx, vy, vz = nn, x, y, z
    if not best > 1e-30:  # a double smallest eigenvalue: any unit vector across the largest row
        u = r0
        for w in (r1, r2):
            if w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > u[0] * u[0] + u[1] * u[1] + u[2] * u[2]:
                u = w
        if abs(u[0]) <= abs(u[1]) and abs(u[0]) <= abs(u[2]):
            vx, vy, vz = 0.0, u[2], -u[1]
        elif abs(u[1]) <= abs(u[2]):
            vx, vy, vz = -u[2], 0.0, u[0]
        else:
            vx, vy, vz = u[1], -u[0], 0.0
        best = vx * vx + vy * vy + vz * vz
        if not best > 0:
            return 0.0, 0.0, 1.0
    norm = np.sqrt(best)
    return vx / norm, vy / norm, vz / norm


@_jit
def normals(b0, b1, X, box, off, ls, K, r2, P, out):
    """Normal of each query from its at most K nearest (itself included) closer than sqrt(r2).

    ``P`` holds the sorted points in double (the covariance's), ``out`` (n, 3) the normals.
    """
    a, iv, stack, stack_d, leaves = _buffers(off, K)
    g = 0.0
    for b in range(b0, b1):
        s0 = ls[b]
        nl = _block_leaves(b, box, off, g, leaves, stack) if g > 0 else 0
        gmax = 0.0
        t1 = g
        for s in range(s0, ls[b + 1]):
            c = _query(s, X, box, off, ls, K, r2, g, t1, nl, a, iv, stack, stack_d, leaves)
            kth = np.float64(_kth(a, K)) if c >= K else np.float64(r2)
            gmax = max(gmax, kth)
            t1 = kth * _GROW1
            c = min(c, K)
            if c < 3:
                out[s, 0] = 0.0
                out[s, 1] = 0.0
                out[s, 2] = 1.0
                continue
            mx = my = mz = 0.0
            for t in range(c):
                j = iv[t]
                mx += P[0, j]
                my += P[1, j]
                mz += P[2, j]
            mx /= c
            my /= c
            mz /= c
            sxx = sxy = sxz = syy = syz = szz = 0.0
            for t in range(c):
                j = iv[t]
                x = P[0, j] - mx
                y = P[1, j] - my
                z = P[2, j] - mz
                sxx += x * x
                sxy += x * y
                sxz += x * z
                syy += y * y
                syz += y * z
                szz += z * z
            nx, ny, nz = _smallest_eigenvector(sxx, sxy, sxz, syy, syz, szz)
            out[s, 0] = nx
            out[s, 1] = ny
            out[s, 2] = nz
        g = min(gmax * _GROW, np.float64(r2))


@_jit
def leaf_starts(cs, leaf):
    """First point of each leaf of the sorted Morton codes ``cs``: the largest octree cells of
    at most ``leaf`` points. A range of more than ``leaf`` points is split at its highest differing bit, depth first
    and left first, so the starts come out sorted; equal codes are cut every ``leaf``."""
    n = cs.shape[0]
    out = np.empty(n + 1, np.int64)
    m = 0
    stack = np.empty((256, 2), np.int64)
    stack[0, 0] = 0
    stack[0, 1] = n
    top = 1
    one = np.uint64(1)
    while top > 0:
        top -= 1
        s = stack[top, 0]
        e = stack[top, 1]
        if e - s <= leaf:
            out[m] = s
            m += 1
            continue
        x = cs[s] ^ cs[e - 1]
        if x == 0:
            for a in range(s, e, leaf):
                out[m] = a
                m += 1
            continue
        t = np.uint64(0)
        while (x >> (t + one)) != 0:
            t += one
        bound = (cs[e - 1] >> t) << t  # the first code with bit t set
        lo = s
        hi = e - 1
        while lo < hi:  # first index in [s, e) whose code >= bound
            mid = (lo + hi) >> 1
            if cs[mid] < bound:
                lo = mid + 1
            else:
                hi = mid
        stack[top, 0] = lo
        stack[top, 1] = e
        stack[top + 1, 0] = s
        stack[top + 1, 1] = lo
        top += 2
    return out[:m]
