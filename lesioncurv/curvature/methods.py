"""The six curvature methods of SPEC.md, principal curvatures and directions.

Public entry points: :func:`curvatures` (per vertex) and
:func:`face_curvatures` (per face). The formulas, their paper equation
numbers and every choice SPEC leaves open are written out in
``docs/methods.md``.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from lesioncurv.curvature import _kernels as _k
from lesioncurv.curvature.derived import principal_curvatures
from lesioncurv.curvature.geometry import (
    _BLOCK,
    MeshGeometry,
    mesh_geometry,
    parallel_chunks,
)

__all__ = ["METHODS", "WEIGHTINGS", "curvatures", "face_curvatures"]

#: Method groups accepted by ``curvatures(..., methods=...)``.
METHODS = ("triangular", "vertex", "laplace_beltrami", "concentrated", "barycentric", "direction")

#: Transfer weightings (SPEC "Weighting variants").
WEIGHTINGS = ("paper", "area")


# ----------------------------------------------------------------------------- kernels


def _run_kernel(
    geom: MeshGeometry, weighting: str, face_values: bool = False
) -> dict[str, np.ndarray]:
    """Run the one-pass face kernel: per-vertex transfer sums, the face directions v_t and,
    if ``face_values``, the per-face H_t and G_t (else those are empty: :func:`curvatures`
    does not need them stored).

    Transfer weights (Eq. 10) are ``φ'_tp`` (``"paper"``) or ``φ'_tp·A_t``
    (``"area"``), zero on degenerate faces. Where a vertex's non-degenerate
    ``φ'`` all vanish (its normal lies in every face plane, a pathological
    umbrella) the plain tip angles stand in (docs/methods.md).
    """
    use_tip = (geom.valid_projected_tip_angle_sums <= 0.0) & geom.has_face
    frames = _k.tangent_frames(geom.vertex_normals)
    args = (
        geom.vertices,
        geom.faces,
        geom.double_face_areas,
        geom.face_normals,
        geom.corner_dots,
        geom.projected_tip_angles,
        geom.tip_angles,
        geom.degenerate,
        geom.vertex_normals,
        frames,
        geom.solid_angles,
        use_tip,
        weighting == "area",
        face_values,
    )
    chunks = parallel_chunks(geom.n_faces)
    if chunks > 1:
        H, G, vdir, acc = _k.face_and_vertex_curvatures_parallel(*args, chunks)
    else:
        H, G, vdir, acc = _k.face_and_vertex_curvatures(*args)
    return {
        "H": H,
        "G": G,
        "omega": geom.solid_angles,
        "direction": vdir,
        "w_sum": acc[:, 0],
        "H_num": acc[:, 1],
        "G_num": acc[:, 2],
        "b_num": acc[:, 3],
        "b_den": acc[:, 4],
        "lb_num": acc[:, 5],
        "c2": np.ascontiguousarray(acc[:, 6]),
        "s2": np.ascontiguousarray(acc[:, 7]),
        "frames": frames,
    }


def _divide(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def _vertex_directions(geom: MeshGeometry, q: dict[str, np.ndarray]) -> np.ndarray:
    """Return v_p (n, 3): the sign-coherent φ'-weighted sum of v_t, projected (Eq. 22).

    The argmax over signs is found without a per-vertex search: the reference
    orientation is the φ'-weighted doubled-angle mean of the projected
    ``v_t``; each ``v_t`` is signed to agree with it; then one pass
    ``s_t = sign(v_t · v̂_p)`` (which never decreases ``|v̂_p|``; its fixed
    points are the local maxima of Eq. 22). See docs/methods.md.
    """
    args = (
        geom.faces,
        q["direction"],
        geom.projected_tip_angles,
        geom.degenerate,
        q["c2"],
        q["s2"],
        q["frames"],
    )
    chunks = parallel_chunks(geom.n_faces)
    if chunks > 1:
        return _k.vertex_directions_parallel(*args, chunks)
    return _k.vertex_directions(*args)


def _concentrated_mean(geom: MeshGeometry) -> np.ndarray:
    """Return the dihedral-angle (concentrated) mean curvature (Eqs. 14–17 as SPEC reads them).

    ``H_p = Σ_{edges pq} |pq| β_pq / (4 A'_p)``, ``β`` the signed angle between
    the two face normals, positive on convex edges; boundary, non-manifold and
    inconsistently oriented edges contribute nothing.
    """
    v, f, fn, degenerate = geom.vertices, geom.faces, geom.face_normals, geom.degenerate
    m = geom.n_faces
    # int32 half-edge indices where they fit: the adjacency is the largest memory of this pass
    index_type = np.int32 if 3 * m < np.iinfo(np.int32).max else np.int64
    start = np.zeros(geom.n_vertices + 1, dtype=np.int64)
    dest = np.empty(3 * m, dtype=index_type)
    half = np.empty(3 * m, dtype=index_type)
    _k.half_edge_adjacency(f, start, dest, half)
    chunks = parallel_chunks(m)
    # serial: one running sum; parallel: one per chunk, kept across the blocks
    parts = np.zeros((chunks, geom.n_vertices, 1))
    # in blocks of faces so that the atan2 arguments stay in cache (as in mesh_geometry)
    for lo in range(0, m, _BLOCK):
        hi = min(lo + _BLOCK, m)
        if chunks > 1:
            y, x = _k.dihedral_arguments_parallel(
                v, f, fn, degenerate, start, dest, half, lo, hi, chunks
            )
            _k.add_dihedral_sums_parallel(v, f, degenerate, np.arctan2(y, x, out=y), lo, hi, parts)
        else:
            y, x = _k.dihedral_arguments(v, f, fn, degenerate, start, dest, half, lo, hi)
            _k.add_dihedral_sums(v, f, degenerate, np.arctan2(y, x, out=y), lo, hi, parts[0])
    total = (_k.sum_parts(parts) if chunks > 1 else parts[0])[:, 0]
    return _divide(total, 4.0 * geom.mixed_areas)


# ----------------------------------------------------------------------------- per face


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
    q = _run_kernel(geom, "paper", face_values=True)
    k1, k2 = principal_curvatures(q["H"], q["G"])
    out = {
        "H": q["H"],
        "G": q["G"],
        "k1": k1,
        "k2": k2,
        "direction": q["direction"],
        "omega": q["omega"].copy(),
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


def curvatures(
    vertices: object,
    faces: object,
    *,
    normals: str = "tip",
    weighting: str = "area",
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
    weighting : {"area", "paper"}
        Transfer weights of per-face curvatures: ``φ'_tp`` (``"paper"``,
        Eq. 10 exactly) or ``φ'_tp·A_t`` (``"area"``, SPEC "Weighting
        variants"; the default, chosen on the anisotropic-phantom benchmark,
        docs/surfaces.md "The default"). Applies to the triangular H and G and
        the barycentric mean; normals and principal directions always use
        ``φ'_tp``.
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

    Notes
    -----
    Threads: the compiled kernels run serially unless
    ``lesioncurv.curvature.geometry.PARALLEL_MIN_FACES`` is set (default
    ``None``); then meshes with at least that many faces run the parallel
    kernels on ``numba.get_num_threads()`` threads (at most 8 face chunks).
    Pin them to one thread with ``numba.set_num_threads(1)`` or the
    environment variable ``NUMBA_NUM_THREADS=1`` — a batch runner with one
    case per worker process should. The parallel kernels sum each vertex's
    face contributions per chunk and then over chunks, so values differ from
    the serial ones by summation order only: ≈ 1e-16 of the field's scale for
    sums, up to ≈ 1e-10 where a result cancels (the angle deficit ``G_vertex``
    and the k1, k2 paired with it). The serial default is bit-reproducible.
    See ``docs/methods.md``, "Implementation and speed".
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
    means = wanted & {"triangular", "laplace_beltrami", "barycentric", "direction"}
    q = _run_kernel(geom, weighting) if means else {}
    if "triangular" in wanted:
        H = _divide(q["H_num"], q["w_sum"])
        G = _divide(q["G_num"], q["w_sum"])
        k1, k2 = _k.principal_from_mean_gaussian(H, G)
        out.update(H_triangular=H, G_triangular=G, k1_triangular=k1, k2_triangular=k2)
    if "direction" in wanted:
        out["principal_direction"] = _vertex_directions(geom, q)
    if "vertex" in wanted or wanted & {"laplace_beltrami", "concentrated", "barycentric"}:
        # angle deficit (Eqs. 11-12): (φ'_p − φ_p)/(A_p/3)
        out["G_vertex"] = _divide(
            geom.projected_tip_angle_sums - geom.tip_angle_sums, geom.vertex_areas
        )
    for name in ("laplace_beltrami", "concentrated", "barycentric"):
        if name not in wanted:
            continue
        if name == "laplace_beltrami":  # Eq. 13, signed by n_p
            H = _divide(q["lb_num"], 4.0 * geom.mixed_areas)
        elif name == "concentrated":
            H = _concentrated_mean(geom)
        else:  # Eqs. 18-19
            # a vertex none of whose corners is usable (n_p ⟂ every N_t) gets 0, not NaN
            H = np.where(q["b_den"] > 0, _divide(q["b_num"], q["b_den"]), 0.0)
        k1, k2 = _k.principal_from_mean_gaussian(H, out["G_vertex"])
        out[f"H_{name}"] = H
        out[f"k1_{name}"] = k1
        out[f"k2_{name}"] = k2
    del q

    out["normal"] = geom.vertex_normals
    out["vertex_area"] = geom.vertex_areas
    out["projected_angle_sum"] = geom.projected_tip_angle_sums
    missing = ~geom.has_face
    if missing.any():
        for key, value in out.items():
            if key != "vertex_area":
                value[missing] = np.nan
    return out
