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
    # raw (for the row's shape features), the configured mode and the compact group's
    # spicule surface (sdf); one field set per surface
    assert calls == {"surface_from_mask": 3, "curvatures": 2}
    assert main(["mesh", str(IBSI_MASK), "--mode", "raw", "-o", str(tmp_path / "raw.vtk")]) == 0
    assert calls == {"surface_from_mask": 5, "curvatures": 4}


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


# --- issue #15: no silent misuse, reasons on the terminal -------------------------------

FAST = ["-s", "methods=[triangular, vertex]", "-q"]


def test_extract_refuses_an_existing_output_without_overwrite_or_append(tmp_path, capsys):
    output = tmp_path / "f.csv"
    assert main(["extract", str(IBSI_MASK), str(BREAST), "-o", str(output), *FAST]) == 0
    before = output.read_bytes()
    assert main(["extract", str(BREAST), "-o", str(output), *FAST]) == 2
    err = capsys.readouterr().err
    assert "f.csv exists; pass --overwrite to replace it, --append" in err
    assert output.read_bytes() == before  # nothing merged in
    # --append: a mask already there is not run again (no second row for one lesion) ...
    assert main(["extract", str(BREAST), "-o", str(output), "--append", *FAST]) == 0
    assert pd.read_csv(output)["case_id"].tolist() == ["1_mask", "2_breast1_label"]
    # ... and a new one is numbered after the output's cases, its rows after theirs
    lung = DATA / "pyradiomics" / "lung1_label.nrrd"
    assert main(["extract", str(lung), "-o", str(output), "--append", *FAST]) == 0
    assert pd.read_csv(output)["case_id"].tolist() == ["1_mask", "2_breast1_label", "3_lung1_label"]
    assert main(["extract", str(lung), "-o", str(output), "--overwrite", *FAST]) == 0
    assert pd.read_csv(output)["case_id"].tolist() == ["1_lung1_label"]


def test_an_image_given_as_a_mask_is_refused_with_a_threshold(tmp_path, capsys):
    image = DATA / "pyradiomics" / "breast1_image.nrrd"
    output = tmp_path / "f.csv"
    assert main(["extract", str(image), "-o", str(output), *FAST]) == 1
    err = capsys.readouterr().err
    assert "mask holds 238 distinct labels, more than max_labels = 100" in err
    assert "image rather than a segmentation" in err
    table = pd.read_csv(output)
    assert table["status"].tolist() == ["error"]
    # the threshold is configurable; an explicit label is never counted
    from lesioncurv.config import apply_settings
    from lesioncurv.rows import extract

    with pytest.raises(Exception, match="more than max_labels = 5"):
        extract(image, config=apply_settings(None, ["max_labels=5"]))
    assert (
        main(["extract", str(BREAST), "-o", str(tmp_path / "g.csv"), "--max-labels", "1", *FAST])
        == 0
    )


def test_each_failed_case_has_a_line_on_stderr(tmp_path, capsys):
    mismatch = tmp_path / "cases.csv"
    mismatch.write_text(
        "ID,Image,Mask,Label\n"
        f"wrong_label,,{BREAST},9\n"
        f"missing,,{tmp_path / 'gone.nii.gz'},\n"
        f"geometry,{DATA / 'pyradiomics' / 'breast1_image.nrrd'},{IBSI_MASK},\n"
        f"fine,,{BREAST},\n"
    )
    code = main(["batch", str(mismatch), "-o", str(tmp_path / "f.csv"), "-j", "1", *FAST])
    assert code == 1
    lines = [line for line in capsys.readouterr().err.splitlines() if "failed:" in line]
    assert len(lines) == 3
    assert lines[0].startswith("lesioncurv: failed: wrong_label: LabelError: ")
    assert "label 9 is absent" in lines[0]
    assert lines[1].startswith("lesioncurv: failed: missing: MaskFileError: ")
    assert "gone.nii.gz: no such file or directory" in lines[1]
    assert lines[2].startswith("lesioncurv: failed: geometry: MaskGeometryError: ")
    assert "spacing" in lines[2] or "grid" in lines[2]


