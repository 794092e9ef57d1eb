"""The six curvature methods of SPEC.md, principal curvatures and directions.

Public entry points: :func:`curvatures` (per vertex) and
:func:`face_curvatures` (per face). The formulas, their paper equation
numbers and every choice SPEC leaves open are written out in
``docs/methods.md``.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
import scipy.sparse as sp

from lesioncurv.curvature.derived import principal_curvatures
from lesioncurv.curvature.geometry import (
    _NEXT,
    _PREV,
    MeshGeometry,
    mesh_geometry,
    scatter_to_vertices,
)

__all__ = ["METHODS", "WEIGHTINGS", "curvatures", "face_curvatures"]

#: Method groups accepted by ``curvatures(..., methods=...)``.
METHODS = ("triangular", "vertex", "laplace_beltrami", "concentrated", "barycentric", "direction")

#: Transfer weightings (SPEC "Weighting variants").
WEIGHTINGS = ("paper", "area")


# ----------------------------------------------------------------------------- per face


def _face_frame(geom: MeshGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Return an orthonormal tangent frame ``(u, w)`` per face, ``u ∥ b − a``, ``w = n_t × u``."""
    e2 = geom.edges[:, 2]  # b - a
    length = np.sqrt(geom.edge_lengths_squared[:, 2])
    u = e2 / np.where(length > 0, length, 1.0)[:, None]
    u[geom.degenerate] = 0.0
    w = np.cross(geom.face_normals, u)
    return u, w


