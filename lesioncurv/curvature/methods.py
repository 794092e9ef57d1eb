"""The six curvature methods, principal curvatures and directions.

Public entry points: :func:`curvatures` (per vertex) and
:func:`face_curvatures` (per face). The formulas, their paper equation
numbers and every choice the paper leaves open are written out in
``docs/methods.md`` ("The six methods" and after).
"""

from __future__ import annotations

import warnings
from collections.abc import Collection

import numpy as np

from lesioncurv.curvature import _kernels as _k
from lesioncurv.curvature.derived import principal_curvatures
from lesioncurv.curvature.geometry import (
    MeshGeometry,
    Workspace,
    _mesh_geometry,
    add_parts,
    mesh_geometry,
    run_split,
    split_ranges,
    workspace,
)
from lesioncurv.curvature.options import WEIGHTINGS, CurvatureOptions, checked_options
from lesioncurv.errors import ConfigError, MeshError
from lesioncurv.mesh import check_edges, corner_index_type, sort_corners_into, validate_mesh
from lesioncurv.options import shown

__all__ = [
    "FACE_CURVATURE_ALIASES",
    "METHODS",
    "WEIGHTINGS",
    "FaceCurvatures",
    "curvatures",
    "face_curvatures",
]

#: Method groups accepted by ``curvatures(..., methods=...)``.
METHODS = ("triangular", "vertex", "laplace_beltrami", "concentrated", "barycentric", "direction")

# the mean-curvature methods whose k1, k2 pair with G_vertex, in result order
_VERTEX_MEANS = ("laplace_beltrami", "concentrated", "barycentric")

# corner slots per block of the dihedral-angle pass (its three buffers stay in cache)
_DIHEDRAL_SLOTS = 16384


# ----------------------------------------------------------------------------- kernels


def _run_kernel(
    geom: MeshGeometry,
    weighting: str,
    face_values: bool = False,
    scratch: Workspace | None = None,
) -> dict[str, np.ndarray]:
    """Run the one-pass face kernel: per-vertex transfer sums, the face directions v_t and,
    if ``face_values``, the per-face H_t and G_t (else those are empty: :func:`curvatures`
    does not need them stored).

    Transfer weights (Eq. 10) are ``φ'_tp`` (``"paper"``) or ``φ'_tp·A_t``
    (``"area"``), zero on degenerate faces. Where a vertex's non-degenerate
    ``φ'`` all vanish (its normal lies in every face plane, a pathological
    umbrella) the plain tip angles stand in (docs/methods.md). With ``scratch``
    the face directions and sums live in it (valid until its next use).
    """
    m = geom.n_faces
    work = scratch if scratch is not None else Workspace()
    use_tip = (geom.valid_projected_tip_angle_sums <= 0.0) & geom.has_face
    H = np.empty(m if face_values else 0)
    G = np.empty(m if face_values else 0)
    direction = work.array("face_directions", (m, 3))
    ranges = split_ranges(m, m)
    parts = [
        work.array(f"curvature_sums{i}", (geom.n_vertices, _k.CURVATURE_CHANNELS), zero=True)
        for i in range(len(ranges))
    ]

    def face_pass(index: int, lo: int, hi: int) -> None:
        _k.face_and_vertex_curvatures(
            geom.vertices, geom.faces, geom.double_face_areas, geom.face_normals,
            geom.projected_tip_angles, geom.degenerate, geom.vertex_normals, geom.solid_angles,
            use_tip, weighting == "area", face_values, lo, hi, H, G, direction, parts[index],
        )  # fmt: skip

    run_split(face_pass, ranges)
    acc = add_parts(parts)
    return {
        "H": H,
        "G": G,
        "direction": direction,
        "w_sum": acc[:, 0],
        "H_num": acc[:, 1],
        "G_num": acc[:, 2],
        "b_num": acc[:, 3],
        "b_den": acc[:, 4],
        "lb_num": acc[:, 5],
    }


