"""Compiled (numba) loops of the curvature engine.

Two kinds of pass:

- *face passes* run over a range ``lo:hi`` of faces, gather the three
  corners, compute the per-face quantities and scatter per-corner
  contributions into a packed per-vertex accumulator ``acc`` (n, channels);
- *vertex passes* run over the vertices and gather each vertex's corners
  through the corner adjacency of :func:`lesioncurv.mesh.sort_corners_into`
  (a counting sort, stable in face order), so each vertex writes only its own
  outputs and its corners are visited in the same order as a face pass would
  scatter them.

The formulas are those of ``docs/methods.md``; the corner convention is the
one of :mod:`lesioncurv.curvature.geometry` (``E_k = x_{k+2} − x_{k+1}``, the
edges leaving corner k are ``E_{k+2}`` and ``−E_{k+1}``).

Every large array is allocated by the caller with numpy and passed in: numpy
advises transparent huge pages for large allocations and numba's allocator
does not, and first-touch page faults of freshly mapped memory were a third of
the engine's time at 1M faces (docs/methods.md, "Implementation and speed").
The kernels allocate only a few scalars' worth of scratch. Arctangents are
left to numpy's SIMD ``arctan2`` between passes (2.5 ns per value against
18 ns for ``math.atan2`` in a loop here), in cache-sized blocks of faces.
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

# columns of the geometry accumulator filled by face_basics and scatter_angles
GEOMETRY_CHANNELS = 7  # 0 A_p/3, 1 mixed area, 2 Σφ, 3 Σφ (non-degenerate), 4–6 normal sum

# columns of the curvature accumulator of face_and_vertex_curvatures
# 0 Σw, 1 Σw H_t, 2 Σw G_t, 3 Σw H_tp (barycentric), 4 its Σw, 5 cotan Laplacian·n_p
CURVATURE_CHANNELS = 6


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
def _face_edges(V, i0, i1, i2):
    """The edges ``E_k = x_{k+2} − x_{k+1}`` of the face (i0, i1, i2), as nine scalars
    ``e0x, e0y, e0z, e1x, …, e2z``."""
    return (
        V[i2, 0] - V[i1, 0],
        V[i2, 1] - V[i1, 1],
        V[i2, 2] - V[i1, 2],
        V[i0, 0] - V[i2, 0],
        V[i0, 1] - V[i2, 1],
        V[i0, 2] - V[i2, 2],
        V[i1, 0] - V[i0, 0],
        V[i1, 1] - V[i0, 1],
        V[i1, 2] - V[i0, 2],
    )


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
def _face_dots(e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z):
    """The dot product of the two edges leaving each corner, ``E_{k+2}·(−E_{k+1})``
    (``2A_t·cot φ_tp``), for k = 0, 1, 2.

    ``0.0 − x`` turns −0.0 into +0.0: a zero-length edge gives angle 0, not π."""
    return (
        0.0 - (e1x * e2x + e1y * e2y + e1z * e2z),
        0.0 - (e2x * e0x + e2y * e0y + e2z * e0z),
        0.0 - (e0x * e1x + e0y * e1y + e0z * e1z),
    )


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
def _three_rows(A, i0, i1, i2):
    """Rows i0, i1, i2 of an (n, 3) array as nine scalars."""
    return (
        A[i0, 0], A[i0, 1], A[i0, 2], A[i1, 0], A[i1, 1], A[i1, 2], A[i2, 0], A[i2, 1], A[i2, 2]
    )  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def face_basics(V, F, tol, rule, lo, hi, dbl, fn, degen, areas, dots, acc):
    """Faces lo:hi: doubled areas ``dbl``, unit normals ``fn``, degeneracy ``degen`` (written
    at ``t``), corner dot products ``dots`` (written at ``t − lo``: a block buffer); adds
    A_p/3 and the mixed Voronoi area to ``acc`` columns 0–1 and, for the ``"area"`` and
    ``"max"`` rules, the vertex-normal sum to columns 4–6.

    Tip angles are ``atan2(2A_t, dots)``, evaluated by the caller with numpy from
    ``areas`` (written at ``t − lo``: ``2A_t`` in each corner's column, so that
    ``arctan2`` runs on two (B, 3) blocks without broadcasting) and ``dots``."""
    for t in range(lo, hi):
        b = t - lo
        i0 = F[t, 0]
        i1 = F[t, 1]
        i2 = F[t, 2]
        e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z = _face_edges(V, i0, i1, i2)
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        d2 = math.sqrt(nx * nx + ny * ny + nz * nz)
        dbl[t] = d2
        areas[b, 0] = d2
        areas[b, 1] = d2
        areas[b, 2] = d2
        sq0 = e0x * e0x + e0y * e0y + e0z * e0z
        sq1 = e1x * e1x + e1y * e1y + e1z * e1z
        sq2 = e2x * e2x + e2y * e2y + e2z * e2z
        longest = max(max(max(0.0, sq0), sq1), sq2)
        dot0, dot1, dot2 = _face_dots(e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z)
        dots[b, 0] = dot0
        dots[b, 1] = dot1
        dots[b, 2] = dot2
        bad = d2 <= tol * longest
        degen[t] = bad
        acc[i0, 0] += d2 / 6.0
        acc[i1, 0] += d2 / 6.0
        acc[i2, 0] += d2 / 6.0
        if bad:
            fn[t, 0] = 0.0
            fn[t, 1] = 0.0
            fn[t, 2] = 0.0
            continue
        area = 0.5 * d2
        inv = 1.0 / d2
        fn[t, 0] = nx * inv
        fn[t, 1] = ny * inv
        fn[t, 2] = nz * inv
        cot0 = dot0 * inv
        cot1 = dot1 * inv
        cot2 = dot2 * inv
        if dot0 < 0.0 or dot1 < 0.0 or dot2 < 0.0:  # obtuse: A_t/2 at the obtuse corner
            acc[i0, 1] += (0.5 if dot0 < 0.0 else 0.25) * area
            acc[i1, 1] += (0.5 if dot1 < 0.0 else 0.25) * area
            acc[i2, 1] += (0.5 if dot2 < 0.0 else 0.25) * area
        else:  # Voronoi part: (|pq|² cot ∠r + |pr|² cot ∠q)/8
            acc[i0, 1] += (sq2 * cot2 + sq1 * cot1) / 8.0
            acc[i1, 1] += (sq0 * cot0 + sq2 * cot2) / 8.0
            acc[i2, 1] += (sq1 * cot1 + sq0 * cot0) / 8.0
        if rule == RULE_AREA or rule == RULE_MAX:
            w0 = 1.0 if rule == RULE_AREA else 1.0 / (sq1 * sq2)
            w1 = 1.0 if rule == RULE_AREA else 1.0 / (sq2 * sq0)
            w2 = 1.0 if rule == RULE_AREA else 1.0 / (sq0 * sq1)
            acc[i0, 4] += w0 * nx
            acc[i0, 5] += w0 * ny
            acc[i0, 6] += w0 * nz
            acc[i1, 4] += w1 * nx
            acc[i1, 5] += w1 * ny
            acc[i1, 6] += w1 * nz
            acc[i2, 4] += w2 * nx
            acc[i2, 5] += w2 * ny
            acc[i2, 6] += w2 * nz


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def scatter_angles(F, angles, first, fn, degen, lo, hi, total, kept, normal, acc):
    """Faces lo:hi, angles ``a_tp`` at row ``t − first`` of ``angles`` (``first = lo``: a
    block buffer; 0: the whole mesh's): add ``Σ a_tp`` to ``acc`` column ``total``, the
    same over the non-degenerate faces to column ``kept`` and ``Σ a_tp n_t`` over them to
    columns ``normal`` to ``normal + 2``; a negative column is not written.

    One kernel for the three scatters after numpy's ``arctan2`` (tip sums and first
    normals, refined normal sums, projected angle sums): one compile instead of three.
    """
    # loads first, then the scatters (a store into ``acc`` could alias ``angles`` or ``fn``)
    for t in range(lo, hi):
        good = not degen[t]
        nx = fn[t, 0]
        ny = fn[t, 1]
        nz = fn[t, 2]
        for k in range(3):
            p = F[t, k]
            a = angles[t - first, k]
            if total >= 0:
                acc[p, total] += a
            if good:
                if kept >= 0:
                    acc[p, kept] += a
                if normal >= 0:
                    acc[p, normal] += a * nx
                    acc[p, normal + 1] += a * ny
                    acc[p, normal + 2] += a * nz


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def corner_dots(V, F):
    """(m, 3) dot product of the two edges leaving each corner (the same bits as
    :func:`face_basics`)."""
    m = F.shape[0]
    out = np.empty((m, 3))
    for t in range(m):
        e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z = _face_edges(V, F[t, 0], F[t, 1], F[t, 2])
        out[t, 0], out[t, 1], out[t, 2] = _face_dots(e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z)
    return out


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def normalise(vectors, fallback, lo, hi, out):
    """Write the unit rows lo:hi of ``vectors`` (n, 3) to ``out``; a zero row takes
    ``fallback``'s row (zero stays zero). Return whether some row lo:hi of ``vectors``
    has length zero.

    ``fallback`` may have no rows (or zero rows): then zero rows stay zero, and
    the caller builds a fallback and normalises again only when one was found
    (rare: faces that cancel, or no face)."""
    found_zero = False
    for p in range(lo, hi):
        x = vectors[p, 0]
        y = vectors[p, 1]
        z = vectors[p, 2]
        length = math.sqrt(x * x + y * y + z * z)
        if length == 0.0:
            found_zero = True
            if fallback.shape[0] > 0:
                x = fallback[p, 0]
                y = fallback[p, 1]
                z = fallback[p, 2]
                length = math.sqrt(x * x + y * y + z * z)
        if length == 0.0:
            length = 1.0
        out[p, 0] = x / length
        out[p, 1] = y / length
        out[p, 2] = z / length
    return found_zero


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def projected_angle_arguments(V, F, dbl, degen, vn, lo, hi, solid, y, x, num, den):
    """Faces lo:hi (outputs at ``t − lo``): arguments ``(y, x)`` of the projected tip angles
    ``φ' = atan2(y, x)`` (Eqs. 7–8) and, if ``solid``, ``(num, den)`` of the solid angle
    of the three vertex normals, ``ω_t = 2·atan2(num, den)`` (Eq. 3, van Oosterom–Strackee).

    ``y = |n·N_t|``, ``x = e1·e2 − (n·e1)(n·e2)`` with e1, e2 the edges leaving
    the corner and n the vertex normal. A degenerate face has no plane to
    project from: its arguments are those of its tip angle, so ``φ' = φ`` and it
    adds nothing to the angle deficit (its ``(num, den)`` are ``(0, 1)``).
    """
    for t in range(lo, hi):
        b = t - lo
        i0 = F[t, 0]
        i1 = F[t, 1]
        i2 = F[t, 2]
        e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z = _face_edges(V, i0, i1, i2)
        d0, d1, d2 = _face_dots(e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z)
        if degen[t]:
            y[b, 0] = dbl[t]
            y[b, 1] = dbl[t]
            y[b, 2] = dbl[t]
            x[b, 0] = d0
            x[b, 1] = d1
            x[b, 2] = d2
            if solid:
                num[b] = 0.0
                den[b] = 1.0
            continue
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        c0x, c0y, c0z, c1x, c1y, c1z, c2x, c2y, c2z = _three_rows(vn, i0, i1, i2)
        # corner k: edges leaving it e1 = E_{k+2}, e2 = −E_{k+1}
        y[b, 0], x[b, 0] = _projected_corner(
            c0x, c0y, c0z, e2x, e2y, e2z, e1x, e1y, e1z, d0, nx, ny, nz
        )
        y[b, 1], x[b, 1] = _projected_corner(
            c1x, c1y, c1z, e0x, e0y, e0z, e2x, e2y, e2z, d1, nx, ny, nz
        )
        y[b, 2], x[b, 2] = _projected_corner(
            c2x, c2y, c2z, e1x, e1y, e1z, e0x, e0y, e0z, d2, nx, ny, nz
        )
        if solid:
            num[b] = (
                c0x * (c1y * c2z - c1z * c2y)
                + c0y * (c1z * c2x - c1x * c2z)
                + c0z * (c1x * c2y - c1y * c2x)
            )
            dd = 1.0
            dd += c0x * c1x + c1x * c2x + c2x * c0x
            dd += c0y * c1y + c1y * c2y + c2y * c0y
            dd += c0z * c1z + c1z * c2z + c2z * c0z
            den[b] = dd


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
def _projected_corner(n0, n1, n2, ax, ay, az, bx, by, bz, dot, nx, ny, nz):
    """``(y, x)`` of one corner's projected tip angle: normal n, edges leaving it
    a = E_{k+2} and −b = −E_{k+1}, corner dot product ``dot``, face cross product N."""
    ne1 = n0 * ax + n1 * ay + n2 * az
    ne2 = -(n0 * bx + n1 * by + n2 * bz)
    return abs(n0 * nx + n1 * ny + n2 * nz), dot - ne1 * ne2


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
def _transfer_corner(
    acc, p, use_tip, projected, dot, cx, cy, cz, dot_a, ax, ay, az, dot_b, bx, by, bz,
    d2, inv, area, area_weighting, Ht, Gt, fx, fy, fz, hx, hy, hz,
):  # fmt: skip
    """Add one corner's transfer terms to vertex p (normal c): its weight φ'_tp (or the tip
    angle ``atan2(2A_t, dot)`` where ``use_tip``; ``·A_t`` if ``area_weighting``), the
    weighted triangular H and G, the barycentric corner mean ``−(n_p·h)/(2 n_p·N_t)``
    (where ``n_p·N_t ≠ 0``) and the L-B term ``cot_a (c·E_a) − cot_b (c·E_b)`` with E_a,
    E_b the edges ``E_{k+1}``, ``E_{k+2}`` and ``dot_a``, ``dot_b`` their corners' dots."""
    wt = math.atan2(d2, dot) if use_tip else projected
    if area_weighting:
        wt *= area
    acc[p, 0] += wt
    acc[p, 1] += wt * Ht
    acc[p, 2] += wt * Gt
    nN = (cx * fx + cy * fy + cz * fz) * d2
    if nN != 0.0:
        nh = cx * hx + cy * hy + cz * hz
        acc[p, 3] += wt * (-nh / (2.0 * nN))
        acc[p, 4] += wt
    acc[p, 5] += (dot_a * inv) * (cx * ax + cy * ay + cz * az) - (dot_b * inv) * (
        cx * bx + cy * by + cz * bz
    )


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def face_and_vertex_curvatures(
    V, F, dbl, fn, phi, degen, vn, omega, use_tip, area_weighting, want_face_values,
    lo, hi, H, G, vdir, acc,
):  # fmt: skip
    """One pass over the faces lo:hi: per-face H_t, G_t = ω_t/A_t, v_t; per-vertex transfer sums of
    the triangular H and G, the barycentric corner means and the cotan Laplacian·n_p
    (``acc`` (n, 6), channels as in :data:`CURVATURE_CHANNELS`).

    Transfer weights are ``φ'_tp`` (``·A_t`` if ``area_weighting``) or, at a vertex
    with ``use_tip[p]``, the plain tip angle ``atan2(2A_t, dots)`` in its place.
    ``H`` and ``G`` (m,) are written only if ``want_face_values``; ``vdir`` (m, 3)
    always (the directions need it)."""
    # scalars, not small scratch arrays: a store into ``acc`` could alias an array,
    # which made LLVM reload every corner value after each scatter (85 -> 51 ms at 1M faces)
    for t in range(lo, hi):
        if degen[t]:
            if want_face_values:
                H[t] = 0.0
                G[t] = 0.0
            vdir[t, 0] = 0.0
            vdir[t, 1] = 0.0
            vdir[t, 2] = 0.0
            continue
        i0 = F[t, 0]
        i1 = F[t, 1]
        i2 = F[t, 2]
        c0x, c0y, c0z, c1x, c1y, c1z, c2x, c2y, c2z = _three_rows(vn, i0, i1, i2)
        fx = fn[t, 0]
        fy = fn[t, 1]
        fz = fn[t, 2]
        d2 = dbl[t]
        e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z = _face_edges(V, i0, i1, i2)
        inv = 1.0 / d2
        # face frame: u along b − a (= E_2), w = n_t × u
        le = math.sqrt(e2x * e2x + e2y * e2y + e2z * e2z)
        ux = e2x / le
        uy = e2y / le
        uz = e2z / le
        wx = fy * uz - fz * uy
        wy = fz * ux - fx * uz
        wz = fx * uy - fy * ux
        # D_t in the face frame (Eq. 21): S = [[s11, s12], [s12, s22]], its symmetric part
        nu0 = c0x * ux + c0y * uy + c0z * uz
        nw0 = c0x * wx + c0y * wy + c0z * wz
        eu0 = e0x * ux + e0y * uy + e0z * uz
        ew0 = e0x * wx + e0y * wy + e0z * wz
        nu1 = c1x * ux + c1y * uy + c1z * uz
        nw1 = c1x * wx + c1y * wy + c1z * wz
        eu1 = e1x * ux + e1y * uy + e1z * uz
        ew1 = e1x * wx + e1y * wy + e1z * wz
        nu2 = c2x * ux + c2y * uy + c2z * uz
        nw2 = c2x * wx + c2y * wy + c2z * wz
        eu2 = e2x * ux + e2y * uy + e2z * uz
        ew2 = e2x * wx + e2y * wy + e2z * wz
        s11 = ((0.0 - nu0 * ew0) - nu1 * ew1) - nu2 * ew2
        s22 = ((0.0 + nw0 * eu0) + nw1 * eu1) + nw2 * eu2
        a12 = ((0.0 + nu0 * eu0) + nu1 * eu1) + nu2 * eu2
        a21 = ((0.0 - nw0 * ew0) - nw1 * ew1) - nw2 * ew2
        s11 *= inv
        s22 *= inv
        s12 = 0.5 * (a12 + a21) * inv
        Ht = 0.5 * (s11 + s22)
        Gt = omega[t] / (0.5 * d2)
        if want_face_values:
            H[t] = Ht
            G[t] = Gt
        # eigenvector of S for the eigenvalue of larger |λ|: (s12, λ − s11) or
        # (λ − s22, s12), whichever is longer (stable); (1, 0) if isotropic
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
        vdir[t, 0] = ct * ux + st * wx
        vdir[t, 1] = ct * uy + st * wy
        vdir[t, 2] = ct * uz + st * wz
        # barycentric: h = Σ_j n_j × E_j (Eqs. 18–19)
        hx = ((0.0 + (c0y * e0z - c0z * e0y)) + (c1y * e1z - c1z * e1y)) + (c2y * e2z - c2z * e2y)
        hy = ((0.0 + (c0z * e0x - c0x * e0z)) + (c1z * e1x - c1x * e1z)) + (c2z * e2x - c2x * e2z)
        hz = ((0.0 + (c0x * e0y - c0y * e0x)) + (c1x * e1y - c1y * e1x)) + (c2x * e2y - c2y * e2x)
        # cot φ = dots·(1/2A_t)
        d0, d1, dd2 = _face_dots(e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z)
        area = 0.5 * d2
        # corner k: its weight, and the L-B term with the edges E_{k+1}, E_{k+2}
        _transfer_corner(
            acc, i0, use_tip[i0], phi[t, 0], d0, c0x, c0y, c0z,
            d1, e1x, e1y, e1z, dd2, e2x, e2y, e2z,
            d2, inv, area, area_weighting, Ht, Gt, fx, fy, fz, hx, hy, hz,
        )  # fmt: skip
        _transfer_corner(
            acc, i1, use_tip[i1], phi[t, 1], d1, c1x, c1y, c1z,
            dd2, e2x, e2y, e2z, d0, e0x, e0y, e0z,
            d2, inv, area, area_weighting, Ht, Gt, fx, fy, fz, hx, hy, hz,
        )  # fmt: skip
        _transfer_corner(
            acc, i2, use_tip[i2], phi[t, 2], dd2, c2x, c2y, c2z,
            d0, e0x, e0y, e0z, d1, e1x, e1y, e1z,
            d2, inv, area, area_weighting, Ht, Gt, fx, fy, fz, hx, hy, hz,
        )  # fmt: skip


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST, inline="always")
def _corner_in_frame(c, vdir, phi_flat, e1x, e1y, e1z, e2x, e2y, e2z):
    """Face direction of corner ``c`` (unsigned: no floor-division sign fix, no negative
    index wrap-around) in the frame (e1, e2), and its φ' (``phi_flat`` = φ' raveled)."""
    t = c // np.uint64(3)
    x = vdir[t, 0] * e1x + vdir[t, 1] * e1y + vdir[t, 2] * e1z
    y = vdir[t, 0] * e2x + vdir[t, 1] * e2y + vdir[t, 2] * e2z
    return x, y, phi_flat[c]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def vertex_directions(start, corner, vdir, phi_flat, degen, vn, lo, hi, kept, out):
    """Write the unit principal directions of the vertices lo:hi to ``out`` (n, 3) (Eq. 22).

    Per vertex p, in its tangent frame (:func:`tangent_frame` of ``vn[p]``), over
    the corners of its non-degenerate faces: the reference orientation is the
    half angle of the φ'-weighted doubled-angle sum of the face directions
    ``v_t`` (sign-free); pass 1 signs each ``v_t`` by the reference and sums
    ``φ'_tp s_t v_t``; pass 2 signs each by that sum and sums again; the
    direction is that sum, normalised (the reference where it vanishes).

    ``phi_flat`` is φ' (m, 3) raveled and ``kept`` (3, the largest valence) the
    caller's scratch for one vertex's corners in its frame (x, y, φ'): no
    reshape or allocation here (each is compiled code of its own), and no second
    copy of the corner loop for vertices with more corners than a fixed scratch
    holds (a third less to compile, the same bits)."""
    for p in range(lo, hi):
        e1x, e1y, e1z, e2x, e2y, e2z = tangent_frame(vn[p, 0], vn[p, 1], vn[p, 2])
        c2 = 0.0
        s2 = 0.0
        count = 0
        for j in range(start[p], start[p + 1]):
            cj = np.uint64(corner[j])
            if degen[cj // np.uint64(3)]:
                continue
            c, s, a = _corner_in_frame(cj, vdir, phi_flat, e1x, e1y, e1z, e2x, e2y, e2z)
            c2 += a * (c * c - s * s)
            s2 += a * 2.0 * c * s
            kept[0, count] = c
            kept[1, count] = s
            kept[2, count] = a
            count += 1
        r0, r1 = _half_angle(c2, s2)
        ref0 = r0
        ref1 = r1
        for _ in range(2):
            sum0 = 0.0
            sum1 = 0.0
            for i in range(count):
                c = kept[0, i]
                s = kept[1, i]
                wt = kept[2, i] if c * ref0 + s * ref1 >= 0.0 else -kept[2, i]
                sum0 += wt * c
                sum1 += wt * s
            ref0 = sum0
            ref1 = sum1
        length = math.sqrt(ref0 * ref0 + ref1 * ref1)
        if length > 0.0:
            a0 = ref0 / length
            a1 = ref1 / length
        else:
            a0 = r0
            a1 = r1
        out[p, 0] = a0 * e1x + a1 * e2x
        out[p, 1] = a0 * e1y + a1 * e2y
        out[p, 2] = a0 * e1z + a1 * e2z


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
# C901 allowed (a numba kernel): one loop nest over each vertex's corner slots whose branches
# are the edge tests of docs/methods.md ("The six methods", 5), kept as one compiled hot loop
def dihedral_arguments(V, fn, degen, start, corner, dest, source, lo, hi, y, x, length):  # noqa: C901
    """Arguments ``(y, x)`` of the dihedral angle ``β = atan2(y, x)`` of the half-edge of
    every corner slot of the vertices lo:hi, and the edge length, written at
    ``slot − start[lo]`` (block buffers).

    Vertex s, slot j: half-edge s → d of face t. The edge s–d is used when s → d
    occurs exactly once and d → s exactly once, and neither face is degenerate;
    both counts and the face t2 of d → s are found among s's own slots (a
    half-edge d → s belongs to a face with a corner at s whose previous vertex is
    d), so a vertex needs nobody else's slots. Then ``y = (n_t × n_t2)·e``,
    ``x = (n_t·n_t2)|e|``, e = d − s (β > 0 on convex edges; the same angle from
    either end, to rounding). Other slots get ``(0, 1)``, i.e. β = 0. ``β`` is
    evaluated by numpy's SIMD ``arctan2``."""
    base = start[lo]
    for s in range(lo, hi):
        first = start[s]
        last = start[s + 1]
        # repeated far ends (non-manifold or inconsistently oriented umbrellas) are
        # rare: check once per vertex, then count per slot only where there are some
        repeated = False
        for i in range(first, last):
            for i2 in range(i + 1, last):
                if dest[i] == dest[i2] or source[i] == source[i2]:
                    repeated = True
        for j in range(first, last):
            b = j - base
            y[b] = 0.0
            x[b] = 1.0
            length[b] = 0.0
            d = dest[j]
            t = corner[j] // 3
            if d == s or degen[t]:
                continue
            t2 = -1
            if repeated:
                out_count = 0
                in_count = 0
                for i in range(first, last):
                    if dest[i] == d:
                        out_count += 1
                    if source[i] == d:
                        in_count += 1
                        t2 = corner[i] // 3
                if out_count != 1 or in_count != 1:
                    continue  # non-manifold or inconsistently oriented edge
            else:
                for i in range(first, last):
                    if source[i] == d:
                        t2 = corner[i] // 3
                        break
            if t2 < 0 or degen[t2]:
                continue  # boundary edge, or the other face is degenerate
            ex = V[d, 0] - V[s, 0]
            ey = V[d, 1] - V[s, 1]
            ez = V[d, 2] - V[s, 2]
            size = math.sqrt(ex * ex + ey * ey + ez * ez)
            ax = fn[t, 0]
            ay = fn[t, 1]
            az = fn[t, 2]
            bx = fn[t2, 0]
            by = fn[t2, 1]
            bz = fn[t2, 2]
            cx = ay * bz - az * by
            cy = az * bx - ax * bz
            cz = ax * by - ay * bx
            y[b] = cx * ex + cy * ey + cz * ez
            x[b] = (ax * bx + ay * by + az * bz) * size
            length[b] = size


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def dihedral_sums(start, lo, hi, beta, length, out):
    """Write ``Σ |pq| β_pq`` over the slots of each vertex p of lo:hi to ``out`` (n,)
    (``beta`` and ``length`` at ``slot − start[lo]``; an unused slot adds 0·0)."""
    base = start[lo]
    for p in range(lo, hi):
        total = 0.0
        for j in range(start[p], start[p + 1]):
            total += length[j - base] * beta[j - base]
        out[p] = total
