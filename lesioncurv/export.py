"""Writing lesion surfaces with per-vertex fields for VTK, ParaView and 3D Slicer.

Meshes are written in lesioncurv's world frame, LPS millimetres. 3D Slicer
reads models as LPS by default (and legacy ``.vtk`` files written here carry
an ``SPACE=LPS`` note in their header line for it).

``.vtk`` and ``.vtp`` carry every field as a named point array. PLY readers
differ: VTK's ``vtkPLYReader`` (so pyvista, ParaView and 3D Slicer) loads
only normals (``nx ny nz``), colours (``red green blue``) and texture
coordinates, and drops every other vertex property. A ``.ply`` written here
therefore holds the normals as ``nx ny nz`` and a colour per vertex (the
size-normalised triangular mean curvature H·R_eq on a blue-white-red scale)
for those readers, and every field as a named property for readers that load
them all (meshio, plyfile, trimesh). Use ``.vtk``/``.vtp`` to analyse fields in VTK.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from lesioncurv.curvature import curvedness, shape_index
from lesioncurv.errors import MeshError, output_error

__all__ = ["MESH_FORMATS", "PLY_COLOUR_FIELD", "lesion_point_data", "write_mesh"]

#: File suffixes :func:`write_mesh` understands.
MESH_FORMATS: tuple[str, ...] = (".vtk", ".vtp", ".ply")
#: The field a ``.ply`` file's vertex colours show, when the fields hold it.
PLY_COLOUR_FIELD = "H_norm_triangular"


def lesion_point_data(fields: Mapping[str, np.ndarray], *, r_eq: float) -> dict[str, np.ndarray]:
    """Return the per-vertex fields of an exported lesion mesh: ``fields`` and derived ones.

    Added for every mean-curvature method ``m`` in ``fields``: ``H_norm_m``
    (H·R_eq, dimensionless, 1 on a sphere: the report's colour scale), and
    where its principal curvatures are there, ``shape_index_m`` (−1 cup, 0
    saddle, +1 cap) and ``curvedness_m`` (1/mm), as in docs/methods.md,
    "Conventions".

    Parameters
    ----------
    fields : mapping of str to ndarray
        Per-vertex curvatures (:func:`lesioncurv.curvatures`).
    r_eq : float
        The lesion's equivalent-sphere radius in mm (its row's ``shape_r_eq``).
    """
    out = dict(fields)
    for key in fields:
        if not key.startswith("H_"):
            continue
        method = key.removeprefix("H_")
        out[f"H_norm_{method}"] = np.asarray(fields[key], dtype=np.float64) * r_eq
        k1, k2 = fields.get(f"k1_{method}"), fields.get(f"k2_{method}")
        if k1 is not None and k2 is not None:
            out[f"shape_index_{method}"] = shape_index(k1, k2)
            out[f"curvedness_{method}"] = curvedness(k1, k2)
    return out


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


def _ply_colours(values: np.ndarray) -> np.ndarray:
    """Return uint8 RGB of values on a blue-white-red scale symmetric about 0.

    The limit is the 95th percentile of |value|, at least 2 (for H·R_eq a
    sphere is 1): the report's colour scale, so a file looks like the report.
    """
    finite = np.isfinite(values)
    limit = (
        max(2.0, float(np.ceil(np.percentile(np.abs(values[finite]), 95)))) if finite.any() else 2.0
    )
    t = np.clip(np.where(finite, values, 0.0) / limit, -1.0, 1.0)
    white = 1.0 - np.abs(t)
    rgb = np.column_stack([np.where(t < 0, white, 1.0), white, np.where(t > 0, white, 1.0)])
    rgb[~finite] = 0.6  # grey where the field is not defined
    return np.round(255 * rgb).astype(np.uint8)


def _write_ply(
    path: Path, vertices: np.ndarray, faces: np.ndarray, arrays: dict[str, np.ndarray]
) -> None:
    # Binary little-endian PLY: the vertex element is one packed record per vertex.
    columns: list[tuple[str, str, np.ndarray]] = [
        (axis, "<f8", vertices[:, i]) for i, axis in enumerate("xyz")
    ]
    normal = arrays.get("normal")
    if normal is not None and normal.ndim == 2 and normal.shape[1] == 3:
        columns += [(name, "<f4", normal[:, i]) for i, name in enumerate(("nx", "ny", "nz"))]
    colour_field = arrays.get(PLY_COLOUR_FIELD)
    if colour_field is not None and colour_field.ndim == 1:
        rgb = _ply_colours(colour_field)
        columns += [(name, "u1", rgb[:, i]) for i, name in enumerate(("red", "green", "blue"))]
    for name, values in arrays.items():
        # PLY properties are scalars: vector fields become name_0, name_1, ...
        parts = [values] if values.ndim == 1 else [values[:, i] for i in range(values.shape[1])]
        suffixes = [""] if values.ndim == 1 else [f"_{i}" for i in range(values.shape[1])]
        safe = name.replace(" ", "_")
        columns += [(f"{safe}{s}", "<f8", part) for s, part in zip(suffixes, parts, strict=True)]
    record = np.empty(len(vertices), dtype=[(name, kind) for name, kind, _ in columns])
    for name, _, values in columns:
        record[name] = values
    ply_type = {"<f8": "double", "<f4": "float", "u1": "uchar"}
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment lesioncurv surface: world coordinates LPS, mm; faces counter-clockwise "
        "seen from outside",
    ]
    if colour_field is not None:
        header.append(f"comment vertex colours: {PLY_COLOUR_FIELD} (blue < 0 < red)")
    header.append(f"element vertex {len(vertices)}")
    header += [f"property {ply_type[kind]} {name}" for name, kind, _ in columns]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    face_record = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face_record["n"] = 3
    face_record["v"] = faces
    with path.open("wb") as out:
        out.write(("\n".join([*header, "end_header"]) + "\n").encode("ascii"))
        out.write(record.tobytes())
        out.write(face_record.tobytes())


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
        raise OSError(f"VTK could not write {path}")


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
        POLYDATA, binary), ``.ply`` (binary little-endian; fields as vertex
        properties, with normals and colours VTK's PLY reader loads; see the
        module's notes) or ``.vtp`` (VTK XML PolyData; needs the optional
        ``vtk`` package). Its folder must exist.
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
    OutputError
        The file cannot be written (no such folder, no permission, a full disk).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise MeshError(
            f"{path}: unknown mesh format '{suffix}'; use one of {', '.join(MESH_FORMATS)}"
        )
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    arrays = _point_arrays(point_data or {}, len(vertices))
    writer = {".vtp": _write_vtp, ".ply": _write_ply, ".vtk": _write_legacy_vtk}[suffix]
    try:
        if not path.parent.is_dir():  # VTK's writer would only say it failed
            raise FileNotFoundError(2, "No such file or directory", str(path.parent))
        writer(path, vertices, faces, arrays)
    except OSError as error:
        raise output_error(path, "mesh", error) from error
    return path
