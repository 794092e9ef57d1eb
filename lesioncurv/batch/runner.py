"""``run_batch``: many cases to one resumable CSV, locally or on a Dask scheduler."""

from __future__ import annotations

import contextlib
import logging
import os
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
from lesioncurv.batch.csvio import ResultsFile, output_header
from lesioncurv.batch.errors import BatchError
from lesioncurv.batch.worker import CaseResult, WorkerSettings

__all__ = ["BatchSummary", "default_jobs", "run_batch"]

logger = logging.getLogger("lesioncurv.batch")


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


def _error_row(case: Case, error: str, elapsed: float) -> dict[str, Any]:
    """Return the single row that stands for a failed case (feature cells empty)."""
    return {
        "case_id": case.case_id,
        "status": "error",
        "error": error,
        "source": case.mask,
        "image": case.image,
        "label": case.label,
        "elapsed_s": elapsed,
        **case.extra,
    }


def _case_rows(case: Case, result: CaseResult, header: Sequence[str]) -> list[dict[str, Any]]:
    """Return the output rows of one case result, turning contract breaches into an error row."""
    if result.error is not None:
        return [_error_row(case, result.error, result.elapsed)]
    if not result.rows:
        return [_error_row(case, "BatchError: the case produced no rows", result.elapsed)]
    known = set(header)
    rows = []
    for produced in result.rows:
        row = dict(produced)
        unknown = [name for name in row if name not in known]
        if unknown:
            message = (
                "BatchError: the case's rows hold columns that row_columns() does not list: "
                + ", ".join(unknown[:5])
            )
            return [_error_row(case, message, result.elapsed)]
        row["case_id"] = case.case_id
        row.setdefault("status", "ok")
        if row.get("elapsed_s") is None:
            row["elapsed_s"] = result.elapsed
        row.update(case.extra)
        rows.append(row)
    return rows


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
) -> BatchSummary:
    """Return the summary of running every case into one CSV (one row per lesion).

    Parameters
    ----------
    cases : sequence of Case, or path
        The cases (a path is read with :func:`read_cases_csv`). Case ids must
        be unique.
    output_csv : str or path-like
        Written as each case finishes (one durable append per case), then
        reordered into the order of ``cases`` when the batch completes.
    config : mapping, path or None
        Extraction configuration (validated with ``load_config``).
    jobs : int or None
        Local worker processes; default: every core this process may use.
        Ignored with ``scheduler``.
    scheduler : str or None
        Address of a running ``dask.distributed`` scheduler
        (``tcp://host:8786``) to run the cases on instead of locally.
    case_timeout : float or None
        Seconds one case may run before its worker is killed and the case
        becomes a ``Timeout`` error row.
    memory_limit : int or None
        Bytes of resident memory a worker process may use before it is killed
        and the case becomes a ``MemoryLimit`` error row.
    resume : bool
        Keep the finished (ok) cases of an existing ``output_csv`` and run only
        the others (failed cases are run again). ``False`` starts afresh.
    progress : bool or None
        Progress bar on stderr; ``None``: when stderr is a terminal.
    log_file : str, path-like or None
        Append a line per case (and the tracebacks of unexpected errors, and the
        worker processes' stderr) to this file.
    case_function : callable or None
        ``f(mask, *, label, config, image, case_id) -> list[dict]``, a
        module-level function; default :func:`lesioncurv.rows.extract`.
    columns : sequence of str or None
        Feature row columns; default ``lesioncurv.rows.row_columns(config)``.

    Returns
    -------
    BatchSummary
        ``ok``/``failed`` count the cases run by this call, ``skipped`` those
        already done; ``summary.all_ok`` says whether every case has rows.

    Raises
    ------
    BatchError
        Bad options, duplicate case ids, a worker process that cannot start,
        an unreachable scheduler.
    OutputConflictError
        ``output_csv`` exists with other columns, configuration or lesioncurv
        version (and ``resume`` is true), or another batch is writing to it.
    KeyboardInterrupt
        After Ctrl-C or SIGTERM: every case finished so far is in the file;
        running the same call again resumes.
    """
    started = time.monotonic()
    if isinstance(cases, str | os.PathLike):
        cases = read_cases_csv(cases)
    cases = list(cases)
    seen: set[str] = set()
    repeated: set[str] = set()
    for case in cases:
        (repeated if case.case_id in seen else seen).add(case.case_id)
    if repeated:
        raise BatchError(f"case ids repeat: {', '.join(sorted(repeated)[:5])}")
    jobs = _check_options(jobs, case_timeout, memory_limit)
    config = _validated_config(config)
    header = output_header(_feature_columns(config, columns), _extra_columns(cases))
    output = os.fspath(output_csv)
    settings = WorkerSettings(
        config=config,
        case_function=case_function,
        case_timeout=case_timeout,
        memory_limit=memory_limit,
        stderr_path=os.fspath(log_file) if log_file is not None else None,
    )
    if progress is None:
        progress = sys.stderr.isatty()

    with _log_to(log_file):
        results = ResultsFile.open(
            output,
            header,
            config=config,
            version=__version__,
            resume=resume,
            case_ids=[case.case_id for case in cases],
        )
        if results.dropped_partial:
            logger.warning("%s: dropped a partial last line (an interrupted write)", output)
        pending = [case for case in cases if case.case_id not in results.kept]
        strangers = sorted(set(results.kept) - {case.case_id for case in cases})
        if strangers:
            logger.warning(
                "%s keeps rows of %d case(s) that are not in this batch (%s); if the cases "
                "CSV was reordered, give it a case_id/ID column and start a new output",
                output,
                len(strangers),
                ", ".join(strangers[:3]) + (", ..." if len(strangers) > 3 else ""),
            )
        skipped = len(cases) - len(pending)
        where = f"Dask scheduler {scheduler}" if scheduler else f"{jobs} local worker(s)"
        logger.info(
            "batch of %d cases (%d already done) on %s -> %s", len(cases), skipped, where, output
        )
        counts = {"ok": 0, "failed": 0}
        bar = tqdm(
            total=len(cases),
            initial=skipped,
            disable=not progress,
            file=sys.stderr,
            unit="case",
            dynamic_ncols=True,
            desc="lesioncurv",
        )

        def record(case: Case, result: CaseResult) -> None:
            """Append one case's rows durably, then count, log and advance the bar."""
            block = results.render_block(case.case_id, _case_rows(case, result, header))
            results.append(block)
            if block.ok:
                counts["ok"] += 1
                logger.info(
                    "%s ok: %d row(s) in %.2f s", case.case_id, len(block.lines), result.elapsed
                )
            else:
                counts["failed"] += 1
                reason = result.error or "a row has status other than ok"
                # INFO, like ok cases: the row records the failure; WARNING is
                # kept for the batch as a whole (and reaches stderr unconfigured)
                logger.info("%s failed: %s", case.case_id, reason)
                if result.detail:
                    logger.info("%s traceback:\n%s", case.case_id, result.detail)
            bar.set_postfix(ok=counts["ok"] + skipped, failed=counts["failed"], refresh=False)
            bar.update(1)

        try:
            with _sigterm_as_interrupt():
                if scheduler is not None:
                    from lesioncurv.batch.dask_backend import run_on_dask

                    run_on_dask(pending, address=scheduler, settings=settings, on_result=record)
                else:
                    from lesioncurv.batch.local_backend import run_locally

                    run_locally(pending, jobs=jobs, settings=settings, on_result=record)
                results.finish([case.case_id for case in cases])
        except KeyboardInterrupt:
            logger.warning(
                "interrupted after %d case(s); run the same command again to resume",
                counts["ok"] + counts["failed"],
            )
            raise
        finally:
            bar.close()
            results.close()
        summary = BatchSummary(
            ok=counts["ok"],
            failed=counts["failed"],
            skipped=skipped,
            elapsed=time.monotonic() - started,
            output=output,
        )
        logger.info("summary: %s", summary)
    return summary