@pytest.mark.parametrize(
    ("arguments", "code", "message"),
    [
        (["phantom", "sphere", "-o", "s.nrrd"], 2, "s.nrrd: phantoms are written as NIfTI"),
        (["mesh", str(IBSI_MASK), "-o", "nodir/x.vtk"], 1, "nodir/x.vtk: cannot write the mesh"),
        (["config", "-o", "nodir/c.yaml"], 1, "nodir/c.yaml: cannot write the configuration"),
        (
            ["report", str(IBSI_MASK), "-o", "taken/r.png"],
            1,
            "taken/r.png: cannot write the report",
        ),
        (
            ["extract", str(BREAST), "-o", "f.csv", "--log-file", "nodir/log.txt"],
            1,
            "nodir/log.txt: cannot write the log file (its folder does not exist)",
        ),
        (["extract", str(BREAST), "-o", "f.csv", "-s", "nope=1"], 2, "no option 'nope'"),
        (["extract", str(BREAST), "-o", "f.csv", "-s", "novalue"], 2, "a setting is KEY=VALUE"),
    ],
)
def test_errors_are_one_line_not_a_traceback(
    arguments, code, message, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").write_text("a file where a folder should be")
    assert main(arguments) == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("lesioncurv: error:")


def test_mesh_mode_choices_are_checked_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["mesh", str(IBSI_MASK), "-o", "x.vtk", "--mode", "smooth"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'smooth' (choose from 'raw'," in capsys.readouterr().err


def test_pyradiomics_style_short_options_and_settings(tmp_path):
    config = _fast_config(tmp_path)
    output = tmp_path / "f.csv"
    arguments = ["extract", str(BREAST), "-o", str(output), "-p", str(config), "-j", "1", "-l", "1"]
    assert main([*arguments, "-s", "min_voxels=100000", "-q"]) == 0
    row = pd.read_csv(output).iloc[0]
    assert row["status"] == "skipped" and row["error"].startswith("LesionTooSmall")
    assert (
        main(
            ["extract", str(BREAST), "-o", str(output), "--param", str(config), "--overwrite", "-q"]
        )
        == 0
    )
    assert pd.read_csv(output).iloc[0]["status"] == "ok"


def test_geometry_tolerance_option(tmp_path):
    import SimpleITK as sitk

    mask = sitk.ReadImage(str(BREAST))
    image = sitk.Cast(mask, sitk.sitkFloat32)
    image.SetSpacing([value * 1.0004 for value in mask.GetSpacing()])
    sitk.WriteImage(image, str(tmp_path / "image.nrrd"))
    cases = tmp_path / "cases.csv"
    cases.write_text(f"Image,Mask\n{tmp_path / 'image.nrrd'},{BREAST}\n")
    output = tmp_path / "f.csv"
    assert main(["batch", str(cases), "-o", str(output), "-j", "1", *FAST]) == 1
    assert "geometry_tolerance" in pd.read_csv(output)["error"].iloc[0]
    arguments = ["batch", str(cases), "-o", str(output), "-j", "1", "--no-resume"]
    assert main([*arguments, "--geometry-tolerance", "0.5", *FAST]) == 0


def test_verbose_shows_a_line_per_case(tmp_path, capsys):
    output = tmp_path / "f.csv"
    assert main(["extract", str(BREAST), "-o", str(output), "-v", *FAST]) == 0
    assert "lesioncurv: 1_breast1_label ok: 1 row(s)" in capsys.readouterr().err
    assert main(["extract", str(BREAST), "-o", str(output), "--overwrite", *FAST]) == 0
    assert "ok: 1 row(s)" not in capsys.readouterr().err
    arguments = ["extract", str(BREAST), "-o", str(output), "--overwrite", "--log-level", "INFO"]
    assert main([*arguments, *FAST]) == 0
    assert "ok: 1 row(s)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("command", "shown"),
    [
        (["phantom", "sphere"], ["(default: 10.0)", "(default: [1.0, 1.0, 1.0])"]),
        (["phantom", "ellipsoid"], ["(default: [12.0, 8.0, 6.0])"]),
        (["phantom", "torus"], ["(default: 10.0)", "(default: 4.0)"]),
        (["phantom", "cohort"], ["(default: 20)", "(default: 0)"]),
        (["mesh"], ["one of raw, sdf, sdf_gauss,", "NIfTI/NRRD/MHA file or DICOM folder"]),
        (["report"], ["lesion label to draw", "a mask (lesion report) or a features CSV"]),
        (["extract"], ["-j JOBS, --jobs JOBS", "-p FILE, --param FILE, --config FILE", "-l LABEL"]),
        ([], ["exit status:", "130  interrupted"]),
    ],
)
def test_help_shows_defaults_choices_and_exit_codes(command, shown, capsys):
    with pytest.raises(SystemExit):
        main([*command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for expected in shown:
        assert " ".join(expected.split()) in text
    assert "exit status:" in text


def test_config_lists_modes_and_their_options(capsys):
    assert main(["config", "--modes"]) == 0
    text = capsys.readouterr().out
    assert "sdf_gauss_detail (the default):" in text and "raw:" in text
    assert "sigma_mm = 3.0:" in text and "no options" in text
    assert main(["config", "-s", "min_voxels=7"]) == 0
    assert "min_voxels: 7" in capsys.readouterr().out


def test_an_interrupted_batch_is_reported_once(tmp_path, monkeypatch, capsys):
    import lesioncurv.batch
    from lesioncurv.batch.errors import BatchInterrupted

    def interrupted(*args, **kwargs):
        raise BatchInterrupted("signal 2")  # the runner has logged it already

    monkeypatch.setattr(lesioncurv.batch, "run_batch", interrupted)
    assert main(["extract", str(BREAST), "-o", str(tmp_path / "f.csv"), "-q"]) == 130
    err = capsys.readouterr().err
    assert "interrupted" not in err
    # Re-running the same extract would refuse the existing output: say how instead.
    assert "re-run with --append to resume" in err
    cases = tmp_path / "cases.csv"
    cases.write_text(f"Mask\n{BREAST}\n")
    assert main(["batch", str(cases), "-o", str(tmp_path / "b.csv"), "-q"]) == 130
    assert "re-run the same command to resume" in capsys.readouterr().err

    def plain(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(lesioncurv.batch, "run_batch", plain)
    assert main(["extract", str(BREAST), "-o", str(tmp_path / "g.csv"), "-q"]) == 130
    assert capsys.readouterr().err.count("interrupted") == 1