def _face_shape_operator(geom: MeshGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(s11, s22, s12)``: sym(P D_t P) in the face frame (paper Eq. 21).

    ``D_t = Σ_k n_k ∇λ_kᵀ`` with ``∇λ_k = N_t × E_k / |N_t|²`` the gradient of
    the barycentric coordinate of corner k, which is SPEC's
    ``m_a = P(b − c)(a − c)/(…)`` (perpendicular to the opposite edge, unit dot
    with ``a − c``). Since ``Σ ∇λ_k = 0`` this equals
    ``(n_a − n_c) m_aᵀ + (n_b − n_c) m_bᵀ``. In the 2-D frame ``(u, w)``,
    ``∇λ_k = (−E_k·w, E_k·u)/(2A_t)``.
    """
    u, w = _face_frame(geom)
    corner_normals = geom.vertex_normals[geom.faces]  # (m, 3, 3)
    nu = np.einsum("mki,mi->mk", corner_normals, u)
    nw = np.einsum("mki,mi->mk", corner_normals, w)
    eu = np.einsum("mki,mi->mk", geom.edges, u)
    ew = np.einsum("mki,mi->mk", geom.edges, w)
    good = ~geom.degenerate
    inv = np.where(good, 1.0 / np.where(good, geom.double_face_areas, 1.0), 0.0)
    s11 = -np.einsum("mk,mk->m", nu, ew) * inv
    s22 = np.einsum("mk,mk->m", nw, eu) * inv
    s12 = 0.5 * (np.einsum("mk,mk->m", nu, eu) - np.einsum("mk,mk->m", nw, ew)) * inv
    return s11, s22, s12


def _solid_angles(geom: MeshGeometry) -> np.ndarray:
    """Return ω_t, the solid angle of the three vertex normals (Eq. 3, van Oosterom–Strackee)."""
    cn = geom.vertex_normals[geom.faces]
    na, nb, nc = cn[:, 0], cn[:, 1], cn[:, 2]
    triple = np.einsum("ij,ij->i", na, np.cross(nb, nc))
    den = (
        1.0
        + np.einsum("ij,ij->i", na, nb)
        + np.einsum("ij,ij->i", nb, nc)
        + np.einsum("ij,ij->i", nc, na)
    )
    return 2.0 * np.arctan2(triple, den)


def _face_direction(
    geom: MeshGeometry, s11: np.ndarray, s22: np.ndarray, s12: np.ndarray
) -> np.ndarray:
    """Return v_t (m, 3): unit eigenvector of sym(P D P) of largest |eigenvalue| (Eq. 21)."""
    u, w = _face_frame(geom)
    theta = 0.5 * np.arctan2(2.0 * s12, s11 - s22)  # eigenvector of the larger eigenvalue
    mean = 0.5 * (s11 + s22)
    theta = np.where(mean < 0.0, theta + 0.5 * np.pi, theta)  # larger |eigenvalue|
    return np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * w


def _face_quantities(geom: MeshGeometry, *, direction: bool) -> dict[str, np.ndarray]:
    s11, s22, s12 = _face_shape_operator(geom)
    H = 0.5 * (s11 + s22)  # = Eq. 5 (H_t = tr(D_t)/2), see docs/methods.md
    omega = _solid_angles(geom)
    good = ~geom.degenerate
    G = np.where(good, omega / np.where(good, geom.face_areas, 1.0), 0.0)
    out = {"H": H, "G": G, "omega": omega}
    if direction:
        out["direction"] = _face_direction(geom, s11, s22, s12)
    return out


def face_curvatures(
    vertices: object,
    faces: object,
    *,
    normals: str = "tip",
    normal_iterations: int = 1,
    geometry: MeshGeometry | None = None,
) -> dict[str, np.ndarray]:
    """Return per-face triangular curvatures: ``H``, ``G``, ``k1``, ``k2``, ``direction``, ...

    The paper's per-triangle quantities (Nevalainen et al. 2017, SPEC.md
    methods 1–2 and "Principal direction"), computed from the vertex normals
    of the chosen rule.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex coordinates in mm.
    faces : (m, 3) array_like of int
        Vertex indices, counter-clockwise seen from outside.
    normals : {"tip", "angle", "area", "max"}
        Vertex normal rule (see :func:`mesh_geometry`).
    normal_iterations : int
        Refinements of the ``"tip"`` normal.
    geometry : MeshGeometry, optional
        A precomputed geometry of this mesh (then ``vertices``, ``faces``,
        ``normals`` and ``normal_iterations`` are taken from it).

    Returns
    -------
    dict of str to ndarray
        ``H`` (m,) triangular mean curvature H_t (Eq. 5), 1/mm;
        ``G`` (m,) triangular Gaussian G_t = ω_t/A_t (Eqs. 3–4), 1/mm²;
        ``k1``, ``k2`` (m,) principal curvatures from (H_t, G_t) (Eq. 20);
        ``direction`` (m, 3) unit principal direction v_t (Eq. 21, defined up
        to sign); ``omega`` (m,) solid angle ω_t; ``area`` (m,) A_t;
        ``normal`` (m, 3) unit face normal n_t. Degenerate faces (zero area)
        get NaN in every field but ``area``.
    """
    geom = (
        geometry
        if geometry is not None
        else mesh_geometry(vertices, faces, normals=normals, normal_iterations=normal_iterations)
    )
    q = _face_quantities(geom, direction=True)
    k1, k2 = principal_curvatures(q["H"], q["G"])
    out = {
        "H": q["H"],
        "G": q["G"],
        "k1": k1,
        "k2": k2,
        "direction": q["direction"],
        "omega": q["omega"],
        "area": geom.face_areas.copy(),
        "normal": geom.face_normals.copy(),
    }
    bad = geom.degenerate
    if bad.any():
        for key, value in out.items():
            if key != "area":
                value[bad] = np.nan
    return out


# ----------------------------------------------------------------------------- per vertex


def _transfer(geom: MeshGeometry, weights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Return ``Σ w_tp X_t / Σ w_tp`` per vertex (Eq. 10) of a per-face scalar ``X_t`` (m,)."""
    num = scatter_to_vertices(geom.faces, weights * values[:, None], geom.n_vertices)
    den = scatter_to_vertices(geom.faces, weights, geom.n_vertices)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def _transfer_weights(geom: MeshGeometry, weighting: str) -> np.ndarray:
    """Return the (m, 3) transfer weights: ``φ'_tp`` or ``φ'_tp·A_t``, zero on degenerate faces.

    Where every weight of a vertex is zero (its umbrella projects to nothing,
    a pathological normal) the plain tip angles stand in (docs/methods.md).
    """
    w = np.where(geom.degenerate[:, None], 0.0, geom.projected_tip_angles)
    den = scatter_to_vertices(geom.faces, w, geom.n_vertices)
    empty = (den <= 0.0) & geom.has_face
    if empty.any():
        use_tip = empty[geom.faces] & ~geom.degenerate[:, None]
        w = np.where(use_tip, geom.tip_angles, w)
    if weighting == "area":
        w = w * geom.face_areas[:, None]
    return w