def _corner_adjacency(
    faces: np.ndarray, n: int, scratch: Workspace
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(start, corner, dest, source)`` of a mesh of ``n`` vertices: the corners of
    vertex p are the slots ``start[p]:start[p + 1]`` of ``corner`` (their indices 3t + k),
    ``dest`` (the far ends of their outgoing half-edges) and ``source`` (the near ends of
    the face's half-edge into p), in face order.

    The surface checks' counting sort (:func:`lesioncurv.mesh.sort_corners_into`), into
    the workspace's arrays: one compiled sort for both (one thread; the two-thread
    count-and-fill it replaced cost two more kernels to compile)."""
    m = faces.shape[0]
    # int32 where it fits: the adjacency is the largest memory of the vertex passes
    index_type = corner_index_type(m, n)
    corner = scratch.array("corner", (3 * m,), index_type)
    dest = scratch.array("dest", (3 * m,), index_type)
    source = scratch.array("source", (3 * m,), index_type)
    start = sort_corners_into(faces, n, dest, source, corner)
    return start, corner, dest, source


def _vertex_directions(
    geom: MeshGeometry, face_directions: np.ndarray, adjacency: tuple[np.ndarray, ...]
) -> np.ndarray:
    """Return v_p (n, 3): the sign-coherent φ'-weighted sum of v_t, projected (Eq. 22).

    The argmax over signs is found without a search: the reference
    orientation is the φ'-weighted doubled-angle mean of the projected
    ``v_t``; each ``v_t`` is signed to agree with it; then one pass
    ``s_t = sign(v_t · v̂_p)`` (which never decreases ``|v̂_p|``; its fixed
    points are the local maxima of Eq. 22). See docs/methods.md.
    """
    start, corner = adjacency[:2]
    out = np.empty((geom.n_vertices, 3))
    ranges = split_ranges(geom.n_vertices, geom.n_faces)
    # one vertex's corners in its frame, per thread
    valence = int(np.diff(start).max()) if geom.n_vertices else 0
    kept = [np.empty((3, valence)) for _ in ranges]

    def vertex_pass(index: int, lo: int, hi: int) -> None:
        _k.vertex_directions(
            start, corner, face_directions, geom.projected_tip_angles.reshape(-1),
            geom.degenerate, geom.vertex_normals, lo, hi, kept[index], out,
        )  # fmt: skip

    run_split(vertex_pass, ranges)
    return out


def _concentrated_mean(
    geom: MeshGeometry, adjacency: tuple[np.ndarray, ...], out: np.ndarray, scratch: Workspace
) -> np.ndarray:
    """Write the dihedral-angle (concentrated) mean curvature to ``out`` (Eqs. 14–17 as
    docs/methods.md reads them, "The six methods", 5) and return it.

    ``H_p = Σ_{edges pq} |pq| β_pq / (4 A'_p)``, ``β`` the signed angle between
    the two face normals, positive on convex edges; boundary, non-manifold and
    inconsistently oriented edges contribute nothing.
    """
    start, corner, dest, source = adjacency
    ranges = split_ranges(geom.n_vertices, geom.n_faces)
    # blocks of vertices: their slots' arguments, angles and lengths stay in cache
    buffers = [
        tuple(scratch.array(f"dihedral{i}_{j}", (_DIHEDRAL_SLOTS,)) for j in range(3))
        for i in range(len(ranges))
    ]

    def vertex_pass(index: int, first: int, last: int) -> None:
        y_all, x_all, length_all = buffers[index]
        lo = first
        while lo < last:
            # as many vertices as fit, at least one (a vertex's slots may exceed a block)
            hi = int(np.searchsorted(start, start[lo] + _DIHEDRAL_SLOTS, side="right")) - 1
            hi = min(max(hi, lo + 1), last)
            slots = int(start[hi] - start[lo])
            if slots > y_all.shape[0]:
                y_all, x_all, length_all = (np.empty(slots) for _ in range(3))
            y, x, length = y_all[:slots], x_all[:slots], length_all[:slots]
            _k.dihedral_arguments(
                geom.vertices, geom.face_normals, geom.degenerate, start, corner, dest, source,
                lo, hi, y, x, length,
            )  # fmt: skip
            _k.dihedral_sums(start, lo, hi, np.arctan2(y, x, out=y), length, out)
            lo = hi

    run_split(vertex_pass, ranges)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.divide(out, 4.0 * geom.mixed_areas, out=out)


# ----------------------------------------------------------------------------- per face


#: Old keys of :func:`face_curvatures` results and the names they have now (the
#: names :func:`curvatures` gives the same quantities). The old keys still index a
#: result, with a DeprecationWarning, until the next release.
FACE_CURVATURE_ALIASES = {
    "H": "H_triangular",
    "G": "G_triangular",
    "k1": "k1_triangular",
    "k2": "k2_triangular",
    "direction": "principal_direction",
}


class FaceCurvatures(dict[str, np.ndarray]):
    """The dict :func:`face_curvatures` returns; its old keys
    (:data:`FACE_CURVATURE_ALIASES`) still index it, with a DeprecationWarning."""

    def __missing__(self, key: str) -> np.ndarray:
        new = FACE_CURVATURE_ALIASES.get(key)
        if new is None:
            raise KeyError(key)
        warnings.warn(
            f"face_curvatures(...)[{key!r}] is deprecated, use [{new!r}] (the name "
            "curvatures() gives the same quantity); the old key goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return self[new]


def face_curvatures(
    vertices: object,
    faces: object,
    *,
    normals: str | None = None,
    normal_iterations: int | None = None,
    geometry: MeshGeometry | None = None,
) -> FaceCurvatures:
    """Return per-face triangular curvatures: ``H_triangular``, ``G_triangular``, ...

    The paper's per-triangle quantities (Nevalainen et al. 2017, methods 1–2
    and "Principal direction" of docs/methods.md), computed from the vertex
    normals of the chosen rule.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex coordinates in mm (may be None when ``geometry`` is given).
    faces : (m, 3) array_like of int
        Vertex indices, counter-clockwise seen from outside (may be None when
        ``geometry`` is given).
    normals : {"tip", "angle", "area", "max"}, optional
        Vertex normal rule (see :func:`mesh_geometry`); default ``"tip"``, or
        the rule of ``geometry``.
    normal_iterations : int, optional
        Refinements of the ``"tip"`` normal; default 1, or those of ``geometry``.
    geometry : MeshGeometry, optional
        A precomputed geometry of this mesh. Arrays and options given with it
        must agree with it.

    Returns
    -------
    FaceCurvatures (a dict of str to ndarray)
        Per-face arrays, named like the per-vertex ones of :func:`curvatures`:
        ``H_triangular`` (m,) triangular mean curvature H_t (Eq. 5), 1/mm;
        ``G_triangular`` (m,) triangular Gaussian G_t = ω_t/A_t (Eqs. 3–4),
        1/mm²; ``k1_triangular``, ``k2_triangular`` (m,) principal curvatures
        from (H_t, G_t) (Eq. 20); ``principal_direction`` (m, 3) unit principal
        direction v_t (Eq. 21, defined up to sign); ``omega`` (m,) solid angle
        ω_t; ``area`` (m,) A_t; ``normal`` (m, 3) unit face normal n_t.
        Degenerate faces (zero area) get NaN in every field but ``area``. The
        old keys ``H``, ``G``, ``k1``, ``k2`` and ``direction`` still work for
        one release (:data:`FACE_CURVATURE_ALIASES`, with a DeprecationWarning).

    Raises
    ------
    lesioncurv.errors.MeshError
        On a malformed or unsound mesh (see :func:`curvatures`), or when
        ``vertices`` or ``faces`` differ from those of ``geometry``.
    ValueError
        On unknown options, or options that differ from those of ``geometry``.
    """
    geom = _face_geometry(vertices, faces, normals, normal_iterations, geometry)
    q = _run_kernel(geom, "paper", face_values=True)
    k1, k2 = principal_curvatures(q["H"], q["G"])
    out = FaceCurvatures(
        H_triangular=q["H"],
        G_triangular=q["G"],
        k1_triangular=k1,
        k2_triangular=k2,
        principal_direction=q["direction"],
        omega=geom.solid_angles.copy(),
        area=geom.face_areas.copy(),
        normal=geom.face_normals.copy(),
    )
    bad = geom.degenerate
    if bad.any():
        for key, value in out.items():
            if key != "area":
                value[bad] = np.nan
    return out


def _face_geometry(
    vertices: object,
    faces: object,
    normals: str | None,
    normal_iterations: int | None,
    geometry: MeshGeometry | None,
) -> MeshGeometry:
    """Return ``geometry`` after checking that the arguments given with it agree with it,
    or the geometry of the mesh (see :func:`face_curvatures`)."""
    if geometry is None:
        return mesh_geometry(
            vertices,
            faces,
            normals="tip" if normals is None else normals,
            normal_iterations=1 if normal_iterations is None else normal_iterations,
        )
    if normals is not None and normals != geometry.normal_rule:
        raise ValueError(
            f"normals={normals!r} differs from the geometry's rule {geometry.normal_rule!r}"
        )
    if (
        normal_iterations is not None
        and geometry.normal_rule == "tip"
        and normal_iterations != geometry.normal_iterations
    ):
        raise ValueError(
            f"normal_iterations={normal_iterations!r} differs from the geometry's "
            f"{geometry.normal_iterations}"
        )
    for label, given, held in (
        ("vertices", vertices, geometry.vertices),
        ("faces", faces, geometry.faces),
    ):
        # the same object (the usual call) costs nothing; other arrays one comparison
        if given is None or given is held:
            continue
        array = np.asarray(given)
        if array.shape != held.shape or not np.array_equal(array, held):
            raise MeshError(
                f"<array>: the {label} given differ from those of the geometry "
                "(pass the mesh the geometry was computed from, or None)"
            )
    return geometry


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
    """Return per-vertex curvatures of a triangle mesh by the six methods of docs/methods.md.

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
        Transfer weights of per-face curvatures (docs/methods.md, "Transfer
        (Eq. 10) and the weighting option"): ``φ'_tp`` (``"paper"``, Eq. 10
        exactly) or ``φ'_tp·A_t`` (``"area"``, the default, chosen on the
        anisotropic-phantom benchmark). Applies to the triangular H and G and
        the barycentric mean; normals and directions always use ``φ'_tp``.
    normal_iterations : int
        Refinements of the ``"tip"`` normal, 0 to
        :data:`~lesioncurv.curvature.options.MAX_NORMAL_ITERATIONS`
        (docs/methods.md, "Vertex normals and the normal/angle circularity").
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
        sums to the mesh area), ``projected_angle_sum`` (φ'_p, 2π at
        interior vertices) and ``boundary`` (bool: on an edge of one face; open
        meshes are computed, finite there). Vertices without a non-degenerate
        face get NaN in every field except ``vertex_area`` and ``boundary``.

    Raises
    ------
    lesioncurv.errors.MeshError
        On malformed or unsound meshes (:func:`lesioncurv.mesh.validate_mesh`).
    lesioncurv.errors.ConfigError
        On unknown ``methods``, and on the options the configuration refuses
        too (:class:`CurvatureOptions`).

    Warns
    -----
    RuntimeWarning
        On an unwelded triangle soup (curvature 0 everywhere).

    Notes
    -----
    Meshes of at least ``geometry.SPLIT_MIN_FACES`` faces are processed as two
    halves on two threads (``geometry.get_num_threads()``; one with
    ``LESIONCURV_THREADS=1``); the split depends on the mesh only, so the bits
    do not depend on the threads. Scratch arrays are kept for the next call
    (``geometry.clear_workspaces()`` frees them); returned arrays are fresh,
    the per-vertex scalars rows of one (k, n) array (docs/methods.md, "Implementation and speed").
    """
    options = checked_options(
        "curvatures()", normals=normals, weighting=weighting, normal_iterations=normal_iterations
    )
    wanted = _wanted_methods(methods)
    with workspace() as scratch:
        return _curvatures(vertices, faces, options, wanted, scratch)


def _wanted_methods(methods: Collection[str] | None) -> set[str]:
    """Return the set of :data:`METHODS` a ``methods=`` argument asks for (None: all)."""
    if methods is None:
        return set(METHODS)
    if isinstance(methods, str):
        methods = (methods,)
    choices = ", ".join(METHODS)
    try:
        wanted = set(methods)
    except TypeError:  # not iterable, or unhashable items
        raise ConfigError(
            f"curvatures(): 'methods' must be a list of method names ({choices}); "
            f"got {shown(methods)}"
        ) from None
    unknown = wanted - set(METHODS)
    if unknown:
        raise ConfigError(
            f"curvatures(): 'methods' must name methods among {choices}; "
            f"got {', '.join(sorted(map(repr, unknown)))}"
        )
    return wanted


def _checked_geometry(
    vertices: object, faces: object, normals: str, normal_iterations: int, scratch: Workspace
) -> tuple[MeshGeometry, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Return the geometry and the corner adjacency of a mesh, after checking it."""
    v, f = validate_mesh(vertices, faces, topology=False)
    # the corner adjacency of the vertex passes also serves the edge check (which
    # then costs one scan of each vertex's corners, no sort of its own)
    adjacency = _corner_adjacency(f, v.shape[0], scratch)
    start, _, dest, source = adjacency
    boundary = check_edges(f, v.shape[0], corners=(start, dest, source))
    _warn_if_triangle_soup(v, f, boundary)
    return _mesh_geometry(v, f, boundary, normals, int(normal_iterations), scratch), adjacency


