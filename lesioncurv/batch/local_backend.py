"""Run cases on this machine: ``jobs`` worker slots, each a thread driving one child process.

The threads only wait on pipes (the work happens in the children), so the
parent stays responsive: results are handed to the caller's ``on_result`` in
the main thread, which is the only writer of the output file.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from typing import TypeAlias

from lesioncurv.batch.cases import Case
from lesioncurv.batch.errors import CaseInterrupted
from lesioncurv.batch.parent import CaseWorker, WorkerSettings
from lesioncurv.batch.protocol import CaseFailed, CaseOutcome

__all__ = ["run_locally"]

#: What a worker thread reports: a finished case, the error that ended the
#: thread, or None when it has no more work.
_Report: TypeAlias = tuple[Case, CaseOutcome] | BaseException | None


def run_locally(
    cases: Sequence[Case],
    *,
    jobs: int,
    settings: WorkerSettings,
    on_result: Callable[[Case, CaseOutcome], None],
) -> None:
    """Run every case in ``jobs`` isolated worker processes, calling ``on_result`` as each ends.

    Results arrive in completion order. On KeyboardInterrupt (or any error in
    ``on_result``) the children are killed at once, unfinished cases produce
    nothing, and the exception propagates.

    Raises
    ------
    BatchError
        A worker process cannot be started at all (the case function cannot be
        imported in a fresh interpreter, for example).
    """
    if not cases:
        return
    todo: queue.SimpleQueue[Case] = queue.SimpleQueue()
    for case in cases:
        todo.put(case)
    reports: queue.SimpleQueue[_Report] = queue.SimpleQueue()
    workers = [CaseWorker(settings) for _ in range(min(jobs, len(cases)))]
    threads = [
        threading.Thread(
            target=_drive, args=(worker, todo, reports), name=f"lesioncurv-batch-{n}", daemon=True
        )
        for n, worker in enumerate(workers)
    ]
    for thread in threads:
        thread.start()
    completed = False
    try:
        _hand_over(reports, len(threads), on_result)
        completed = True
    finally:
        if not completed:
            for worker in workers:
                worker.interrupt()  # its thread then stops at once, reporting nothing more
        for thread in threads:
            thread.join(timeout=10)
        for worker in workers:
            worker.close()


def _drive(
    worker: CaseWorker, todo: queue.SimpleQueue[Case], reports: queue.SimpleQueue[_Report]
) -> None:
    """Feed cases to one worker until none is left or the worker is interrupted."""
    try:
        while True:
            try:
                case = todo.get_nowait()
            except queue.Empty:
                return
            outcome = worker.run(case)
            if isinstance(outcome, CaseFailed) and isinstance(outcome.failure, CaseInterrupted):
                return
            reports.put((case, outcome))
    except BaseException as error:
        reports.put(error)
    finally:
        reports.put(None)


def _hand_over(
    reports: queue.SimpleQueue[_Report],
    running: int,
    on_result: Callable[[Case, CaseOutcome], None],
) -> None:
    """Pass every finished case to ``on_result`` until ``running`` threads have stopped."""
    while running:
        try:
            report = reports.get(timeout=0.5)  # a timeout keeps Ctrl-C prompt
        except queue.Empty:
            continue
        if report is None:
            running -= 1
        elif isinstance(report, BaseException):
            raise report
        else:
            on_result(*report)
