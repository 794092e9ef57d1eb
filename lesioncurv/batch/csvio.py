"""The batch output CSV: header, cell formatting, crash-safe appends and resume.

Invariants the runner relies on:

- Every case's rows are one *block* of consecutive lines, written with a single
  ``write`` followed by ``fsync``; a signal cannot split such a write, so after
  Ctrl-C or SIGKILL the file ends at a block boundary.
- No cell holds a raw line break (they are replaced by spaces), so a line is a
  record and a torn write (power loss, full disk) shows as a last line without
  ``\\n``. On resume that partial line is dropped and so is the block of the
  line before it, which might be incomplete too; the case is simply run again.
- A sidecar ``<output>.batch.json`` records the columns, configuration and
  lesioncurv version; resuming with different ones is refused, never mixed, and
  so is resuming an output that has rows but no sidecar (nothing to check
  against; an empty sidecar, as a kill while it is written leaves, only checks
  the header). The sidecar is also locked for the whole run, so two batches
  cannot write to the same output at once.
- When a run finishes, the file is rewritten (atomically) in the order of the
  cases list, so the output does not depend on the number of workers. That
  needs room for a second copy: without it the rows stay complete, in the order
  cases finished, and a warning says so (a full disk never fails a finished run).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import logging
import math
import os
import shutil
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from lesioncurv.batch.errors import BatchError, CaseFailure, OutputConflictError
from lesioncurv.rows import TIMING_COLUMNS

__all__ = [
    "REQUIRED_COLUMNS",
    "TIMING_COLUMNS",
    "Block",
    "ResultsFile",
    "error_cell",
    "format_cell",
    "output_header",
]

#: Columns every row must have, whatever the case function (the subset of
#: lesioncurv.rows.REQUIRED_COLUMNS an error row fills in).
REQUIRED_COLUMNS: tuple[str, ...] = ("case_id", "status", "error", "source", "label", "component")
#: Row statuses of a finished lesion (a skipped one, under min_voxels, is not run again).
DONE_STATUSES = frozenset({"ok", "skipped"})
_SIDECAR_SUFFIX = ".batch.json"
#: Output names that promise another format than the comma-separated CSV written.
_OTHER_FORMATS = frozenset({".tsv", ".tab", ".xlsx", ".xlsm", ".xls", ".ods"})
_SIDECAR_FORMAT = 1
#: errno values that mean "the disk (or quota) is full".
_NO_SPACE = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
logger = logging.getLogger("lesioncurv.batch")


def format_cell(value: Any) -> str:
    """Return the CSV text of one value.

    Floats use ``repr`` (the shortest text that reads back to the same double),
    NaN is ``NaN`` and infinities ``Inf``/``-Inf`` (read as such by pandas and
    R), ``None`` is an empty cell, booleans are ``True``/``False``; line breaks
    inside text become spaces so that every record is one line.
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()  # numpy scalar -> Python scalar (np.float64 repr is not a number)
        if isinstance(value, bool):
            return "True" if value else "False"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "Inf" if value > 0 else "-Inf"
        return repr(value)
    text = str(value)
    if "\n" in text or "\r" in text:
        text = text.replace("\r\n", " ").replace("\n", " ").replace("\r", " ")
    return text


def error_cell(failure: CaseFailure) -> str:
    """Return the ``error`` cell of a failed case: ``"<kind>: <message>"``.

    The kind is :attr:`CaseFailure.kind <lesioncurv.batch.errors.CaseFailure.kind>`:
    ``WorkerCrashed``, ``Timeout``, ``MemoryLimit``, or the type name of the
    exception the case raised (``LabelError``, ...).
    """
    return f"{failure.kind}: {failure.message}"


