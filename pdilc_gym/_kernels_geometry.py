"""Compiled contour geometry (numba) of the trial kernels: exact distances to lines, arcs, parabolas
and monotone-x polylines (the segment rows of :meth:`pdilc_gym.contours.Contour.kernel_geometry`), and
the position-domain reference ``y_ref(x)`` of each segment type.

Used by :mod:`pdilc_gym._kernels` (and through it by :mod:`pdilc_gym._kernel_api`); the numpy
segments of :mod:`pdilc_gym.contours.segments` are the reference. Note: numba's on-disk cache of a
kernel in :mod:`pdilc_gym._kernels` is keyed on that module's source only; after editing this module,
clear ``__pycache__`` (or touch ``_kernels.py``) so that the callers are recompiled.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Segment type codes of :meth:`pdilc_gym.contours.Contour.kernel_geometry`: line, arc, parabola, and a
#: curve given by a polyline with strictly monotone x (its distance) and a piecewise cubic y(x)
#: (its position-domain reference), e.g. the spline ``y = S(x)``; its arrays are in the geometry's
#: ``aux`` table (:func:`mono_row`).
LINE, ARC, PARA, MONO = 0, 1, 2, 3
#: Edges per chunk of a ``MONO`` polyline's distance search.
MONO_CHUNK = 8
#: Chunks per group of that search: a group's bounding box lets it skip the group's chunks at once.
MONO_GROUP = 8
#: Absolute margin [mm] of the lower bounds that let a distance search skip a piece of a curve: added to a
#: ``MONO`` chunk's largest offset from its chord, and around a parabola's bounding box (1 pm: far above
#: the rounding of distances between points within metres, far below any tracking error).
BOUND_SLACK_MM = 1e-9


def mono_row(vx, vy, breaks, coef, dcoef) -> tuple[tuple[float, ...], np.ndarray]:
    """Leading row parameters and ``aux`` data of a ``MONO`` segment.

    Parameters
    ----------
    vx, vy : ndarray (M,)
        Polyline vertices [mm] whose x is strictly monotone (either direction): the distance is
        the exact distance to this polyline.
    breaks : ndarray (P + 1,)
        Increasing breakpoints [mm] of the piecewise polynomial y(x).
    coef, dcoef : ndarray (4, P) and (3, P)
        Coefficients of y(x) and of dy/dx per piece, highest power first, in ``x - breaks[j]``
        (``scipy.interpolate.PPoly.c``: the kernels evaluate them as ``PPoly`` does).

    Returns
    -------
    (m, direction, P), aux
        Row columns 0-4 (``m, direction, P, MONO_CHUNK``, number of chunks) and the segment's ``aux``
        block: ``vx, vy, breaks, coef, dcoef`` (piece-major), then the bounding box ``(x_min, x_max,
        y_min, y_max)`` of each chunk of :data:`MONO_CHUNK` consecutive edges (the distance search),
        each edge's ``dx, dy, 1 / (dx^2 + dy^2)``, and each chunk's chord (first vertex, ``dx, dy,
        1 / (dx^2 + dy^2)``) with the largest distance of the chunk's vertices from it (inflated for
        rounding): the search's second, tighter bound; last, the bounding box of each group of
        :data:`MONO_GROUP` consecutive chunks (the union of their boxes): a first, coarser one.

    Raises
    ------
    ValueError
        If x is not strictly monotone or the arrays do not fit together.
    """
    vx, vy = np.asarray(vx, dtype=float), np.asarray(vy, dtype=float)
    breaks = np.asarray(breaks, dtype=float)
    coef, dcoef = np.asarray(coef, dtype=float), np.asarray(dcoef, dtype=float)
    step = np.diff(vx)
    sgn = 1.0 if step.size and step[0] > 0 else -1.0
    npc = breaks.size - 1
    if vx.size < 2 or vy.shape != vx.shape or not np.all(sgn * step > 0):
        raise ValueError("a MONO segment needs at least 2 vertices with strictly monotone x")
    if npc < 1 or not np.all(np.diff(breaks) > 0) or coef.shape != (4, npc) or dcoef.shape != (3, npc):
        raise ValueError("a MONO segment needs increasing breaks (P + 1,), coef (4, P) and dcoef (3, P)")
    n_edges = vx.size - 1
    nch = -(-n_edges // MONO_CHUNK)
    starts = np.arange(nch) * MONO_CHUNK  # chunk c: vertices c * MONO_CHUNK to its last edge's end
    box = np.empty((nch, 4))
    for col, (v, red) in enumerate(((vx, np.minimum), (vx, np.maximum), (vy, np.minimum), (vy, np.maximum))):
        box[:, col] = red.reduceat(v, starts)
        box[:-1, col] = red(box[:-1, col], v[starts[1:]])  # the vertex shared with the next chunk
    ex, ey = np.diff(vx), np.diff(vy)  # as PolylineDistance: the same numbers, so the same distances
    edges = np.column_stack([ex, ey, 1.0 / (ex * ex + ey * ey)])
    # each chunk's chord and the largest distance of its vertices from it (the ends lie on it): every point
    # of its edges is within that of the chord (a distance to a segment is convex: an edge's largest is at
    # a vertex), so the distance to the chord less it bounds the distance to the chunk from below
    last = np.minimum(starts + MONO_CHUNK, n_edges)
    chord_x, chord_y = vx[last] - vx[starts], vy[last] - vy[starts]
    chord_il = 1.0 / (chord_x * chord_x + chord_y * chord_y)
    inner = np.flatnonzero(np.arange(n_edges) % MONO_CHUNK != 0)  # the vertices inside a chunk
    c = inner // MONO_CHUNK
    qx, qy = vx[inner] - vx[starts[c]], vy[inner] - vy[starts[c]]
    t = np.clip((qx * chord_x[c] + qy * chord_y[c]) * chord_il[c], 0.0, 1.0)
    off = np.zeros(nch)
    np.maximum.at(off, c, np.hypot(qx - t * chord_x[c], qy - t * chord_y[c]))
    off = off * (1.0 + 1e-9) + BOUND_SLACK_MM  # rounding never lifts the bound above a distance
    chords = np.column_stack([vx[starts], vy[starts], chord_x, chord_y, chord_il, off])
    group_starts = np.arange(0, nch, MONO_GROUP)
    groups = np.column_stack([np.minimum.reduceat(box[:, 0], group_starts), np.maximum.reduceat(box[:, 1], group_starts),
                              np.minimum.reduceat(box[:, 2], group_starts), np.maximum.reduceat(box[:, 3], group_starts)])
    aux = np.concatenate([vx, vy, breaks, coef.T.ravel(), dcoef.T.ravel(), box.ravel(), edges.ravel(),
                          chords.ravel(), groups.ravel()])
    return (float(vx.size), sgn, float(npc), float(MONO_CHUNK), float(nch)), aux
#: Parameters per segment row in the geometry table.
N_PARAMS = 20



@numba.njit(cache=True, fastmath=False, inline="always")
def _pd2(P, Q, a, X):
    ex = P - X
    ey = Q - a * X * X
    return ex * ex + ey * ey


@numba.njit(cache=True, fastmath=False, inline="always")
def _segment_d2(px, py, ax, ay, dx, dy, il):
    """squared distance from (px, py) to the segment from (ax, ay) along (dx, dy), il = 1 / (dx^2 + dy^2):
    the operations of :func:`pdilc_gym.contours.segments.base.point_edge_distance2` (one place for lines,
    polyline edges and chords)"""
    qx = px - ax
    qy = py - ay
    t = qx * dx
    t += qy * dy
    t *= il
    t = min(max(t, 0.0), 1.0)
    qx -= t * dx
    qy -= t * dy
    return qx * qx + qy * qy


@numba.njit(cache=True, fastmath=False, inline="always")
def _d2_line(px, py, p, s_):
    return _segment_d2(px, py, p[s_, 0], p[s_, 1], p[s_, 2], p[s_, 3], p[s_, 4])


@numba.njit(cache=True, fastmath=False, inline="always")
def _d2_arc(px, py, p, s_):
    rx = px - p[s_, 0]
    ry = py - p[s_, 1]
    d_in = math.sqrt(rx * rx + ry * ry) - p[s_, 2]
    d_in *= d_in
    if p[s_, 3] != 0.0:
        return d_in
    ca = p[s_, 4] * ry - p[s_, 5] * rx
    cb = p[s_, 7] * rx - p[s_, 6] * ry
    if p[s_, 8] != 0.0:
        inside = ca >= 0.0 and cb >= 0.0
    else:
        inside = ca >= 0.0 or cb >= 0.0
    if inside:
        return d_in
    ux = px - p[s_, 9]
    uy = py - p[s_, 10]
    vx = px - p[s_, 11]
    vy = py - p[s_, 12]
    return min(ux * ux + uy * uy, vx * vx + vy * vy)


@numba.njit(cache=True, fastmath=False, inline="always")
def _d2_para(px, py, p, s_):
    a = p[s_, 0]
    P = px - p[s_, 3]
    Q = py - p[s_, 4]
    X0 = p[s_, 5]
    X1 = p[s_, 6]
    inv = 1.0 / (2.0 * a * a)
    p3 = Q * (-2.0 * a * inv / 3.0) + inv / 3.0
    hq = P * (-0.5 * inv)
    D = hq * hq + p3 * p3 * p3

    best = min(_pd2(P, Q, a, X0), _pd2(P, Q, a, X1))
    w = math.sqrt(max(D, 0.0)) + abs(hq)
    A = np.cbrt(w) + 1e-300
    A = -math.copysign(A, hq)
    r = A - p3 / A
    rr = r * -0.5
    r = min(max(r, X0), X1)
    rr = min(max(rr, X0), X1)
    best = min(best, _pd2(P, Q, a, r))
    best = min(best, _pd2(P, Q, a, rr))
    if D < 0.0:
        sq = math.sqrt(-p3)
        m = 2.0 * sq
        c = math.cos(math.acos(min(max(hq / (p3 * sq), -1.0), 1.0)) / 3.0)
        sn = math.sqrt(max(1.0 - c * c, 0.0)) * (math.sqrt(3.0) / 2.0)
        best = min(best, _pd2(P, Q, a, min(max(m * c, X0), X1)))
        best = min(best, _pd2(P, Q, a, min(max(m * (-0.5 * c + sn), X0), X1)))
        best = min(best, _pd2(P, Q, a, min(max(m * (-0.5 * c - sn), X0), X1)))
    return best


@numba.njit(cache=True, fastmath=False, inline="always")
def _d2(typ, p, s_, px, py):
    if typ == 0:
        return _d2_line(px, py, p, s_)
    if typ == 1:
        return _d2_arc(px, py, p, s_)
    return _d2_para(px, py, p, s_)


@numba.njit(cache=True, fastmath=False, inline="always")
def _y_and_slope_inside(typ, p, s_, x):
    if typ == 0:
        return p[s_, 1] + (x - p[s_, 0]) * p[s_, 5], p[s_, 5]
    if typ == 1:
        dx = x - p[s_, 0]
        up = p[s_, 13]
        y = p[s_, 1] + up * math.sqrt(max(p[s_, 2] * p[s_, 2] - dx * dx, 0.0))
        s = -dx / (up * math.sqrt(max(p[s_, 2] * p[s_, 2] - dx * dx, 1e-300)))
        return y, s
    y = (p[s_, 0] * x + p[s_, 1]) * x + p[s_, 2]
    return y, 2.0 * p[s_, 0] * x + p[s_, 1]


@numba.njit(cache=True, fastmath=False, inline="always")
def _y_of_x(typ, p, s_, x):
    lo = p[s_, 18]
    hi = p[s_, 19]
    xc = min(max(x, lo), hi)
    y, s = _y_and_slope_inside(typ, p, s_, xc)
    return y + s * (x - xc)



@numba.njit(cache=True, fastmath=False)
def _ce_line(px, py, p, s_, out):
    ax, ay, dx, dy, il = p[s_, 0], p[s_, 1], p[s_, 2], p[s_, 3], p[s_, 4]
    for k in range(px.size):
        out[k] = min(out[k], _segment_d2(px[k], py[k], ax, ay, dx, dy, il))


@numba.njit(cache=True, fastmath=False)
def _ce_arc(px, py, p, s_, out):
    cx, cy, r = p[s_, 0], p[s_, 1], p[s_, 2]
    full = p[s_, 3] != 0.0
    lo_x, lo_y, hi_x, hi_y = p[s_, 4], p[s_, 5], p[s_, 6], p[s_, 7]
    small = p[s_, 8] != 0.0
    e0x, e0y, e1x, e1y = p[s_, 9], p[s_, 10], p[s_, 11], p[s_, 12]
    if full:
        for k in range(px.size):
            rx = px[k] - cx
            ry = py[k] - cy
            d = math.sqrt(rx * rx + ry * ry) - r
            out[k] = min(out[k], d * d)
        return
    for k in range(px.size):
        rx = px[k] - cx
        ry = py[k] - cy
        d = math.sqrt(rx * rx + ry * ry) - r
        d *= d
        ca = lo_x * ry - lo_y * rx
        cb = hi_y * rx - hi_x * ry
        inside = ((ca >= 0.0) & (cb >= 0.0)) if small else ((ca >= 0.0) | (cb >= 0.0))
        ux = px[k] - e0x
        uy = py[k] - e0y
        vx = px[k] - e1x
        vy = py[k] - e1y
        e = min(ux * ux + uy * uy, vx * vx + vy * vy)
        out[k] = min(out[k], d if inside else e)


@numba.njit(cache=True, fastmath=False, inline="always")
def _rect_d2(xlo, xhi, ylo, yhi, px, py):
    """squared distance from the point to the axis-aligned rectangle [xlo, xhi] x [ylo, yhi] (0 inside)"""
    dx = max(xlo - px, 0.0, px - xhi)
    dy = max(ylo - py, 0.0, py - yhi)
    return dx * dx + dy * dy


@numba.njit(cache=True, fastmath=False)
def _ce_para(px, py, p, s_, out):
    """the closed-form distance (:func:`_d2_para`) where the parabola's bounding box, widened by
    :data:`BOUND_SLACK_MM`, is not already farther than the nearest segment so far (``out``): a skipped
    sample's distance to the parabola exceeds ``out`` (the box bounds it from below, the margin covers
    the rounding), so the minimum is the same number"""
    a, x0, x1 = p[s_, 0], p[s_, 5], p[s_, 6]
    y0 = a * x0 * x0
    y1 = a * x1 * x1
    ylo = min(y0, y1)
    yhi = max(y0, y1)
    if x0 < 0.0 < x1:  # the vertex is inside
        ylo = min(ylo, 0.0)
        yhi = max(yhi, 0.0)
    xlo = x0 - BOUND_SLACK_MM
    xhi = x1 + BOUND_SLACK_MM
    ylo -= BOUND_SLACK_MM
    yhi += BOUND_SLACK_MM
    for k in range(px.size):
        if _rect_d2(xlo, xhi, ylo, yhi, px[k] - p[s_, 3], py[k] - p[s_, 4]) > out[k]:
            continue
        out[k] = min(out[k], _d2_para(px[k], py[k], p, s_))


@numba.njit(cache=True, fastmath=False, inline="always")
def _mono_edge_d2(vx, vy, ed, e, px, py):
    """squared distance to edge e of the polyline (ed holds each edge's dx, dy and 1 / (dx^2 + dy^2) as
    PolylineDistance computes them)"""
    return _segment_d2(px, py, vx[e], vy[e], ed[3 * e], ed[3 * e + 1], ed[3 * e + 2])


@numba.njit(cache=True, fastmath=False, inline="always")
def _mono_chunk(vx, vy, ed, c, csize, m, px, py, best, arg):
    """the best squared distance and its chunk: so far, and over the edges of chunk c"""
    for e in range(c * csize, min((c + 1) * csize, m - 1)):
        d2 = _mono_edge_d2(vx, vy, ed, e, px, py)
        if d2 < best:
            best = d2
            arg = c
    return best, arg


@numba.njit(cache=True, fastmath=False, inline="always")
def _box_d2(box, c, px, py):
    """squared distance from the point to chunk c's bounding box (a lower bound of its edges')"""
    return _rect_d2(box[4 * c], box[4 * c + 1], box[4 * c + 2], box[4 * c + 3], px, py)


@numba.njit(cache=True, fastmath=False, inline="always")
def _chord_bound(ch, c, px, py, best):
    """whether chunk c may hold an edge within sqrt(best) of the point: its chord bound (the distance
    to the chunk's chord less the chunk's largest offset from it) is not beyond"""
    d2 = _segment_d2(px, py, ch[6 * c], ch[6 * c + 1], ch[6 * c + 2], ch[6 * c + 3], ch[6 * c + 4])
    lb = math.sqrt(d2) - ch[6 * c + 5]
    return lb <= 0.0 or lb * lb <= best


@numba.njit(cache=True, fastmath=False)
def _ce_mono(px, py, p, s_, aux, base, out):
    """exact distance to a polyline whose x is strictly monotone, by chunks of consecutive edges: the
    chunk of the previous sample's nearest edge, the chunk under the point, then the chunks on each side
    until their x gap alone exceeds the best distance so far, skipping those whose bounding box, then
    whose chord bound (:func:`_chord_bound`, tighter on a curve run diagonally) is farther. A group of
    chunks (:data:`MONO_GROUP`) whose box is farther is skipped at once: its box holds its chunks'
    boxes, so each of them would have been skipped (the same chunks are scanned, in the same order)."""
    m = int(p[s_, 0])
    sgn = p[s_, 1]
    npc = int(p[s_, 2])
    csize = int(p[s_, 3])
    nch = int(p[s_, 4])
    vx = aux[base:base + m]
    vy = aux[base + m:base + 2 * m]
    off = base + 2 * m + 8 * npc + 1
    box = aux[off:off + 4 * nch]
    ed = aux[off + 4 * nch:off + 4 * nch + 3 * (m - 1)]
    ch = aux[off + 4 * nch + 3 * (m - 1):off + 10 * nch + 3 * (m - 1)]
    ngr = -(-nch // MONO_GROUP)
    grp = aux[off + 10 * nch + 3 * (m - 1):off + 10 * nch + 3 * (m - 1) + 4 * ngr]
    slack = 1.0 + 1e-9  # pruning never drops an edge that rounding could make the nearest
    lo = 0
    near = 0  # the chunk of the previous sample's nearest edge: a first bound for this sample
    for k in range(px.size):
        x = px[k]
        y = py[k]
        xq = sgn * x
        # the last vertex at or left of the point (0 if none), walked from the previous sample's
        while lo < m - 2 and sgn * vx[lo + 1] <= xq:
            lo += 1
        while lo > 0 and sgn * vx[lo] > xq:
            lo -= 1
        jc = lo // csize
        best, arg = _mono_chunk(vx, vy, ed, near, csize, m, x, y, np.inf, near)
        if jc != near and _chord_bound(ch, jc, x, y, best * slack):
            best, arg = _mono_chunk(vx, vy, ed, jc, csize, m, x, y, best, arg)
        c = jc - 1
        while c >= 0:
            gap = xq - sgn * vx[(c + 1) * csize]
            if gap > 0.0 and gap * gap > best * slack:
                break
            g = c // MONO_GROUP
            if (c == jc - 1 or c % MONO_GROUP == MONO_GROUP - 1) and _box_d2(grp, g, x, y) > best * slack:
                c = g * MONO_GROUP - 1  # the rest of the group, to its left
                continue
            if c != near and _box_d2(box, c, x, y) <= best * slack and _chord_bound(ch, c, x, y, best * slack):
                best, arg = _mono_chunk(vx, vy, ed, c, csize, m, x, y, best, arg)
            c -= 1
        c = jc + 1
        while c < nch:
            gap = sgn * vx[c * csize] - xq
            if gap > 0.0 and gap * gap > best * slack:
                break
            g = c // MONO_GROUP
            if (c == jc + 1 or c % MONO_GROUP == 0) and _box_d2(grp, g, x, y) > best * slack:
                c = (g + 1) * MONO_GROUP  # the rest of the group, to its right
                continue
            if c != near and _box_d2(box, c, x, y) <= best * slack and _chord_bound(ch, c, x, y, best * slack):
                best, arg = _mono_chunk(vx, vy, ed, c, csize, m, x, y, best, arg)
            c += 1
        near = arg
        out[k] = min(out[k], best)


@numba.njit(cache=True, fastmath=False, inline="always")
def _ppoly(c, k, brk, j, x):
    """scipy's PPoly evaluation of piece j (k coefficients, highest power first) at x: a power sum"""
    sx = x - brk[j]
    res = 0.0
    z = 1.0
    for kp in range(k):
        res = res + c[j * k + k - kp - 1] * z
        if kp < k - 1:
            z *= sx
    return res


