"""napari writer: a Surface layer with its per-vertex values as a .vtk or .vtp mesh.

The vertices are written in world coordinates (the layer's scale, translate,
rotate, shear and affine applied), napari's world axes 0, 1, 2 as the file's
x, y, z: lesioncurv's own layers are in LPS mm, so their files open in
3D Slicer and ParaView where :func:`lesioncurv.export.write_mesh` files do. The
layer's values are a point field (named after the quantity for lesioncurv's
layers, else ``values``), followed by every curvature field lesioncurv kept
with the layer.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from lesioncurv.errors import MeshError
from lesioncurv.export import write_mesh
from lesioncurv.napari._layers import surface_point_data

__all__ = ["WRITE_SUFFIXES", "layer_world_affine", "write_surface"]

#: File endings the writer offers (the manifest lists the same).
WRITE_SUFFIXES: tuple[str, ...] = (".vtk", ".vtp")


def layer_world_affine(meta: Mapping[str, Any], ndim: int) -> np.ndarray:
    """Return a layer's data→world map as an ``(ndim + 1)``-square matrix, from its state.

    ``meta`` holds napari's layer attributes (``scale``, ``translate``,
    ``rotate``, ``shear``, ``affine``); missing ones are the identity.
    """
    from napari.utils.transforms import Affine

    physical = Affine(
        scale=meta.get("scale", np.ones(ndim)),
        translate=meta.get("translate", np.zeros(ndim)),
        rotate=meta.get("rotate"),
        shear=meta.get("shear"),
        ndim=ndim,
    ).affine_matrix
    world = np.asarray(meta.get("affine", np.eye(ndim + 1)), dtype=np.float64)
    return world @ physical


def write_surface(path: str, data: Any, meta: dict[str, Any]) -> list[str]:
    """Return ``[path]`` after writing a Surface layer to a .vtk or .vtp file (napari's writer).

    Parameters
    ----------
    path : str
        Output file, ``.vtk`` (legacy POLYDATA) or ``.vtp`` (VTK XML, needs ``vtk``).
    data : tuple
        The layer's ``(vertices, faces[, values])``; 3-D vertices only.
    meta : dict
        The layer's attributes (napari passes them): transforms and ``metadata``.

    Raises
    ------
    MeshError
        Not a 3-D surface, or an unknown suffix.
    """
    if not str(path).lower().endswith(WRITE_SUFFIXES):
        raise MeshError(f"{path}: a surface is written as {' or '.join(WRITE_SUFFIXES)}")
    vertices = np.asarray(data[0], dtype=np.float64)
    faces = np.asarray(data[1], dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"{path}: surface vertices have shape {vertices.shape}; expected (n, 3)")
    values = data[2] if len(data) > 2 else np.ones(len(vertices))
    matrix = layer_world_affine(meta, 3)
    world = vertices @ matrix[:3, :3].T + matrix[:3, 3]
    if np.linalg.det(matrix[:3, :3]) < 0:
        faces = faces[:, ::-1]  # a mirroring transform would turn the triangles inside out
    point_data = surface_point_data(values, meta.get("metadata") or {})
    write_mesh(path, world, faces, point_data=point_data)
    return [str(path)]
