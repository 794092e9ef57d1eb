"""Run cases on an existing ``dask.distributed`` scheduler (a cluster, or a LocalCluster).

Each Dask task runs one case through the same :class:`CaseWorker` isolation as
local runs: every thread of every Dask worker keeps one child interpreter, so a
case that crashes, hangs past the timeout or exceeds the memory limit costs one
child, never the Dask worker, and becomes the same error row as locally. The
driver (the process calling :func:`run_on_dask`) alone writes the output.
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from lesioncurv.batch.cases import Case
from lesioncurv.batch.errors import BatchError, WorkerCrashed
from lesioncurv.batch.parent import CaseWorker, WorkerSettings
from lesioncurv.batch.protocol import CaseFailed, CaseOutcome

__all__ = ["case_worker_count", "close_case_workers", "run_case_on_dask_worker", "run_on_dask"]

#: Seconds a child of another batch may sit idle on a Dask worker before it is
#: closed (its driver may have been killed before it could clean up).
_IDLE_CHILD_SECONDS = 120.0

# Per Dask-worker process: children by (batch token, thread id), and when each was last used.
_children: dict[tuple[str, int], CaseWorker] = {}
_last_used: dict[tuple[str, int], float] = {}
_children_lock = threading.Lock()


def _import_distributed() -> Any:
    """Return the ``distributed`` module, or raise a BatchError saying how to install it."""
    try:
        import distributed
    except ImportError as error:
        raise BatchError(
            "running on a Dask scheduler needs dask.distributed: pip install 'lesioncurv[cluster]'"
        ) from error
    return distributed


def run_case_on_dask_worker(case: Case, settings: WorkerSettings, token: str) -> CaseOutcome:
    """Return one case's outcome, computed in this Dask thread's child process (a Dask task)."""
    key = (token, threading.get_ident())
    now = time.monotonic()
    with _children_lock:
        worker = _children.get(key)
        if worker is None:
            worker = _children[key] = CaseWorker(settings)
        _last_used[key] = now
        stale = [k for k, used in _last_used.items() if k[0] != token]
        stale = [k for k in stale if now - _last_used[k] > _IDLE_CHILD_SECONDS]
        retired = [_children.pop(k) for k in stale]
        for k in stale:
            del _last_used[k]
    for old in retired:
        old.close()
    return worker.run(case)


def case_worker_count() -> int:
    """Return how many child processes this Dask worker keeps for batches (diagnostics)."""
    with _children_lock:
        return len(_children)


def close_case_workers(token: str) -> int:
    """Return how many child processes of batch ``token`` were closed on this Dask worker."""
    with _children_lock:
        keys = [k for k in _children if k[0] == token]
        closing = [_children.pop(k) for k in keys]
        for k in keys:
            _last_used.pop(k, None)
    for worker in closing:
        worker.interrupt()  # a cancelled task may still be running in it
        worker.close()
    return len(closing)


def run_on_dask(
    cases: Sequence[Case],
    *,
    address: str,
    settings: WorkerSettings,
    on_result: Callable[[Case, CaseOutcome], None],
) -> None:
    """Run every case as a task on the scheduler at ``address``, calling ``on_result`` as each ends.

    A task lost with its Dask worker (Dask retries it on others, then gives
    up with ``KilledWorker``) becomes a :class:`~lesioncurv.batch.errors.WorkerCrashed` failure. On
    KeyboardInterrupt the tasks are cancelled, this batch's children are
    closed on every worker, and the exception propagates.

    Raises
    ------
    BatchError
        dask.distributed is not installed, the scheduler cannot be reached, or
        a worker cannot start a child process.
    """
    if not cases:
        return
    distributed = _import_distributed()
    try:
        client = distributed.Client(address, set_as_default=False, timeout="30s")
    except (OSError, TimeoutError) as error:
        raise BatchError(f"cannot connect to the Dask scheduler at {address} ({error})") from error
    token = uuid.uuid4().hex
    futures: dict[Any, Case] = {}
    try:
        for number, case in enumerate(cases):
            future = client.submit(
                run_case_on_dask_worker,
                case,
                settings,
                token,
                key=f"lesioncurv-case-{number}-{token}",
                pure=False,
            )
            futures[future] = case
        for future in distributed.as_completed(list(futures), loop=client.loop):
            case = futures[future]
            try:
                outcome = future.result()
            except BatchError:
                raise
            except Exception as error:
                outcome = CaseFailed(case.case_id, WorkerCrashed.task_lost(error), 0.0)
            on_result(case, outcome)
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futures), force=True)
        raise
    finally:
        with contextlib.suppress(Exception):
            client.run(close_case_workers, token)
        client.close()
