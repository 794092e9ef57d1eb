"""Cases of a batch and the PyRadiomics-compatible cases CSV reader."""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from lesioncurv.batch.errors import CasesFileError
from lesioncurv.read.validate import MAX_LABEL

__all__ = ["CASE_ID_COLUMNS", "Case", "derive_case_id", "read_cases_csv"]

#: Columns that name a case explicitly, in order of preference.
CASE_ID_COLUMNS: tuple[str, ...] = ("case_id", "ID")
#: Columns the reader consumes itself; every other column is copied to the output rows.
_CONSUMED_COLUMNS = frozenset({"Image", "Mask", "Label", *CASE_ID_COLUMNS})
#: Suffixes stripped from a mask's file name to make its stem (longest first).
_MASK_SUFFIXES = (".nii.gz", ".nrrd.gz", ".mha.gz", ".nii", ".nrrd", ".nhdr", ".mha", ".mhd")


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
    an integer from 1 to :data:`MAX_LABEL`, written so that it reads back as
    itself: ``1e20`` or ``12345678901234567890`` are refused, not rounded.
    """
    if text == "":
        return None
    problem = f"{where}: Label {text!r} is not a label (an integer from 1 to {MAX_LABEL})"
    try:
        number = int(text)
    except ValueError:
        try:
            value = float(text)
        except ValueError:
            raise CasesFileError(problem) from None
        # Only a plain decimal such as "3.0": exponents and huge values would be rounded.
        if not (value.is_integer() and abs(value) <= MAX_LABEL and "e" not in text.lower()):
            raise CasesFileError(problem) from None
        number = int(value)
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


def _checked_header(records: list[list[str]], where: str) -> list[str]:
    """Return the header of a cases CSV's records, or raise CasesFileError saying what is wrong."""
    if not records:
        raise CasesFileError(f"{where}: cases CSV is empty (it needs a header with 'Mask')")
    header = [name.strip() for name in records[0]]
    if "Mask" not in header:
        raise CasesFileError(
            f"{where}: cases CSV has no 'Mask' column (columns: {', '.join(header) or 'none'})"
        )
    duplicated = sorted({name for name in header if header.count(name) > 1})
    if duplicated:
        raise CasesFileError(f"{where}: duplicate column(s) {', '.join(duplicated)}")
    return header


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
    try:
        with open(where, newline="", encoding="utf-8-sig") as handle:
            records = list(csv.reader(handle))
    except OSError as error:
        raise CasesFileError(
            f"{where}: cannot read cases CSV ({error.strerror or error})"
        ) from error
    except (UnicodeDecodeError, csv.Error) as error:
        raise CasesFileError(f"{where}: not a readable CSV file ({error})") from error
    header = _checked_header(records, where)
    id_column = next((name for name in CASE_ID_COLUMNS if name in header), None)
    extra_columns = [name for name in header if name not in _CONSUMED_COLUMNS]

    cases: list[Case] = []
    case_lines: list[str] = []
    first_line_of: dict[str, int] = {}
    for row_number, record in enumerate(records[1:], start=1):
        line = f"{where}, row {row_number} (line {row_number + 1})"
        if not any(cell.strip() for cell in record):
            continue
        if len(record) > len(header):
            raise CasesFileError(f"{line}: {len(record)} cells but {len(header)} columns")
        cells = dict(zip(header, record + [""] * (len(header) - len(record)), strict=True))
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
