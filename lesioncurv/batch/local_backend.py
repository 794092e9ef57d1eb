"""Run cases on this machine: ``jobs`` worker slots, each a thread driving one child process.

The threads only wait on pipes (the work happens in the children), so the
parent stays responsive: results are handed to the caller's ``on_result`` in
the main thread, which is the only writer of the output file.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence

from lesioncurv.batch.cases import Case
from lesioncurv.batch.worker import CaseResult, CaseWorker, WorkerSettings

__all__ = ["run_locally"]


def run_locally(
    cases: Sequence[Case],
    *,
    jobs: int,
    settings: WorkerSettings,
    on_result: Callable[[Case, CaseResult], None],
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
    done: queue.SimpleQueue[tuple[str, Case | None, CaseResult | BaseException | None]]
    done = queue.SimpleQueue()
    stop = threading.Event()
    workers = [CaseWorker(settings) for _ in range(min(jobs, len(cases)))]

    def drive(worker: CaseWorker) -> None:
        """Feed cases to one worker until none is left or the batch stops."""
        try:
            while not stop.is_set():
                try:
                    case = todo.get_nowait()
                except queue.Empty:
                    return
                result = worker.run(case)
                if not stop.is_set():
                    done.put(("result", case, result))
        except BaseException as error:
            if not stop.is_set():
                done.put(("fatal", None, error))
        finally:
            done.put(("exit", None, None))

    threads = [
        threading.Thread(target=drive, args=(worker,), name=f"lesioncurv-batch-{n}", daemon=True)
        for n, worker in enumerate(workers)
    ]
    for thread in threads:
        thread.start()
    running = len(threads)
    try:
        while running:
            try:
                kind, finished, outcome = done.get(timeout=0.5)  # a timeout keeps Ctrl-C prompt
            except queue.Empty:
                continue
            if kind == "exit":
                running -= 1
            elif kind == "fatal":
                assert isinstance(outcome, BaseException)
                raise outcome
            else:
                assert finished is not None and isinstance(outcome, CaseResult)
                on_result(finished, outcome)
    finally:
        stop.set()
        if running:
            for worker in workers:
                worker.interrupt()
        for thread in threads:
            thread.join(timeout=10)
        for worker in workers:
            worker.close()
