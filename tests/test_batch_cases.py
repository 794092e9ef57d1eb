"""read_cases_csv: PyRadiomics' batch CSV, unchanged."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from lesioncurv.batch import Case, CasesFileError, derive_case_id, read_cases_csv
from lesioncurv.errors import LesioncurvError


def write(path: Path, text: str, encoding: str = "utf-8") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding=encoding)
    return path


def test_pyradiomics_csv_paths_labels_and_extra_columns(tmp_path, monkeypatch):
    cases_csv = write(
        tmp_path / "study" / "cases.csv",
        "Image,Mask,Label,Patient,Reader\n"
        "img/p1.nrrd,masks/p1_label.nrrd,,P1,anna\n"
        "/abs/p2.nii.gz,/abs/p2_label.nii.gz,2,P2,ben\n"
        ",masks/p3.nii.gz,1.0,P3,anna\n"
        ",,,,\n",
    )
    monkeypatch.chdir(tmp_path)  # relative paths must not depend on the working folder
    cases = read_cases_csv("study/cases.csv")
    study = str(cases_csv.parent.resolve())
    assert cases == [
        Case(
            case_id="1_p1_label",
            mask=os.path.join(study, "masks", "p1_label.nrrd"),
            image=os.path.join(study, "img", "p1.nrrd"),
            label=None,
            extra={"Patient": "P1", "Reader": "anna"},
        ),
        Case(
            case_id="2_p2_label",
            mask="/abs/p2_label.nii.gz",
            image="/abs/p2.nii.gz",
            label=2,
            extra={"Patient": "P2", "Reader": "ben"},
        ),
        Case(
            case_id="3_p3",
            mask=os.path.join(study, "masks", "p3.nii.gz"),
            image=None,
            label=1,
            extra={"Patient": "P3", "Reader": "anna"},
        ),
    ]
    assert list(cases[0].extra) == ["Patient", "Reader"]  # input order is kept


def test_explicit_case_id_and_id_columns(tmp_path):
    with_case_id = write(tmp_path / "a.csv", "ID,case_id,Mask\nx,first,m1.nii\ny,second,m2.nii\n")
    assert [c.case_id for c in read_cases_csv(with_case_id)] == ["first", "second"]
    assert [c.extra for c in read_cases_csv(with_case_id)] == [{}, {}]
    with_id = write(tmp_path / "b.csv", "Mask,ID\nm1.nii,P-001\nm2.nii,P-002\n")
    assert [c.case_id for c in read_cases_csv(with_id)] == ["P-001", "P-002"]


def test_derived_case_ids_are_unique_when_stems_repeat(tmp_path):
    cases_csv = write(tmp_path / "c.csv", "Mask\nA/seg.nii.gz\nB/seg.nii.gz\nC/seg.NRRD\n")
    assert [c.case_id for c in read_cases_csv(cases_csv)] == ["1_seg", "2_seg", "3_seg"]
    assert derive_case_id(7, "/x/lesion.mha") == "7_lesion"


def test_labels_read_back_as_themselves(tmp_path):
    cases_csv = write(
        tmp_path / "l.csv", "Mask,Label\na.nii,2\nb.nii,3.0\nc.nii,\nd.nii,2147483647\n"
    )
    assert [c.label for c in read_cases_csv(cases_csv)] == [2, 3, None, 2147483647]


def test_repeated_lesion_rows_are_allowed_with_ids_or_other_labels(tmp_path):
    # With an ID column the user says both rows are meant (e.g. two readers of one mask).
    with_ids = write(tmp_path / "ids.csv", "ID,Mask\nP1-a,m.nii\nP1-b,m.nii\n")
    assert [c.case_id for c in read_cases_csv(with_ids)] == ["P1-a", "P1-b"]
    labels = write(tmp_path / "labels.csv", "Mask,Label\nm.nii,1\nm.nii,2\n")
    assert [c.label for c in read_cases_csv(labels)] == [1, 2]


def test_excel_byte_order_mark_is_accepted(tmp_path):
    cases_csv = write(tmp_path / "bom.csv", "Image,Mask\n,m.nii\n", encoding="utf-8-sig")
    assert [c.case_id for c in read_cases_csv(cases_csv)] == ["1_m"]


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("Image,Label\nimg.nii,1\n", "no 'Mask' column"),
        ("", "empty"),
        ("Mask,Label\nm.nii,one\n", "Label 'one' is not a label (an integer from 1 to"),
        ("Mask,Label\nm.nii,1.5\n", "not a label"),
        ("Mask,Label\nm.nii,1e20\n", "Label '1e20' is not a label"),
        ("Mask,Label\nm.nii,12345678901234567890\n", "is not a label"),
        ("Mask,Label\nm.nii,2147483648\n", "is not a label"),
        ("Mask,Label\nm.nii,0\n", "Label '0' is not a label"),
        ("Mask,Label\nm.nii,-2\n", "is not a label"),
        ("Mask,Label\nm.nii,1\nm.nii,1\n", "row 2 (line 3): repeats row 1 (line 2)"),
        ("Image,Mask\ni.nii,m.nii\n,x.nii\ni.nii,./m.nii\n", "row 3 (line 4): repeats row 1"),
        ("Mask,Image\n,img.nii\n", "empty 'Mask' cell"),
        ("Mask,ID\na.nii,P1\nb.nii,P1\n", "repeats row 1"),
        ("Mask,Mask\na.nii,b.nii\n", "duplicate column"),
    ],
)
def test_bad_cases_csv_errors_name_the_file(tmp_path, text, problem):
    cases_csv = write(tmp_path / "bad.csv", text)
    with pytest.raises(CasesFileError) as raised:
        read_cases_csv(cases_csv)
    assert str(cases_csv) in str(raised.value)
    assert problem in str(raised.value)
    assert isinstance(raised.value, LesioncurvError)


def test_unreadable_cases_csv_errors_name_the_file(tmp_path):
    missing = tmp_path / "nowhere.csv"
    with pytest.raises(CasesFileError, match="nowhere.csv: cannot read"):
        read_cases_csv(missing)
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"Mask\n\xff\xfe\x00junk\n")
    with pytest.raises(CasesFileError, match="binary.csv: not a readable CSV"):
        read_cases_csv(binary)
