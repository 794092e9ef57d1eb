"""``run_batch``: many cases to one resumable CSV, locally or on a Dask scheduler."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tqdm import tqdm

from lesioncurv._version import __version__
from lesioncurv.batch.cases import Case, read_cases_csv
from lesioncurv.batch.csvio import ResultsFile, error_cell, output_header
from lesioncurv.batch.errors import BatchError, BatchInterrupted, CaseFailure, CaseRaised
from lesioncurv.batch.parent import WorkerSettings
from lesioncurv.batch.protocol import CaseFailed, CaseOutcome

__all__ = ["BatchSummary", "default_jobs", "run_batch"]

logger = logging.getLogger("lesioncurv.batch")
#: A terminal narrower than this gets a progress bar of the fallback width.
_NARROWEST_BAR = 20
_FALLBACK_BAR_WIDTH = 80


@dataclass(frozen=True)
class BatchSummary:
    """Counts of one :func:`run_batch` call; ``str()`` gives the one-line summary.

    Attributes
    ----------
    ok : int
        Cases that ran in this call and produced feature rows.
    failed : int
        Cases that ran in this call and ended as error rows.
    skipped : int
        Cases already finished (ok) in the existing output, not run again.
    elapsed : float
        Seconds the call took.
    output : str
        The output CSV.
    """

    ok: int
    failed: int
    skipped: int
    elapsed: float
    output: str = ""

    @property
    def all_ok(self) -> bool:
        """Whether every case of the batch has feature rows (the CLI's exit status 0)."""
        return self.failed == 0

    def __str__(self) -> str:
        where = f" -> {self.output}" if self.output else ""
        return (
            f"{self.ok} ok, {self.failed} failed, {self.skipped} skipped (already done) "
            f"in {self.elapsed:.1f} s{where}"
        )


def default_jobs() -> int:
    """Return the number of cores this process may use (its CPU affinity: a SLURM job's)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def _validated_config(config: Any) -> Mapping[str, Any] | None:
    """Return the validated config (load_config), or the value as given if config.py is absent."""
    try:
        from lesioncurv.config import load_config
    except ImportError:  # pragma: no cover - only before the config stage exists
        return config
    return load_config(config)


def _feature_columns(config: Any, columns: Sequence[str] | None) -> list[str]:
    """Return the feature row columns: given, or ``lesioncurv.rows.row_columns(config)``."""
    if columns is not None:
        return list(columns)
    from lesioncurv.rows import row_columns

    return list(row_columns(config))


def _extra_columns(cases: Iterable[Case]) -> list[str]:
    """Return the union of the cases' extra columns in first-seen order."""
    names: dict[str, None] = {}
    for case in cases:
        names.update(dict.fromkeys(case.extra))
    return list(names)


def _read_unique_cases(cases: Sequence[Case] | str | os.PathLike[str]) -> list[Case]:
    """Return the cases as a list (read from a cases CSV when given a path), ids unique.

    Raises
    ------
    BatchError
        Two cases share an id.
    """
    if isinstance(cases, str | os.PathLike):
        cases = read_cases_csv(cases)
    cases = list(cases)
    seen: set[str] = set()
    repeated: set[str] = set()
    for case in cases:
        (repeated if case.case_id in seen else seen).add(case.case_id)
    if repeated:
        raise BatchError(f"case ids repeat: {', '.join(sorted(repeated)[:5])}")
    return cases


def _error_row(case: Case, failure: CaseFailure, elapsed: float) -> dict[str, Any]:
    """Return the single row that stands for a failed case (feature cells empty)."""
    return {
        "case_id": case.case_id,
        "status": "error",
        "error": error_cell(failure),
        "source": case.mask,
        "image": case.image,
        "label": case.label,
        "elapsed_s": elapsed,
        **case.extra,
    }


def _contract_breach(message: str) -> CaseRaised:
    """Return the failure of a case whose rows break the case function's contract."""
    return CaseRaised.from_exception(BatchError(message))


def _case_rows(case: Case, outcome: CaseOutcome, header: Sequence[str]) -> list[dict[str, Any]]:
    """Return the output rows of one case's outcome, turning contract breaches into an error row."""
    if isinstance(outcome, CaseFailed):
        return [_error_row(case, outcome.failure, outcome.elapsed)]
    if not outcome.rows:
        return [_error_row(case, _contract_breach("the case produced no rows"), outcome.elapsed)]
    known = set(header)
    rows = []
    for produced in outcome.rows:
        row = dict(produced)
        unknown = [name for name in row if name not in known]
        if unknown:
            breach = _contract_breach(
                "the case's rows hold columns that row_columns() does not list: "
                + ", ".join(unknown[:5])
            )
            return [_error_row(case, breach, outcome.elapsed)]
        row["case_id"] = case.case_id
        row.setdefault("status", "ok")
        if row.get("elapsed_s") is None:
            row["elapsed_s"] = outcome.elapsed
        row.update(case.extra)
        rows.append(row)
    return rows


class _Recorder:
    """The ``on_result`` of a batch: each finished case goes to the output, the counts,
    the log and the progress bar, in the calling (main) thread."""

    def __init__(
        self,
        results: ResultsFile,
        header: Sequence[str],
        *,
        total: int,
        skipped: int,
        progress: bool,
    ) -> None:
        self.results = results
        self.header = header
        self.skipped = skipped
        self.ok = 0
        self.failed = 0
        width = _bar_width()
        self.bar = tqdm(
            total=total,
            initial=skipped,
            disable=not progress,
            file=sys.stderr,
            unit="case",
            # A terminal that reports no width (0 columns: some CI logs, emacs
            # shells) would get a blank bar: give it a fixed one instead.
            dynamic_ncols=width is None,
            ncols=width,
            desc="lesioncurv",
        )

    def __call__(self, case: Case, outcome: CaseOutcome) -> None:
        """Append one case's rows durably, then count, log and advance the bar."""
        rows = _case_rows(case, outcome, self.header)
        block = self.results.render_block(case.case_id, rows)
        self.results.append(block)
        if block.ok:
            self.ok += 1
            logger.info("%s ok: %d row(s) in %.2f s", case.case_id, len(rows), outcome.elapsed)
        else:
            self.failed += 1
            reason = next(
                (
                    str(row["error"])
                    for row in rows
                    if row.get("status") != "ok" and row.get("error")
                ),
                "a row has status other than ok",
            )
            # INFO, like ok cases: the row records the failure; WARNING is
            # kept for the batch as a whole (and reaches stderr unconfigured)
            logger.info("%s failed: %s", case.case_id, reason)
            if isinstance(outcome, CaseFailed) and outcome.failure.detail:
                logger.info("%s traceback:\n%s", case.case_id, outcome.failure.detail)
        self.bar.set_postfix(ok=self.ok + self.skipped, failed=self.failed, refresh=False)
        self.bar.update(1)


def _bar_width() -> int | None:
    """Return a fixed progress-bar width when the terminal reports too few columns, else None."""
    columns = shutil.get_terminal_size(fallback=(0, 0)).columns
    return None if columns >= _NARROWEST_BAR else _FALLBACK_BAR_WIDTH


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM (scancel, kill) like Ctrl-C while the batch runs, so it stops cleanly."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(number: int, frame: Any) -> None:
        """Raise KeyboardInterrupt in the main thread, as SIGINT would."""
        raise KeyboardInterrupt(f"signal {number}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _log_to(log_file: str | os.PathLike[str] | None) -> Iterator[None]:
    """Send the ``lesioncurv.batch`` logger's INFO records to ``log_file`` while the batch runs."""
    if log_file is None:
        yield
        return
    handler = logging.FileHandler(os.fspath(log_file), encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    handler.setLevel(logging.INFO)
    previous_level = logger.level
    logger.addHandler(handler)
    if logger.getEffectiveLevel() > logging.INFO:
        logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(previous_level)
        handler.close()


def _checked_backend(
    jobs: int | None,
    scheduler: str | None,
    in_process: bool,
    case_timeout: float | None,
    memory_limit: int | None,
) -> _Backend:
    """Return where the cases run, rejecting bad option values (limits need workers)."""
    jobs = _check_options(jobs, case_timeout, memory_limit)
    if in_process and (case_timeout is not None or memory_limit is not None or scheduler):
        raise BatchError(
            "cases run in this process (in_process) cannot have a case_timeout or "
            "memory_limit, nor run on a scheduler"
        )
    return _Backend(scheduler, jobs, in_process)


def _check_options(jobs: int | None, case_timeout: float | None, memory_limit: int | None) -> int:
    """Return the number of local jobs, rejecting bad option values."""
    if jobs is None:
        jobs = default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise BatchError(f"jobs must be a positive integer, not {jobs!r}")
    if case_timeout is not None and not case_timeout > 0:
        raise BatchError(f"case_timeout must be a positive number of seconds, not {case_timeout!r}")
    if memory_limit is not None and (isinstance(memory_limit, bool) or memory_limit <= 0):
        raise BatchError(f"memory_limit must be a positive number of bytes, not {memory_limit!r}")
    return jobs


def run_batch(
    cases: Sequence[Case] | str | os.PathLike[str],
    output_csv: str | os.PathLike[str],
    *,
    config: Mapping[str, Any] | str | os.PathLike[str] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    case_timeout: float | None = None,
    memory_limit: int | None = None,
    resume: bool = True,
    progress: bool | None = None,
    log_file: str | os.PathLike[str] | None = None,
    case_function: Callable[..., Any] | None = None,
    columns: Sequence[str] | None = None,
    in_process: bool = False,
) -> BatchSummary:
    """Return the summary of running every case into one CSV (one row per lesion).

    Parameters
    ----------
    cases : sequence of Case, or path
        The cases, with unique ids (a path is read with :func:`read_cases_csv`).
    output_csv : str or path-like
        Appended to as each case finishes (one durable write per case), then
        put in the order of ``cases`` when the batch completes.
    config : mapping, path or None
        Extraction configuration (validated with ``load_config``).
    jobs : int or None
        Local worker processes (default: every core this process may use).
    scheduler, in_process : str or None, bool
        Address of a running ``dask.distributed`` scheduler (``tcp://host:8786``)
        to run the cases on instead (``jobs`` is ignored); or run them one after
        another in this process (no worker start-up, warm-up or isolation: no limits).
    case_timeout, memory_limit : float, int or None
        Seconds one case may run and bytes of resident memory its worker may
        use before it is killed: the case becomes a ``Timeout`` or ``MemoryLimit`` row.
    resume : bool
        Keep the finished (ok) cases of an existing ``output_csv`` and run only
        the others (failed cases run again); ``False`` starts afresh.
    progress : bool or None
        Progress bar on stderr; ``None``: when stderr is a terminal.
    log_file : str, path-like or None
        Append a line per case, the tracebacks of unexpected errors and the
        worker processes' stderr to this file.
    case_function, columns : callable, sequence of str or None
        A module-level ``f(mask, *, label, config, image, case_id) -> list[dict]``
        and its feature row columns; default :func:`lesioncurv.rows.extract`
        and ``lesioncurv.rows.row_columns(config)``.

    Returns
    -------
    BatchSummary
        ``ok``/``failed`` count the cases this call ran, ``skipped`` those already done.

    Raises
    ------
    BatchError
        Bad options, repeated case ids, a worker that cannot start, no scheduler.
    OutputConflictError
        ``output_csv`` holds other columns, configuration or lesioncurv
        version (when resuming), or another batch is writing to it.
    KeyboardInterrupt
        After Ctrl-C or SIGTERM, every finished case in the file; the same call resumes.
    """
    started = time.monotonic()
    cases = _read_unique_cases(cases)
    backend = _checked_backend(jobs, scheduler, in_process, case_timeout, memory_limit)
    config = _validated_config(config)
    log = None if log_file is None else os.fspath(log_file)
    return _run(
        cases,
        os.fspath(output_csv),
        header=output_header(_feature_columns(config, columns), _extra_columns(cases)),
        settings=WorkerSettings(config, case_function, case_timeout, memory_limit, log),
        backend=backend,
        resume=resume,
        progress=sys.stderr.isatty() if progress is None else progress,
        log_file=log_file,
        started=started,
    )


@dataclass(frozen=True)
class _Backend:
    """Where the cases run: in this process, on the Dask scheduler ``scheduler``, else in
    ``jobs`` local workers."""

    scheduler: str | None
    jobs: int
    in_process: bool = False

    def __str__(self) -> str:
        if self.in_process:
            return "this process"
        if self.scheduler is not None:
            return f"Dask scheduler {self.scheduler}"
        return f"{self.jobs} local worker(s)"

    def run(
        self,
        cases: Sequence[Case],
        settings: WorkerSettings,
        on_result: Callable[[Case, CaseOutcome], None],
    ) -> None:
        """Run every case, calling ``on_result`` in this thread as each one ends."""
        if self.in_process:
            from lesioncurv.batch.local_backend import run_in_process

            run_in_process(cases, settings=settings, on_result=on_result)
        elif self.scheduler is not None:
            from lesioncurv.batch.dask_backend import run_on_dask

            run_on_dask(cases, address=self.scheduler, settings=settings, on_result=on_result)
        else:
            from lesioncurv.batch.local_backend import run_locally

            run_locally(cases, jobs=self.jobs, settings=settings, on_result=on_result)


def _pending_cases(results: ResultsFile, cases: Sequence[Case]) -> list[Case]:
    """Return the cases the output does not hold yet, warning about what resuming found."""
    if results.dropped_partial:
        logger.warning("%s: dropped a partial last line (an interrupted write)", results.path)
    strangers = sorted(set(results.kept) - {case.case_id for case in cases})
    if strangers:
        logger.warning(
            "%s keeps rows of %d case(s) that are not in this batch (%s); if the cases "
            "CSV was reordered, give it a case_id/ID column and start a new output",
            results.path,
            len(strangers),
            ", ".join(strangers[:3]) + (", ..." if len(strangers) > 3 else ""),
        )
    return [case for case in cases if case.case_id not in results.kept]


def _run(
    cases: Sequence[Case],
    output: str,
    *,
    header: list[str],
    settings: WorkerSettings,
    backend: _Backend,
    resume: bool,
    progress: bool,
    log_file: str | os.PathLike[str] | None,
    started: float,
) -> BatchSummary:
    """Return the summary of running the cases the output lacks, logging to ``log_file``."""
    case_ids = [case.case_id for case in cases]
    with _log_to(log_file):
        results = ResultsFile.open(
            output,
            header,
            config=settings.config,
            version=__version__,
            resume=resume,
            case_ids=case_ids,
        )
        pending = _pending_cases(results, cases)
        skipped = len(cases) - len(pending)
        logger.info(
            "batch of %d cases (%d already done) on %s -> %s", len(cases), skipped, backend, output
        )
        record = _Recorder(results, header, total=len(cases), skipped=skipped, progress=progress)
        try:
            with _sigterm_as_interrupt():
                backend.run(pending, settings, record)
                results.finish(case_ids)
        except KeyboardInterrupt as interrupt:
            # The bar first, so the warning starts on a line of its own.
            record.bar.close()
            logger.warning(
                "interrupted after %d case(s); their rows are kept, and a run with the same "
                "output resumes after them",
                record.ok + record.failed,
            )
            raise BatchInterrupted(str(interrupt)) from interrupt
        finally:
            record.bar.close()
            results.close()
        summary = BatchSummary(
            record.ok, record.failed, skipped, time.monotonic() - started, output
        )
        logger.info("summary: %s", summary)
    return summary
