"""The batch CSV: exact numbers, pandas and csv parsing, resume after a torn write, conflicts."""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from test_batch_support import FAKE_COLUMNS, fake_extract, make_cases, read_rows

from lesioncurv.batch import (
    BatchError,
    OutputConflictError,
    csvio,
    format_cell,
    read_cases_csv,
    run_batch,
)
from lesioncurv.batch.csvio import ResultsFile

NAMES = [f"{n:02d}_lesions={n % 3 + 1}.nii" for n in range(6)] + ["06_bad.nii"]


def run(cases_csv: Path, output: Path, **options):
    options.setdefault("jobs", 1)
    return run_batch(
        read_cases_csv(cases_csv),
        output,
        case_function=fake_extract,
        columns=options.pop("columns", FAKE_COLUMNS),
        progress=options.pop("progress", False),
        **options,
    )


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    """A complete serial run: (cases CSV, output CSV)."""
    folder = tmp_path_factory.mktemp("clean")
    cases_csv = make_cases(folder, NAMES)
    output = folder / "features.csv"
    summary = run(cases_csv, output)
    assert (summary.ok, summary.failed, summary.skipped) == (6, 1, 0)
    return cases_csv, output


@pytest.mark.parametrize(
    "value",
    [0.1, 1 / 3, 0.1 + 0.2, 1e-300, 5e-324, 1.7976931348623157e308, -0.0, 123456789.123456789],
)
def test_floats_round_trip_exactly(value):
    for given in (value, np.float64(value)):
        text = format_cell(given)
        assert float(text) == value and math.copysign(1, float(text)) == math.copysign(1, value)
    if abs(value) < 1e38:
        assert float(format_cell(np.float32(value))) == float(np.float32(value))


def test_special_values_and_types():
    assert format_cell(math.nan) == "NaN"
    assert format_cell(np.float64("nan")) == "NaN"
    assert format_cell(math.inf) == "Inf" and format_cell(-np.inf) == "-Inf"
    assert format_cell(None) == ""
    assert format_cell(True) == "True" and format_cell(np.bool_(False)) == "False"
    assert format_cell(np.int64(3)) == "3" and format_cell(7) == "7"
    assert format_cell("a\nb\r\nc") == "a b c"  # one record per line, always


def test_output_parses_with_csv_module_one_header_error_rows_empty(clean_run):
    _, output = clean_run
    lines = output.read_text(encoding="utf-8").split("\n")
    assert lines[-1] == ""  # ends with a newline
    with open(output, newline="", encoding="utf-8") as handle:
        records = list(csv.reader(handle))
    header = records[0]
    assert header[:7] == ["case_id", "status", "error", "source", "label", "component", "Reader"]
    assert header[7] == "elapsed_s" and header[8:] == FAKE_COLUMNS[7:]
    assert sum(record == header for record in records) == 1
    assert all(len(record) == len(header) for record in records)
    assert len(records) - 1 == sum(n % 3 + 1 for n in range(6)) + 1  # one row per lesion
    rows = [dict(zip(header, record, strict=True)) for record in records[1:]]
    errors = [row for row in rows if row["status"] == "error"]
    assert [row["case_id"] for row in errors] == ["7_06_bad"]
    assert errors[0]["error"].startswith("LabelError: ")
    assert all(errors[0][name] == "" for name in FAKE_COLUMNS[7:])
    assert errors[0]["Reader"] == "reader0"  # extra columns are in error rows too
    for row in rows:
        if row["status"] == "ok":
            expected = fake_extract(row["source"], case_id=row["case_id"])[
                int(row["component"]) - 1
            ]
            assert float(row["volume"]) == expected["volume"]
            assert float(row["ratio"]) == expected["ratio"]
            assert row["note"] == 'comma, "quote" newline'


def test_output_parses_with_pandas_exactly(clean_run):
    pandas = pytest.importorskip("pandas")
    _, output = clean_run
    frame = pandas.read_csv(output)  # pandas' default parser, as users call it
    ok = frame[frame["status"] == "ok"]
    for _, row in ok.iterrows():
        expected = fake_extract(row["source"], case_id=row["case_id"])[int(row["component"]) - 1]
        assert row["volume"] == expected["volume"] and row["ratio"] == expected["ratio"]
        if math.isnan(expected["tiny"]):
            assert math.isnan(row["tiny"])  # "NaN" reads back as NaN
        else:
            assert row["tiny"] == expected["tiny"]
    errors = frame[frame["status"] == "error"]
    assert len(errors) == 1 and errors[FAKE_COLUMNS[7:]].isna().all(axis=None)
    assert frame["volume"].dtype == np.float64