def output_header(row_columns: Sequence[str], extra_columns: Sequence[str]) -> list[str]:
    """Return the output header: identity columns, the cases' extra columns, then the rest.

    Raises
    ------
    OutputConflictError
        ``row_columns`` lacks an identity column, or an extra column repeats one.
    """
    columns = list(row_columns)
    broken = next((name for name in [*columns, *extra_columns] if _has_line_break(name)), None)
    if broken is not None:
        # The header must be one line: torn writes and resume are found line by line.
        raise OutputConflictError(f"column name {broken!r} holds a line break")
    missing = [name for name in REQUIRED_COLUMNS if name not in columns]
    if missing:
        raise OutputConflictError(f"row columns lack the identity column(s) {', '.join(missing)}")
    clashes = [name for name in extra_columns if name in columns]
    if clashes:
        raise OutputConflictError(
            f"cases column(s) {', '.join(clashes)} clash with feature row columns; "
            "rename them in the cases CSV"
        )
    timing = [name for name in TIMING_COLUMNS if name in columns]
    if timing:
        split = columns.index(timing[0])
    else:
        split = max(columns.index(name) for name in REQUIRED_COLUMNS) + 1
    return columns[:split] + list(extra_columns) + columns[split:]


def _has_line_break(text: str) -> bool:
    """Return whether a text holds a line break (which no cell of the output keeps)."""
    return "\n" in text or "\r" in text


def _check_output_path(path: str, case_ids: Collection[str]) -> None:
    """Refuse an output that is a folder or named as another format, and ids the file would change.

    Raises
    ------
    BatchError
        The output names a folder, a file in a missing folder or a TSV or
        spreadsheet file, or a case id holds a line break (written as a space,
        it would not be found on resume).
    """
    if path.endswith(("/", os.sep)) or os.path.isdir(path):
        raise BatchError(
            f"{path}: is a folder; name the output file, e.g. {os.path.join(path, 'features.csv')}"
        )
    folder = os.path.dirname(path)
    if folder and not os.path.isdir(folder):
        raise BatchError(
            f"{path}: cannot write the output (the folder {folder} does not exist; create it first)"
        )
    stem, extension = os.path.splitext(path)
    if extension.lower() in _OTHER_FORMATS:
        raise BatchError(
            f"{path}: lesioncurv writes comma-separated CSV; name it {stem}.csv "
            "(pandas.read_csv, R's read.csv and spreadsheets read it)"
        )
    broken = next((case_id for case_id in case_ids if _has_line_break(case_id)), None)
    if broken is not None:
        raise BatchError(
            f"case id {broken!r} holds a line break, which the output writes as a space, so "
            "resuming would not find the case; give it an id on one line"
        )


def _render_line(cells: Iterable[str]) -> str:
    """Return one CSV record (quoted where needed) ending in ``\\n``."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(list(cells))
    return buffer.getvalue()


def _split_lines(text: str) -> list[str]:
    """Return the ``\\n``-terminated lines of a text (other line breaks are cell content)."""
    parts = text.split("\n")
    return [part + "\n" for part in parts[:-1]] + ([parts[-1]] if parts[-1] else [])


def _parse_line(line: str) -> list[str]:
    """Return the cells of one CSV record."""
    return next(csv.reader([line]))


@dataclass
class Block:
    """The consecutive lines one case wrote."""

    case_id: str
    lines: list[str]
    ok: bool


def _write_all(descriptor: int, data: bytes) -> None:
    """Write every byte (os.write may write less than asked)."""
    view = memoryview(data)
    while view:
        written = os.write(descriptor, view)
        view = view[written:]


def _replace_atomically(path: str, text: str) -> None:
    """Replace a file's content so that a crash leaves either the old or the new file."""
    temporary = f"{path}.tmp-{os.getpid()}"
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            _write_all(descriptor, text.encode("utf-8"))
            os.fsync(descriptor)
        finally:
            os.close(descriptor)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    _fsync_folder(path)


def _fsync_folder(path: str) -> None:
    """Make a rename durable (not supported everywhere, hence best effort)."""
    with contextlib.suppress(OSError):
        folder = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)


