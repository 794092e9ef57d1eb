"""Per-face and per-corner geometry shared by every curvature method.

Everything here is computed once per mesh by :func:`mesh_geometry` and reused
by :func:`lesioncurv.curvature.curvatures` and
:func:`lesioncurv.curvature.face_curvatures` (SPEC.md, "Per-face building
blocks"; paper Eqs. 2, 6–10).

Corner convention. Face ``t`` has corners ``k = 0, 1, 2`` at vertices
``x_0, x_1, x_2`` (``a, b, c`` in the paper). Edge ``E_k`` is the edge
*opposite* corner ``k``, oriented along the face: ``E_k = x_{k+2} − x_{k+1}``
(so ``E_0 = c − b``, ``E_1 = a − c``, ``E_2 = b − a``). The two edges leaving
corner ``k`` are ``E_{k+2}`` (to the next corner) and ``−E_{k+1}`` (to the
previous one), and ``N_t = E_1 × E_2 = (b − a) × (c − a)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from lesioncurv.curvature import _kernels as _k
from lesioncurv.errors import MeshError

__all__ = [
    "DEGENERATE_TOLERANCE",
    "NORMAL_RULES",
    "PARALLEL_MIN_FACES",
    "MeshGeometry",
    "mesh_geometry",
    "parallel_chunks",
    "scatter_to_vertices",
    "validate_mesh",
]

#: Vertex-normal rules (paper Sec. 2.5, SPEC "The normal/angle circularity").
NORMAL_RULES = ("tip", "angle", "area", "max")

#: A face is degenerate when ``2·A_t <= DEGENERATE_TOLERANCE · L²`` with ``L``
#: its longest edge, i.e. its smallest angle is below ~1e-12 rad, or all its
#: corners coincide. See docs/methods.md, "Degenerate meshes".
DEGENERATE_TOLERANCE = 1e-12

# faces per block of the projected-angle passes (atan2 arguments ≈ 3.5 MiB, kept in cache)
_BLOCK = 65536
#: Meshes with at least this many faces run the parallel kernels when numba has
#: more than one thread; ``None`` (the default) keeps every mesh on the serial
#: kernels. Measured on the shared 2-core development machine (load 5–7), the
#: parallel path was slower at every size, and libgomp's spinning threads slowed
#: the serial calls after it (docs/methods.md, "Implementation and speed"). With
#: idle cores, set it, e.g. ``geometry.PARALLEL_MIN_FACES = 200_000`` (a value
#: not tuned here: this machine had no idle cores to measure on).
PARALLEL_MIN_FACES: int | None = None

# at most this many per-chunk vertex accumulators (extra memory grows with the count)
_MAX_CHUNKS = 8


def parallel_chunks(n_faces: int) -> int:
    """Return the number of face chunks the kernels run in parallel; 1 means the serial kernels.

    ``min(numba.get_num_threads(), 8)`` for meshes of at least
    :data:`PARALLEL_MIN_FACES` faces (if set), else 1. A caller pins the engine
    to one thread with ``numba.set_num_threads(1)`` or ``NUMBA_NUM_THREADS=1``.
    """
    if PARALLEL_MIN_FACES is None or n_faces < PARALLEL_MIN_FACES:
        return 1
    return max(1, min(numba.get_num_threads(), _MAX_CHUNKS))


@dataclass(frozen=True, eq=False)
class MeshGeometry:
    """Geometry of a triangle mesh shared by all curvature methods.

    Arrays indexed by face have length ``m``; per-corner arrays are ``(m, 3)``
    with column ``k`` the corner at ``faces[:, k]``; per-vertex arrays have
    length ``n``. Degenerate faces (see :data:`DEGENERATE_TOLERANCE`) have a
    zero unit normal, zero cotangents and zero mixed area, and carry no weight
    in any transfer. Derived arrays (``face_areas``, ``cotangents``, ``edges``,
    ...) are properties computed on demand.
    """

    vertices: np.ndarray
    """(n, 3) float64 vertex coordinates."""
    faces: np.ndarray
    """(m, 3) intp vertex indices, counter-clockwise seen from outside."""
    double_face_areas: np.ndarray
    """(m,) ``|N_t| = 2·A_t`` with ``N_t = (b − a) × (c − a)`` (paper Eq. 2)."""
    face_normals: np.ndarray
    """(m, 3) unit ``n_t``; zero on degenerate faces."""
    degenerate: np.ndarray
    """(m,) bool, True for degenerate faces."""
    corner_dots: np.ndarray
    """(m, 3) dot product of the two edges leaving each corner (``2A_t·cot φ_tp``)."""
    tip_angles: np.ndarray
    """(m, 3) tip angle ``φ_tp`` in [0, π] (paper Fig. 2)."""
    vertex_normals: np.ndarray
    """(n, 3) unit vertex normals ``n_p`` by the chosen rule."""
    projected_tip_angles: np.ndarray
    """(m, 3) ``φ'_tp`` measured in the plane perpendicular to the final ``n_p`` (Eqs. 7–8)."""
    solid_angles: np.ndarray
    """(m,) ω_t, solid angle of the three vertex normals (Eq. 3); 0 on degenerate faces."""
    tip_angle_sums: np.ndarray
    """(n,) ``φ_p = Σ φ_tp`` over all incident faces (Eq. 11)."""
    projected_tip_angle_sums: np.ndarray
    """(n,) ``φ'_p = Σ φ'_tp`` over all incident faces (Eq. 9); 2π at an interior vertex."""
    valid_projected_tip_angle_sums: np.ndarray
    """(n,) ``Σ φ'_tp`` over the non-degenerate incident faces (the transfer denominator)."""
    vertex_areas: np.ndarray
    """(n,) ``A_p/3 = Σ A_t / 3``; sums to the mesh area."""
    mixed_areas: np.ndarray
    """(n,) mixed Voronoi area ``A'_p`` (Meyer et al. 2003)."""
    has_face: np.ndarray
    """(n,) bool, True where the vertex belongs to at least one non-degenerate face."""
    normal_rule: str
    """The vertex normal rule used."""
    normal_iterations: int
    """Refinements of the tip-angle normal applied (0 unless the rule is ``tip``)."""

    @property
    def face_areas(self) -> np.ndarray:
        """(m,) ``A_t = |N_t|/2``."""
        return 0.5 * self.double_face_areas

    @property
    def cotangents(self) -> np.ndarray:
        """(m, 3) ``cot φ_tp = dots/(2A_t)``; zero on degenerate faces (computed on demand;
        the kernels recompute it per face instead of storing it)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = self.corner_dots * (1.0 / self.double_face_areas)[:, None]
        cot[self.degenerate] = 0.0
        return cot

    @property
    def face_cross(self) -> np.ndarray:
        """(m, 3) ``N_t = (b − a) × (c − a) = 2A_t·n_t`` (paper Eq. 2); zero if degenerate."""
        return self.face_normals * self.double_face_areas[:, None]

    @property
    def n_vertices(self) -> int:
        """Number of vertices ``n``."""
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of faces ``m``."""
        return int(self.faces.shape[0])

    @property
    def edges(self) -> np.ndarray:
        """(m, 3, 3) edge opposite each corner, ``E_k = x_{k+2} − x_{k+1}`` (computed on demand;
        the kernels gather vertices instead of storing it)."""
        corners = self.vertices[self.faces]
        return corners[:, [2, 0, 1]] - corners[:, [1, 2, 0]]

    def vertex_face_incidence(self) -> sp.csr_matrix:
        """Return the (n, m) sparse vertex–face incidence matrix (1 where vertex p is in face t)."""
        m = self.n_faces
        rows = self.faces.reshape(-1)
        cols = np.repeat(np.arange(m), 3)
        data = np.ones(3 * m)
        return sp.csr_matrix((data, (rows, cols)), shape=(self.n_vertices, m))

    @property
    def corner_vertices(self) -> np.ndarray:
        """(3m,) vertex index of every corner, face-major (``faces.ravel()``)."""
        return self.faces.reshape(-1)


