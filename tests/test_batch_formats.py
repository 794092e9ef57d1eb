"""Cases CSVs as spreadsheets and people write them, and where the output may (not) go."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest
from test_batch_support import FAKE_COLUMNS, fake_extract, make_cases, read_rows

from lesioncurv.batch import (
    BatchError,
    Case,
    CasesFileError,
    OutputConflictError,
    read_cases_csv,
    run_batch,
)


def write(path: Path, data: str | bytes) -> Path:
    if isinstance(data, str):
        data = data.encode("utf-8")
    path.write_bytes(data)
    return path


def refusal(cases_csv: Path) -> str:
    """Return the message of the CasesFileError reading ``cases_csv`` raises; it names the file."""
    with pytest.raises(CasesFileError) as raised:
        read_cases_csv(cases_csv)
    assert str(cases_csv) in str(raised.value)
    return str(raised.value)


def run(cases, output: Path, **options):
    return run_batch(
        cases,
        output,
        case_function=fake_extract,
        columns=options.pop("columns", FAKE_COLUMNS),
        progress=False,
        jobs=1,
        **options,
    )


def test_excel_exports_are_read(tmp_path):
    # BOM, CRLF, a trailing empty line, quoted paths with commas and spaces, non-ASCII,
    # a label with spaces around it, an Image cell on some rows only.
    text = (
        "\ufeffImage,Mask,Label,Patient\r\n"
        'ct/é 1.nii.gz,"seg/p1, left.nii.gz", 2 ,Zoë\r\n'
        ",seg/中文.nii.gz,,P2\r\n"
        "\r\n"
    )
    cases = read_cases_csv(write(tmp_path / "cases.csv", text))
    assert [(c.case_id, c.label, c.extra) for c in cases] == [
        ("1_p1, left", 2, {"Patient": "Zoë"}),
        ("2_中文", None, {"Patient": "P2"}),
    ]
    assert cases[0].mask == str(tmp_path / "seg" / "p1, left.nii.gz")
    assert cases[0].image == str(tmp_path / "ct" / "é 1.nii.gz") and cases[1].image is None


@pytest.mark.parametrize("label", ["1_0", "٢", "²"])
def test_labels_are_ascii_decimal_digits(tmp_path, label):
    # int() takes '1_0' as 10 and Arabic-Indic digits as numbers: a label must read as written.
    assert "is not a label" in refusal(write(tmp_path / "l.csv", f"Mask,Label\nm.nii,{label}\n"))


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("Image;Mask;Label\n;m.nii;1\n", "semicolon-separated"),
        ("Mask\tLabel\nm.nii\t1\n", "tab-separated"),
        ('Mask,Label\n"a.nii,1\nb.nii,2\nc.nii,3\n', "line 2: malformed CSV"),
        ('Mask,Label\n"a.nii,1\nb.nii",2\n', "row 1 (line 2): 'Mask' cell holds a line break"),
        ('ID,Mask\n"P1\nP2",a.nii\n', "'ID' cell holds a line break"),
        ("Mask,Label,,\nm.nii,1,,x\n", "column 4 has no name in the header"),
        ("Mask,Label\nm.nii,1,x\n", "3 cells but 2 columns"),
        ("Mask,Note,Note\nm.nii,a,b\n", "duplicate column(s) Note"),
        ('Mask,"Note\r\nA","Note\nA"\nm.nii,a,b\n', "duplicate column(s) Note A"),
    ],
)
def test_malformed_cases_csv_is_refused_clearly(tmp_path, text, problem):
    assert problem in refusal(write(tmp_path / "bad.csv", text))


def test_unnamed_empty_columns_and_empty_trailing_cells_are_ignored(tmp_path):
    # Excel exports the columns a sheet ever used: "Mask,Label,," and rows "m.nii,1,,".
    cases_csv = write(tmp_path / "c.csv", "Mask,Label,,\nm.nii,1,,\nn.nii,,\no.nii,2,,,\n")
    cases = read_cases_csv(cases_csv)
    assert [(c.case_id, c.label, dict(c.extra)) for c in cases] == [
        ("1_m", 1, {}),
        ("2_n", None, {}),
        ("3_o", 2, {}),
    ]


def test_header_names_with_line_breaks_become_one_line(tmp_path):
    # Alt+Enter in an Excel header cell: the output header must still be one line.
    cases_csv = write(tmp_path / "c.csv", 'Mask,"Tumour\r\ngrade"\na.nii,2\nb_lesions=2.nii,3\n')
    for name in ("a.nii", "b_lesions=2.nii"):
        (tmp_path / name).write_bytes(b"")
    cases = read_cases_csv(cases_csv)
    assert [dict(c.extra) for c in cases] == [{"Tumour grade": "2"}, {"Tumour grade": "3"}]
    output = tmp_path / "features.csv"
    assert run(cases, output).ok == 2
    rows = read_rows(output)
    assert [(r["case_id"], r["Tumour grade"]) for r in rows] == [
        ("1_a", "2"),
        ("2_b_lesions=2", "3"),
        ("2_b_lesions=2", "3"),
    ]
    assert run(cases, output).skipped == 2  # and it resumes


def test_python_cases_with_line_breaks_in_ids_or_columns_are_refused(tmp_path):
    # The output writes line breaks as spaces, so such an id would never be found on resume.
    with pytest.raises(BatchError, match="case id 'a\\\\nb' holds a line break"):
        run([Case(case_id="a\nb", mask="a.nii")], tmp_path / "f.csv")
    with pytest.raises(OutputConflictError, match="column name 'x\\\\ny' holds a line break"):
        run([Case(case_id="a", mask="a.nii", extra={"x\ny": "1"})], tmp_path / "f.csv")


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        ("Mask,Patient\nm.nii,José\n".encode("cp1252"), "line 2 is not UTF-8 .*CSV UTF-8"),
        ("Mask,Patient\nm.nii,x\n".encode("utf-16"), "UTF-16"),
        ("Mask,Patient\nm.nii,x\n".encode("utf-16-le"), "NUL"),
        (b"Mask\nm.nii\x00\n", "NUL"),
        (b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + bytes(200), "Excel workbook"),
    ],
)
def test_files_that_are_not_utf8_csv_say_what_they_are(tmp_path, data, problem):
    assert re.search(problem, refusal(write(tmp_path / "cases.csv", data)))


def test_an_xlsx_given_as_cases_csv_is_named_as_such(tmp_path):
    workbook = tmp_path / "cases.xlsx"
    with zipfile.ZipFile(workbook, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("xl/workbook.xml", "<workbook/>" * 100)
    assert "cases.xlsx: an Excel workbook, not a CSV" in refusal(workbook)


def test_an_output_folder_is_refused_without_leaving_a_sidecar(tmp_path):
    cases = read_cases_csv(make_cases(tmp_path, ["a.nii"]))
    folder = tmp_path / "results"
    folder.mkdir()
    for given in (folder, f"{folder}/"):
        with pytest.raises(BatchError, match="is a folder; name the output file"):
            run(cases, given)
    assert list(folder.iterdir()) == [] and not Path(f"{folder}.batch.json").exists()


def test_a_missing_output_folder_leaves_no_sidecar(tmp_path):
    cases = read_cases_csv(make_cases(tmp_path, ["a.nii"]))
    with pytest.raises(BatchError, match="the folder .*nowhere does not exist; create it first"):
        run(cases, tmp_path / "nowhere" / "f.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.nii", "cases.csv"]


def test_a_failed_open_removes_the_sidecar_it_created(tmp_path, monkeypatch):
    from lesioncurv.batch import csvio

    cases = read_cases_csv(make_cases(tmp_path, ["a.nii"]))

    def fail(path, text):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(csvio, "_replace_atomically", fail)
    with pytest.raises(BatchError, match="cannot write the output .Permission denied"):
        run(cases, tmp_path / "f.csv")
    assert not (tmp_path / "f.csv.batch.json").exists()


@pytest.mark.parametrize("name", ["features.tsv", "features.xlsx", "features.TAB"])
def test_output_names_of_other_formats_are_refused(tmp_path, name):
    cases = read_cases_csv(make_cases(tmp_path, ["a.nii"]))
    with pytest.raises(BatchError, match="comma-separated CSV; name it .*\\.csv"):
        run(cases, tmp_path / name)
    assert not (tmp_path / name).exists()
    assert not (tmp_path / f"{name}.batch.json").exists()


def test_resume_with_other_cases_columns_names_them(tmp_path):
    cases_csv = make_cases(tmp_path, ["a.nii"])
    output = tmp_path / "features.csv"
    run(read_cases_csv(cases_csv), output)
    more = [Case(case_id="1_a", mask=str(tmp_path / "a.nii"), extra={"Reader": "r", "Site": "A"})]
    with pytest.raises(OutputConflictError, match="other columns .this run adds Site."):
        run(more, output)
    fewer = [Case(case_id="1_a", mask=str(tmp_path / "a.nii"))]
    with pytest.raises(OutputConflictError, match="other columns .this run lacks Reader."):
        run(fewer, output)


def test_cli_refuses_to_write_over_its_cases_csv(tmp_path, capsys):
    from lesioncurv.cli import main

    cases_csv = make_cases(tmp_path, ["a.nii"])
    before = cases_csv.read_bytes()
    status = main(["batch", str(cases_csv), "-o", str(cases_csv), "--no-resume", "-q"])
    assert status == 2
    assert "is the cases CSV" in capsys.readouterr().err
    assert cases_csv.read_bytes() == before
