"""Per-face and per-corner geometry shared by every curvature method.

Everything here is computed once per mesh by :func:`mesh_geometry` and reused
by :func:`lesioncurv.curvature.curvatures` and
:func:`lesioncurv.curvature.face_curvatures` (docs/methods.md, "Per-face
building blocks" and "Vertex normals and the normal/angle circularity"; paper
Eqs. 2, 6–10).

Corner convention. Face ``t`` has corners ``k = 0, 1, 2`` at vertices
``x_0, x_1, x_2`` (``a, b, c`` in the paper). Edge ``E_k`` is the edge
*opposite* corner ``k``, oriented along the face: ``E_k = x_{k+2} − x_{k+1}``
(so ``E_0 = c − b``, ``E_1 = a − c``, ``E_2 = b − a``). The two edges leaving
corner ``k`` are ``E_{k+2}`` (to the next corner) and ``−E_{k+1}`` (to the
previous one), and ``N_t = E_1 × E_2 = (b − a) × (c − a)``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import math
import os
import threading
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from lesioncurv.curvature import _kernels as _k
from lesioncurv.curvature.options import NORMAL_RULES, checked_options
from lesioncurv.mesh import check_edges, validate_mesh

__all__ = [
    "DEGENERATE_TOLERANCE",
    "NORMAL_RULES",
    "SPLIT_MIN_FACES",
    "WORKSPACE_LIMIT",
    "MeshGeometry",
    "Workspace",
    "clear_workspaces",
    "get_num_threads",
    "mesh_geometry",
    "scatter_to_vertices",
    "set_num_threads",
    "validate_mesh",
]

#: A face is degenerate when ``2·A_t <= DEGENERATE_TOLERANCE · L²`` with ``L``
#: its longest edge, i.e. its smallest angle is below ~1e-12 rad, or all its
#: corners coincide. See docs/methods.md, "Degenerate meshes".
DEGENERATE_TOLERANCE = 1e-12

# faces per block of the arctangent passes: the block's atan2 arguments and
# angles (a few (BLOCK, 3) float64 buffers) stay in the core's cache between
# the compiled pass that writes them, numpy's arctan2 and the pass that reads them
BLOCK = 16384

#: Meshes with at least this many faces are processed as two halves (of the
#: faces, and of the vertices for the vertex passes), each half with its own
#: per-vertex sums, added in a fixed order. The halves run on two threads when
#: :func:`get_num_threads` allows; the split depends on the mesh only, so the
#: values are the same bits whatever the number of threads.
SPLIT_MIN_FACES = 50_000

_threads: int | None = None
_pool: tuple[int, ThreadPoolExecutor] | None = None


def get_num_threads() -> int:
    """Return the number of threads the curvature engine uses (1 or 2).

    The default is 2 when the process may run on at least two CPUs, unless the
    environment variable ``LESIONCURV_THREADS`` says otherwise (a value that is
    not an integer warns and means 1); :func:`set_num_threads` overrides both.
    The batch runner's workers use 1.
    """
    global _threads
    if _threads is None:
        try:
            cpus = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not Linux
            cpus = os.cpu_count() or 1
        setting = os.environ.get("LESIONCURV_THREADS", "").strip()
        try:
            wanted = int(setting) if setting else cpus
        except ValueError:
            warnings.warn(
                f"LESIONCURV_THREADS={setting!r} is not an integer; the curvature engine "
                "uses 1 thread",
                RuntimeWarning,
                stacklevel=2,
            )
            wanted = 1
        _threads = 2 if wanted >= 2 and cpus >= 2 else 1
    return _threads


def set_num_threads(threads: int) -> None:
    """Set the number of threads of the curvature engine: 1 (serial) or 2.

    Values do not depend on it (see :data:`SPLIT_MIN_FACES`), only speed.
    """
    global _threads
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    _threads = min(int(threads), 2)


def split_ranges(size: int, n_faces: int) -> list[tuple[int, int]]:
    """Return the ranges ``[(lo, hi), ...]`` that split ``range(size)``: two halves when the
    mesh has at least :data:`SPLIT_MIN_FACES` faces, else the whole range."""
    if n_faces < SPLIT_MIN_FACES or size < 2:
        return [(0, size)]
    return [(0, size // 2), (size // 2, size)]


def run_split(task: Callable[[int, int, int], None], ranges: list[tuple[int, int]]) -> None:
    """Call ``task(index, lo, hi)`` for every range, on two threads when allowed.

    The kernels release the GIL (``nogil``) and so does numpy's ``arctan2``.
    """
    global _pool
    if len(ranges) == 1 or get_num_threads() == 1:
        for index, (lo, hi) in enumerate(ranges):
            task(index, lo, hi)
        return
    if _pool is None or _pool[0] != os.getpid():  # a forked child gets its own pool
        _pool = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="lesioncurv"))
    futures = [_pool[1].submit(task, i, lo, hi) for i, (lo, hi) in enumerate(ranges[1:], 1)]
    try:
        task(0, *ranges[0])
    finally:
        # wait even when this half failed: the other half writes into arrays (scratch
        # included) that must not be reused before it is done
        concurrent.futures.wait(futures)
    for future in futures:
        future.result()


#: Bytes of scratch arrays an engine call may keep for the next call (see
#: :class:`Workspace`); a call that needed more frees its scratch on return.
WORKSPACE_LIMIT = 1 << 30

_free_workspaces: list[Workspace] = []
_workspace_lock = threading.Lock()


class Workspace:
    """Scratch arrays of one engine call, kept for the next call.

    :func:`lesioncurv.curvature.curvatures` needs about 250 bytes of
    per-call scratch per face (per-vertex sums, face directions, the corner
    adjacency, dihedral-angle arguments). Freshly mapped memory costs a
    first-touch page fault per page, and glibc returns large freed blocks to
    the kernel, so allocating it anew on every call cost 0.05–0.6 s of system
    time at 1M faces (more than VTK's whole call, and the most variable part of
    the time). The engine therefore keeps its scratch between calls, up to
    :data:`WORKSPACE_LIMIT` bytes; :func:`clear_workspaces` frees it. Scratch
    never leaves the engine: every array a function returns is fresh.
    """

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    def array(
        self, name: str, shape: tuple[int, ...], dtype: type = np.float64, *, zero: bool = False
    ) -> np.ndarray:
        """Return the scratch array ``name`` viewed as ``shape`` (contents undefined unless
        ``zero``), growing its buffer when it is too small."""
        size = math.prod(shape)
        buffer = self._arrays.get(name)
        if buffer is None or buffer.dtype != dtype or buffer.size < size:
            buffer = np.empty(size, dtype=dtype)
            self._arrays[name] = buffer
        view = buffer[:size].reshape(shape)
        if zero:
            view.fill(0)
        return view

    @property
    def nbytes(self) -> int:
        """Bytes held."""
        return sum(a.nbytes for a in self._arrays.values())


@contextlib.contextmanager
def workspace() -> Iterator[Workspace]:
    """Lend a :class:`Workspace` for one call (each concurrent caller gets its own)."""
    with _workspace_lock:
        lent = _free_workspaces.pop() if _free_workspaces else Workspace()
    try:
        yield lent
    finally:
        if lent.nbytes <= WORKSPACE_LIMIT:
            with _workspace_lock:
                if len(_free_workspaces) < 2:
                    _free_workspaces.append(lent)


def clear_workspaces() -> None:
    """Free the scratch arrays the engine keeps between calls."""
    with _workspace_lock:
        _free_workspaces.clear()


def add_parts(parts: list[np.ndarray]) -> np.ndarray:
    """Return ``parts[0]`` with the other halves' sums added, in order (in place; the rows
    split in two halves on two threads when allowed)."""
    if len(parts) == 1:
        return parts[0]

    def add(index: int, lo: int, hi: int) -> None:
        for part in parts[1:]:
            parts[0][lo:hi] += part[lo:hi]

    run_split(add, split_ranges(parts[0].shape[0], SPLIT_MIN_FACES))
    return parts[0]


@dataclass(frozen=True, eq=False)
class MeshGeometry:
    """Geometry of a triangle mesh shared by all curvature methods.

    Arrays indexed by face have length ``m``; per-corner arrays are ``(m, 3)``
    with column ``k`` the corner at ``faces[:, k]``; per-vertex arrays have
    length ``n``. Degenerate faces (see :data:`DEGENERATE_TOLERANCE`) have a
    zero unit normal, zero cotangents and zero mixed area, and carry no weight
    in any transfer. Derived arrays (``corner_dots``, ``tip_angles``,
    ``face_areas``, ``cotangents``, ``edges``, ...) are properties computed on
    demand.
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
    boundary: np.ndarray
    """(n,) bool, True at the vertices of a boundary edge (an edge of one face; see
    :func:`lesioncurv.mesh.check_edges`)."""
    normal_rule: str
    """The vertex normal rule used."""
    normal_iterations: int
    """Refinements of the tip-angle normal applied (0 unless the rule is ``tip``)."""

    @cached_property
    def corner_dots(self) -> np.ndarray:
        """(m, 3) dot product of the two edges leaving each corner (``2A_t·cot φ_tp``;
        computed on first use: the kernels recompute it per face instead of storing it)."""
        return _k.corner_dots(self.vertices, self.faces)

    @cached_property
    def tip_angles(self) -> np.ndarray:
        """(m, 3) tip angle ``φ_tp = atan2(2A_t, dots)`` in [0, π] (paper Fig. 2; computed on
        first use, the same values :func:`mesh_geometry` summed)."""
        return np.arctan2(self.double_face_areas[:, None], self.corner_dots)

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
        Vertex normal rule (docs/methods.md, "Vertex normals and the
        normal/angle circularity"; paper Sec. 2.5). ``"angle"``:
        ``n⁰ = (Σ φ_tp n_t)⁰``. ``"tip"``: starting from ``n⁰``,
        ``normal_iterations`` times ``n = (Σ φ'_tp n_t)⁰`` with ``φ'``
        measured against the previous normal. ``"area"``: ``(Σ A_t n_t)⁰``.
        ``"max"``: Max (1999), ``(Σ N_t/(|e1|²|e2|²))⁰``.
    normal_iterations : int
        Number of refinements of the ``"tip"`` normal, 0 to
        :data:`~lesioncurv.curvature.options.MAX_NORMAL_ITERATIONS` (0 gives
        ``"angle"``). Ignored by the other rules.

    Returns
    -------
    MeshGeometry
        The shared geometry; projected tip angles are measured against the
        final vertex normals.

    Raises
    ------
    MeshError
        On malformed input or an unsound mesh (see
        :func:`lesioncurv.mesh.validate_mesh`).
    lesioncurv.errors.ConfigError
        (a ValueError) on an option the configuration refuses too
        (:class:`~lesioncurv.curvature.CurvatureOptions`): an unknown normal
        rule, or a ``normal_iterations`` that is no integer within its bounds.
    """
    options = checked_options(
        "mesh_geometry()", normals=normals, normal_iterations=normal_iterations
    )
    v, f = validate_mesh(vertices, faces, topology=False)
    boundary = check_edges(f, v.shape[0])
    return _mesh_geometry(v, f, boundary, options.normals, options.normal_iterations, None)


#: The face-basics kernel's rule for the first vertex normals of each ``normals`` choice
#: (``tip`` starts from the angle normal and refines it).
_FIRST_NORMALS = {
    "tip": _k.RULE_ANGLE,
    "angle": _k.RULE_ANGLE,
    "area": _k.RULE_AREA,
    "max": _k.RULE_MAX,
}


def _mesh_geometry(
    v: np.ndarray,
    f: np.ndarray,
    boundary: np.ndarray,
    normals: str,
    normal_iterations: int,
    scratch: Workspace | None,
) -> MeshGeometry:
    """:func:`mesh_geometry` of a mesh checked by the caller (arrays, edges and options;
    ``boundary`` from :func:`lesioncurv.mesh.check_edges`). With ``scratch``, the per-face
    arrays of the result live in it (for a geometry private to one engine call); the
    per-vertex ones are always fresh (:func:`curvatures` returns some of them)."""
    n = v.shape[0]
    # (without a workspace, a fresh one: every array is a new allocation)
    passes = _GeometryPasses(v, f, scratch if scratch is not None else Workspace())
    total = passes.face_basics(normals)
    # the per-vertex results are rows of one block: one large allocation (huge-page
    # advice) instead of five of 8n bytes each (4 MB at 500k vertices: below numpy's
    # 4 MiB threshold, so each would take ~1000 first-touch page faults per call)
    per_vertex = np.empty((5, n))
    vertex_areas, mixed, tip_sums, projected_sums, valid_projected_sums = per_vertex
    per_vertex[:3] = total[:, :3].T
    has_face = total[:, 3] > 0.0  # a non-degenerate face has all tip angles > 0
    vn = passes.unit(np.ascontiguousarray(total[:, 4:]), np.empty((n, 3)))
    # the normal and angle sums below reuse the buffers of these sums (done with)
    iterations = int(normal_iterations) if normals == "tip" else 0
    passes.refine_normals(vn, iterations)
    per_vertex[3:] = passes.projected_angles(vn).T
    return MeshGeometry(
        vertices=v,
        faces=f,
        double_face_areas=passes.double_area,
        face_normals=passes.face_normals,
        degenerate=passes.degenerate,
        vertex_normals=vn,
        projected_tip_angles=passes.projected_tip_angles,
        solid_angles=passes.solid_angles,
        tip_angle_sums=tip_sums,
        projected_tip_angle_sums=projected_sums,
        valid_projected_tip_angle_sums=valid_projected_sums,
        vertex_areas=vertex_areas,
        mixed_areas=mixed,
        has_face=has_face,
        boundary=boundary,
        normal_rule=normals,
        normal_iterations=iterations,
    )


#: The fallback normals of :func:`~lesioncurv.curvature._kernels.normalise`'s first pass: none.
_NO_FALLBACK = np.zeros((0, 3))


class _GeometryPasses:
    """The face passes of :func:`_mesh_geometry` over one mesh, in their order: face basics,
    normal refinements, final projected angles.

    They share the per-face arrays they fill and, per split of the faces, cache-sized
    block buffers and one per-vertex sum buffer (``sums{i}`` of the workspace: each pass's
    sums reuse it, so a pass's sums are valid until the next pass starts).
    """

    def __init__(self, v: np.ndarray, f: np.ndarray, work: Workspace) -> None:
        self.v, self.f, self.work = v, f, work
        self.n, m = v.shape[0], f.shape[0]
        self.ranges = split_ranges(m, m)
        self.vertex_ranges = split_ranges(self.n, m)
        # every large array comes from numpy (huge-page advice; see _kernels); the
        # scratch ones from the call's workspace
        self.double_area = work.array("double_area", (m,))
        self.face_normals = work.array("face_normals", (m, 3))
        self.degenerate = work.array("degenerate", (m,), np.bool_)
        self.projected_tip_angles = work.array("projected_tip_angles", (m, 3))
        self.solid_angles = work.array("solid_angles", (m,))
        self.buffers = [
            tuple(
                work.array(f"block{i}_{j}", shape)
                for j, shape in enumerate(((BLOCK, 3), (BLOCK, 3), (BLOCK,), (BLOCK,)))
            )
            for i in range(len(self.ranges))
        ]

    def split_sums(self, width: int, *, zero: bool) -> list[np.ndarray]:
        """Return one (n, width) per-vertex sum per split of the faces."""
        return [
            self.work.array(f"sums{i}", (self.n, width), zero=zero) for i in range(len(self.ranges))
        ]

    def face_basics(self, normals: str) -> np.ndarray:
        """Fill areas, face normals and degeneracy; return the per-vertex sums of the basics
        pass (n, ``GEOMETRY_CHANNELS``): areas, tip angles and first normal sums."""
        v, f = self.v, self.f
        sums = self.split_sums(_k.GEOMETRY_CHANNELS, zero=True)
        rule = _FIRST_NORMALS[normals]
        want_angle_normals = normals in ("tip", "angle")

        def basics(index: int, first: int, last: int) -> None:
            block_a, block_b = self.buffers[index][:2]
            for lo in range(first, last, BLOCK):
                hi = min(lo + BLOCK, last)
                dots, tip = block_a[: hi - lo], block_b[: hi - lo]
                _k.face_basics(
                    v, f, DEGENERATE_TOLERANCE, rule, lo, hi,
                    self.double_area, self.face_normals, self.degenerate, tip, dots, sums[index],
                )  # fmt: skip
                np.arctan2(tip, dots, out=tip)
                # Σφ in column 2, over the non-degenerate faces in 3, Σφ n_t in 4-6
                _k.scatter_angles(
                    f, tip, lo, self.face_normals, self.degenerate, lo, hi, 2, 3,
                    4 if want_angle_normals else -1, sums[index],
                )  # fmt: skip

        run_split(basics, self.ranges)
        return add_parts(sums)

    def unit(self, vectors: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the unit vectors of per-vertex sums to ``out`` and return it."""
        # a zero sum (faces that cancel, or no face) takes the first face's normal: built,
        # and the rows normalised again, only when the first pass met one (no separate
        # scan for zero rows, one kernel fewer to compile)
        found = [False] * len(self.vertex_ranges)

        def first(index: int, lo: int, hi: int) -> None:
            found[index] = _k.normalise(vectors, _NO_FALLBACK, lo, hi, out)

        run_split(first, self.vertex_ranges)
        if any(found):
            fallback = _k.first_face_normals(self.f, self.face_normals, self.degenerate, self.n)
            run_split(
                lambda i, lo, hi: _k.normalise(vectors, fallback, lo, hi, out), self.vertex_ranges
            )
        return out

    def refine_normals(self, vn: np.ndarray, iterations: int) -> None:
        """Replace the vertex normals ``vn``, ``iterations`` times, by the unit φ'-weighted
        sums of the face normals, φ' measured against the previous ``vn``."""
        v, f = self.v, self.f
        normal_sums = self.split_sums(3, zero=False)

        def refine(index: int, first: int, last: int) -> None:
            # the angles of a block are not kept: only their normal sums are needed
            y_all, x_all, num, den = self.buffers[index]
            normal_sums[index][:] = 0.0
            for lo in range(first, last, BLOCK):
                hi = min(lo + BLOCK, last)
                y, x = y_all[: hi - lo], x_all[: hi - lo]
                _k.projected_angle_arguments(
                    v, f, self.double_area, self.degenerate, vn, lo, hi, False, y, x, num, den
                )
                np.arctan2(y, x, out=y)
                _k.scatter_angles(  # only Σφ' n_t, in columns 0-2
                    f, y, lo, self.face_normals, self.degenerate, lo, hi, -1, -1, 0,
                    normal_sums[index],
                )  # fmt: skip

        for _ in range(iterations):
            run_split(refine, self.ranges)
            self.unit(add_parts(normal_sums), vn)

    def projected_angles(self, vn: np.ndarray) -> np.ndarray:
        """Fill the projected tip angles φ' against ``vn`` and the solid angles ω_t; return the
        per-vertex sums (n, 2): Σ φ' and Σ φ' over the non-degenerate faces."""
        v, f = self.v, self.f
        phi_p, solid_angles = self.projected_tip_angles, self.solid_angles
        angle_sums = self.split_sums(2, zero=True)

        def final(index: int, first: int, last: int) -> None:
            y_all, x_all, num_all, den_all = self.buffers[index]
            for lo in range(first, last, BLOCK):
                hi = min(lo + BLOCK, last)
                y, x = y_all[: hi - lo], x_all[: hi - lo]
                num, den = num_all[: hi - lo], den_all[: hi - lo]
                _k.projected_angle_arguments(
                    v, f, self.double_area, self.degenerate, vn, lo, hi, True, y, x, num, den
                )
                np.arctan2(y, x, out=phi_p[lo:hi])
                np.arctan2(num, den, out=solid_angles[lo:hi])
                _k.scatter_angles(  # Σφ' in column 0, over the non-degenerate faces in 1
                    f, phi_p, 0, self.face_normals, self.degenerate, lo, hi, 0, 1, -1,
                    angle_sums[index],
                )  # fmt: skip
            solid_angles[first:last] *= 2.0

        run_split(final, self.ranges)
        return add_parts(angle_sums)
