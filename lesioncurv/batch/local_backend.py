"""Run cases on this machine: ``jobs`` worker slots, each a thread driving one child process,
or one after another in this process (:func:`run_in_process`).

The threads only wait on pipes (the work happens in the children), so the
parent stays responsive: results are handed to the caller's ``on_result`` in
the main thread, which is the only writer of the output file.

With the default extractor the first worker starts alone and the others only
once it is ready: its warm-up compiles the kernels when the cache is empty (or
loads them), so the machine compiles once and the other workers load the
cache, instead of every worker compiling the same kernels at the same time.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from typing import TypeAlias

from lesioncurv.batch.cases import Case
from lesioncurv.batch.child import load_case_function, run_case
from lesioncurv.batch.errors import CaseInterrupted
from lesioncurv.batch.parent import CaseWorker, WorkerSettings
from lesioncurv.batch.protocol import CaseFailed, CaseOutcome
from lesioncurv.batch.warmup import kernels_cached, warm_up
from lesioncurv.kernel_cache import CompileNotice, announce_compiling

__all__ = ["run_in_process", "run_locally"]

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
    completed = False
    try:
        if settings.case_function is None:
            workers[0].start()  # its warm-up compiles (or loads) the kernels; the others load
        for thread in threads:
            thread.start()
        _hand_over(reports, len(threads), on_result)
        completed = True
    finally:
        if not completed:
            for worker in workers:
                worker.interrupt()  # its thread then stops at once, reporting nothing more
        for thread in threads:
            if thread.is_alive():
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


def run_in_process(
    cases: Sequence[Case],
    *,
    settings: WorkerSettings,
    on_result: Callable[[Case, CaseOutcome], None],
) -> None:
    """Run every case in this process, one after another, calling ``on_result`` as each ends.

    No worker is started, and nothing is warmed up unless the kernels are not
    cached yet (then the warm-up compiles them on two cores). A case's failures
    become its outcome as in a worker, but a crash ends the process and there
    is no time or memory limit (``settings.case_timeout`` and ``memory_limit``
    must be None). Ctrl-C propagates at once.
    """
    if settings.case_timeout is not None or settings.memory_limit is not None:
        raise ValueError("cases run in this process cannot have a time or memory limit")
    function = load_case_function(settings.case_function)
    if settings.case_function is None and cases and not kernels_cached():
        warm_up(None, settings.config, on_compile=announce_compiling)
    with CompileNotice(announce_compiling):
        for case in cases:
            on_result(case, run_case(function, settings.config, case, interruptible=True))
