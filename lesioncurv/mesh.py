"""Mesh toolkit: checks and basic measurements of triangle meshes, used by every stage.

A bottom-layer module (it imports only :mod:`lesioncurv.errors`): the surface,
curvature, descriptor and report stages all take their face cross products,
areas, volumes, edge counts, Euler characteristic, components and input
checks from here, so each fact has one definition.

Every function is a pure function of ``(vertices, faces)`` (or of ``faces``
alone when no coordinates are needed): ``vertices`` (n, 3) coordinates,
``faces`` (m, 3) vertex indices, counter-clockwise seen from outside.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from numba import njit
from numpy.typing import ArrayLike
from scipy.sparse.csgraph import connected_components

from lesioncurv.errors import MeshError

__all__ = [
    "check_edges",
    "components",
    "corner_index_type",
    "edge_face_counts",
    "euler_characteristic",
    "face_areas",
    "face_cross",
    "face_normals",
    "face_volumes",
    "signed_volume",
    "sort_corners",
    "sort_corners_into",
    "surface_area",
    "validate_mesh",
]


# ----------------------------------------------------------------------------- checks


def validate_mesh(
    vertices: object,
    faces: object,
    *,
    allow_empty: bool = False,
    topology: bool = True,
    name: str = "<array>",
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)`` as C-contiguous float64 (n, 3) and intp (m, 3), or raise.

    Parameters
    ----------
    vertices : (n, 3) array_like of real numbers
        Vertex coordinates.
    faces : (m, 3) array_like of int
        Vertex indices of each triangle.
    allow_empty : bool
        Accept a mesh without vertices or faces (an empty face array of any
        dtype or shape is read as (0, 3)).
    topology : bool
        Also run :func:`check_edges` (a counting sort of the corners and one scan).
    name : str
        What the error messages call the mesh (a file, a lesion).

    Returns
    -------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of intp
        The input itself when it already has these types, else a copy.

    Raises
    ------
    MeshError
        If the shapes are not (n, 3) and (m, 3), the mesh is empty (unless
        ``allow_empty``), the vertices are not real numbers or not finite,
        the faces are not integers, a face index is outside ``[0, n)`` or,
        with ``topology``, :func:`check_edges` fails.
    """
    try:
        v = np.asarray(vertices)
        f = np.asarray(faces)
    except Exception as exc:  # ragged lists and the like
        raise MeshError(f"{name}: cannot read the mesh as arrays: {exc}") from exc
    if allow_empty and f.size == 0:
        f = np.zeros((0, 3), dtype=np.intp)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{name}: vertices must have shape (n, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"{name}: faces must have shape (m, 3), got {f.shape}")
    if not allow_empty and v.shape[0] == 0:
        raise MeshError(f"{name}: the mesh has no vertices")
    if not allow_empty and f.shape[0] == 0:
        raise MeshError(f"{name}: the mesh has no faces")
    if v.dtype == np.bool_ or not (
        np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)
    ):
        raise MeshError(f"{name}: vertices must be real numbers, got dtype {v.dtype}")
    if not np.issubdtype(f.dtype, np.integer) or f.dtype == np.bool_:
        raise MeshError(f"{name}: faces must be integer vertex indices, got dtype {f.dtype}")
    v = np.ascontiguousarray(v, dtype=np.float64)
    finite = np.isfinite(v)
    if not finite.all():
        bad = int(np.flatnonzero(~finite.all(axis=1))[0])
        raise MeshError(f"{name}: vertex {bad} has a non-finite coordinate {v[bad].tolist()}")
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        bad_face = int(np.flatnonzero(((f < 0) | (f >= v.shape[0])).any(axis=1))[0])
        raise MeshError(
            f"{name}: face {bad_face} = {f[bad_face].tolist()} has a vertex index outside "
            f"[0, {v.shape[0]})"
        )
    f = np.ascontiguousarray(f, dtype=np.intp)
    if topology:
        check_edges(f, v.shape[0], name=name)
    return v, f