class ResultsFile:
    """An output CSV open for appending case blocks, after resume checks.

    Use :meth:`open`; then :meth:`append`, :meth:`finish` and :meth:`close`.

    Attributes
    ----------
    path : str
    header : list of str
    kept : dict of str to Block
        Blocks kept from an existing file, by case id: finished (ok) cases, and
        cases that are not part of this batch.
    dropped_partial : bool
        Whether a torn last line was found and dropped.
    """

    def __init__(self, path: str, header: list[str]) -> None:
        self.path = path
        self.header = header
        self.kept: dict[str, Block] = {}
        self.dropped_partial = False
        self._descriptor: int | None = None
        self._sidecar: int | None = None
        self._sidecar_created = False
        self._case_index = header.index("case_id")
        self._status_index = header.index("status")

    # -- opening and resume -------------------------------------------------
    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str],
        header: list[str],
        *,
        config: Mapping[str, Any] | None,
        version: str,
        resume: bool,
        case_ids: Collection[str],
    ) -> ResultsFile:
        """Return the output opened for appending, keeping finished cases when resuming.

        With ``resume`` an existing file must have the same header and its
        sidecar the same configuration and version (a file with rows and no
        sidecar is refused: nothing says what it was made with); its ok blocks are kept and
        every other block (error rows, a possibly torn last block) is removed so
        that those cases run again; blocks of cases not in ``case_ids`` are kept
        as they are (nothing is lost). Without ``resume`` an existing file is
        replaced.

        Raises
        ------
        OutputConflictError
            Different columns, configuration or version; a corrupt line; or
            another batch holds the output's lock.
        BatchError
            The output (or its folder) cannot be written.
        """
        _check_output_path(os.fspath(path), case_ids)
        results = cls(os.fspath(path), header)
        meta = {
            "format": _SIDECAR_FORMAT,
            "lesioncurv_version": version,
            "columns": header,
            # load_config gives a Mapping, not a dict: json would write its repr.
            "config": json.loads(
                json.dumps(
                    dict(config) if isinstance(config, Mapping) else config,
                    sort_keys=True,
                    default=repr,
                )
            ),
        }
        try:
            results._lock_sidecar()
            if resume and os.path.exists(results.path):
                results._check_sidecar(meta)
                results._load_existing(set(case_ids))
            results._write_sidecar(meta)
            results._rewrite(list(results.kept.values()))
            results._descriptor = os.open(results.path, os.O_WRONLY | os.O_APPEND)
        except OSError as error:
            results._abandon()
            raise BatchError(
                f"{results.path}: {_write_problem(error, 'cannot write the output')}"
            ) from error
        except BaseException:
            results._abandon()
            raise
        return results

    def _abandon(self) -> None:
        """Close after a failed :meth:`open`, removing the sidecar it created.

        A sidecar left behind with no rows beside it would let a later run resume
        whatever file appears there unchecked, as after a kill while it was written.
        """
        self.close()
        if self._sidecar_created:
            with contextlib.suppress(OSError):
                os.unlink(self.path + _SIDECAR_SUFFIX)

    def _lock_sidecar(self) -> None:
        """Open and lock ``<output>.batch.json`` so no second batch writes the same output."""
        sidecar_path = self.path + _SIDECAR_SUFFIX
        try:
            self._sidecar = os.open(sidecar_path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            self._sidecar_created = True
        except FileExistsError:
            self._sidecar = os.open(sidecar_path, os.O_RDWR, 0o644)
        try:
            import fcntl
        except ImportError:  # Windows: no advisory locks; one batch per output is on the user
            return
        try:
            fcntl.flock(self._sidecar, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._sidecar)
            self._sidecar = None
            raise OutputConflictError(
                f"{self.path}: another batch is writing to this output (lock on {sidecar_path})"
            ) from None

    def _check_sidecar(self, meta: Mapping[str, Any]) -> None:
        """Refuse to resume when the sidecar records other columns, config or version."""
        assert self._sidecar is not None
        if self._sidecar_created and _has_rows(self.path):
            self._refuse_without_sidecar()
        os.lseek(self._sidecar, 0, os.SEEK_SET)
        raw = b""
        while chunk := os.read(self._sidecar, 1 << 16):
            raw += chunk
        try:
            previous = json.loads(raw.decode("utf-8")) if raw else None
        except (UnicodeDecodeError, json.JSONDecodeError):
            previous = None  # torn by a kill while written: the header check still applies
        if not isinstance(previous, dict):
            return
        advice = "use another output file, or resume=False (--no-resume) to start it afresh"
        if previous.get("config") != meta["config"]:
            old, new = previous.get("config") or {}, meta["config"] or {}
            keys = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise OutputConflictError(
                f"{self.path} was written with another configuration "
                f"(differs in {', '.join(keys) or 'its layout'}); {advice}"
            )
        if previous.get("lesioncurv_version") != meta["lesioncurv_version"]:
            raise OutputConflictError(
                f"{self.path} was written by lesioncurv {previous.get('lesioncurv_version')}, "
                f"this is {meta['lesioncurv_version']}; {advice}"
            )
        if previous.get("columns") != meta["columns"]:
            difference = _column_difference(previous.get("columns") or [], meta["columns"])
            raise OutputConflictError(
                f"{self.path} was written with other columns ({difference}); {advice}"
            )

    def _refuse_without_sidecar(self) -> None:
        """Raise OutputConflictError: rows without a sidecar cannot be checked against this run."""
        sidecar_path = self.path + _SIDECAR_SUFFIX
        # Remove the sidecar the lock just created, or the next run would take it
        # for one torn by a kill and resume unchecked.
        with contextlib.suppress(OSError):
            os.unlink(sidecar_path)
        raise OutputConflictError(
            f"{self.path} has rows but no {os.path.basename(sidecar_path)} beside it (the "
            "record of the configuration, columns and version it was written with), so "
            "resuming cannot check that its rows match this run; use another output file, or "
            "resume=False (--no-resume) to start it afresh, or, if you know its rows were made "
            f"with this configuration, create an empty sidecar (touch {sidecar_path}) to resume "
            "with only the header checked"
        )

    def _write_sidecar(self, meta: Mapping[str, Any]) -> None:
        """Record what the output was made with (in place: the lock stays on this inode)."""
        assert self._sidecar is not None
        data = (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode("utf-8")
        os.ftruncate(self._sidecar, 0)
        os.lseek(self._sidecar, 0, os.SEEK_SET)
        _write_all(self._sidecar, data)
        os.fsync(self._sidecar)

    def _load_existing(self, case_ids: set[str]) -> None:
        """Read an existing output into ``kept``, checking its header.

        Kept are ok blocks, and every block of a case not in ``case_ids``.
        """
        with open(self.path, "rb") as handle:
            data = handle.read()
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as error:
            raise OutputConflictError(f"{self.path}: not UTF-8 text ({error})") from error
        if not text.endswith("\n"):
            self.dropped_partial = bool(text)
            text = text[: text.rfind("\n") + 1]  # rfind -1 -> empty text
        lines = _split_lines(text)
        if not lines:
            return
        found = _parse_line(lines[0])
        if found != self.header:
            raise OutputConflictError(
                f"{self.path} has other columns than this batch writes "
                f"({len(found)} vs {len(self.header)}"
                + (f", first difference: {_first_difference(found, self.header)}" if found else "")
                + "); use another output file, or resume=False (--no-resume) to start it afresh"
            )
        blocks: list[Block] = []
        for number, line in enumerate(lines[1:], start=2):
            cells = _parse_line(line) if line.strip() else []
            if len(cells) != len(self.header):
                raise OutputConflictError(
                    f"{self.path}, line {number}: {len(cells)} cells where the header has "
                    f"{len(self.header)}; the file was changed by something other than lesioncurv"
                )
            case_id, ok = cells[self._case_index], cells[self._status_index] in DONE_STATUSES
            if blocks and blocks[-1].case_id == case_id:
                blocks[-1].lines.append(line)
                blocks[-1].ok = blocks[-1].ok and ok
            else:
                blocks.append(Block(case_id, [line], ok))
        if self.dropped_partial and blocks:
            blocks.pop()  # the block before a torn line may be torn at a line boundary too
        for block in blocks:
            if block.case_id in self.kept:
                continue  # a repeated case: the first block stands
            if block.ok or block.case_id not in case_ids:
                self.kept[block.case_id] = block

    def _rewrite(self, blocks: Sequence[Block]) -> None:
        """Replace the file by the header and ``blocks``, unless it already holds exactly that."""
        text = _render_line(self.header) + "".join(line for b in blocks for line in b.lines)
        if os.path.exists(self.path):
            with open(self.path, "rb") as handle:
                if handle.read() == text.encode("utf-8"):
                    return
        _replace_atomically(self.path, text)

    # -- writing -------------------------------------------------------------
    def render_block(self, case_id: str, rows: Sequence[Mapping[str, Any]]) -> Block:
        """Return the lines of one case's rows (missing columns are empty cells)."""
        lines = [_render_line(format_cell(row.get(name)) for name in self.header) for row in rows]
        ok = all(row.get("status") in DONE_STATUSES for row in rows)
        return Block(case_id, lines, ok)

    def append(self, block: Block) -> None:
        """Write one case's block durably (one write, then fsync).

        Raises
        ------
        BatchError
            The write failed (a full disk, ...); the blocks written before stay
            whole and a re-run resumes after them.
        """
        assert self._descriptor is not None, "ResultsFile is closed"
        try:
            _write_all(self._descriptor, "".join(block.lines).encode("utf-8"))
            os.fsync(self._descriptor)
        except OSError as error:
            doing = f"cannot append the rows of {block.case_id}"
            raise BatchError(
                f"{self.path}: {_write_problem(error, doing)}; the cases written before "
                "are kept: re-run the same command to resume"
            ) from error

    def finish(self, case_order: Sequence[str]) -> bool:
        """Rewrite the file in ``case_order`` (unknown cases last, in file order), atomically.

        Returns whether the file is now in that order. The rewrite needs room
        for a second copy beside the file; without it (checked first, and on a
        write that fails for want of space) the file is left complete in the
        order the cases finished and a warning is logged: a full disk never
        fails a finished batch.
        """
        with open(self.path, encoding="utf-8", newline="") as handle:
            text = handle.read()
        blocks: dict[str, Block] = {}
        for line in _split_lines(text)[1:]:
            case_id = _parse_line(line)[self._case_index]
            block = blocks.setdefault(case_id, Block(case_id, [], True))
            block.lines.append(line)
        rank = {case_id: number for number, case_id in enumerate(case_order)}
        ordered = sorted(blocks.values(), key=lambda b: rank.get(b.case_id, len(rank)))
        if [b.case_id for b in ordered] == list(blocks):
            return True  # already in case order: nothing to copy
        needed = len(text.encode("utf-8"))
        try:
            if shutil.disk_usage(os.path.dirname(os.path.abspath(self.path))).free < needed:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self._rewrite(ordered)
        except OSError as error:
            if error.errno not in _NO_SPACE:
                raise
            logger.warning(
                "%s: rows left in the order the cases finished, not the cases list's: no "
                "room for the reordered copy (%s free needed); every row is there",
                self.path,
                f"{needed / 2**20:.1f} MiB",
            )
            return False
        return True

    def close(self) -> None:
        """Close the output and release the lock."""
        for name in ("_descriptor", "_sidecar"):
            descriptor = getattr(self, name)
            if descriptor is not None:
                with contextlib.suppress(OSError):
                    os.close(descriptor)
                setattr(self, name, None)


def _has_rows(path: str) -> bool:
    """Return whether a CSV file holds a line after its header (reads only its start)."""
    with open(path, "rb") as handle:
        start = b""
        while chunk := handle.read(1 << 16):
            start += chunk
            first_end = start.find(b"\n")
            if first_end >= 0 and start[first_end + 1 :].strip():
                return True
        return False


def _write_problem(error: OSError, doing: str) -> str:
    """Return a failed write's message: what was being done and why, a full disk named as such."""
    if error.errno in _NO_SPACE:
        return f"{doing} (the disk or quota is full: {error.strerror})"
    return f"{doing} ({error.strerror or error})"


def _column_difference(previous: Sequence[str], columns: Sequence[str]) -> str:
    """Return what a run's columns add to and lack from an output's, as text."""
    added = [name for name in columns if name not in previous]
    lacking = [name for name in previous if name not in columns]
    parts = [
        f"{verb} {', '.join(names[:5])}{', ...' if len(names) > 5 else ''}"
        for verb, names in (("adds", added), ("lacks", lacking))
        if names
    ]
    return "this run " + " and ".join(parts) if parts else "the same columns in another order"


def _first_difference(found: Sequence[str], expected: Sequence[str]) -> str:
    """Return the first position where two headers differ, as text."""
    for position, (a, b) in enumerate(zip(found, expected, strict=False)):
        if a != b:
            return f"column {position + 1} is {a!r}, expected {b!r}"
    return f"{min(len(found), len(expected))} columns agree, then one header ends"