def test_resume_drops_torn_line_and_the_block_before_it(clean_run, tmp_path):
    cases_csv, clean = clean_run
    text = clean.read_text(encoding="utf-8")
    lines = text.split("\n")
    # Cut inside the first line of the 4th case's block (case blocks: 1,2,3,1,2,3,1 lines).
    cut_line = 1 + 1 + 2 + 3
    torn = "\n".join(lines[:cut_line]) + "\n" + lines[cut_line][:25]
    output = tmp_path / "features.csv"
    output.write_text(torn, encoding="utf-8")
    _copy_sidecar(clean, output)
    summary = run(cases_csv, output, log_file=tmp_path / "log.txt")
    # cases 1 and 2 survive; case 3 (before the torn line) and the rest run again
    assert (summary.skipped, summary.ok, summary.failed) == (2, 4, 1)
    assert read_rows(output) == read_rows(clean)
    assert "dropped a partial last line" in (tmp_path / "log.txt").read_text()


def test_resume_reruns_failed_cases_and_skips_finished(tmp_path):
    names = ["a_lesions=2.nii", "b_slow0.5.nii", "c.nii"]
    cases_csv = make_cases(tmp_path, names)
    output = tmp_path / "features.csv"
    first = run(cases_csv, output, case_timeout=0.2)
    assert (first.ok, first.failed) == (2, 1)
    timed_out = [row for row in read_rows(output) if row["status"] == "error"]
    assert timed_out[0]["error"].startswith("Timeout: ")
    second = run(cases_csv, output)
    assert (second.ok, second.failed, second.skipped) == (1, 0, 2)
    assert second.all_ok
    assert [row["status"] for row in read_rows(output)] == ["ok"] * 4
    third = run(cases_csv, output)
    assert (third.ok, third.failed, third.skipped) == (0, 0, 3)


def test_rows_of_cases_missing_from_the_list_are_kept_with_a_warning(tmp_path, caplog):
    cases_csv = make_cases(tmp_path, ["a.nii", "b.nii", "c_bad.nii"])
    output = tmp_path / "features.csv"
    run(cases_csv, output)
    fewer = read_cases_csv(cases_csv)[:1]
    with caplog.at_level(logging.WARNING, logger="lesioncurv.batch"):
        run_batch(fewer, output, case_function=fake_extract, columns=FAKE_COLUMNS, jobs=1)
    assert [row["case_id"] for row in read_rows(output)] == ["1_a", "2_b", "3_c_bad"]
    assert "keeps rows of 2 case(s) that are not in this batch (2_b, 3_c_bad)" in caplog.text


def test_changed_columns_or_config_are_refused(clean_run, tmp_path):
    cases_csv, clean = clean_run
    output = tmp_path / "features.csv"
    run(cases_csv, output, config={"normals": "tip"})
    before = output.read_bytes()
    with pytest.raises(OutputConflictError, match="other columns"):
        run(cases_csv, output, columns=[*FAKE_COLUMNS, "extra_feature"])
    with pytest.raises(OutputConflictError, match="another configuration .*normals"):
        run(cases_csv, output, config={"normals": "angle"})
    assert output.read_bytes() == before  # nothing was mixed in
    fresh = run(cases_csv, output, config={"normals": "angle"}, resume=False)
    assert fresh.skipped == 0 and read_rows(output) == read_rows(clean)


def _copy_sidecar(source: Path, output: Path) -> None:
    sidecar = Path(f"{source}.batch.json")
    Path(f"{output}.batch.json").write_bytes(sidecar.read_bytes())


def test_header_checked_even_with_an_empty_sidecar(clean_run, tmp_path):
    cases_csv, clean = clean_run
    output = tmp_path / "features.csv"
    output.write_bytes(clean.read_bytes().replace(b"n_lesions", b"n_lesion", 1))
    Path(f"{output}.batch.json").write_bytes(b"")  # as a kill while it is written leaves it
    with pytest.raises(OutputConflictError, match="column 9 is 'n_lesion'"):
        run(cases_csv, output)


def test_rows_without_a_sidecar_are_not_resumed(clean_run, tmp_path):
    cases_csv, clean = clean_run
    output = tmp_path / "features.csv"
    output.write_bytes(clean.read_bytes())
    sidecar = Path(f"{output}.batch.json")
    for _ in range(2):  # the refusal leaves no sidecar behind, so it repeats
        with pytest.raises(
            OutputConflictError, match=r"has rows but no features\.csv\.batch\.json"
        ):
            run(cases_csv, output, config={"normals": "angle"})
        assert not sidecar.exists() and output.read_bytes() == clean.read_bytes()
    sidecar.write_bytes(b"")  # the documented way to force it: only the header is checked
    assert run(cases_csv, output).skipped == 6
    output.write_bytes(clean.read_bytes().split(b"\n", 1)[0] + b"\n")  # a header alone is no work
    sidecar.unlink()
    assert run(cases_csv, output).ok == 6