def _warn_if_triangle_soup(vertices: np.ndarray, faces: np.ndarray, boundary: np.ndarray) -> None:
    """Warn when no face shares an edge with another although vertices coincide.

    Such a mesh has every curvature 0 (each face is a flat patch of its own):
    an unwelded triangle soup, as an STL file is read without merging its
    vertices. A closed mesh (every surface lesioncurv builds) has no boundary
    vertex and costs one ``any``; an open one, one pass over its faces.
    """
    if len(faces) < 2 or not boundary.any():
        return
    referenced = np.zeros(len(vertices), dtype=bool)
    referenced[faces.reshape(-1)] = True
    if (referenced & ~boundary).any():
        return
    distinct = len(np.unique(vertices[referenced], axis=0))
    if distinct < np.count_nonzero(referenced):
        warnings.warn(
            f"curvatures(): every vertex is on an open edge although "
            f"{np.count_nonzero(referenced) - distinct} vertices repeat another's position: "
            "an unwelded triangle soup (e.g. an STL read without merging vertices), whose "
            "curvature is 0 everywhere; merge coincident vertices first "
            "(trimesh.Trimesh(vertices, faces) merges them)",
            RuntimeWarning,
            stacklevel=5,  # the caller of curvatures()
        )


def _curvatures(
    vertices: object,
    faces: object,
    options: CurvatureOptions,
    wanted: set[str],
    scratch: Workspace,
) -> dict[str, np.ndarray]:
    """:func:`curvatures` with its options checked, scratch arrays from ``scratch``."""
    geom, adjacency = _checked_geometry(
        vertices, faces, options.normals, options.normal_iterations, scratch
    )
    means = [name for name in _VERTEX_MEANS if name in wanted]
    names = _scalar_names("triangular" in wanted, "vertex" in wanted, means)
    # every per-vertex scalar result is a row of one block: one large allocation
    # (huge-page advice) instead of up to 14 separate ones
    block = np.empty((len(names), geom.n_vertices))
    out: dict[str, np.ndarray] = dict(zip(names, block, strict=True))

    q = (
        _run_kernel(geom, options.weighting, scratch=scratch)
        if wanted & {"triangular", "laplace_beltrami", "barycentric", "direction"}
        else {}
    )
    if "direction" in wanted:
        out["principal_direction"] = _vertex_directions(geom, q["direction"], adjacency)
    if "concentrated" in wanted:
        _concentrated_mean(geom, adjacency, out["H_concentrated"], scratch)

    def finish(index: int, lo: int, hi: int) -> None:
        _vertex_results(geom, q, out, "triangular" in wanted, means, lo, hi)

    run_split(finish, split_ranges(geom.n_vertices, geom.n_faces))
    return _with_mesh_fields(out, geom)