def validate_mesh(vertices: object, faces: object) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)`` as float64 (n, 3) and intp (m, 3) arrays, or raise.

    Raises
    ------
    MeshError
        If the shapes are not (n, 3) and (m, 3), the mesh is empty, the
        vertices are not real numbers or not finite, the faces are not
        integers, or a face index is outside ``[0, n)``.
    """
    try:
        v = np.asarray(vertices)
        f = np.asarray(faces)
    except Exception as exc:  # ragged lists and the like
        raise MeshError(f"<array>: cannot read the mesh as arrays: {exc}") from exc
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"<array>: vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"<array>: faces must have shape (m, 3), got {f.shape}")
    if v.shape[0] == 0:
        raise MeshError("<array>: the mesh has no vertices")
    if f.shape[0] == 0:
        raise MeshError("<array>: the mesh has no faces")
    if v.dtype == np.bool_ or not (
        np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)
    ):
        raise MeshError(f"<array>: vertices must be real numbers, got dtype {v.dtype}")
    if not (np.issubdtype(f.dtype, np.integer)) or f.dtype == np.bool_:
        raise MeshError(f"<array>: faces must be integer vertex indices, got dtype {f.dtype}")
    v = np.ascontiguousarray(v, dtype=np.float64)
    if not np.isfinite(v).all():
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise MeshError(f"<array>: vertex {bad} has a non-finite coordinate {v[bad].tolist()}")
    lo = f.min()
    hi = f.max()
    if lo < 0 or hi >= v.shape[0]:
        bad_face = int(np.flatnonzero(((f < 0) | (f >= v.shape[0])).any(axis=1))[0])
        raise MeshError(
            f"<array>: face {bad_face} = {f[bad_face].tolist()} has a vertex index outside "
            f"[0, {v.shape[0]})"
        )
    f = np.ascontiguousarray(f, dtype=np.intp)
    return v, f


def scatter_to_vertices(faces: np.ndarray, values: np.ndarray, n_vertices: int) -> np.ndarray:
    """Return the per-vertex sums of per-corner ``values`` (m, 3) as an (n,) array.

    Uses :func:`numpy.bincount` (no ``np.add.at``). The curvature kernels
    scatter inside their compiled loops; this is for callers and tests.
    """
    return np.bincount(faces.reshape(-1), weights=values.reshape(-1), minlength=n_vertices)


def mesh_geometry(
    vertices: object,
    faces: object,
    *,
    normals: str = "tip",
    normal_iterations: int = 1,
) -> MeshGeometry:
    """Return the :class:`MeshGeometry` of a mesh: areas, angles, cotangents, normals.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Vertex coordinates in mm.
    faces : (m, 3) array_like of int
        Vertex indices, counter-clockwise seen from outside.
    normals : {"tip", "angle", "area", "max"}
        Vertex normal rule (SPEC "The normal/angle circularity", paper
        Sec. 2.5). ``"angle"``: ``n⁰ = (Σ φ_tp n_t)⁰``. ``"tip"``: starting
        from ``n⁰``, ``normal_iterations`` times ``n = (Σ φ'_tp n_t)⁰`` with
        ``φ'`` measured against the previous normal. ``"area"``:
        ``(Σ A_t n_t)⁰``. ``"max"``: Max (1999), ``(Σ N_t/(|e1|²|e2|²))⁰``.
    normal_iterations : int
        Number of refinements of the ``"tip"`` normal (0 gives ``"angle"``).
        Ignored by the other rules.

    Returns
    -------
    MeshGeometry
        The shared geometry; projected tip angles are measured against the
        final vertex normals.

    Raises
    ------
    MeshError
        On malformed input (see :func:`validate_mesh`).
    ValueError
        On an unknown normal rule or a negative ``normal_iterations``.
    """
    if normals not in NORMAL_RULES:
        raise ValueError(f"normals must be one of {NORMAL_RULES}, got {normals!r}")
    if isinstance(normal_iterations, bool) or not isinstance(normal_iterations, (int, np.integer)):
        raise ValueError(f"normal_iterations must be an integer >= 0, got {normal_iterations!r}")
    if normal_iterations < 0:
        raise ValueError(f"normal_iterations must be >= 0, got {normal_iterations}")
    v, f = validate_mesh(vertices, faces)
    rule = {"tip": _k.RULE_ANGLE, "angle": _k.RULE_ANGLE, "area": _k.RULE_AREA, "max": _k.RULE_MAX}
    n = v.shape[0]
    chunks = parallel_chunks(f.shape[0])
    parallel = chunks > 1
    (
        double_area,
        corner_dots,
        face_normals,
        degenerate,
        vertex_areas,
        mixed,
        normal_sum,
    ) = (
        _k.face_basics_parallel(v, f, DEGENERATE_TOLERANCE, rule[normals], chunks)
        if parallel
        else _k.face_basics(v, f, DEGENERATE_TOLERANCE, rule[normals])
    )
    m = f.shape[0]
    want_normals = normals in ("tip", "angle")

    def add_sums(angles: np.ndarray, lo: int, hi: int, parts: np.ndarray) -> None:
        # per-vertex angle sums of faces lo:hi, right after their angles (still in cache)
        if parallel:
            _k.add_angle_sums_parallel(f, angles, face_normals, degenerate, lo, hi, parts)
        else:
            _k.add_angle_sums(f, angles, face_normals, degenerate, lo, hi, parts[0])

    def total(parts: np.ndarray) -> np.ndarray:
        return _k.sum_parts(parts) if parallel else parts[0]

    def projected_arguments(block: slice, solid: bool) -> tuple[np.ndarray, ...]:
        args = (v, f[block], double_area[block], corner_dots[block], degenerate[block], vn, solid)
        if parallel:
            return _k.projected_angle_arguments_parallel(*args, chunks)
        return _k.projected_angle_arguments(*args)

    # numpy's arctan2 is SIMD-vectorised (several times faster than a scalar loop);
    # all blocked passes: serial, one running sum; parallel, one sum per chunk
    tip = np.empty((m, 3))
    parts = np.zeros((chunks, n, 5 if want_normals else 2))
    for lo in range(0, m, _BLOCK):
        block = slice(lo, lo + _BLOCK)
        np.arctan2(double_area[block, None], corner_dots[block], out=tip[block])
        add_sums(tip, lo, min(lo + _BLOCK, m), parts)
    tip_sums, valid_tip_sums, angle_normal_sum = _k.split_angle_sums(total(parts))
    has_face = valid_tip_sums > 0.0  # a non-degenerate face has all tip angles > 0
    if want_normals:
        normal_sum = angle_normal_sum

    def unit(vectors: np.ndarray) -> np.ndarray:
        # a zero sum (faces that cancel, or no face) takes the first face's normal
        fallback = np.zeros((0, 3))
        if _k.has_zero_rows(vectors):
            fallback = _k.first_face_normals(f, face_normals, degenerate, n)
        return _k.normalise(vectors, fallback)

    vn = unit(normal_sum)
    iterations = int(normal_iterations) if normals == "tip" else 0
    for _ in range(iterations):
        # in blocks of faces, so that the atan2 arguments stay in cache (the
        # angles themselves are not kept: only their normal sums are needed);
        # the serial path has one running sum, the parallel one a sum per chunk
        parts = np.zeros((chunks, n, 3))
        for lo in range(0, m, _BLOCK):
            block = slice(lo, lo + _BLOCK)
            y, x, _, _ = projected_arguments(block, False)
            block_args = (f[block], np.arctan2(y, x), face_normals[block], degenerate[block])
            if parallel:
                _k.add_angle_normals_parallel(*block_args, parts)
            else:
                _k.add_angle_normals(*block_args, parts[0])
        vn = unit(total(parts))
    phi_p = np.empty((m, 3))
    solid_angles = np.empty(m)
    parts = np.zeros((chunks, n, 2))
    for lo in range(0, m, _BLOCK):
        block = slice(lo, lo + _BLOCK)
        y, x, num, den = projected_arguments(block, True)
        np.arctan2(y, x, out=phi_p[block])
        np.arctan2(num, den, out=solid_angles[block])
        add_sums(phi_p, lo, min(lo + _BLOCK, m), parts)
    solid_angles *= 2.0
    solid_angles[degenerate] = 0.0
    phi_sums, valid_sums, _ = _k.split_angle_sums(total(parts))
    return MeshGeometry(
        vertices=v,
        faces=f,
        double_face_areas=double_area,
        face_normals=face_normals,
        degenerate=degenerate,
        corner_dots=corner_dots,
        tip_angles=tip,
        vertex_normals=vn,
        projected_tip_angles=phi_p,
        solid_angles=solid_angles,
        tip_angle_sums=tip_sums,
        projected_tip_angle_sums=phi_sums,
        valid_projected_tip_angle_sums=valid_sums,
        vertex_areas=vertex_areas,
        mixed_areas=mixed,
        has_face=has_face,
        normal_rule=normals,
        normal_iterations=iterations,
    )