def check_edges(
    faces: np.ndarray,
    n_vertices: int,
    *,
    corners: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    name: str = "<array>",
) -> np.ndarray:
    """Return the (n,) boolean mask of boundary vertices of a mesh whose edges are sound.

    A boundary vertex ends an edge that only one face holds (an open mesh:
    a cap, a plane patch, an unwelded seam); boundaries are legitimate. What
    is not: a face that repeats a vertex index, a face on the same three
    vertices as another, an edge in more than two faces (non-manifold) and
    an edge that both of its faces traverse the same way (inconsistent
    orientation: a flipped face). Vertices where two fans of faces touch
    (non-manifold vertices) are not checked.

    Parameters
    ----------
    faces : (m, 3) ndarray of int
        Vertex indices in ``[0, n_vertices)`` (see :func:`validate_mesh`).
    n_vertices : int
        Number of vertices ``n``.
    corners : (start, ahead, behind), optional
        The corners already sorted by vertex: vertex p's corners are the
        slots ``start[p]:start[p + 1]``, the face's next vertex after p in
        ``ahead`` and its previous one in ``behind`` (as the curvature
        engine's corner adjacency has them). Default: sorted here.
    name : str
        What the error messages call the mesh.

    Returns
    -------
    (n,) ndarray of bool
        True at vertices of a boundary edge.

    Raises
    ------
    MeshError
        Naming the defect, how many faces or edges have it and the first one.

    Notes
    -----
    One counting sort of the 3m corners by vertex (8 bytes each), then every
    vertex compares its own corners' neighbours: O(m), no global sort.
    """
    f = np.ascontiguousarray(faces, dtype=np.intp).reshape(-1, 3)
    n = int(n_vertices)
    start, ahead, behind = sort_corners(f, n) if corners is None else corners
    boundary = np.empty(n, dtype=np.bool_)
    counts = np.zeros(4, dtype=np.int64)
    examples = np.full((3, 3), -1, dtype=np.int64)
    # the scan's hash tables: key owners -1, slots 0
    owners = np.full((2, _TABLE_SIZE), -1, dtype=np.int64)
    slots = np.zeros(_TABLE_SIZE, dtype=np.int64)
    _scan_corners(start, ahead, behind, boundary, counts, examples, owners[0], slots, owners[1])
    if counts[3]:  # the scan saw a face repeat a vertex: find them (rare, so numpy)
        repeated = np.flatnonzero(
            (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
        )
        raise MeshError(
            f"{name}: {repeated.size} face(s) repeat a vertex index "
            f"(first: face {repeated[0]} = {f[repeated[0]].tolist()})"
        )
    _raise_edge_defects(f, counts, examples, name)
    return boundary


def _faces_with(faces: np.ndarray, *corners: int) -> list[int]:
    """Return the indices of the faces holding every vertex in ``corners`` (error messages)."""
    hold = np.ones(faces.shape[0], dtype=np.bool_)
    for vertex in corners:
        hold &= (faces == vertex).any(axis=1)
    return [int(t) for t in np.flatnonzero(hold)]


def _raise_edge_defects(
    faces: np.ndarray, counts: np.ndarray, examples: np.ndarray, name: str
) -> None:
    """Raise the MeshError of the first defect kind :func:`_scan_corners` counted (if any)."""
    duplicates, overshared, misoriented = (int(c) for c in counts[:3])
    if duplicates:
        held = _faces_with(faces, *examples[0].tolist())
        raise MeshError(
            f"{name}: {duplicates} face(s) repeat the three vertices of another face "
            f"(first: faces {held} on vertices {sorted(examples[0].tolist())})"
        )
    if overshared:
        p, q = examples[1, :2].tolist()
        raise MeshError(
            f"{name}: {overshared} edge(s) are in more than two faces, the mesh is not "
            f"manifold (first: edge ({p}, {q}) in faces {_faces_with(faces, p, q)})"
        )
    if misoriented:
        p, q = examples[2, :2].tolist()
        raise MeshError(
            f"{name}: {misoriented} edge(s) are traversed the same way by both of their "
            f"faces, the faces are not consistently oriented (first: edge ({p}, {q}) in "
            f"faces {_faces_with(faces, p, q)})"
        )


def sort_corners(faces: ArrayLike, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(start, ahead, behind)``: the face corners sorted by vertex.

    Vertex p's corners are the slots ``start[p]:start[p + 1]``, in face order;
    ``ahead`` holds the next vertex of each corner's face (the far end of its
    half-edge out of p), ``behind`` the previous one (the near end of the
    half-edge into p). A counting sort, O(m); the slots are int32 when they fit.

    Parameters
    ----------
    faces : (m, 3) array_like of int
        Vertex indices in ``[0, n_vertices)``.
    n_vertices : int
        Number of vertices ``n``.

    Returns
    -------
    start : (n + 1,) ndarray of int64
    ahead, behind : (3m,) ndarray of int32 or int64
    """
    f = np.ascontiguousarray(faces, dtype=np.intp).reshape(-1, 3)
    ahead = np.empty(3 * f.shape[0], dtype=corner_index_type(f.shape[0], int(n_vertices)))
    behind = np.empty_like(ahead)
    return sort_corners_into(f, int(n_vertices), ahead, behind), ahead, behind


def corner_index_type(n_faces: int, n_vertices: int) -> type[np.signedinteger]:
    """Return the dtype of corner slots of a mesh: int32 where every index fits (half the
    memory traffic), else int64."""
    small = n_vertices < np.iinfo(np.int32).max and 3 * n_faces < np.iinfo(np.int32).max
    return np.int32 if small else np.int64


def sort_corners_into(
    faces: np.ndarray,
    n_vertices: int,
    ahead: np.ndarray,
    behind: np.ndarray,
    corner: np.ndarray | None = None,
) -> np.ndarray:
    """Return ``start`` of :func:`sort_corners`, filling the caller's (3m,) ``ahead``,
    ``behind`` and, if given, ``corner`` (each slot's corner index 3t + k).

    ``faces`` must be C-contiguous intp (m, 3); the three slot arrays of the
    :func:`corner_index_type` (the curvature engine passes its scratch arrays).
    """
    # no corner indices: an empty slot array of the same type (the same compiled sort);
    # the counts and fill pointers are allocated here (an allocation in a kernel is
    # compiled code of its own)
    start = np.zeros(n_vertices + 1, dtype=np.int64)
    fill = np.empty(n_vertices, dtype=np.int64)
    corner = ahead[:0] if corner is None else corner
    _sort_corners(faces, n_vertices, ahead, behind, corner, start, fill)
    return start


@njit(cache=True, nogil=True)
def _sort_corners(faces, n, ahead, behind, corner, start, fill):  # pragma: no cover - compiled
    """Counting sort of the corners by vertex, stable in face order: fills ``start``
    (n + 1,, zeros on entry) and ``ahead``/``behind`` (3m,) with each corner's next and
    previous vertex in its face and, unless it is empty, ``corner`` with its index
    3t + k; ``fill`` (n,) is scratch."""
    for t in range(faces.shape[0]):
        for k in range(3):
            start[faces[t, k] + 1] += 1
    for p in range(n):
        start[p + 1] += start[p]
    for p in range(n):
        fill[p] = start[p]
    indices = corner.shape[0] > 0
    for t in range(faces.shape[0]):
        for k in range(3):
            p = faces[t, k]
            slot = fill[p]
            ahead[slot] = faces[t, (k + 1) % 3]
            behind[slot] = faces[t, (k + 2) % 3]
            if indices:
                corner[slot] = 3 * t + k
            fill[p] = slot + 1
    return start


# slots of the small hash tables of _scan_corners (a power of two; 12 KiB stays in L1)
_TABLE_SIZE = 1024


@njit(cache=True, nogil=True)
def _scan_corners(  # pragma: no cover - compiled
    start, ahead, behind, boundary, counts, examples, behind_owner, behind_slot, ahead_owner
):
    """Judge every edge from the corners of its vertices; write ``boundary``; count defects.

    Corner s of vertex p (face p → a → b) holds the half-edges p → a and
    b → p. The usual vertex is checked in O(valence): its corners' ``behind``
    vertices go into a small hash table (keyed by their low bits) and so do
    their ``ahead`` vertices; when no two keys collide, the values are
    distinct (no edge leaves p twice, none arrives twice), each ``ahead`` a
    has at most one corner r with ``behind[r] == a``, found by its key, and
    the vertex is sound unless that corner's face is the reversed twin
    (p, b, a) of s's. It is on the boundary when some ``ahead`` is nobody's
    ``behind``. A vertex with a collision or a twin (rare) is counted corner
    by corner (:func:`_count_corner`). ``counts`` (4,) adds the faces
    repeating an earlier face's vertices, the edges in more than two faces,
    the edges two faces traverse the same way and the corners of faces that
    repeat a vertex index (a corner whose face's next or previous vertex is
    its own: the other counts mean nothing then); ``examples`` rows hold
    the first repeated face's vertices and the first edge of each kind.
    The hash tables (:data:`_TABLE_SIZE` each) come from the caller (no allocation
    or slicing to compile): the vertex that last used a ``behind`` key (-1 on
    entry), its slot, and the vertex that last used an ``ahead`` key (-1).
    """
    mask = _TABLE_SIZE - 1
    for p in range(start.shape[0] - 1):
        lo = start[p]
        hi = start[p + 1]
        simple = True
        for r in range(lo, hi):
            if ahead[r] == p or behind[r] == p:
                counts[3] += 1
            key = behind[r] & mask
            simple &= behind_owner[key] != p
            behind_owner[key] = p
            behind_slot[key] = r
            key = ahead[r] & mask
            simple &= ahead_owner[key] != p
            ahead_owner[key] = p
        on_boundary = False
        if simple:
            for s in range(lo, hi):
                a = ahead[s]
                key = a & mask
                r = behind_slot[key]
                if behind_owner[key] != p or behind[r] != a:
                    on_boundary = True  # no face of p runs a -> p
                elif ahead[r] == behind[s]:
                    simple = False
        if not simple:
            on_boundary = False
            for s in range(lo, hi):
                on_boundary |= _count_corner(ahead, behind, lo, hi, s, p, counts, examples)
        boundary[p] = on_boundary


@njit(cache=True, nogil=True)
def _count_corner(ahead, behind, lo, hi, s, p, counts, examples):  # pragma: no cover
    """Count the defects at corner s of vertex p (face p → a → b) into ``counts`` and
    ``examples`` (see :func:`_scan_corners`); return True if it is on a boundary edge.

    Among p's corners ``forward`` traverse p → a, ``backward`` a → p. Sound:
    one forward and at most one backward (none: a boundary edge). A face is
    judged at its lowest vertex, an edge at the first corner leaving along it
    from its lower vertex (or from its only tail)."""
    a = ahead[s]
    b = behind[s]
    forward = 0
    backward = 0
    leaving_to_b = 0
    first = True
    repeated = False
    for r in range(lo, hi):
        if ahead[r] == a:
            forward += 1
            if r < s:
                first = False
                repeated |= behind[r] == b
        elif behind[r] == a:
            backward += 1
            repeated |= r < s and ahead[r] == b
        if ahead[r] == b:
            leaving_to_b += 1
    if repeated and p < a and p < b:
        if counts[0] == 0:
            examples[0, 0] = p
            examples[0, 1] = a
            examples[0, 2] = b
        counts[0] += 1
    if first and (p < a or backward == 0) and (forward + backward > 2 or forward == 2):
        kind = 1 if forward + backward > 2 else 2
        if counts[kind] == 0:
            examples[kind, 0] = p
            examples[kind, 1] = a
        counts[kind] += 1
    return backward == 0 or leaving_to_b == 0


# ----------------------------------------------------------------------------- per face


@njit(cache=True, nogil=True, error_model="numpy")
def _face_cross_kernel(points, faces, out):  # pragma: no cover - compiled
    """Write ``(b − a) × (c − a)`` of every face to ``out`` (m, 3), with the operations (and
    bits) of ``np.cross``."""
    for t in range(faces.shape[0]):
        a = faces[t, 0]
        b = faces[t, 1]
        c = faces[t, 2]
        u0 = points[b, 0] - points[a, 0]
        u1 = points[b, 1] - points[a, 1]
        u2 = points[b, 2] - points[a, 2]
        v0 = points[c, 0] - points[a, 0]
        v1 = points[c, 1] - points[a, 1]
        v2 = points[c, 2] - points[a, 2]
        out[t, 0] = u1 * v2 - u2 * v1
        out[t, 1] = u2 * v0 - u0 * v2
        out[t, 2] = u0 * v1 - u1 * v0


def face_cross(vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """Return the (m, 3) cross products ``N_t = (b − a) × (c − a)`` of the faces (a, b, c).

    ``N_t`` is normal to the face, points out of a counter-clockwise face and
    has length twice the face's area. The values are those of
    ``np.cross(v[f[:, 1]] − v[f[:, 0]], v[f[:, 2]] − v[f[:, 0]])``, bit for bit,
    in one compiled pass.
    """
    f = np.ascontiguousarray(faces, dtype=np.intp).reshape(-1, 3)
    out = np.empty((f.shape[0], 3))
    _face_cross_kernel(np.ascontiguousarray(vertices, dtype=np.float64), f, out)
    return out


def face_normals(vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """Return the (m, 3) unit normals ``N_t/|N_t|`` of the faces; zero where a face has no area."""
    cross = face_cross(vertices, faces)
    length = np.linalg.norm(cross, axis=1, keepdims=True)
    return cross / np.where(length > 0, length, 1.0)


def face_areas(vertices: ArrayLike, faces: ArrayLike) -> np.ndarray:
    """Return the (m,) face areas ``|N_t|/2`` (see :func:`face_cross`)."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def surface_area(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Return the mesh area ``Σ |N_t|/2`` (0 without faces)."""
    return float(np.sum(face_areas(vertices, faces)))


def _triple_products(vertices: ArrayLike, faces: ArrayLike, origin: ArrayLike | None) -> np.ndarray:
    """Return ``a·(b × c)`` of every face, corners taken relative to ``origin``."""
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.intp).reshape(-1, 3)
    if origin is None:
        centre = points.mean(axis=0) if points.shape[0] else np.zeros(3)
    else:
        centre = np.asarray(origin, dtype=np.float64).reshape(3)
    if centre.any():
        points = points - centre
    a, b, c = points[f[:, 0]], points[f[:, 1]], points[f[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c))


def face_volumes(
    vertices: ArrayLike, faces: ArrayLike, *, origin: ArrayLike | None = None
) -> np.ndarray:
    """Return the (m,) signed volumes ``a·(b × c)/6`` of the tetrahedra (origin, a, b, c).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    origin : (3,) array_like of float, optional
        The common apex, relative to which the corners are taken. Default:
        the vertex centroid. The sum over a closed mesh (or over one closed
        shell) does not depend on it, but its rounding does: far from the
        apex the products lose the digits of the offset.
    """
    return _triple_products(vertices, faces, origin) / 6.0


def signed_volume(
    vertices: ArrayLike, faces: ArrayLike, *, origin: ArrayLike | None = None
) -> float:
    """Return the signed volume ``Σ a·(b × c)/6`` enclosed by a mesh (0 without faces).

    Positive when the faces are counter-clockwise seen from outside (normals
    out), negative for an inverted mesh. ``origin`` as in :func:`face_volumes`.
    """
    return float(np.sum(_triple_products(vertices, faces, origin)) / 6.0)


# ----------------------------------------------------------------------------- edges and topology


def _edge_keys(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Return ``(keys, forward, stride)`` of the 3m directed edges ``(f_k, f_{k+1})``.

    ``keys = low·stride + high`` orders the undirected edges like their
    ``(low, high)`` pairs (a 1-D key sorts many times faster than rows);
    ``forward`` is 1 where the face traverses the edge from low to high.
    """
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    low_high = np.sort(directed, axis=1)
    forward = (directed[:, 0] == low_high[:, 0]).astype(np.int64)
    stride = int(faces.max()) + 1 if faces.size else 1
    return low_high[:, 0] * stride + low_high[:, 1], forward, stride


def edge_face_counts(faces: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(edges, undirected_counts, directed_counts)`` of a face array.

    ``edges`` (e, 2) are the sorted unique undirected edges ``(low, high)``,
    ``undirected_counts`` how many faces hold each, ``directed_counts`` how
    many faces traverse it from low to high. A closed, consistently oriented
    manifold has every undirected count 2 and every directed count 1; a
    boundary edge has count 1.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    keys, forward, stride = _edge_keys(f)
    unique, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    edges = np.stack([unique // stride, unique % stride], axis=1)
    directed = np.bincount(inverse.reshape(-1), weights=forward, minlength=len(edges))
    return edges, counts, directed.astype(np.int64)


def euler_characteristic(faces: ArrayLike) -> int:
    """Return ``χ = V − E + F`` of a triangle mesh (0 without faces).

    ``V`` counts the vertices used by some face (an unreferenced vertex is not
    part of the surface), ``E`` the distinct undirected edges, ``F`` the
    faces. A closed genus-g surface has ``χ = 2 − 2g``; several shells add up.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] == 0:
        return 0
    n_edges = np.unique(_edge_keys(f)[0]).size
    return int(np.unique(f).size - n_edges + f.shape[0])


def components(
    faces: ArrayLike, n_vertices: int, *, within: ArrayLike | None = None
) -> tuple[int, np.ndarray]:
    """Return ``(count, labels)``: the edge-connected pieces of a mesh and each vertex's piece.

    ``labels`` (n,) numbers the pieces 0, 1, ... in the order of their
    lowest vertex; an unreferenced vertex is a piece of its own. With
    ``within`` (a boolean mask of the vertices), only edges between two
    vertices of the mask connect (every other vertex is a piece of its own).
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    n = int(n_vertices)
    # vertex adjacency through each face's edges (a sparse matrix, duplicates summed)
    rows = f.reshape(-1)
    cols = f[:, [1, 2, 0]].reshape(-1)
    if within is not None:
        chosen = np.asarray(within, dtype=bool).reshape(-1)
        inside = chosen[rows] & chosen[cols]
        rows, cols = rows[inside], cols[inside]
    graph = sparse.coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n, n))
    count, labels = connected_components(graph.tocsr(), directed=False)
    return int(count), labels
