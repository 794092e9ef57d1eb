"""End to end: real masks through lesioncurv.rows.extract in worker processes."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
from test_batch_support import read_rows

from lesioncurv.batch import read_cases_csv, run_batch

rows_module = pytest.importorskip("lesioncurv.rows")
DATA = Path(__file__).resolve().parent / "data"


def write_cases(folder: Path) -> Path:
    """Write a PyRadiomics-style cases CSV over the shared test masks (relative paths)."""
    folder.mkdir(parents=True, exist_ok=True)
    data = DATA
    cases_csv = folder / "cases.csv"
    rows = [
        ("Image", "Mask", "Label", "Patient"),
        (data / "ibsi/phantom.nii.gz", data / "ibsi/mask.nii.gz", "", "ibsi"),
        (
            data / "pyradiomics/breast1_image.nrrd",
            data / "pyradiomics/breast1_label.nrrd",
            "1",
            "b1",
        ),
        ("", data / "pyradiomics/breast1_label.nrrd", "9", "absent-label"),
        ("", "missing_label.nii.gz", "", "missing-file"),  # relative: next to the CSV
        (data / "pyradiomics/breast1_image.nrrd", data / "ibsi/mask.nii.gz", "", "mismatch"),
    ]
    with open(cases_csv, "w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    return cases_csv


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("extract")
    cases_csv = write_cases(folder)
    output = folder / "serial.csv"
    summary = run_batch(read_cases_csv(cases_csv), output, jobs=1, progress=False)
    return cases_csv, output, summary


def test_real_masks_rows_and_error_rows(serial_run):
    _, output, summary = serial_run
    assert (summary.ok, summary.failed) == (2, 3)
    rows = read_rows(output, drop_timing=False)
    header = list(rows[0])
    columns = rows_module.row_columns(None)
    split = columns.index("elapsed_s")
    assert header == columns[:split] + ["Patient"] + columns[split:]
    by_patient = {row["Patient"]: row for row in rows}
    assert by_patient["ibsi"]["status"] == "ok" and by_patient["b1"]["status"] == "ok"
    assert float(by_patient["ibsi"]["shape_mesh_volume"]) > 0
    assert math.isfinite(float(by_patient["b1"]["elapsed_s"]))
    assert by_patient["absent-label"]["error"].startswith("LabelError: ")
    assert by_patient["missing-file"]["error"].startswith("MaskFileError: ")
    assert "missing_label.nii.gz" in by_patient["missing-file"]["error"]
    assert by_patient["mismatch"]["error"].startswith("MaskGeometryError: ")
    for row in rows:
        if row["status"] == "error":
            assert all(row[name] == "" for name in columns[split + 1 :])


def test_real_masks_two_workers_equal_one(serial_run, tmp_path):
    cases_csv, serial, _ = serial_run
    output = tmp_path / "parallel.csv"
    summary = run_batch(read_cases_csv(cases_csv), output, jobs=2, progress=False)
    assert (summary.ok, summary.failed) == (2, 3)
    assert read_rows(output) == read_rows(serial)


def test_phantoms_cohort_cases_csv_runs_unchanged(tmp_path):
    phantoms = pytest.importorskip("phantoms")
    cases_csv = phantoms.write_cohort(tmp_path / "cohort", n_per_class=1, seed=3)
    cases = read_cases_csv(cases_csv)
    assert [case.case_id for case in cases] == ["smooth_000", "lobulated_000", "spiculated_000"]
    summary = run_batch(cases, tmp_path / "features.csv", jobs=2, progress=False)
    assert (summary.ok, summary.failed) == (3, 0) and summary.all_ok
    rows = read_rows(tmp_path / "features.csv")
    with open(cases_csv, newline="") as handle:
        given = list(csv.DictReader(handle))
    assert [row["class"] for row in rows] == [case["class"] for case in given]
    assert [row["voxels"] for row in rows] == [case["voxels"] for case in given]
    assert all(row["image"].endswith("_image.nii.gz") for row in rows)  # geometry was checked


def test_skipped_lesions_count_as_done_on_resume(tmp_path):
    import nibabel as nib
    import numpy as np

    labels = np.zeros((16, 16, 16), np.uint8)
    labels[2:9, 2:9, 2:9] = 1
    labels[13, 13, 12:14] = 2  # 2 voxels: under min_voxels
    nib.save(nib.Nifti1Image(labels, np.eye(4)), str(tmp_path / "speck.nii.gz"))
    (tmp_path / "cases.csv").write_text("Mask\nspeck.nii.gz\n")
    cases = read_cases_csv(tmp_path / "cases.csv")
    config = {"methods": ["triangular"], "min_voxels": 5}
    output = tmp_path / "features.csv"
    first = run_batch(cases, output, config=config, jobs=1, progress=False)
    assert (first.ok, first.failed) == (1, 0)
    assert [row["status"] for row in read_rows(output)] == ["ok", "skipped"]
    assert read_rows(output)[1]["error"].startswith("LesionTooSmall: 2 voxel(s)")
    again = run_batch(cases, output, config=config, jobs=1, progress=False)
    assert (again.ok, again.failed, again.skipped) == (0, 0, 1)
