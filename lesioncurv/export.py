"""Writing lesion surfaces with per-vertex fields for VTK, ParaView and 3D Slicer.

Meshes are written in lesioncurv's world frame, LPS millimetres. 3D Slicer
reads models as LPS by default (and legacy ``.vtk`` files written here carry
an ``SPACE=LPS`` note in their header line for it).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from lesioncurv.errors import MeshError

__all__ = ["MESH_FORMATS", "write_mesh"]

#: File suffixes :func:`write_mesh` understands.
MESH_FORMATS: tuple[str, ...] = (".vtk", ".vtp", ".ply")


def _point_arrays(point_data: Mapping[str, np.ndarray], n_vertices: int) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for name, values in point_data.items():
        array = np.ascontiguousarray(values, dtype=np.float64)
        if array.shape[0] != n_vertices or array.ndim not in (1, 2):
            raise MeshError(
                f"point field '{name}' has shape {array.shape}; expected ({n_vertices},) "
                f"or ({n_vertices}, k)"
            )
        arrays[name] = array
    return arrays


def _write_legacy_vtk(
    path: Path, vertices: np.ndarray, faces: np.ndarray, arrays: dict[str, np.ndarray]
) -> None:
    # Legacy VTK POLYDATA (not meshio's UNSTRUCTURED_GRID) because 3D Slicer and
    # ParaView open POLYDATA as a surface model; binary sections are big-endian.
    with path.open("wb") as out:
        out.write(b"# vtk DataFile Version 4.2\n")
        out.write(b"lesioncurv surface SPACE=LPS units=mm\nBINARY\nDATASET POLYDATA\n")
        out.write(f"POINTS {len(vertices)} double\n".encode())
        out.write(vertices.astype(">f8").tobytes() + b"\n")
        cells = np.column_stack([np.full(len(faces), 3), faces]).astype(">i4")
        out.write(f"POLYGONS {len(faces)} {cells.size}\n".encode())
        out.write(cells.tobytes() + b"\n")
        if arrays:
            out.write(f"POINT_DATA {len(vertices)}\nFIELD FieldData {len(arrays)}\n".encode())
            for name, values in arrays.items():
                components = 1 if values.ndim == 1 else values.shape[1]
                safe_name = name.replace(" ", "_")
                out.write(f"{safe_name} {components} {len(vertices)} double\n".encode())
                out.write(values.astype(">f8").tobytes() + b"\n")


def _write_vtp(
    path: Path, vertices: np.ndarray, faces: np.ndarray, arrays: dict[str, np.ndarray]
) -> None:
    try:
        import vtk
        from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    except ImportError as error:  # vtk is an optional, heavy dependency
        raise MeshError(
            f"{path}: writing .vtp needs the 'vtk' package (pip install vtk); "
            "use .vtk or .ply, which need nothing extra"
        ) from error
    polydata = vtk.vtkPolyData()
    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(vertices, deep=True))
    polydata.SetPoints(points)
    cells = vtk.vtkCellArray()
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_to_vtkIdTypeArray(faces.astype(np.int64).ravel(), deep=True),
    )
    polydata.SetPolys(cells)
    for name, values in arrays.items():
        vtk_array = numpy_to_vtk(values, deep=True)
        vtk_array.SetName(name)
        polydata.GetPointData().AddArray(vtk_array)
    writer = vtk.vtkXMLPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(polydata)
    writer.SetDataModeToBinary()
    if writer.Write() != 1:
        raise MeshError(f"{path}: VTK could not write the file")


def write_mesh(
    path: str | Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    point_data: Mapping[str, np.ndarray] | None = None,
) -> Path:
    """Return the path written: a triangle mesh with per-vertex fields.

    Parameters
    ----------
    path : str or Path
        Output file; the suffix picks the format: ``.vtk`` (legacy VTK
        POLYDATA, binary), ``.ply`` (binary little-endian; fields as vertex properties)
        or ``.vtp`` (VTK XML PolyData; needs the optional ``vtk`` package).
    vertices : ndarray, shape (n, 3)
        World coordinates (mm, LPS).
    faces : ndarray, shape (m, 3)
        Triangles, counter-clockwise seen from outside.
    point_data : mapping of str to ndarray, optional
        Per-vertex fields, shape ``(n,)`` or ``(n, k)`` (e.g. normals).

    Raises
    ------
    MeshError
        Unknown suffix, fields of the wrong length, or a missing writer.
    """
    import meshio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise MeshError(
            f"{path}: unknown mesh format '{suffix}'; use one of {', '.join(MESH_FORMATS)}"
        )
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    arrays = _point_arrays(point_data or {}, len(vertices))
    if suffix == ".vtp":
        _write_vtp(path, vertices, faces, arrays)
        return path
    if suffix == ".ply":
        # PLY properties are scalars: split vector fields into name_0, name_1, ...
        flat: dict[str, np.ndarray] = {}
        for name, values in arrays.items():
            if values.ndim == 1:
                flat[name] = values
            else:
                flat.update({f"{name}_{i}": values[:, i] for i in range(values.shape[1])})
        arrays = flat
    if suffix == ".vtk":
        _write_legacy_vtk(path, vertices, faces, arrays)
        return path
    # PLY indices are 32-bit; cast here so meshio does not warn about it.
    mesh = meshio.Mesh(vertices, [("triangle", faces.astype(np.int32))], point_data=arrays)
    meshio.write(path, mesh, file_format="ply", binary=True)
    return path