def _vertex_gaussian(geom: MeshGeometry) -> np.ndarray:
    """Return the angle-deficit Gaussian ``(φ'_p − φ_p)/(A_p/3)`` (Eqs. 11–12)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return (geom.projected_tip_angle_sums - geom.tip_angle_sums) / geom.vertex_areas


def _laplace_beltrami(geom: MeshGeometry) -> np.ndarray:
    """Return the cotan Laplace–Beltrami mean curvature, signed by ``n_p`` (Eq. 13).

    At corner k (vertex p) the face contributes to ``Σ (cot α + cot β)(p − q)``
    the vector ``cot_{k+1} E_{k+1} − cot_{k+2} E_{k+2}``; only its component
    along ``n_p`` is needed.
    """
    ne = geom.corner_normal_dot_edges
    k = np.arange(3)
    cot = geom.cotangents
    contrib = cot[:, _NEXT] * ne[:, k, _NEXT] - cot[:, _PREV] * ne[:, k, _PREV]
    total = scatter_to_vertices(geom.faces, contrib, geom.n_vertices)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / (4.0 * geom.mixed_areas)


def interior_edge_pairs(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Return half-edge pairs ``(h1, h2)`` of the edges shared by exactly two faces.

    Half-edge ``h = 3t + k`` is the edge opposite corner k of face t, running
    ``x_{k+1} → x_{k+2}``. An edge is paired when each direction occurs exactly
    once (a manifold, consistently oriented edge); boundary edges,
    non-manifold edges (three or more faces) and edges whose faces disagree
    on orientation are left out. Each pair appears once.
    """
    m = faces.shape[0]
    src = faces[:, _NEXT].reshape(-1)
    dst = faces[:, _PREV].reshape(-1)
    # data: count in the high bits, half-edge id + 1 in the low bits (duplicates add up)
    unit = np.int64(1) << np.int64(32)
    data = unit + np.arange(1, 3 * m + 1, dtype=np.int64)
    fwd = sp.csr_matrix((data, (src, dst)), shape=(n_vertices, n_vertices))
    fwd.sum_duplicates()
    bwd = fwd.T.tocsr()
    bwd.sum_duplicates()
    a = fwd.multiply(bwd != 0).tocsr()
    b = bwd.multiply(fwd != 0).tocsr()
    a.sort_indices()
    b.sort_indices()
    if not (np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)):
        raise AssertionError("half-edge pairing: sparsity patterns disagree")  # pragma: no cover
    rows = np.repeat(np.arange(n_vertices), np.diff(a.indptr))
    keep = (rows < a.indices) & (a.data < 2 * unit) & (b.data < 2 * unit)
    h1 = (a.data[keep] - unit - 1).astype(np.intp)
    h2 = (b.data[keep] - unit - 1).astype(np.intp)
    return h1, h2