def test_a_full_disk_leaves_rows_in_finishing_order_with_a_warning(tmp_path, monkeypatch, caplog):
    cases_csv = make_cases(tmp_path, ["a.nii", "b.nii"])
    output = tmp_path / "features.csv"
    assert run(cases_csv, output).all_ok
    # The rows as a parallel batch leaves them when b finishes before a (which
    # worker finishes first is timing, so the order is made here, not raced for).
    header, *rows = output.read_text(encoding="utf-8").splitlines(keepends=True)
    assert [r.split(",", 1)[0] for r in rows] == ["1_a", "2_b"]
    output.write_text(header + rows[1] + rows[0], encoding="utf-8")

    class Full:
        free = 0

    monkeypatch.setattr("lesioncurv.batch.csvio.shutil.disk_usage", lambda path: Full)
    with caplog.at_level(logging.WARNING, logger="lesioncurv.batch"):
        summary = run(cases_csv, output, jobs=2)
    assert summary.skipped == 2
    assert [row["case_id"] for row in read_rows(output)] == ["2_b", "1_a"]
    assert "no room for the reordered copy" in caplog.text
    monkeypatch.undo()
    assert run(cases_csv, output).skipped == 2  # the re-run reorders, nothing fails
    assert [row["case_id"] for row in read_rows(output)] == ["1_a", "2_b"]


def test_a_failed_append_is_a_clear_error(tmp_path, monkeypatch):
    cases_csv = make_cases(tmp_path, ["a.nii"])

    write_all = csvio._write_all

    def no_space_for_rows(descriptor, data):
        if b"1_a," in data:  # the case's row, not the header or the sidecar
            raise OSError(28, "No space left on device")
        write_all(descriptor, data)

    monkeypatch.setattr(csvio, "_write_all", no_space_for_rows)
    with pytest.raises(BatchError, match="cannot append the rows of 1_a .*disk or quota is full"):
        run(cases_csv, tmp_path / "features.csv")


def test_corrupt_middle_line_is_refused(clean_run, tmp_path):
    cases_csv, clean = clean_run
    output = tmp_path / "features.csv"
    lines = clean.read_text(encoding="utf-8").split("\n")
    lines[3] = "garbage"
    output.write_text("\n".join(lines), encoding="utf-8")
    _copy_sidecar(clean, output)
    with pytest.raises(OutputConflictError, match="line 4: 1 cells"):
        run(cases_csv, output)


def test_unwritable_output_is_a_clear_error(tmp_path):
    cases_csv = make_cases(tmp_path, ["a.nii"])
    with pytest.raises(BatchError, match="no_such_folder/features.csv: cannot write the output"):
        run(cases_csv, tmp_path / "no_such_folder" / "features.csv")


def test_second_writer_is_locked_out(tmp_path):
    output = tmp_path / "features.csv"
    options = {"config": None, "version": "x", "resume": True, "case_ids": []}
    first = ResultsFile.open(output, list(FAKE_COLUMNS), **options)
    try:
        with pytest.raises(OutputConflictError, match="another batch is writing"):
            ResultsFile.open(output, list(FAKE_COLUMNS), **options)
    finally:
        first.close()
    ResultsFile.open(output, list(FAKE_COLUMNS), **options).close()  # released on close


def stop_on_second(mask, *, label=None, config=None, image=None, case_id=None):
    """A case function for in-process runs: the second case is a Ctrl-C."""
    if "second" in mask:
        raise KeyboardInterrupt
    return fake_extract(mask, label=label, config=config, image=image, case_id=case_id)


def test_an_interrupt_closes_the_bar_before_one_warning(tmp_path, capsys):
    from lesioncurv.batch.errors import BatchInterrupted

    cases_csv = make_cases(tmp_path, ["first.nii", "second.nii", "third.nii"])
    logger = logging.getLogger("lesioncurv.batch")
    handler = logging.StreamHandler()  # as the CLI does: records on (captured) stderr
    logger.addHandler(handler)
    try:
        with pytest.raises(BatchInterrupted):
            run_batch(
                read_cases_csv(cases_csv),
                tmp_path / "features.csv",
                case_function=stop_on_second,
                columns=FAKE_COLUMNS,
                progress=True,
                in_process=True,
            )
    finally:
        logger.removeHandler(handler)
    err = capsys.readouterr().err
    assert err.count("interrupted after 1 case(s)") == 1
    # the warning starts a line of its own: the bar was closed (with its newline) first
    assert "\ninterrupted after 1 case(s)" in err


def test_a_terminal_without_columns_gets_a_fixed_bar(tmp_path, monkeypatch, capsys):
    import os as os_module

    from lesioncurv.batch import runner

    monkeypatch.setattr(
        runner.shutil, "get_terminal_size", lambda fallback: os_module.terminal_size((0, 0))
    )
    assert runner._bar_width() == 80
    cases_csv = make_cases(tmp_path, ["a.nii", "b.nii"])
    run(cases_csv, tmp_path / "features.csv", progress=True)
    bar = capsys.readouterr().err
    assert "lesioncurv: 100%" in bar and "2/2" in bar  # drawn, not blank
    monkeypatch.setattr(
        runner.shutil, "get_terminal_size", lambda fallback: os_module.terminal_size((120, 40))
    )
    assert runner._bar_width() is None  # a real terminal: the bar follows its width
