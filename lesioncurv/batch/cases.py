"""Cases of a batch and the PyRadiomics-compatible cases CSV reader."""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from lesioncurv.batch.csvio import format_cell
from lesioncurv.batch.errors import CasesFileError
from lesioncurv.read.validate import MAX_LABEL

__all__ = ["CASE_ID_COLUMNS", "Case", "derive_case_id", "read_cases_csv"]

#: Columns that name a case explicitly, in order of preference.
CASE_ID_COLUMNS: tuple[str, ...] = ("case_id", "ID")
#: Columns the reader consumes itself; every other column is copied to the output rows.
_CONSUMED_COLUMNS = frozenset({"Image", "Mask", "Label", *CASE_ID_COLUMNS})
#: Suffixes stripped from a mask's file name to make its stem (longest first).
_MASK_SUFFIXES = (".nii.gz", ".nrrd.gz", ".mha.gz", ".nii", ".nrrd", ".nhdr", ".mha", ".mhd")
#: A Label cell: ASCII digits, optionally ".0" as spreadsheets write integers. int() alone
#: would also take "1_0" (10) and non-ASCII digits ("٢", 2), which do not read as written.
_LABEL_TEXT = re.compile(r"\+?[0-9]+(\.0*)?", re.ASCII)
#: How spreadsheet workbooks begin (xlsx and ods are ZIP archives, xls an OLE2 file).
_WORKBOOK_STARTS = (b"PK\x03\x04", b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1")
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")
_SAVE_AS = "save it from the spreadsheet as 'CSV UTF-8 (Comma delimited)'"


@dataclass(frozen=True)
class Case:
    """One unit of batch work: a mask (and optional image) to extract rows from.

    Attributes
    ----------
    case_id : str
        Unique name of the case within a batch; it is the ``case_id`` column of
        its rows and the key by which a resumed batch recognises finished cases.
    mask : str
        Path of the mask file.
    image : str or None
        Path of the image whose geometry is checked against the mask's.
    label : int or None
        Label to extract; ``None`` means the configuration's default.
    extra : mapping of str to str
        Further columns copied into every output row of the case, in order.
    """

    case_id: str
    mask: str
    image: str | None = None
    label: int | None = None
    extra: Mapping[str, str] = field(default_factory=dict)


def derive_case_id(row_number: int, mask: str) -> str:
    """Return the case id of a cases-CSV row that has no ``case_id``/``ID`` column.

    The id is ``"<row number>_<mask stem>"``, where the row number counts data
    rows from 1 (the header is row 0) and the stem is the mask's file name
    without its image suffix (``.nii.gz``, ``.nrrd``, ...): row 3 with mask
    ``masks/p7_label.nii.gz`` gives ``"3_p7_label"``. It depends only on the
    CSV's content, so re-running the same CSV gives the same ids (resume relies
    on that), and the row number keeps it unique when stems repeat.
    """
    name = Path(mask).name
    lowered = name.lower()
    for suffix in _MASK_SUFFIXES:
        if lowered.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return f"{row_number}_{name}"


def _resolve(path_text: str, folder: str) -> str:
    """Return ``path_text`` made absolute against ``folder`` when it is relative."""
    path_text = os.path.expanduser(path_text)
    if os.path.isabs(path_text):
        return os.path.normpath(path_text)
    return os.path.normpath(os.path.join(folder, path_text))


def _parse_label(text: str, where: str) -> int | None:
    """Return the label of a ``Label`` cell; an empty cell means the default (None).

    ``"2"`` and ``"2.0"`` (as spreadsheets write it) are label 2. A label must be
    an integer from 1 to :data:`MAX_LABEL` in ASCII digits, written so that it
    reads back as itself: ``1e20``, ``1_0`` or ``12345678901234567890`` are
    refused, not rounded or reinterpreted.
    """
    if text == "":
        return None
    problem = f"{where}: Label {text!r} is not a label (an integer from 1 to {MAX_LABEL})"
    if not _LABEL_TEXT.fullmatch(text):
        raise CasesFileError(problem)
    number = int(text.partition(".")[0])
    if not 1 <= number <= MAX_LABEL:
        raise CasesFileError(problem)
    return number


def _check_repeated_lesions(cases: list[Case], lines: list[str], where: str) -> None:
    """Refuse two rows that name the same mask, image and label (one lesion, two rows)."""
    first: dict[tuple[str, str | None, int | None], int] = {}
    for number, case in enumerate(cases):
        key = (case.mask, case.image, case.label)
        if key in first:
            raise CasesFileError(
                f"{lines[number]}: repeats {lines[first[key]].removeprefix(where + ', ')} "
                f"(mask {case.mask}, label {case.label or 'default'}): each lesion would get "
                "two rows; remove the repeated row, or give the CSV an ID column if both "
                "are meant"
            )
        first[key] = number


def _read_text(where: str) -> str:
    """Return a cases CSV's text, or raise CasesFileError saying what the file is instead."""
    try:
        with open(where, "rb") as handle:
            data = handle.read()
    except OSError as error:
        raise CasesFileError(
            f"{where}: cannot read cases CSV ({error.strerror or error})"
        ) from error
    unreadable = f"{where}: not a readable CSV file"
    if data.startswith(_WORKBOOK_STARTS):
        raise CasesFileError(f"{where}: an Excel workbook, not a CSV; {_SAVE_AS}")
    if data.startswith(_UTF16_BOMS):
        raise CasesFileError(f"{unreadable}: UTF-16 text (Excel's 'Unicode Text'); {_SAVE_AS}")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise CasesFileError(
            f"{unreadable}: line {line} is not UTF-8 text (byte 0x{data[error.start]:02x}); "
            f"{_SAVE_AS} (its plain 'CSV (Comma delimited)' is not UTF-8)"
        ) from error
    if "\x00" in text:
        raise CasesFileError(f"{unreadable}: it holds NUL bytes (UTF-16 text?); {_SAVE_AS}")
    return text


def _records(text: str, where: str) -> list[list[str]]:
    """Return the records of a cases CSV's text; malformed quoting is refused, not guessed."""
    # strict: an unclosed quote would otherwise swallow every following row into one cell.
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    records: list[list[str]] = []
    start = 1
    try:
        for record in reader:
            records.append(record)
            start = reader.line_num + 1
    except csv.Error as error:
        raise CasesFileError(
            f"{where}, line {start}: malformed CSV ({error}; a quote opened and not closed?)"
        ) from None
    return records


def _checked_header(records: list[list[str]], where: str) -> list[str]:
    """Return the header of a cases CSV's records, or raise CasesFileError saying what is wrong.

    Names are stripped and written as the output writes a cell
    (:func:`~lesioncurv.batch.csvio.format_cell`: line breaks become spaces), so
    the output header is one line; a column without a name is ``""`` (ignored
    when empty, see :func:`_row_cells`).
    """
    if not records:
        raise CasesFileError(f"{where}: cases CSV is empty (it needs a header with 'Mask')")
    header = [format_cell(name.strip()) for name in records[0]]
    if "Mask" not in header:
        for delimiter, kind in ((";", "semicolon"), ("\t", "tab")):
            if any(part.strip() == "Mask" for name in header for part in name.split(delimiter)):
                raise CasesFileError(
                    f"{where}: cases CSV is {kind}-separated; lesioncurv reads comma-separated "
                    f"CSV, as PyRadiomics does: {_SAVE_AS} with ',' as the list separator"
                )
        raise CasesFileError(
            f"{where}: cases CSV has no 'Mask' column (columns: {', '.join(header) or 'none'})"
        )
    duplicated = sorted({name for name in header if name and header.count(name) > 1})
    if duplicated:
        raise CasesFileError(f"{where}: duplicate column(s) {', '.join(duplicated)}")
    return header


def _row_cells(record: list[str], header: list[str], line: str) -> dict[str, str]:
    """Return a record's cells by column name, refusing cells no column or path can hold.

    Empty cells past the header's end and in unnamed columns are ignored (a
    spreadsheet exports every column a sheet ever used); a value there is refused.
    """
    width = len(header)
    if any(cell.strip() for cell in record[width:]):
        raise CasesFileError(f"{line}: {len(record)} cells but {width} columns")
    cells: dict[str, str] = {}
    for number, (name, cell) in enumerate(zip(header, record, strict=False), start=1):
        if name:
            cells[name] = cell
        elif cell.strip():
            raise CasesFileError(
                f"{line}: column {number} has no name in the header but holds {cell!r}; "
                "name the column or empty it"
            )
    for name in sorted(_CONSUMED_COLUMNS & set(cells)):
        if "\n" in cells[name] or "\r" in cells[name]:
            raise CasesFileError(
                f"{line}: '{name}' cell holds a line break (a quote opened and not closed?)"
            )
    return {name: cells.get(name, "") for name in header if name}


def read_cases_csv(path: str | os.PathLike[str]) -> list[Case]:
    """Return the cases of a batch CSV in PyRadiomics' format, in file order.

    Parameters
    ----------
    path : str or path-like
        A CSV with a header row holding at least ``Mask``; ``Image`` and
        ``Label`` are optional, as are ``case_id`` or ``ID`` (the case's name).
        Every other column is copied, in input order, into the case's output
        rows right after the identity columns. Relative paths resolve against
        the CSV's folder; an empty ``Label`` cell means the configuration's
        default labels; an empty ``Image`` cell means no image. Blank rows are
        skipped. Without a ``case_id``/``ID`` column the id is derived by
        :func:`derive_case_id`.

    Raises
    ------
    CasesFileError
        The file cannot be read or decoded, has no ``Mask`` column, a row has
        no mask or a label that is not an integer from 1 to :data:`MAX_LABEL`,
        two rows share a case id, or (without an id column) two rows name the
        same mask, image and label. The message names the file (and the row's line).
    """
    where = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(where))
    records = _records(_read_text(where), where)
    header = _checked_header(records, where)
    id_column = next((name for name in CASE_ID_COLUMNS if name in header), None)
    extra_columns = [name for name in header if name and name not in _CONSUMED_COLUMNS]

    cases: list[Case] = []
    case_lines: list[str] = []
    first_line_of: dict[str, int] = {}
    for row_number, record in enumerate(records[1:], start=1):
        line = f"{where}, row {row_number} (line {row_number + 1})"
        if not any(cell.strip() for cell in record):
            continue
        cells = _row_cells(record, header, line)
        mask_text = cells["Mask"].strip()
        if not mask_text:
            raise CasesFileError(f"{line}: empty 'Mask' cell")
        mask = _resolve(mask_text, folder)
        image_text = cells.get("Image", "").strip()
        image = _resolve(image_text, folder) if image_text else None
        label = _parse_label(cells.get("Label", "").strip(), line)
        case_id = cells[id_column].strip() if id_column else derive_case_id(row_number, mask)
        if not case_id:
            raise CasesFileError(f"{line}: empty '{id_column}' cell")
        if case_id in first_line_of:
            raise CasesFileError(
                f"{line}: case id {case_id!r} repeats row {first_line_of[case_id]}"
            )
        first_line_of[case_id] = row_number
        extra = {name: cells[name] for name in extra_columns}
        cases.append(Case(case_id=case_id, mask=mask, image=image, label=label, extra=extra))
        case_lines.append(line)
    if id_column is None:
        # Without ids the row number tells repeated rows apart, so nothing else would.
        _check_repeated_lesions(cases, case_lines, where)
    return cases