@numba.njit(cache=True, fastmath=False)
def _yref_mono(px, py, p, s_, aux, base, out, k0, k1):
    """y(x) of the piecewise cubic (tangent-line extension outside [lo, hi]) minus py"""
    m = int(p[s_, 0])
    npc = int(p[s_, 2])
    lo, hi = p[s_, 18], p[s_, 19]
    brk = aux[base + 2 * m:base + 2 * m + npc + 1]
    c = aux[base + 2 * m + npc + 1:base + 2 * m + npc + 1 + 4 * npc]
    dc = aux[base + 2 * m + 5 * npc + 1:base + 2 * m + 8 * npc + 1]
    for k in range(k0, k1):
        x = px[k]
        xc = min(max(x, lo), hi)
        # scipy's find_interval: brk[j] <= xc < brk[j + 1], the last piece closed on the right
        a = 0
        b = npc - 1
        while a < b:
            mid = (a + b + 1) // 2
            if brk[mid] <= xc:
                a = mid
            else:
                b = mid - 1
        y = _ppoly(c, 4, brk, a, xc)
        sl = _ppoly(dc, 3, brk, a, xc)
        out[k] = (y + sl * (x - xc)) - py[k]


@numba.njit(cache=True, fastmath=False)
def _contour_error_into(stype, spar, aux, aux_start, px, py, out):
    """out = the distance [mm] of each point (px, py) to the contour"""
    _contour_d2_into(stype, spar, aux, aux_start, px, py, out)
    for k in range(px.size):
        out[k] = math.sqrt(out[k])


