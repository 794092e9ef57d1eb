"""Compiled (numba) loops over faces and corners for the curvature engine.

Each kernel is one pass over the faces that gathers the three corners,
computes the per-face quantities and scatters per-corner contributions to the
vertices — the work numpy would spread over dozens of (m, 3, 3) temporaries.
The formulas are those of ``docs/methods.md``; the corner convention is the
one of :mod:`lesioncurv.curvature.geometry` (``E_k = x_{k+2} − x_{k+1}``,
edges leaving corner k: ``E_{k+2}`` and ``−E_{k+1}``).

Serial and parallel paths share one loop body per pass, ``_<pass>_range(...,
lo, hi, ...)``, which handles the faces ``lo:hi`` and scatters into a packed
per-vertex accumulator ``acc`` (n, channels). The serial kernel runs it once
over all faces. The ``*_parallel`` kernel (``parallel=True``) splits the faces
into ``chunks`` contiguous ranges, runs them under ``prange`` with one private
accumulator per chunk (a scatter into a shared array would race) and sums the
chunks per vertex afterwards. A vertex whose faces all lie in one chunk gets
bit-identical sums; for the others the sum is reassociated (≈ 1 ulp per sum,
amplified where a result cancels, e.g. the angle deficit; docs/methods.md).
Per-face outputs are written by their own face only. All kernels are
``cache=True``; the parallel ones are used only when
``geometry.PARALLEL_MIN_FACES`` is set (opt-in).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# Floating-point licences: fused multiply-add and reciprocal multiplication
# only (no "no-NaN"/"no-inf"/"no-signed-zero" assumptions, no reassociation),
# so results move by an ulp at most and NaN/inf semantics are kept.
_FAST = {"contract", "arcp"}

# normal-rule codes for face_basics
RULE_ANGLE = 0
RULE_AREA = 1
RULE_MAX = 2


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _chunk_bounds(m, chunks, c):
    """Faces ``lo:hi`` of chunk ``c`` of ``chunks`` near-equal contiguous ranges of ``m``."""
    return (m * c) // chunks, (m * (c + 1)) // chunks


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def sum_parts(parts):
    """Per-vertex sum over the chunk axis of ``parts`` (chunks, n, c), in chunk order, into
    ``parts[0]`` (returned; no fresh array to page in).

    Chunk 0 comes first, so a vertex touched by one chunk only keeps its exact sum."""
    chunks, n, channels = parts.shape
    for p in prange(n):
        for j in range(channels):
            s = parts[0, p, j]
            for c in range(1, chunks):
                s += parts[c, p, j]
            parts[0, p, j] = s
    return parts[0]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _corner_edges(V, F, t, E):
    """Fill E[k] = x_{k+2} − x_{k+1} for face t."""
    for k in range(3):
        a = F[t, (k + 2) % 3]
        b = F[t, (k + 1) % 3]
        for i in range(3):
            E[k, i] = V[a, i] - V[b, i]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _face_basics_range(V, F, tol, rule, lo, hi, dbl, dots, fn, degen, acc):
    """Faces lo:hi of :func:`face_basics`; scatters into ``acc`` (n, 2) A_p/3 and mixed area,
    or (n, 5) with the vertex-normal sum of the ``"area"`` and ``"max"`` rules."""
    N = np.empty(3)
    sq = np.empty(3)
    cot = np.empty(3)
    E = np.empty((3, 3))
    for t in range(lo, hi):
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
            acc[F[t, k], 0] += d2 / 6.0
        if bad:
            for i in range(3):
                fn[t, i] = 0.0
            continue
        area = 0.5 * d2
        inv = 1.0 / d2
        for i in range(3):
            fn[t, i] = N[i] * inv
        obtuse = False
        for k in range(3):
            cot[k] = dots[t, k] * inv
            if dots[t, k] < 0.0:
                obtuse = True
        for k in range(3):
            p = F[t, k]
            k1 = (k + 1) % 3
            k2 = (k + 2) % 3
            if obtuse:
                acc[p, 1] += (0.5 if dots[t, k] < 0.0 else 0.25) * area
            else:
                acc[p, 1] += (sq[k2] * cot[k2] + sq[k1] * cot[k1]) / 8.0
            if rule == RULE_AREA:
                w = 1.0
            elif rule == RULE_MAX:
                w = 1.0 / (sq[k1] * sq[k2])
            else:
                continue
            for i in range(3):
                acc[p, 2 + i] += w * N[i]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _split_basics(acc):
    normal_sum = acc[:, 2:].copy() if acc.shape[1] > 2 else np.zeros((acc.shape[0], 3))
    return acc[:, 0].copy(), acc[:, 1].copy(), normal_sum


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def face_basics(V, F, tol, rule):
    """Per-face doubled areas, corner dot products, unit normals, degeneracy; per-vertex
    A_p/3, mixed Voronoi areas and (``"area"``, ``"max"`` rules) the vertex-normal sums.

    Tip angles are ``atan2(2A_t, dots)``, evaluated afterwards by numpy's SIMD
    ``arctan2``; cotangents are ``dots/(2A_t)``, recomputed where needed instead
    of stored (one (m, 3) array less to allocate and page in)."""
    m = F.shape[0]
    dbl = np.empty(m)
    dots = np.empty((m, 3))
    fn = np.empty((m, 3))
    degen = np.empty(m, dtype=np.bool_)
    acc = np.zeros((V.shape[0], 2 if rule == RULE_ANGLE else 5))
    _face_basics_range(V, F, tol, rule, 0, m, dbl, dots, fn, degen, acc)
    return (dbl, dots, fn, degen) + _split_basics(acc)


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def face_basics_parallel(V, F, tol, rule, chunks):
    """:func:`face_basics` over ``chunks`` face ranges in parallel."""
    m = F.shape[0]
    dbl = np.empty(m)
    dots = np.empty((m, 3))
    fn = np.empty((m, 3))
    degen = np.empty(m, dtype=np.bool_)
    parts = np.zeros((chunks, V.shape[0], 2 if rule == RULE_ANGLE else 5))
    for c in prange(chunks):
        lo, hi = _chunk_bounds(m, chunks, c)
        _face_basics_range(V, F, tol, rule, lo, hi, dbl, dots, fn, degen, parts[c])
    return (dbl, dots, fn, degen) + _split_basics(sum_parts(parts))


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _angle_normals_range(F, angles, fn, degen, lo, hi, acc):
    """Faces lo:hi: add ``a_tp n_t`` of the non-degenerate faces to ``acc`` (n, 3)."""
    for t in range(lo, hi):
        if degen[t]:
            continue
        for k in range(3):
            p = F[t, k]
            a = angles[t, k]
            acc[p, 0] += a * fn[t, 0]
            acc[p, 1] += a * fn[t, 1]
            acc[p, 2] += a * fn[t, 2]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def add_angle_normals(F, angles, fn, degen, normal_sum):
    """Add ``a_tp n_t`` of the non-degenerate faces to ``normal_sum`` (n, 3) in place."""
    _angle_normals_range(F, angles, fn, degen, 0, F.shape[0], normal_sum)


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def add_angle_normals_parallel(F, angles, fn, degen, parts):
    """:func:`add_angle_normals` into per-chunk sums ``parts`` (chunks, n, 3), in place;
    the caller sums them with :func:`sum_parts` after the last block of faces."""
    m = F.shape[0]
    chunks = parts.shape[0]
    for c in prange(chunks):
        lo, hi = _chunk_bounds(m, chunks, c)
        _angle_normals_range(F, angles, fn, degen, lo, hi, parts[c])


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
def _angle_sums_range(F, angles, fn, degen, lo, hi, want_normals, acc):
    """Faces lo:hi of :func:`add_angle_sums` into ``acc`` (n, 2) or, with normals, (n, 5)."""
    for t in range(lo, hi):
        good = not degen[t]
        for k in range(3):
            p = F[t, k]
            a = angles[t, k]
            acc[p, 0] += a
            if good:
                acc[p, 1] += a
                if want_normals:
                    acc[p, 2] += a * fn[t, 0]
                    acc[p, 3] += a * fn[t, 1]
                    acc[p, 4] += a * fn[t, 2]


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def split_angle_sums(acc):
    """Columns of an angle-sum accumulator (n, 2) or (n, 5): ``Σ a_tp`` (all faces),
    ``Σ a_tp`` (non-degenerate faces), ``Σ a_tp n_t`` ((0, 3) if not accumulated)."""
    normal_sum = acc[:, 2:].copy() if acc.shape[1] > 2 else np.zeros((0, 3))
    return acc[:, 0].copy(), acc[:, 1].copy(), normal_sum


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def add_angle_sums(F, angles, fn, degen, lo, hi, acc):
    """Add the angle sums of faces lo:hi to ``acc`` (n, 2), or (n, 5) with the
    ``Σ a_tp n_t`` of the angle / tip normal rules, in place (see :func:`split_angle_sums`)."""
    _angle_sums_range(F, angles, fn, degen, lo, hi, acc.shape[1] > 2, acc)


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def add_angle_sums_parallel(F, angles, fn, degen, lo, hi, parts):
    """:func:`add_angle_sums` into per-chunk sums ``parts`` (chunks, n, 2 or 5), in place."""
    chunks = parts.shape[0]
    want_normals = parts.shape[2] > 2
    for c in prange(chunks):
        a, b = _chunk_bounds(hi - lo, chunks, c)
        _angle_sums_range(F, angles, fn, degen, lo + a, lo + b, want_normals, parts[c])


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
def _projected_angle_arguments_range(V, F, dbl, dots, degen, vn, solid, lo, hi, y, x, num, den):
    """Faces lo:hi of :func:`projected_angle_arguments`."""
    E = np.empty((3, 3))
    C = np.empty((3, 3))
    for t in range(lo, hi):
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
    _projected_angle_arguments_range(V, F, dbl, dots, degen, vn, solid, 0, m, y, x, num, den)
    return y, x, num, den


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def projected_angle_arguments_parallel(V, F, dbl, dots, degen, vn, solid, chunks):
    """:func:`projected_angle_arguments` over ``chunks`` face ranges in parallel."""
    m = F.shape[0]
    y = np.empty((m, 3))
    x = np.empty((m, 3))
    num = np.zeros(m if solid else 0)
    den = np.ones(m if solid else 0)
    for c in prange(chunks):
        lo, hi = _chunk_bounds(m, chunks, c)
        _projected_angle_arguments_range(V, F, dbl, dots, degen, vn, solid, lo, hi, y, x, num, den)
    return y, x, num, den


# channels of the packed per-vertex accumulator of face_and_vertex_curvatures
# (one cache line per corner): 0 Σw, 1 Σw H_t, 2 Σw G_t, 3 Σw H_tp (barycentric),
# 4 its Σw, 5 cotan Laplacian·n_p, 6, 7 doubled-angle direction sums
_CURVATURE_CHANNELS = 8


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _curvatures_range(
    V,
    F,
    dbl,
    fn,
    dots,
    phi,
    tip,
    degen,
    vn,
    frames,
    omega,
    use_tip,
    area_weighting,
    want_face_values,
    lo,
    hi,
    H,
    G,
    vdir,
    acc,
):
    """Faces lo:hi of :func:`face_and_vertex_curvatures` (H, G written if
    ``want_face_values``)."""
    E = np.empty((3, 3))
    C = np.empty((3, 3))  # corner normals
    u = np.empty(3)
    w = np.empty(3)
    h = np.empty(3)
    for t in range(lo, hi):
        if degen[t]:
            if want_face_values:
                H[t] = 0.0
                G[t] = 0.0
            for i in range(3):
                vdir[t, i] = 0.0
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
        Gt = omega[t] / (0.5 * d2)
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
        vx = ct * u[0] + st * w[0]
        vy = ct * u[1] + st * w[1]
        vz = ct * u[2] + st * w[2]
        vdir[t, 0] = vx
        vdir[t, 1] = vy
        vdir[t, 2] = vz
        if want_face_values:
            H[t] = Ht
            G[t] = Gt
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
            # cot φ = dots·(1/2A_t), bit-identical to face_basics' cotangent
            acc[p, 5] += (dots[t, k1] * inv) * ne1 - (dots[t, k2] * inv) * ne2
            # v_t in the vertex frame; vertex_directions recomputes the same two dot
            # products from the stored v_t (cheaper than storing six numbers per face)
            c = vx * frames[p, 0] + vy * frames[p, 1] + vz * frames[p, 2]
            sn = vx * frames[p, 3] + vy * frames[p, 4] + vz * frames[p, 5]
            acc[p, 6] += phi[t, k] * (c * c - sn * sn)
            acc[p, 7] += phi[t, k] * 2.0 * c * sn


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def face_and_vertex_curvatures(
    V, F, dbl, fn, dots, phi, tip, degen, vn, frames, omega, use_tip, area_weighting,
    want_face_values,
):  # fmt: skip
    """One pass: per-face H_t, G_t = ω_t/A_t, v_t; per-vertex transfer sums of the
    triangular H and G, the barycentric corner means and the cotan Laplacian·n_p;
    the doubled-angle sums of v_t in each corner's vertex frame (:func:`tangent_frame`)
    (``acc`` (n, 8), channels as in ``_CURVATURE_CHANNELS``). The per-face H_t and
    G_t arrays are filled only if ``want_face_values`` (else empty: the per-vertex
    transfer does not need them stored); v_t (m, 3) always (the directions need it)."""
    m = F.shape[0]
    mf = m if want_face_values else 0
    H = np.empty(mf)
    G = np.empty(mf)
    vdir = np.empty((m, 3))
    acc = np.zeros((V.shape[0], _CURVATURE_CHANNELS))
    _curvatures_range(
        V, F, dbl, fn, dots, phi, tip, degen, vn, frames, omega, use_tip, area_weighting,
        want_face_values, 0, m, H, G, vdir, acc,
    )  # fmt: skip
    return H, G, vdir, acc


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def face_and_vertex_curvatures_parallel(
    V, F, dbl, fn, dots, phi, tip, degen, vn, frames, omega, use_tip, area_weighting,
    want_face_values, chunks,
):  # fmt: skip
    """:func:`face_and_vertex_curvatures` over ``chunks`` face ranges in parallel."""
    m = F.shape[0]
    mf = m if want_face_values else 0
    H = np.empty(mf)
    G = np.empty(mf)
    vdir = np.empty((m, 3))
    parts = np.zeros((chunks, V.shape[0], _CURVATURE_CHANNELS))
    for c in prange(chunks):
        lo, hi = _chunk_bounds(m, chunks, c)
        _curvatures_range(
            V, F, dbl, fn, dots, phi, tip, degen, vn, frames, omega, use_tip, area_weighting,
            want_face_values, lo, hi, H, G, vdir, parts[c],
        )  # fmt: skip
    return H, G, vdir, sum_parts(parts)


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _half_angle(c2, s2):
    """Unit (x, y) at half the angle of (c2, s2): the direction of (|·| + c2, s2) (sign-free
    reference of the doubled-angle sum); (0, 1) if that angle is exactly π, (1, 0) at zero."""
    r = math.sqrt(c2 * c2 + s2 * s2)
    hx = r + c2
    hy = s2
    h = math.sqrt(hx * hx + hy * hy)
    if h > 0.0:
        return hx / h, hy / h
    if r > 0.0:  # doubled angle exactly π
        return 0.0, 1.0
    return 1.0, 0.0


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _signed_direction_sums_range(F, vdir, frames, phi, degen, ref, lo, hi, acc):
    """Faces lo:hi: add ``±φ' v_t`` (sign of ``v_t·ref_p``) to ``acc`` (n, 2) in vertex frames."""
    for t in range(lo, hi):
        if degen[t]:
            continue
        vx = vdir[t, 0]
        vy = vdir[t, 1]
        vz = vdir[t, 2]
        for k in range(3):
            p = F[t, k]
            # the same expressions as in _curvatures_range, so the same bits
            c = vx * frames[p, 0] + vy * frames[p, 1] + vz * frames[p, 2]
            s = vx * frames[p, 3] + vy * frames[p, 4] + vz * frames[p, 5]
            wt = phi[t, k] if c * ref[p, 0] + s * ref[p, 1] >= 0.0 else -phi[t, k]
            acc[p, 0] += wt * c
            acc[p, 1] += wt * s


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _direction_reference(c2, s2):
    n = c2.shape[0]
    ref = np.empty((n, 2))
    for p in range(n):
        ref[p, 0], ref[p, 1] = _half_angle(c2[p], s2[p])
    return ref


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _unit_vertex_directions(total, ref, frames):
    """``total`` (n, 2) in vertex frames → unit 3-D directions; ``ref`` where ``total = 0``."""
    n = total.shape[0]
    out = np.empty((n, 3))
    for p in range(n):
        length = math.sqrt(total[p, 0] * total[p, 0] + total[p, 1] * total[p, 1])
        if length > 0.0:
            a = total[p, 0] / length
            b = total[p, 1] / length
        else:
            a = ref[p, 0]
            b = ref[p, 1]
        out[p, 0] = a * frames[p, 0] + b * frames[p, 3]
        out[p, 1] = a * frames[p, 1] + b * frames[p, 4]
        out[p, 2] = a * frames[p, 2] + b * frames[p, 5]
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def vertex_directions(F, vdir, phi, degen, c2, s2, frames):
    """Sign-coherent φ'-weighted sums of the face directions in each vertex frame (Eq. 22).

    ``vdir`` (m, 3): the face directions v_t, taken into the frame of each corner's
    vertex (``frames``, (n, 6)); ``c2``, ``s2`` (n,): the φ'-weighted doubled-angle sums. Reference:
    their half angle (sign-free). Pass 1 signs each v_t by the reference and
    sums; pass 2 signs each v_t by that sum and sums again. Returns the unit
    vertex directions (n, 3): ``v̂_p/|v̂_p|`` in 3-D, the reference where ``v̂_p = 0``.
    """
    m = F.shape[0]
    ref = _direction_reference(c2, s2)
    signs = ref
    for _ in range(2):
        total = np.zeros((c2.shape[0], 2))
        _signed_direction_sums_range(F, vdir, frames, phi, degen, signs, 0, m, total)
        signs = total
    return _unit_vertex_directions(signs, ref, frames)


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def vertex_directions_parallel(F, vdir, phi, degen, c2, s2, frames, chunks):
    """:func:`vertex_directions` with the two face passes over ``chunks`` ranges in parallel."""
    m = F.shape[0]
    ref = _direction_reference(c2, s2)
    signs = ref
    for _ in range(2):
        parts = np.zeros((chunks, c2.shape[0], 2))
        for c in prange(chunks):
            lo, hi = _chunk_bounds(m, chunks, c)
            _signed_direction_sums_range(F, vdir, frames, phi, degen, signs, lo, hi, parts[c])
        signs = sum_parts(parts)
    return _unit_vertex_directions(signs, ref, frames)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def half_edge_adjacency(F, start, dest, half):
    """Group the half-edges by source vertex (counting sort, stable in half-edge order).

    Half-edge ``h = 3t + k`` runs ``x_{k+1} → x_{k+2}`` of face t. Fills
    ``start`` (n + 1,, zeros on entry): the half-edges leaving vertex s are
    ``start[s]:start[s + 1]``; ``dest`` (3m,): their end vertices; ``half``
    (3m,): their indices h. The caller picks the integer type of ``dest`` and
    ``half`` (int32 halves the memory of the largest arrays of the pass)."""
    m = F.shape[0]
    n = start.shape[0] - 1
    for t in range(m):
        for k in range(3):
            start[F[t, (k + 1) % 3] + 1] += 1
    for p in range(n):
        start[p + 1] += start[p]
    fill = start[:-1].copy()
    for t in range(m):
        for k in range(3):
            s = F[t, (k + 1) % 3]
            j = fill[s]
            fill[s] += 1
            dest[j] = F[t, (k + 2) % 3]
            half[j] = 3 * t + k


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _dihedral_arguments_range(V, F, fn, degen, start, dest, half, lo, hi, offset, y, x):
    """Faces lo:hi of :func:`dihedral_arguments`; half-edge h is stored at ``h − 3·offset``."""
    for t in range(lo, hi):
        for k in range(3):
            h = 3 * (t - offset) + k
            # unused half-edge: atan2(0, 1) = 0, it adds nothing
            y[h] = 0.0
            x[h] = 1.0
            if degen[t]:
                continue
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
            y[h] = cx * ex + cy * ey + cz * ez
            x[h] = cosine * length


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def dihedral_arguments(V, F, fn, degen, start, dest, half, lo, hi):
    """Arguments ``(y, x)`` (3·(hi − lo),) of the dihedral angles ``β = atan2(y, x)`` of the
    half-edges of faces lo:hi.

    An edge is used when each direction occurs exactly once; it is stored at
    its half-edge s → d with s < d: ``y = (n1 × n2)·e``, ``x = (n1·n2)|e|``,
    e the edge as face 1 traverses it (β > 0 on convex edges). Every other
    half-edge gets ``(0, 1)``, i.e. β = 0. ``β`` is evaluated by numpy's SIMD
    ``arctan2`` (≈ 7× a scalar ``math.atan2`` loop here)."""
    y = np.empty(3 * (hi - lo))
    x = np.empty(3 * (hi - lo))
    _dihedral_arguments_range(V, F, fn, degen, start, dest, half, lo, hi, lo, y, x)
    return y, x


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def dihedral_arguments_parallel(V, F, fn, degen, start, dest, half, lo, hi, chunks):
    """:func:`dihedral_arguments` over ``chunks`` face ranges in parallel."""
    y = np.empty(3 * (hi - lo))
    x = np.empty(3 * (hi - lo))
    for c in prange(chunks):
        a, b = _chunk_bounds(hi - lo, chunks, c)
        _dihedral_arguments_range(V, F, fn, degen, start, dest, half, lo + a, lo + b, lo, y, x)
    return y, x


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _dihedral_sums_range(V, F, degen, beta, lo, hi, offset, acc):
    """Faces lo:hi: add ``|pq| β_pq`` of each half-edge s → d with s < d to both ends
    (β of half-edge h at ``h − 3·offset``)."""
    for t in range(lo, hi):
        if degen[t]:
            continue
        for k in range(3):
            s = F[t, (k + 1) % 3]
            d = F[t, (k + 2) % 3]
            if s >= d:
                continue
            ex = V[d, 0] - V[s, 0]
            ey = V[d, 1] - V[s, 1]
            ez = V[d, 2] - V[s, 2]
            # an unused edge has β = 0 and adds +0.0, which leaves every sum unchanged
            value = math.sqrt(ex * ex + ey * ey + ez * ez) * beta[3 * (t - offset) + k]
            acc[s, 0] += value
            acc[d, 0] += value


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def add_dihedral_sums(V, F, degen, beta, lo, hi, acc):
    """Add ``Σ |pq| β_pq`` of the faces lo:hi to ``acc`` (n, 1) in place (``beta`` from
    :func:`dihedral_arguments` of the same faces)."""
    _dihedral_sums_range(V, F, degen, beta, lo, hi, lo, acc)


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def add_dihedral_sums_parallel(V, F, degen, beta, lo, hi, parts):
    """:func:`add_dihedral_sums` into per-chunk sums ``parts`` (chunks, n, 1), in place."""
    chunks = parts.shape[0]
    for c in prange(chunks):
        a, b = _chunk_bounds(hi - lo, chunks, c)
        _dihedral_sums_range(V, F, degen, beta, lo + a, lo + b, lo, parts[c])


# no fastmath: the same roundings as numpy's ``H * H - G`` (no FMA) and ``np.maximum``
@njit(cache=True, error_model="numpy")
def principal_from_mean_gaussian(H, G):
    """``(k1, k2) = H ± sqrt(max(H² − G, 0))`` (Eq. 20) in one pass, bit-identical to
    :func:`lesioncurv.curvature.derived.principal_curvatures` (which takes six numpy
    passes and as many temporaries); NaN propagates as in ``np.maximum``."""
    n = H.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    for p in range(n):
        h = H[p]
        d = h * h - G[p]
        if not (d >= 0.0 or d != d):  # np.maximum(d, 0.0): d unless d < 0.0
            d = 0.0
        root = math.sqrt(d)
        k1[p] = h + root
        k2[p] = h - root
    return k1, k2
