"""Compiled (numba) loops over faces and corners for the curvature engine.

Each kernel is one pass over the faces that gathers the three corners,
computes the per-face quantities and scatters per-corner contributions to the
vertices — the work numpy would spread over dozens of (m, 3, 3) temporaries.
The formulas are those of ``docs/methods.md``; the corner convention is the
one of :mod:`lesioncurv.curvature.geometry` (``E_k = x_{k+2} − x_{k+1}``,
edges leaving corner k: ``E_{k+2}`` and ``−E_{k+1}``).

All kernels are serial (``cache=True``): a scatter has write conflicts, and
the batch stage runs one lesion per process anyway.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Floating-point licences: fused multiply-add and reciprocal multiplication
# only (no "no-NaN"/"no-inf"/"no-signed-zero" assumptions, no reassociation),
# so results move by an ulp at most and NaN/inf semantics are kept.
_FAST = {"contract", "arcp"}

# normal-rule codes for face_basics
RULE_ANGLE = 0
RULE_AREA = 1
RULE_MAX = 2


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _corner_edges(V, F, t, E):
    """Fill E[k] = x_{k+2} − x_{k+1} for face t."""
    for k in range(3):
        a = F[t, (k + 2) % 3]
        b = F[t, (k + 1) % 3]
        for i in range(3):
            E[k, i] = V[a, i] - V[b, i]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def face_basics(V, F, tol, rule):
    """Per-face areas, corner dot products, cotangents, unit normals, degeneracy;
    per-vertex A_p/3, mixed Voronoi areas and (``"area"``, ``"max"`` rules) the
    vertex-normal sums. Tip angles are ``atan2(2A_t, dots)``,
    evaluated afterwards by numpy's SIMD ``arctan2``."""
    m = F.shape[0]
    n = V.shape[0]
    N = np.empty(3)
    sq = np.empty(3)
    dbl = np.empty(m)
    dots = np.empty((m, 3))
    cot = np.zeros((m, 3))
    fn = np.zeros((m, 3))
    degen = np.empty(m, dtype=np.bool_)
    vertex_area = np.zeros(n)
    mixed = np.zeros(n)
    normal_sum = np.zeros((n, 3))
    E = np.empty((3, 3))
    for t in range(m):
        _corner_edges(V, F, t, E)
        N[0] = E[1, 1] * E[2, 2] - E[1, 2] * E[2, 1]
        N[1] = E[1, 2] * E[2, 0] - E[1, 0] * E[2, 2]
        N[2] = E[1, 0] * E[2, 1] - E[1, 1] * E[2, 0]
        d2 = math.sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2])
        dbl[t] = d2
        longest = 0.0
        for k in range(3):
            s = E[k, 0] * E[k, 0] + E[k, 1] * E[k, 1] + E[k, 2] * E[k, 2]
            sq[k] = s
            if s > longest:
                longest = s
            k1 = (k + 1) % 3
            k2 = (k + 2) % 3
            # + 0.0 turns -0.0 into +0.0: a zero-length edge gives angle 0, not π
            dots[t, k] = 0.0 - (E[k1, 0] * E[k2, 0] + E[k1, 1] * E[k2, 1] + E[k1, 2] * E[k2, 2])
        bad = d2 <= tol * longest
        degen[t] = bad
        for k in range(3):
            vertex_area[F[t, k]] += d2 / 6.0
        if bad:
            continue
        area = 0.5 * d2
        inv = 1.0 / d2
        for i in range(3):
            fn[t, i] = N[i] * inv
        obtuse = False
        for k in range(3):
            cot[t, k] = dots[t, k] * inv
            if dots[t, k] < 0.0:
                obtuse = True
        for k in range(3):
            p = F[t, k]
            k1 = (k + 1) % 3
            k2 = (k + 2) % 3
            if obtuse:
                mixed[p] += (0.5 if dots[t, k] < 0.0 else 0.25) * area
            else:
                mixed[p] += (sq[k2] * cot[t, k2] + sq[k1] * cot[t, k1]) / 8.0
            if rule == RULE_AREA:
                w = 1.0
            elif rule == RULE_MAX:
                w = 1.0 / (sq[k1] * sq[k2])
            else:
                continue
            for i in range(3):
                normal_sum[p, i] += w * N[i]
    return dbl, dots, cot, fn, degen, vertex_area, mixed, normal_sum


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def add_angle_normals(F, angles, fn, degen, normal_sum):
    """Add ``a_tp n_t`` of the non-degenerate faces to ``normal_sum`` (n, 3) in place."""
    for t in range(F.shape[0]):
        if degen[t]:
            continue
        for k in range(3):
            p = F[t, k]
            a = angles[t, k]
            normal_sum[p, 0] += a * fn[t, 0]
            normal_sum[p, 1] += a * fn[t, 1]
            normal_sum[p, 2] += a * fn[t, 2]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def first_face_normals(F, fn, degen, n):
    """Per vertex, the unit normal of its lowest-numbered non-degenerate face (else 0)."""
    out = np.zeros((n, 3))
    seen = np.zeros(n, dtype=np.bool_)
    for t in range(F.shape[0]):
        if degen[t]:
            continue
        for k in range(3):
            p = F[t, k]
            if not seen[p]:
                seen[p] = True
                out[p, 0] = fn[t, 0]
                out[p, 1] = fn[t, 1]
                out[p, 2] = fn[t, 2]
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def angle_sums(F, angles, fn, degen, n, want_normals):
    """Per-vertex ``Σ a_tp`` (all faces), ``Σ a_tp`` (non-degenerate faces) and,
    if ``want_normals``, ``Σ a_tp n_t`` (the angle / tip normal rules)."""
    total = np.zeros(n)
    valid = np.zeros(n)
    normal_sum = np.zeros((n, 3)) if want_normals else np.zeros((0, 3))
    for t in range(F.shape[0]):
        good = not degen[t]
        for k in range(3):
            p = F[t, k]
            a = angles[t, k]
            total[p] += a
            if good:
                valid[p] += a
                if want_normals:
                    normal_sum[p, 0] += a * fn[t, 0]
                    normal_sum[p, 1] += a * fn[t, 1]
                    normal_sum[p, 2] += a * fn[t, 2]
    return total, valid, normal_sum


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def normalise(vectors, fallback):
    """Unit rows of ``vectors``; a zero row takes ``fallback``'s row (zero stays zero).

    ``fallback`` may have zero rows, then zero rows stay zero; use
    :func:`has_zero_rows` first to build it only when needed."""
    n = vectors.shape[0]
    out = np.empty((n, 3))
    for p in range(n):
        x = vectors[p, 0]
        y = vectors[p, 1]
        z = vectors[p, 2]
        length = math.sqrt(x * x + y * y + z * z)
        if length == 0.0 and fallback.shape[0] > 0:
            x = fallback[p, 0]
            y = fallback[p, 1]
            z = fallback[p, 2]
            length = math.sqrt(x * x + y * y + z * z)
        if length == 0.0:
            length = 1.0
        out[p, 0] = x / length
        out[p, 1] = y / length
        out[p, 2] = z / length
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def has_zero_rows(vectors):
    """True if some row of ``vectors`` (n, 3) is exactly zero."""
    for p in range(vectors.shape[0]):
        if vectors[p, 0] == 0.0 and vectors[p, 1] == 0.0 and vectors[p, 2] == 0.0:
            return True
    return False


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def tangent_frame(nx, ny, nz):
    """Deterministic tangent frame of a unit normal: e1 = (h × n)⁰, e2 = n × e1,
    with h = z unless |n_z| >= 0.9, then h = x."""
    if abs(nz) < 0.9:  # h = (0, 0, 1): h x n = (-ny, nx, 0)
        ax = -ny
        ay = nx
        az = 0.0
    else:  # h = (1, 0, 0): h x n = (0, -nz, ny)
        ax = 0.0
        ay = -nz
        az = ny
    length = math.sqrt(ax * ax + ay * ay + az * az)
    if length > 0.0:
        ax /= length
        ay /= length
        az /= length
    bx = ny * az - nz * ay
    by = nz * ax - nx * az
    bz = nx * ay - ny * ax
    return ax, ay, az, bx, by, bz


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def tangent_frames(vn):
    """(n, 6) rows ``(e1, e2)`` of :func:`tangent_frame` for every vertex normal."""
    n = vn.shape[0]
    out = np.empty((n, 6))
    for p in range(n):
        ax, ay, az, bx, by, bz = tangent_frame(vn[p, 0], vn[p, 1], vn[p, 2])
        out[p, 0] = ax
        out[p, 1] = ay
        out[p, 2] = az
        out[p, 3] = bx
        out[p, 4] = by
        out[p, 5] = bz
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def projected_angle_arguments(V, F, dbl, dots, degen, vn, solid):
    """Arguments ``(y, x)`` (m, 3) of the projected tip angles ``φ' = atan2(y, x)`` (Eqs. 7–8)
    and, if ``solid``, the arguments ``(num, den)`` (m,) of the solid angle of the
    three vertex normals, ``ω_t = 2·atan2(num, den)`` (Eq. 3, van Oosterom–Strackee).

    ``y = |n·N_t|``, ``x = e1·e2 − (n·e1)(n·e2)`` with e1, e2 the edges leaving
    the corner and n the vertex normal. A degenerate face has no plane to
    project from: its arguments are those of its tip angle, so ``φ' = φ`` and it
    adds nothing to the angle deficit.
    """
    m = F.shape[0]
    y = np.empty((m, 3))
    x = np.empty((m, 3))
    num = np.zeros(m if solid else 0)
    den = np.ones(m if solid else 0)
    E = np.empty((3, 3))
    C = np.empty((3, 3))
    for t in range(m):
        d2 = dbl[t]
        if degen[t]:
            for k in range(3):
                y[t, k] = d2
                x[t, k] = dots[t, k]
            continue
        _corner_edges(V, F, t, E)
        nx = E[1, 1] * E[2, 2] - E[1, 2] * E[2, 1]
        ny = E[1, 2] * E[2, 0] - E[1, 0] * E[2, 2]
        nz = E[1, 0] * E[2, 1] - E[1, 1] * E[2, 0]
        for k in range(3):
            p = F[t, k]
            k1 = (k + 1) % 3
            k2 = (k + 2) % 3
            n0 = vn[p, 0]
            n1 = vn[p, 1]
            n2 = vn[p, 2]
            C[k, 0] = n0
            C[k, 1] = n1
            C[k, 2] = n2
            # edges leaving corner k: e1 = E_{k+2}, e2 = -E_{k+1}
            ne1 = n0 * E[k2, 0] + n1 * E[k2, 1] + n2 * E[k2, 2]
            ne2 = -(n0 * E[k1, 0] + n1 * E[k1, 1] + n2 * E[k1, 2])
            y[t, k] = abs(n0 * nx + n1 * ny + n2 * nz)
            x[t, k] = dots[t, k] - ne1 * ne2
        if solid:
            num[t] = (
                C[0, 0] * (C[1, 1] * C[2, 2] - C[1, 2] * C[2, 1])
                + C[0, 1] * (C[1, 2] * C[2, 0] - C[1, 0] * C[2, 2])
                + C[0, 2] * (C[1, 0] * C[2, 1] - C[1, 1] * C[2, 0])
            )
            dd = 1.0
            for i in range(3):
                dd += C[0, i] * C[1, i] + C[1, i] * C[2, i] + C[2, i] * C[0, i]
            den[t] = dd
    return y, x, num, den


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def face_and_vertex_curvatures(
    V, F, dbl, fn, cot, phi, tip, degen, vn, frames, omega, use_tip, area_weighting
):
    """One pass: per-face H_t, G_t = ω_t/A_t, v_t; per-vertex transfer sums of the
    triangular H and G, the barycentric corner means and the cotan Laplacian·n_p;
    v_t in each corner's vertex frame (:func:`tangent_frame`) and its doubled-angle sums."""
    m = F.shape[0]
    n = V.shape[0]
    H = np.zeros(m)
    G = np.zeros(m)
    vdir = np.zeros((m, 3))
    # per-vertex accumulators packed in one row (one cache line per corner):
    # 0 Σw, 1 Σw H_t, 2 Σw G_t, 3 Σw H_tp (barycentric), 4 its Σw, 5 cotan Laplacian·n_p,
    # 6, 7 doubled-angle direction sums
    acc = np.zeros((n, 8))
    dir_c = np.zeros((m, 3))
    dir_s = np.zeros((m, 3))
    E = np.empty((3, 3))
    C = np.empty((3, 3))  # corner normals
    u = np.empty(3)
    w = np.empty(3)
    h = np.empty(3)
    for t in range(m):
        if degen[t]:
            continue
        _corner_edges(V, F, t, E)
        for k in range(3):
            p = F[t, k]
            for i in range(3):
                C[k, i] = vn[p, i]
        d2 = dbl[t]
        inv = 1.0 / d2
        # face frame: u along b - a (= E_2), w = n_t x u
        le = math.sqrt(E[2, 0] ** 2 + E[2, 1] ** 2 + E[2, 2] ** 2)
        for i in range(3):
            u[i] = E[2, i] / le
        w[0] = fn[t, 1] * u[2] - fn[t, 2] * u[1]
        w[1] = fn[t, 2] * u[0] - fn[t, 0] * u[2]
        w[2] = fn[t, 0] * u[1] - fn[t, 1] * u[0]
        s11 = 0.0
        s22 = 0.0
        a12 = 0.0
        a21 = 0.0
        for k in range(3):
            nu = C[k, 0] * u[0] + C[k, 1] * u[1] + C[k, 2] * u[2]
            nw = C[k, 0] * w[0] + C[k, 1] * w[1] + C[k, 2] * w[2]
            eu = E[k, 0] * u[0] + E[k, 1] * u[1] + E[k, 2] * u[2]
            ew = E[k, 0] * w[0] + E[k, 1] * w[1] + E[k, 2] * w[2]
            s11 -= nu * ew
            s22 += nw * eu
            a12 += nu * eu
            a21 -= nw * ew
        s11 *= inv
        s22 *= inv
        s12 = 0.5 * (a12 + a21) * inv
        Ht = 0.5 * (s11 + s22)
        H[t] = Ht
        Gt = omega[t] / (0.5 * d2)
        G[t] = Gt
        # eigenvector of [[s11, s12], [s12, s22]] for the eigenvalue of larger |λ|:
        # (s12, λ − s11) or (λ − s22, s12), whichever is longer (stable); (1, 0) if isotropic
        half = 0.5 * (s11 - s22)
        radius = math.sqrt(half * half + s12 * s12)
        lam = Ht + radius if Ht >= 0.0 else Ht - radius
        ax = s12
        ay = lam - s11
        bx = lam - s22
        by = s12
        na = ax * ax + ay * ay
        nb = bx * bx + by * by
        if nb > na:
            ax = bx
            ay = by
            na = nb
        if na > 0.0:
            scale = 1.0 / math.sqrt(na)
            ct = ax * scale
            st = ay * scale
        else:
            ct = 1.0
            st = 0.0
        for i in range(3):
            vdir[t, i] = ct * u[i] + st * w[i]
        # barycentric: h = sum_j n_j x E_j
        h[0] = 0.0
        h[1] = 0.0
        h[2] = 0.0
        for j in range(3):
            h[0] += C[j, 1] * E[j, 2] - C[j, 2] * E[j, 1]
            h[1] += C[j, 2] * E[j, 0] - C[j, 0] * E[j, 2]
            h[2] += C[j, 0] * E[j, 1] - C[j, 1] * E[j, 0]
        area = 0.5 * d2
        for k in range(3):
            p = F[t, k]
            k1 = (k + 1) % 3
            k2 = (k + 2) % 3
            wt = tip[t, k] if use_tip[p] else phi[t, k]
            if area_weighting:
                wt *= area
            acc[p, 0] += wt
            acc[p, 1] += wt * Ht
            acc[p, 2] += wt * Gt
            nN = (C[k, 0] * fn[t, 0] + C[k, 1] * fn[t, 1] + C[k, 2] * fn[t, 2]) * d2
            if nN != 0.0:
                nh = C[k, 0] * h[0] + C[k, 1] * h[1] + C[k, 2] * h[2]
                acc[p, 3] += wt * (-nh / (2.0 * nN))
                acc[p, 4] += wt
            ne1 = C[k, 0] * E[k1, 0] + C[k, 1] * E[k1, 1] + C[k, 2] * E[k1, 2]
            ne2 = C[k, 0] * E[k2, 0] + C[k, 1] * E[k2, 1] + C[k, 2] * E[k2, 2]
            acc[p, 5] += cot[t, k1] * ne1 - cot[t, k2] * ne2
            c = vdir[t, 0] * frames[p, 0] + vdir[t, 1] * frames[p, 1] + vdir[t, 2] * frames[p, 2]
            sn = vdir[t, 0] * frames[p, 3] + vdir[t, 1] * frames[p, 4] + vdir[t, 2] * frames[p, 5]
            dir_c[t, k] = c
            dir_s[t, k] = sn
            acc[p, 6] += phi[t, k] * (c * c - sn * sn)
            acc[p, 7] += phi[t, k] * 2.0 * c * sn
    return H, G, vdir, acc, dir_c, dir_s


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def vertex_directions(F, dir_c, dir_s, phi, degen, c2, s2, frames):
    """Sign-coherent φ'-weighted sums of the face directions in each vertex frame (Eq. 22).

    ``dir_c``, ``dir_s`` (m, 3): components of v_t in the frame of each corner's
    vertex; ``c2``, ``s2`` (n,): the φ'-weighted doubled-angle sums. Reference:
    their half angle (sign-free). Pass 1 signs each v_t by the reference and
    sums; pass 2 signs each v_t by that sum and sums again. Returns the unit
    vertex directions (n, 3): ``v̂_p/|v̂_p|`` in 3-D, the reference where ``v̂_p = 0``.
    """
    m = F.shape[0]
    n = c2.shape[0]
    rx = np.empty(n)
    ry = np.empty(n)
    for p in range(n):
        # half angle of (c2, s2): direction of (|·| + c2, s2)
        r = math.sqrt(c2[p] * c2[p] + s2[p] * s2[p])
        hx = r + c2[p]
        hy = s2[p]
        h = math.sqrt(hx * hx + hy * hy)
        if h > 0.0:
            rx[p] = hx / h
            ry[p] = hy / h
        elif r > 0.0:  # doubled angle exactly π
            rx[p] = 0.0
            ry[p] = 1.0
        else:
            rx[p] = 1.0
            ry[p] = 0.0
    x = rx.copy()
    y = ry.copy()
    for _ in range(2):
        nx = np.zeros(n)
        ny = np.zeros(n)
        for t in range(m):
            if degen[t]:
                continue
            for k in range(3):
                p = F[t, k]
                c = dir_c[t, k]
                s = dir_s[t, k]
                wt = phi[t, k] if c * x[p] + s * y[p] >= 0.0 else -phi[t, k]
                nx[p] += wt * c
                ny[p] += wt * s
        x = nx
        y = ny
    out = np.empty((n, 3))
    for p in range(n):
        length = math.sqrt(x[p] * x[p] + y[p] * y[p])
        if length > 0.0:
            a = x[p] / length
            b = y[p] / length
        else:
            a = rx[p]
            b = ry[p]
        out[p, 0] = a * frames[p, 0] + b * frames[p, 3]
        out[p, 1] = a * frames[p, 1] + b * frames[p, 4]
        out[p, 2] = a * frames[p, 2] + b * frames[p, 5]
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def dihedral_sums(V, F, fn, degen):
    """Per-vertex ``Σ_{edges pq} |pq| β_pq`` over manifold, consistently oriented edges.

    Half-edge ``h = 3t + k`` runs ``x_{k+1} → x_{k+2}`` of face t. An edge is
    used when each direction occurs exactly once; ``β = atan2((n1 × n2)·e, (n1·n2)|e|)``
    with e the edge as face 1 traverses it (positive on convex edges).
    """
    m = F.shape[0]
    n = V.shape[0]
    start = np.zeros(n + 1, dtype=np.int64)
    for t in range(m):
        for k in range(3):
            start[F[t, (k + 1) % 3] + 1] += 1
    for p in range(n):
        start[p + 1] += start[p]
    fill = start[:-1].copy()
    dest = np.empty(3 * m, dtype=np.int64)
    half = np.empty(3 * m, dtype=np.int64)
    for t in range(m):
        for k in range(3):
            s = F[t, (k + 1) % 3]
            j = fill[s]
            fill[s] += 1
            dest[j] = F[t, (k + 2) % 3]
            half[j] = 3 * t + k
    acc = np.zeros(n)
    for t in range(m):
        if degen[t]:
            continue
        for k in range(3):
            s = F[t, (k + 1) % 3]
            d = F[t, (k + 2) % 3]
            if s >= d:
                continue  # each edge once, from its half-edge s -> d with s < d
            mult = 0
            for j in range(start[s], start[s + 1]):
                if dest[j] == d:
                    mult += 1
            if mult != 1:
                continue
            twin = -1
            count = 0
            for j in range(start[d], start[d + 1]):
                if dest[j] == s:
                    twin = half[j]
                    count += 1
            if count != 1:
                continue  # boundary, non-manifold or inconsistently oriented edge
            t2 = twin // 3
            if degen[t2]:
                continue
            ex = V[d, 0] - V[s, 0]
            ey = V[d, 1] - V[s, 1]
            ez = V[d, 2] - V[s, 2]
            length = math.sqrt(ex * ex + ey * ey + ez * ez)
            cx = fn[t, 1] * fn[t2, 2] - fn[t, 2] * fn[t2, 1]
            cy = fn[t, 2] * fn[t2, 0] - fn[t, 0] * fn[t2, 2]
            cz = fn[t, 0] * fn[t2, 1] - fn[t, 1] * fn[t2, 0]
            cosine = fn[t, 0] * fn[t2, 0] + fn[t, 1] * fn[t2, 1] + fn[t, 2] * fn[t2, 2]
            beta = math.atan2(cx * ex + cy * ey + cz * ez, cosine * length)
            acc[s] += length * beta
            acc[d] += length * beta
    return acc
