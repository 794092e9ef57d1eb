"""The lesioncurv command: sub-commands, exit codes, outputs readable by real readers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lesioncurv.cli import main

DATA = Path(__file__).parent / "data"
IBSI_MASK = DATA / "ibsi" / "mask.nii.gz"
BREAST = DATA / "pyradiomics" / "breast1_label.nrrd"


def _fast_config(tmp_path: Path) -> Path:
    path = tmp_path / "fast.yaml"
    path.write_text("methods: [triangular, vertex]\n")
    return path


@pytest.mark.parametrize(
    "command", [[], ["extract"], ["batch"], ["mesh"], ["phantom"], ["config"], ["report"]]
)
def test_help_for_every_command(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--help"])
    assert exit_info.value.code == 0
    assert "usage: lesioncurv" in capsys.readouterr().out


def _extract(tmp_path: Path, *masks: Path) -> tuple[int, pd.DataFrame]:
    output = tmp_path / "f.csv"
    config = _fast_config(tmp_path)
    arguments = ["extract", *map(str, masks), "-o", str(output), "--config", str(config)]
    code = main([*arguments, "-q", "--jobs", "1"])
    return code, pd.read_csv(output)


def test_extract_exit_zero_when_all_ok(tmp_path):
    code, table = _extract(tmp_path, IBSI_MASK, BREAST)
    assert code == 0
    assert list(table["status"]) == ["ok", "ok"]
    assert list(table["case_id"]) == ["1_mask", "2_breast1_label"]
    assert table["shape_mesh_volume"].gt(0).all()


def test_extract_exit_one_and_error_row_when_a_case_fails(tmp_path, capsys):
    code, table = _extract(tmp_path, BREAST, tmp_path / "missing.nii.gz")
    assert code == 1
    assert list(table["status"]) == ["ok", "error"]
    assert "missing.nii.gz" in table["error"].iloc[1]
    assert "1 ok, 1 failed" in capsys.readouterr().err


def test_bad_config_exits_two(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("normals: sideways\n")
    code = main(["extract", str(BREAST), "-o", str(tmp_path / "f.csv"), "--config", str(bad), "-q"])
    assert code == 2
    assert "normals" in capsys.readouterr().err


def test_config_prints_loadable_defaults(tmp_path, capsys):
    from lesioncurv.config import load_config

    assert main(["config"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "defaults.yaml"
    path.write_text(text)
    assert load_config(path) == load_config()


def test_mesh_vtk_is_read_back_by_vtk_with_point_data(tmp_path):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    output = tmp_path / "lesion.vtk"
    assert main(["mesh", str(BREAST), "-o", str(output)]) == 0
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(output))
    reader.Update()
    polydata = reader.GetOutput()
    assert polydata.GetNumberOfPolys() > 0
    point_data = polydata.GetPointData()
    names = {point_data.GetArrayName(i) for i in range(point_data.GetNumberOfArrays())}
    assert {"H_triangular", "G_vertex", "H_laplace_beltrami", "normal"} <= names
    H = vtk_to_numpy(point_data.GetArray("H_triangular"))
    assert H.shape == (polydata.GetNumberOfPoints(),) and np.isfinite(H).all()
    # World coordinates: the points lie inside the mask's physical extent.
    from lesioncurv.read import read_mask

    mask = read_mask(BREAST)
    corners = mask.index_to_world(np.array([[0, 0, 0], np.array(mask.shape) - 1]))
    points = vtk_to_numpy(polydata.GetPoints().GetData())
    low, high = corners.min(axis=0) - 2, corners.max(axis=0) + 2
    assert ((points >= low) & (points <= high)).all()


def test_mesh_ply_and_vtp(tmp_path):
    import meshio

    ply = tmp_path / "lesion.ply"
    assert main(["mesh", str(IBSI_MASK), "-o", str(ply)]) == 0
    mesh = meshio.read(ply)
    assert "H_triangular" in mesh.point_data and "normal_0" in mesh.point_data
    vtk = pytest.importorskip("vtk")
    vtp = tmp_path / "lesion.vtp"
    assert main(["mesh", str(IBSI_MASK), "-o", str(vtp)]) == 0
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(vtp))
    reader.Update()
    assert reader.GetOutput().GetPointData().GetArray("G_triangular") is not None


def test_mesh_meshes_and_computes_once(tmp_path, monkeypatch):
    from test_rows import count_pipeline_calls

    calls = count_pipeline_calls(monkeypatch)
    assert main(["mesh", str(IBSI_MASK), "-o", str(tmp_path / "default.vtk")]) == 0
    # raw (for the row's shape features) and the configured mode; one field set
    assert calls == {"surface_from_mask": 2, "curvatures": 1}
    assert main(["mesh", str(IBSI_MASK), "--mode", "raw", "-o", str(tmp_path / "raw.vtk")]) == 0
    assert calls == {"surface_from_mask": 3, "curvatures": 2}


def test_mesh_with_several_labels_asks_for_one(tmp_path, capsys):
    prostate = DATA / "pyradiomics" / "prostate_phantom_subvolume-label.nrrd"
    assert main(["mesh", str(prostate), "-o", str(tmp_path / "m.vtk")]) == 1
    assert "--label" in capsys.readouterr().err
    assert main(["mesh", str(prostate), "--label", "9", "-o", str(tmp_path / "m.vtk")]) == 0


def test_phantom_sphere_round_trip(tmp_path):
    from lesioncurv.read import read_mask

    output = tmp_path / "sphere.nii.gz"
    assert (
        main(
            [
                "phantom",
                "sphere",
                "--radius",
                "5",
                "--spacing",
                "0.5",
                "0.5",
                "2",
                "-o",
                str(output),
            ]
        )
        == 0
    )
    mask = read_mask(output)
    assert np.allclose(mask.spacing, [0.5, 0.5, 2.0])
    volume = np.count_nonzero(mask.labels) * mask.voxel_volume
    assert volume == pytest.approx(4 / 3 * np.pi * 125, rel=0.05)


def test_python_dash_m_entry_point():
    result = subprocess.run(
        [sys.executable, "-m", "lesioncurv", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0 and result.stdout.startswith("lesioncurv ")


def test_phantom_cohort_writes_a_batch_ready_cases_csv(tmp_path):
    from lesioncurv.batch import read_cases_csv

    output = tmp_path / "cohort"
    args = ["phantom", "cohort", "-o", str(output), "--n-per-class", "1", "--seed", "3"]
    assert main([*args, "--classes", "smooth", "spiculated"]) == 0
    table = pd.read_csv(output / "cases.csv")
    assert list(table["class"]) == ["smooth", "spiculated"]
    cases = read_cases_csv(output / "cases.csv")
    assert all(Path(case.mask).exists() for case in cases)
    assert main([*args, "--classes", "square"]) == 2


def test_phantom_bundled_regenerates_the_committed_files(tmp_path):
    from phantoms import bundled_names

    assert main(["phantom", "bundled", "-o", str(tmp_path)]) == 0
    written = sorted(p.name for p in tmp_path.glob("*.nii.gz"))
    assert written == sorted(f"{name}.nii.gz" for name in bundled_names())
