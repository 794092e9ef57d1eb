"""Software rendering of a coloured triangle mesh into a matplotlib 3-D axis.

Matplotlib's ``Poly3DCollection`` paints polygons back to front (painter's
algorithm) and has no depth buffer, so the cost grows with the number of
faces and hidden faces can bleed through. :func:`draw_mesh` therefore

1. culls the faces that point away from the viewer (exact for a closed
   outward-oriented surface: they are hidden behind the front faces);
2. decimates big meshes by vertex clustering (:func:`cluster_decimate`) so a
   100 000-face lesion renders in about a second;
3. shades each face by a head-light Lambert term so the shape reads in 3-D,
   while the hue still shows the curvature value.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lesioncurv.mesh import face_normals, surface_area

__all__ = ["VIEWS", "cluster_decimate", "draw_mesh", "face_values", "view_direction"]

#: Default viewpoints ``(title, elevation, azimuth)`` in degrees.
VIEWS: tuple[tuple[str, float, float], ...] = (
    ("oblique", 25.0, -60.0),
    ("opposite", -25.0, 120.0),
    ("top", 89.0, -90.0),
)


def view_direction(*, elevation: float, azimuth: float) -> np.ndarray:
    """Return the unit vector from the scene towards matplotlib's camera for a view."""
    e, a = np.radians(elevation), np.radians(azimuth)
    return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])


def face_values(faces: np.ndarray, vertex_values: np.ndarray) -> np.ndarray:
    """Return the per-face mean of per-vertex values (NaN where all three corners are NaN)."""
    corner = vertex_values[faces]
    finite = np.isfinite(corner)
    count = finite.sum(axis=1)
    total = np.where(finite, corner, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def cluster_decimate(
    vertices: np.ndarray, faces: np.ndarray, values: np.ndarray, *, max_faces: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(vertices, faces, values)`` reduced to at most about ``max_faces`` faces.

    Vertex clustering: vertices in one cubic cell of a grid merge into their
    mean (and their values into the mean of the finite values); faces that
    collapse are dropped. Orientation is kept, so culling still works. The
    cell grows until the face budget is met. Meshes already within budget
    are returned unchanged.
    """
    if len(faces) <= max_faces:
        return vertices, faces, values
    # A cell of side s holds about two faces of area s²/2 each on a flat sheet.
    cell = float(np.sqrt(surface_area(vertices, faces) / max_faces))
    origin = vertices.min(axis=0)
    for _ in range(8):
        keys = np.floor((vertices - origin) / cell).astype(np.int64)
        _, cluster = np.unique(keys, axis=0, return_inverse=True)
        cluster = cluster.ravel()
        n_clusters = int(cluster.max()) + 1
        counts = np.bincount(cluster, minlength=n_clusters).astype(float)
        merged = np.stack(
            [np.bincount(cluster, vertices[:, k], n_clusters) / counts for k in range(3)], axis=1
        )
        finite = np.isfinite(values)
        value_sum = np.bincount(cluster, np.where(finite, values, 0.0), n_clusters)
        value_count = np.bincount(cluster, finite.astype(float), n_clusters)
        with np.errstate(invalid="ignore", divide="ignore"):
            merged_values = np.where(value_count > 0, value_sum / value_count, np.nan)
        new_faces = cluster[faces]
        keep = (
            (new_faces[:, 0] != new_faces[:, 1])
            & (new_faces[:, 1] != new_faces[:, 2])
            & (new_faces[:, 2] != new_faces[:, 0])
        )
        new_faces = np.unique(new_faces[keep], axis=0)
        if len(new_faces) <= max_faces:
            return merged, new_faces, merged_values
        cell *= 1.3
    return merged, new_faces, merged_values


def draw_mesh(
    ax: Any,
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_values: np.ndarray,
    *,
    cmap: Any,
    norm: Any,
    elevation: float,
    azimuth: float,
    max_faces: int = 12000,
) -> int:
    """Return the number of faces drawn after culling and decimation into a 3-D axis.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.Axes3D
        Target axis; its limits are set to a cube around the mesh so that
        millimetres are equal along the three axes.
    vertices, faces : ndarray
        Closed, outward-oriented mesh (world mm).
    vertex_values : (n,) ndarray
        Value per vertex; faces take the mean of their corners, NaN is grey.
    cmap, norm : matplotlib colormap and normalisation
        Colour mapping of the values.
    elevation, azimuth : float
        Camera position in degrees (matplotlib's ``view_init``).
    max_faces : int
        Face budget of the visible half; bigger meshes are decimated.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.intp)
    values = np.asarray(vertex_values, dtype=np.float64)
    # Decimate before culling so the budget covers both halves of the surface.
    vertices, faces, values = cluster_decimate(vertices, faces, values, max_faces=2 * max_faces)
    eye = view_direction(elevation=elevation, azimuth=azimuth)
    normals = face_normals(vertices, faces)
    facing = normals @ eye
    front = facing > 0.0
    faces, normals, facing = faces[front], normals[front], facing[front]

    colours = np.asarray(cmap(norm(face_values(faces, values))), dtype=np.float64)
    missing = ~np.isfinite(face_values(faces, values))
    colours[missing, :3] = 0.6
    # Head-light slightly above the camera: shape cue without hiding the hue.
    light = eye + np.array([0.0, 0.0, 0.35])
    light /= np.linalg.norm(light)
    lambert = np.clip(normals @ light, 0.0, 1.0)
    colours[:, :3] *= (0.45 + 0.55 * lambert)[:, None]

    collection = Poly3DCollection(
        vertices[faces], facecolors=colours, edgecolors="none", linewidths=0.0
    )
    ax.add_collection3d(collection)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, half = 0.5 * (low + high), 0.5 * float((high - low).max())
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_proj_type("ortho")  # culling above assumes a parallel projection
    ax.view_init(elev=elevation, azim=azimuth)
    _label_axes(ax, low=centre - half, high=centre + half)
    return len(faces)


def _label_axes(ax: Any, *, low: np.ndarray, high: np.ndarray) -> None:
    """Put three ticks on each axis, inside the box, so labels at a corner cannot collide."""
    for axis, name, start, stop in zip(
        (ax.xaxis, ax.yaxis, ax.zaxis), "xyz", low, high, strict=True
    ):
        # The ends sit at the box's corners, where two axes' labels meet: tick at
        # 1/6, 1/2 and 5/6 of the side instead, rounded to a readable step.
        side = float(stop - start)
        step = _round_step(side / 3.0)
        middle = step * np.round(0.5 * (start + stop) / step)
        axis.set_ticks([middle - step, middle, middle + step])
        axis.set_label_text(f"{name} (mm)", fontsize=7)
        axis.labelpad = -4
    ax.tick_params(labelsize=6, pad=-2)


def _round_step(step: float) -> float:
    """Return ``step`` rounded down to 1, 2 or 5 times a power of ten (> 0)."""
    if not step > 0:
        return 1.0
    power = 10.0 ** np.floor(np.log10(step))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * power <= step) * power)
