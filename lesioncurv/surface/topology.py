"""Topology checks of surface meshes: closedness, manifoldness, fans per vertex.

The measurements (volume, area, edge counts) come from :mod:`lesioncurv.mesh`
and are re-exported here under their old names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sparse
from numba import njit
from scipy.sparse.csgraph import connected_components

from lesioncurv.mesh import (
    corner_index_type,
    edge_face_counts,
    face_areas,
    face_volumes,
    signed_volume,
    sort_corners_into,
    surface_area,
)

__all__ = [
    "ManifoldReport",
    "check_closed_manifold",
    "edge_face_counts",
    "face_areas",
    "face_volumes",
    "fans_per_vertex",
    "manifold_report",
    "signed_volume",
    "surface_area",
]


@njit(cache=True)
def _count_cycles(
    successor: np.ndarray, vertex_of: np.ndarray, fans: np.ndarray, seen: np.ndarray
) -> None:
    """Add, per vertex, how many cycles of the permutation ``successor`` start at its corners
    to ``fans`` (zeros on entry); ``seen`` (False on entry) is scratch of ``successor``'s
    length (from the caller: an allocation in a kernel is compiled code of its own)."""
    for start in range(len(successor)):
        if seen[start]:
            continue
        fans[vertex_of[start]] += 1
        corner = start
        while not seen[corner]:
            seen[corner] = True
            corner = successor[corner]


@njit(cache=True)
def _reverse_edges(
    start: np.ndarray, corner: np.ndarray, ahead: np.ndarray, reverse: np.ndarray
) -> bool:
    """Write, per directed edge ``3f+i`` (corner i to corner i+1 of face f), its reverse edge
    to ``reverse``; return whether every directed edge occurs once and its reverse occurs
    too (then each undirected edge is in two faces, once each way; else ``reverse`` is
    incomplete).

    From the corners sorted by vertex (:func:`lesioncurv.mesh.sort_corners_into`:
    the edges grouped by tail, ``corner`` their ids, ``ahead`` their heads). Each
    edge's reverse is looked up among the few edges leaving its head: no global sort.
    """
    for tail in range(start.shape[0] - 1):
        for position in range(start[tail], start[tail + 1]):
            head = ahead[position]
            same = 0
            for other in range(start[tail], start[tail + 1]):
                if ahead[other] == head:
                    same += 1
            found = 0
            for other in range(start[head], start[head + 1]):
                if ahead[other] == tail:
                    found += 1
                    reverse[corner[position]] = corner[other]
            if same != 1 or found != 1:
                return False
    return True


def _fans_of_oriented_manifold(faces: np.ndarray, n_vertices: int) -> np.ndarray | None:
    """Return the fans per vertex when every edge is in two faces, once each way; else None.

    On such a mesh the corners round a vertex form cycles: from the corner of
    ``v`` whose face leaves ``v`` towards ``b``, the next corner is ``v``'s in
    the face that holds the directed edge ``(b, v)``. Each cycle is one fan.
    """
    faces = np.ascontiguousarray(faces, dtype=np.intp)
    n = int(n_vertices)
    # the surface checks' counting sort (compiled once for both) groups the edges by tail
    corner = np.empty(3 * faces.shape[0], dtype=corner_index_type(faces.shape[0], n))
    ahead, behind = np.empty_like(corner), np.empty_like(corner)
    partner = np.empty(corner.shape[0], dtype=np.int64)
    if not _reverse_edges(
        sort_corners_into(faces, n, ahead, behind, corner), corner, ahead, partner
    ):
        return None
    # Corner 3f+i (vertex v, the tail of edge 3f+i towards b): its successor
    # is v's corner in the face of edge (b, v), the corner after that edge's tail.
    successor = (partner // 3) * 3 + (partner % 3 + 1) % 3
    fans = np.zeros(n, dtype=np.int64)
    _count_cycles(successor, faces.reshape(-1), fans, np.zeros(len(successor), dtype=np.bool_))
    return fans


def fans_per_vertex(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Return, per vertex, the number of edge-connected fans of faces around it.

    A manifold vertex has exactly one fan; a vertex where two sheets touch
    (a "bow-tie") has more. Computed on the graph whose nodes are (vertex,
    neighbour) pairs and whose arcs are the faces' opposite edges (the links).
    """
    if len(faces) == 0:
        return np.zeros(n_vertices, dtype=np.int64)
    # (vertex, neighbour) keys reach n_vertices²: int32 faces would wrap above 46,341 vertices.
    faces = np.asarray(faces, dtype=np.int64)
    centre = faces.T.reshape(-1)
    nxt = faces[:, [1, 2, 0]].T.reshape(-1)
    prv = faces[:, [2, 0, 1]].T.reshape(-1)
    keys = np.concatenate([centre * n_vertices + nxt, centre * n_vertices + prv])
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    n = len(unique_keys)
    m = len(centre)
    graph = sparse.coo_matrix((np.ones(m), (inverse[:m], inverse[m:])), shape=(n, n))
    _, component = connected_components(graph, directed=False)
    first = np.unique(component, return_index=True)[1]
    return np.bincount(unique_keys[first] // n_vertices, minlength=n_vertices)


@dataclass(frozen=True)
class ManifoldReport:
    """Counts of the defects that keep a mesh from being a closed oriented 2-manifold."""

    boundary_edges: int
    overshared_edges: int
    misoriented_edges: int
    nonmanifold_vertices: int
    unused_vertices: int
    degenerate_faces: int

    @property
    def ok(self) -> bool:
        """True when the mesh is a closed, consistently oriented 2-manifold."""
        return not any(
            (
                self.boundary_edges,
                self.overshared_edges,
                self.misoriented_edges,
                self.nonmanifold_vertices,
                self.unused_vertices,
                self.degenerate_faces,
            )
        )


def manifold_report(vertices: np.ndarray, faces: np.ndarray) -> ManifoldReport:
    """Return the defect counts of a mesh (see :class:`ManifoldReport`)."""
    faces = np.asarray(faces, dtype=np.int64)
    degenerate = (
        (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    )
    fans = None
    if len(faces) and not np.any(degenerate) and 0 <= faces.min() and faces.max() < len(vertices):
        # Fast path for the expected case, a closed oriented manifold.
        fans = _fans_of_oriented_manifold(faces, len(vertices))
    if fans is not None:
        counts = directed = np.empty(0, dtype=np.int64)  # all edges verified good
    else:
        _, counts, directed = edge_face_counts(faces)
        fans = fans_per_vertex(faces, len(vertices))
    return ManifoldReport(
        boundary_edges=int(np.count_nonzero(counts == 1)),
        overshared_edges=int(np.count_nonzero(counts > 2)),
        misoriented_edges=int(np.count_nonzero((counts == 2) & (directed != 1))),
        nonmanifold_vertices=int(np.count_nonzero(fans > 1)),
        unused_vertices=int(np.count_nonzero(fans == 0)),
        degenerate_faces=int(np.count_nonzero(degenerate)),
    )


def check_closed_manifold(vertices: np.ndarray, faces: np.ndarray, *, what: str) -> None:
    """Return None when the mesh is a closed oriented 2-manifold; raise MeshError otherwise."""
    from lesioncurv.errors import MeshError

    report = manifold_report(vertices, faces)
    if not report.ok:
        raise MeshError(f"{what}: mesh is not a closed oriented 2-manifold ({report})")
