"""Exported meshes: every field reaches the reader each format serves; unwritable targets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lesioncurv import curvatures, surface_from_mask
from lesioncurv.errors import OutputError
from lesioncurv.export import lesion_point_data, write_mesh

SPHERE = Path(__file__).parents[1] / "phantoms" / "data" / "sphere_r10_aniso.nii.gz"


@pytest.fixture(scope="module")
def lesion():
    surface = surface_from_mask(SPHERE)[0]
    fields = curvatures(surface.vertices, surface.faces)
    return surface, lesion_point_data(fields, r_eq=10.0)


def test_derived_fields_are_those_of_the_report(lesion):
    _, fields = lesion
    np.testing.assert_array_equal(fields["H_norm_triangular"], fields["H_triangular"] * 10.0)
    for method in ("triangular", "laplace_beltrami", "concentrated", "barycentric"):
        assert {f"shape_index_{method}", f"curvedness_{method}"} <= set(fields)
    # a ball: caps everywhere (shape index near +1), curvedness near 1/R
    assert np.median(fields["shape_index_triangular"]) > 0.9
    assert np.median(fields["curvedness_triangular"]) == pytest.approx(0.1, rel=0.1)


def test_ply_loads_normals_and_colours_in_vtk_and_every_field_in_meshio(lesion, tmp_path):
    import meshio

    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    surface, fields = lesion
    path = write_mesh(tmp_path / "ball.ply", surface.vertices, surface.faces, point_data=fields)
    reader = vtk.vtkPLYReader()  # what pyvista, ParaView and 3D Slicer use
    reader.SetFileName(str(path))
    reader.Update()
    polydata = reader.GetOutput()
    assert polydata.GetNumberOfPoints() == len(surface.vertices)
    assert polydata.GetNumberOfCells() == len(surface.faces)
    point_data = polydata.GetPointData()
    assert point_data.GetNumberOfArrays() >= 2  # it used to load none
    normals = vtk_to_numpy(point_data.GetNormals())
    np.testing.assert_allclose(normals, fields["normal"], atol=1e-6)
    colours = vtk_to_numpy(point_data.GetArray("RGB"))
    convex = fields["H_norm_triangular"] > 0.5  # red: more red than blue
    assert (colours[convex, 0] > colours[convex, 2]).all()
    mesh = meshio.read(path)
    np.testing.assert_array_equal(mesh.points, surface.vertices)
    np.testing.assert_array_equal(mesh.cells_dict["triangle"], surface.faces)
    for name in ("H_triangular", "shape_index_triangular", "curvedness_laplace_beltrami"):
        np.testing.assert_array_equal(mesh.point_data[name], fields[name])
    np.testing.assert_array_equal(mesh.point_data["normal_2"], fields["normal"][:, 2])


@pytest.mark.parametrize("suffix", [".vtk", ".vtp"])
def test_vtk_formats_carry_every_field(lesion, tmp_path, suffix):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    surface, fields = lesion
    path = write_mesh(
        tmp_path / f"ball{suffix}", surface.vertices, surface.faces, point_data=fields
    )
    reader = vtk.vtkPolyDataReader() if suffix == ".vtk" else vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    if suffix == ".vtk":
        reader.ReadAllFieldsOn()
    reader.Update()
    point_data = reader.GetOutput().GetPointData()
    assert point_data.GetNumberOfArrays() == len(fields)
    for name in ("H_norm_triangular", "shape_index_triangular", "curvedness_triangular"):
        np.testing.assert_array_equal(vtk_to_numpy(point_data.GetArray(name)), fields[name])


@pytest.mark.parametrize("suffix", [".vtk", ".vtp", ".ply"])
def test_unwritable_targets_are_output_errors(lesion, tmp_path, suffix):
    surface, _ = lesion
    with pytest.raises(
        OutputError, match=r"nodir.*cannot write the mesh \(its folder does not exist\)"
    ):
        write_mesh(tmp_path / "nodir" / f"x{suffix}", surface.vertices, surface.faces)
    (tmp_path / f"folder{suffix}").mkdir()
    with pytest.raises(OutputError, match=r"cannot write the mesh"):
        write_mesh(tmp_path / f"folder{suffix}", surface.vertices, surface.faces)