def _concentrated_mean(geom: MeshGeometry) -> np.ndarray:
    """Return the dihedral-angle (concentrated) mean curvature (Eqs. 14–17 as SPEC reads them).

    ``H_p = Σ_{edges pq} |pq| β_pq / (4 A'_p)`` with ``β = atan2((n1 × n2)·ê, n1·n2)``,
    ``ê`` the unit edge direction as traversed by face 1: positive on convex edges.
    """
    h1, h2 = interior_edge_pairs(geom.faces, geom.n_vertices)
    t1, k1 = np.divmod(h1, 3)
    t2 = h2 // 3
    n1 = geom.face_normals[t1]
    n2 = geom.face_normals[t2]
    edge = geom.edges[t1, k1]  # x_{k+1} -> x_{k+2} of face 1
    sin_len = np.einsum("ij,ij->i", np.cross(n1, n2), edge)  # |e| sin β
    cos_len = np.einsum("ij,ij->i", n1, n2) * np.sqrt(geom.edge_lengths_squared[t1, k1])
    length = np.sqrt(geom.edge_lengths_squared[t1, k1])
    beta = np.arctan2(sin_len, cos_len)
    value = np.where(geom.degenerate[t1] | geom.degenerate[t2], 0.0, length * beta)
    f = geom.faces
    p = f[t1, _NEXT[k1]]
    q = f[t1, _PREV[k1]]
    n = geom.n_vertices
    total = np.bincount(p, weights=value, minlength=n) + np.bincount(q, weights=value, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / (4.0 * geom.mixed_areas)


def _barycentric_corner_means(geom: MeshGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Return ``H_tp = −(n_p·h)/(2 n_p·N_t)`` (m, 3) and a mask of usable corners (Eq. 18)."""
    cn = geom.vertex_normals[geom.faces]
    h = np.cross(cn, geom.edges).sum(axis=1)  # Σ_j n_j × E_j
    nh = np.einsum("mki,mi->mk", cn, h)
    nn = geom.corner_normal_dot_cross
    usable = (nn != 0.0) & ~geom.degenerate[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        value = np.where(usable, -nh / (2.0 * np.where(usable, nn, 1.0)), 0.0)
    return value, usable


def _vertex_tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return a deterministic orthonormal tangent frame ``(e1, e2)`` per vertex normal."""
    helper = np.zeros_like(normals)
    use_z = np.abs(normals[:, 2]) < 0.9
    helper[use_z, 2] = 1.0
    helper[~use_z, 0] = 1.0
    e1 = np.cross(helper, normals)
    length = np.sqrt(np.einsum("ij,ij->i", e1, e1))
    e1 /= np.where(length > 0, length, 1.0)[:, None]
    e2 = np.cross(normals, e1)
    return e1, e2


def _vertex_directions(geom: MeshGeometry, face_direction: np.ndarray) -> np.ndarray:
    """Return v_p (n, 3): the sign-coherent φ'-weighted sum of v_t, projected (Eq. 22).

    The argmax over signs is found without a loop: the reference orientation
    is the φ'-weighted doubled-angle mean of the projected ``v_t``; each
    ``v_t`` is signed to agree with it; then one pass
    ``s_t = sign(v_t · v̂_p)`` (which never decreases ``|v̂_p|``; its fixed
    points are the local maxima of Eq. 22). See docs/methods.md.
    """
    f = geom.faces
    n = geom.n_vertices
    e1, e2 = _vertex_tangent_frames(geom.vertex_normals)
    vt = face_direction[:, None, :]  # (m, 1, 3)
    c = np.einsum("mki,mki->mk", e1[f], np.broadcast_to(vt, (f.shape[0], 3, 3)))
    s = np.einsum("mki,mki->mk", e2[f], np.broadcast_to(vt, (f.shape[0], 3, 3)))
    w = np.where(geom.degenerate[:, None], 0.0, geom.projected_tip_angles)
    cos2 = scatter_to_vertices(f, w * (c * c - s * s), n)
    sin2 = scatter_to_vertices(f, w * (2.0 * c * s), n)
    ref = 0.5 * np.arctan2(sin2, cos2)
    rx, ry = np.cos(ref), np.sin(ref)
    x, y = rx, ry
    for _ in range(2):  # sign by the reference, then one refinement against the sum
        sign = np.where(c * x[f] + s * y[f] >= 0.0, w, -w)
        x = scatter_to_vertices(f, sign * c, n)
        y = scatter_to_vertices(f, sign * s, n)
    length = np.hypot(x, y)
    zero = length == 0.0
    x = np.where(zero, rx, x / np.where(zero, 1.0, length))
    y = np.where(zero, ry, y / np.where(zero, 1.0, length))
    return x[:, None] * e1 + y[:, None] * e2


def curvatures(
    vertices: object,
    faces: object,
    *,
    normals: str = "tip",
    weighting: str = "paper",
    normal_iterations: int = 1,
    methods: Collection[str] | None = None,
) -> dict[str, np.ndarray]:
    """Return per-vertex curvatures of a triangle mesh by the six methods of SPEC.md.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex coordinates in mm (world space).
    faces : (m, 3) array_like of int
        Vertex indices, counter-clockwise seen from outside (normals point
        out of the object).
    normals : {"tip", "angle", "area", "max"}
        Vertex normal rule (paper Sec. 2.5; see :func:`mesh_geometry`).
    weighting : {"paper", "area"}
        Transfer weights of per-face curvatures: ``φ'_tp`` (Eq. 10) or
        ``φ'_tp·A_t`` (SPEC "Weighting variants"). Applies to the triangular
        H and G and the barycentric mean; normals and principal directions
        always use ``φ'_tp``.
    normal_iterations : int
        Refinements of the ``"tip"`` normal (SPEC circularity rule).
    methods : collection of str, optional
        Subset of :data:`METHODS` to compute (default: all). Values do not
        depend on the subset. ``"triangular"`` gives ``H_/G_/k1_/k2_triangular``;
        ``"vertex"`` gives ``G_vertex``; ``"laplace_beltrami"``,
        ``"concentrated"``, ``"barycentric"`` give ``H_<method>`` and, paired
        with ``G_vertex`` (then always included), ``k1_<method>``,
        ``k2_<method>``; ``"direction"`` gives ``principal_direction``.

    Returns
    -------
    dict of str to ndarray
        Per-vertex arrays (n,) unless noted, H and k in 1/mm, G in 1/mm²:
        ``H_triangular``, ``G_triangular``, ``k1_triangular``, ``k2_triangular``,
        ``G_vertex``, ``H_laplace_beltrami``, ``H_concentrated``,
        ``H_barycentric``, ``k1_/k2_laplace_beltrami``, ``k1_/k2_concentrated``,
        ``k1_/k2_barycentric``, ``normal`` (n, 3), ``principal_direction``
        (n, 3, unit, tangent, defined up to sign), ``vertex_area`` (A_p/3,
        sums to the mesh area) and ``projected_angle_sum`` (φ'_p, 2π at
        interior vertices). Vertices without a non-degenerate face get NaN
        in every field except ``vertex_area``.

    Raises
    ------
    lesioncurv.errors.MeshError
        On malformed meshes (shape, dtype, index range, non-finite coordinates).
    ValueError
        On unknown option values.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    if methods is None:
        wanted = set(METHODS)
    else:
        if isinstance(methods, str):
            methods = (methods,)
        wanted = set(methods)
        unknown = wanted - set(METHODS)
        if unknown:
            raise ValueError(f"unknown methods {sorted(unknown)}; choose from {METHODS}")
    geom = mesh_geometry(vertices, faces, normals=normals, normal_iterations=normal_iterations)
    out: dict[str, np.ndarray] = {}
    weights = None

    if wanted & {"triangular", "direction"}:
        q = _face_quantities(geom, direction="direction" in wanted)
        if "triangular" in wanted:
            weights = _transfer_weights(geom, weighting)
            H = _transfer(geom, weights, q["H"])
            G = _transfer(geom, weights, q["G"])
            k1, k2 = principal_curvatures(H, G)
            out.update(H_triangular=H, G_triangular=G, k1_triangular=k1, k2_triangular=k2)
        if "direction" in wanted:
            out["principal_direction"] = _vertex_directions(geom, q["direction"])
        del q

    pair = wanted & {"laplace_beltrami", "concentrated", "barycentric"}
    if "vertex" in wanted or pair:
        out["G_vertex"] = _vertex_gaussian(geom)
    for name in ("laplace_beltrami", "concentrated", "barycentric"):
        if name not in wanted:
            continue
        if name == "laplace_beltrami":
            H = _laplace_beltrami(geom)
        elif name == "concentrated":
            H = _concentrated_mean(geom)
        else:
            if weights is None:
                weights = _transfer_weights(geom, weighting)
            corner_h, usable = _barycentric_corner_means(geom)
            wb = np.where(usable, weights, 0.0)
            num = scatter_to_vertices(geom.faces, wb * corner_h, geom.n_vertices)
            den = scatter_to_vertices(geom.faces, wb, geom.n_vertices)
            with np.errstate(invalid="ignore", divide="ignore"):
                H = num / den
        k1, k2 = principal_curvatures(H, out["G_vertex"])
        out[f"H_{name}"] = H
        out[f"k1_{name}"] = k1
        out[f"k2_{name}"] = k2

    out["normal"] = geom.vertex_normals
    out["vertex_area"] = geom.vertex_areas
    out["projected_angle_sum"] = geom.projected_tip_angle_sums
    missing = ~geom.has_face
    if missing.any():
        for key, value in out.items():
            if key != "vertex_area":
                value[missing] = np.nan
    return out