@numba.njit(cache=True, fastmath=False)
def _contour_d2_into(stype, spar, aux, aux_start, px, py, out):
    """out = the squared distance [mm^2] of each point to the contour (:func:`_contour_error_into` before its root)"""
    n = px.size
    for k in range(n):
        out[k] = np.inf
    for s in range(stype.size):
        t = stype[s]
        if t == 0:
            _ce_line(px, py, spar, s, out)
        elif t == 1:
            _ce_arc(px, py, spar, s, out)
        elif t == 3:
            _ce_mono(px, py, spar, s, aux, aux_start[s], out)
    # the parabolas last: their closed form is the costly one, skipped where the others are nearer
    for s in range(stype.size):
        if stype[s] == 2:
            _ce_para(px, py, spar, s, out)


@numba.njit(cache=True, fastmath=False)
def _yref_line(px, py, p, s_, out, k0, k1):
    x0, y0, slope = p[s_, 0], p[s_, 1], p[s_, 5]
    for k in range(k0, k1):
        out[k] = (y0 + (px[k] - x0) * slope) - py[k]


@numba.njit(cache=True, fastmath=False)
def _yref_arc(px, py, p, s_, out, k0, k1):
    cx, cy, r, up, lo, hi = p[s_, 0], p[s_, 1], p[s_, 2], p[s_, 13], p[s_, 18], p[s_, 19]
    r2 = r * r
    for k in range(k0, k1):
        x = px[k]
        xc = min(max(x, lo), hi)
        dx = xc - cx
        h = r2 - dx * dx
        root = math.sqrt(max(h, 0.0))
        y = cy + up * root
        sl = -dx / (up * (root if h >= 1e-300 else 1e-150))  # sqrt(max(h, 1e-300)), one root
        out[k] = (y + sl * (x - xc)) - py[k]


@numba.njit(cache=True, fastmath=False)
def _y_ref_into(stype, spar, aux, aux_start, seg_start, seg_stop, px, py, out):
    """out = y_ref(px) - py over contiguous segment slices"""
    for s in range(stype.size):
        t = stype[s]
        if t == 0:
            _yref_line(px, py, spar, s, out, seg_start[s], seg_stop[s])
        elif t == 1:
            _yref_arc(px, py, spar, s, out, seg_start[s], seg_stop[s])
        elif t == 3:
            _yref_mono(px, py, spar, s, aux, aux_start[s], out, seg_start[s], seg_stop[s])
        else:
            for k in range(seg_start[s], seg_stop[s]):
                out[k] = _y_of_x(t, spar, s, px[k]) - py[k]
