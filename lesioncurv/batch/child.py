"""The worker child: a fresh interpreter that runs one case at a time for its parent.

:class:`~lesioncurv.batch.parent.CaseWorker` starts it with ``python -c``
and :func:`serve`. The child reads requests on stdin and answers on stdout
(:mod:`lesioncurv.batch.protocol`). It ignores SIGINT and runs in its own
session, so Ctrl-C reaches only the parent, which decides what is written; if
the parent disappears (SIGKILL) the child notices within half a second and exits.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from typing import IO, Any

from lesioncurv.batch.cases import Case
from lesioncurv.batch.errors import CaseMemoryLimit, CaseRaised
from lesioncurv.batch.protocol import (
    CaseDone,
    CaseFailed,
    CaseOutcome,
    Compiling,
    Ready,
    RunCase,
    Start,
    StartFailed,
    encode_message,
    read_message,
    write_message,
)
from lesioncurv.batch.warmup import warm_up
from lesioncurv.errors import LesioncurvError

__all__ = ["load_case_function", "run_case", "serve"]

#: Exit status of a child whose parent is gone.
_ORPHAN_EXIT_STATUS = 3


def run_case(
    function: Callable[..., Any],
    config: Mapping[str, Any] | None,
    case: Case,
    *,
    interruptible: bool = False,
) -> CaseOutcome:
    """Return the outcome of calling the case function on one case, catching its failures.

    A :class:`~lesioncurv.errors.LesioncurvError` (bad input) and a
    ``MemoryError`` (the address-space limit) become their failure kinds; any
    other exception is a bug in the case function and keeps its traceback.
    With ``interruptible`` (cases run in the batch's own process) a
    ``KeyboardInterrupt`` propagates instead of becoming the case's failure.
    """
    started = time.perf_counter()
    try:
        rows = function(
            case.mask, label=case.label, config=config, image=case.image, case_id=case.case_id
        )
        outcome: CaseOutcome = CaseDone(
            case.case_id, [dict(row) for row in rows], time.perf_counter() - started
        )
        encode_message(outcome)  # fail here, as this case's error, if a value cannot travel
        return outcome
    except KeyboardInterrupt as error:
        if interruptible:
            raise
        failure: CaseRaised | CaseMemoryLimit = CaseRaised.from_exception(
            error, detail=traceback.format_exc()
        )
    except LesioncurvError as error:
        failure = CaseRaised.from_exception(error)
    except MemoryError as error:
        failure = CaseMemoryLimit.out_of_memory(error)
    except BaseException as error:  # a bug in a case must not end the worker
        failure = CaseRaised.from_exception(error, detail=traceback.format_exc())
    return CaseFailed(case.case_id, failure, time.perf_counter() - started)


def serve() -> None:
    """Run the child's loop: read :class:`Start`, then answer one :class:`RunCase` at a time."""
    requests, replies = _take_over_standard_streams()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_when_orphaned, args=(os.getppid(),), daemon=True).start()

    start = read_message(requests)
    if not isinstance(start, Start):
        return
    try:
        if start.address_space_limit:
            _limit_address_space(start.address_space_limit)
        function = load_case_function(start.case_function)
    except BaseException as error:
        write_message(replies, StartFailed(f"{type(error).__name__}: {error}"))
        return

    def compiling() -> None:  # the parent then says why this start takes long
        write_message(replies, Compiling())

    warm_up(start.case_function, start.config, on_compile=compiling)
    write_message(replies, Ready())
    while isinstance(request := read_message(requests), RunCase):
        write_message(replies, run_case(function, start.config, request.case))


def _take_over_standard_streams() -> tuple[IO[bytes], IO[bytes]]:
    """Return private (requests, replies) streams; stdin becomes /dev/null, stdout stderr.

    Our stdout is the reply pipe: whatever the case code prints must go to
    stderr instead, and nothing may read the request pipe but :func:`serve`.
    """
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    requests = os.fdopen(os.dup(0), "rb")
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    return requests, replies


def _exit_when_orphaned(parent: int) -> None:
    """Exit the child once its parent is gone (e.g. SIGKILLed), so no work is left running."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(_ORPHAN_EXIT_STATUS)


def load_case_function(function: Callable[..., Any] | None) -> Callable[..., Any]:
    """Return the case function, importing the default extractor when none was given."""
    if function is not None:
        return function
    from lesioncurv.rows import extract

    return extract


def _limit_address_space(limit: int) -> None:
    """Cap this process's address space (best effort: some systems do not enforce it)."""
    try:
        import resource

        _, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard != resource.RLIM_INFINITY:
            limit = min(limit, hard)
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    except (ImportError, ValueError, OSError) as error:
        print(f"lesioncurv batch worker: memory limit not enforced ({error})", file=sys.stderr)