def _scalar_names(triangular: bool, vertex: bool, means: list[str]) -> list[str]:
    """Return the names of the per-vertex scalar results, in result order."""
    names = ["H_triangular", "G_triangular", "k1_triangular", "k2_triangular"] * triangular
    if vertex or means:
        names.append("G_vertex")  # the means' k1, k2 pair with it
    for name in means:
        names += [f"H_{name}", f"k1_{name}", f"k2_{name}"]
    return names


def _vertex_results(
    geom: MeshGeometry,
    q: dict[str, np.ndarray],
    out: dict[str, np.ndarray],
    triangular: bool,
    means: list[str],
    lo: int,
    hi: int,
) -> None:
    """Write the per-vertex results of vertices lo:hi from their sums ``q`` into ``out``
    (``H_concentrated`` is there already)."""

    def divide(num: np.ndarray, den: np.ndarray, into: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.divide(num[lo:hi], den[lo:hi], out=into[lo:hi])

    def principal(kind: str, G: np.ndarray) -> None:
        # derived.principal_curvatures' operations in place (root in k2, no temporaries):
        # the same bits, and one kernel fewer to compile for a pass numpy does at memory speed
        H, k1, root = out[f"H_{kind}"][lo:hi], out[f"k1_{kind}"][lo:hi], out[f"k2_{kind}"][lo:hi]
        np.multiply(H, H, out=root)
        np.subtract(root, G[lo:hi], out=root)
        np.maximum(root, 0.0, out=root)
        np.sqrt(root, out=root)
        np.add(H, root, out=k1)
        np.subtract(H, root, out=root)

    if triangular:
        divide(q["H_num"], q["w_sum"], out["H_triangular"])
        divide(q["G_num"], q["w_sum"], out["G_triangular"])
        principal("triangular", out["G_triangular"])
    if "G_vertex" in out:
        # angle deficit (Eqs. 11-12): (φ'_p − φ_p)/(A_p/3). Inside a closed umbrella
        # Σφ'_p is 2π exactly (docs/methods.md, "Vertex Gaussian"): take 2π there,
        # so a fold in the projected umbrella cannot break Gauss–Bonnet; only a
        # boundary vertex's Σφ'_p is less than a full turn.
        deficit = out["G_vertex"][lo:hi]
        turn = np.where(geom.boundary[lo:hi], geom.projected_tip_angle_sums[lo:hi], 2.0 * np.pi)
        np.subtract(turn, geom.tip_angle_sums[lo:hi], out=deficit)
        divide(out["G_vertex"], geom.vertex_areas, out["G_vertex"])
    for name in means:
        if name == "laplace_beltrami":  # Eq. 13, signed by n_p
            with np.errstate(invalid="ignore", divide="ignore"):
                np.divide(
                    q["lb_num"][lo:hi], 4.0 * geom.mixed_areas[lo:hi], out=out[f"H_{name}"][lo:hi]
                )
        elif name == "barycentric":  # Eqs. 18-19
            H = divide(q["b_num"], q["b_den"], out[f"H_{name}"])
            # a vertex none of whose corners is usable (n_p ⟂ every N_t) gets 0, not NaN
            H[q["b_den"][lo:hi] <= 0] = 0.0
        principal(name, out["G_vertex"])


def _with_mesh_fields(out: dict[str, np.ndarray], geom: MeshGeometry) -> dict[str, np.ndarray]:
    """Return ``out`` with the geometry's per-vertex fields added and NaN at the vertices
    without a non-degenerate face (except their area and boundary flag)."""
    out["normal"] = geom.vertex_normals
    out["vertex_area"] = geom.vertex_areas
    out["projected_angle_sum"] = geom.projected_tip_angle_sums
    missing = ~geom.has_face
    if missing.any():
        for key, value in out.items():
            if key != "vertex_area":
                value[missing] = np.nan
    out["boundary"] = geom.boundary
    return out
