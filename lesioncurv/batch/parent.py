"""Isolated case execution, parent side: one long-lived child process per worker slot.

:class:`CaseWorker` starts a fresh Python interpreter (``subprocess``, not
``multiprocessing``, so it also works inside daemonic Dask worker processes)
running :func:`lesioncurv.batch.child.serve`, sends it the case function and
configuration once, then one case at a time (:mod:`lesioncurv.batch.protocol`).
While a case runs the parent watches three things:

- the reply pipe: a :class:`~lesioncurv.batch.protocol.CaseDone` or
  :class:`~lesioncurv.batch.protocol.CaseFailed` ends the case; end-of-file
  means the child died (segfault, ``os._exit``, OOM killer, a ``kill`` by
  hand): :class:`~lesioncurv.batch.errors.WorkerCrashed`;
- the clock: past ``case_timeout`` the child is killed:
  :class:`~lesioncurv.batch.errors.CaseTimeout`;
- the child's resident set size (``/proc/<pid>/statm``, or psutil where
  there is no ``/proc`` and psutil is installed): above ``memory_limit`` the
  child is killed: :class:`~lesioncurv.batch.errors.CaseMemoryLimit`.
  Otherwise the child limits its own address space with ``RLIMIT_AS``
  instead, and a ``MemoryError`` becomes the same kind.

A killed or crashed child is replaced before the next case, so one bad case
costs one interpreter start (about a second) and never the batch.
"""

from __future__ import annotations

import contextlib
import enum
import os
import pickle
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO, Any

from lesioncurv.batch.cases import Case
from lesioncurv.batch.errors import (
    BatchError,
    CaseFailure,
    CaseInterrupted,
    CaseMemoryLimit,
    CaseTimeout,
    WorkerCrashed,
)
from lesioncurv.batch.protocol import (
    CaseDone,
    CaseFailed,
    CaseOutcome,
    Compiling,
    MessageBuffer,
    Ready,
    RunCase,
    Start,
    StartFailed,
    encode_message,
)
from lesioncurv.kernel_cache import announce_compiling

__all__ = ["CaseWorker", "WorkerSettings"]

#: Seconds between checks of a running case's clock and memory.
_POLL_INTERVAL = 0.02
#: Seconds a new child may take to import the case function (and warm up) before we give up.
_STARTUP_TIMEOUT = 300.0
#: Times a child that dies while starting is started again before the batch stops.
_STARTUP_ATTEMPTS = 3
#: Thread pools of numerical libraries, pinned to one thread per worker unless
#: the user set them: N single-threaded workers beat N workers fighting over cores.
_THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "ITK_GLOBAL_DEFAULT_NUMBER_OF_THREADS",
    "NUMBA_NUM_THREADS",
    "LESIONCURV_THREADS",
)
_PROC_STATM_AVAILABLE = os.path.exists(f"/proc/{os.getpid()}/statm")

# The child is started with ``python -c`` and this bootstrap, so it finds the
# same modules as its parent (the parent's sys.path, e.g. pytest's test folder)
# whether or not lesioncurv is installed.
_BOOTSTRAP = (
    "import sys; sys.path[:0] = {path!r}; from lesioncurv.batch.child import serve; serve()"
)


@dataclass(frozen=True)
class WorkerSettings:
    """What every case of a batch shares.

    Attributes
    ----------
    config : mapping
        Validated configuration passed to the case function.
    case_function : callable or None
        ``f(mask, *, label, config, image, case_id) -> list[dict]``, importable
        by reference (a module-level function); ``None`` means
        :func:`lesioncurv.rows.extract`.
    case_timeout : float or None
        Seconds one case may run.
    memory_limit : int or None
        Bytes of resident memory one worker may use.
    stderr_path : str or None
        File that receives the children's stderr (appended); None inherits it.
    """

    config: Mapping[str, Any] | None = None
    case_function: Callable[..., Any] | None = None
    case_timeout: float | None = None
    memory_limit: int | None = None
    stderr_path: str | None = None


# -- what a wait can end with besides a message ---------------------------------
class _Silence(enum.Enum):
    """Why a wait for the child's next message ended without one."""

    PAST_DEADLINE = "the deadline passed first"
    PIPE_CLOSED = "the reply pipe ended: the child is gone"


@dataclass(frozen=True)
class _OverMemory:
    """The child's resident memory exceeded the limit."""

    resident: int


def _psutil_available() -> bool:
    """Whether psutil (optional) can read other processes' memory where /proc cannot."""
    try:
        import psutil  # noqa: F401
    except ImportError:
        return False
    return True


def _can_watch_memory() -> bool:
    """Whether the parent can read a child's resident memory (else the child uses RLIMIT_AS)."""
    return _PROC_STATM_AVAILABLE or _psutil_available()


def _resident_bytes(pid: int) -> int:
    """Return a process's resident set size in bytes (0 if unknown)."""
    if not _PROC_STATM_AVAILABLE:
        import psutil

        try:
            return int(psutil.Process(pid).memory_info().rss)
        except psutil.Error:
            return 0
    try:
        with open(f"/proc/{pid}/statm", "rb") as handle:
            fields = handle.read().split()
    except OSError:
        return 0
    return int(fields[1]) * os.sysconf("SC_PAGE_SIZE")


def _signal_name(number: int) -> str:
    """Return ``SIGSEGV``-style text for a signal number."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class CaseWorker:
    """A child interpreter that runs cases one at a time, replaced when it dies.

    Parameters
    ----------
    settings : WorkerSettings
        Shared by every case this worker runs.

    Notes
    -----
    Not thread-safe: one thread drives one worker (only :meth:`interrupt` may
    be called from another).
    """

    def __init__(self, settings: WorkerSettings) -> None:
        self.settings = settings
        self._process: subprocess.Popen[bytes] | None = None
        self._replies = MessageBuffer()
        self._stderr: IO[bytes] | None = None
        self._interrupted = False

    # -- lifecycle ---------------------------------------------------------
    def _child_environment(self) -> dict[str, str]:
        """Return the child's environment: ours with numerical thread pools pinned to 1."""
        environment = dict(os.environ)
        for name in _THREAD_VARIABLES:
            environment.setdefault(name, "1")
        return environment

    def start(self) -> None:
        """Start the child and wait until it has imported the case function.

        A child that dies while starting (killed, out of memory) is started
        again, up to :data:`_STARTUP_ATTEMPTS` times, unless the worker was
        interrupted meanwhile.

        Raises
        ------
        BatchError
            The child could not import the case function, the function cannot
            be sent to it, or it died on every attempt to start.
        """
        reason = ""
        for _ in range(_STARTUP_ATTEMPTS):
            reason = self._start_once()
            if not reason or self._interrupted:
                return
        raise BatchError(
            f"batch worker process could not start ({reason}; {_STARTUP_ATTEMPTS} attempts)"
        )

    def _start_message(self) -> bytes:
        """Return the encoded :class:`Start` message, or raise BatchError if it cannot travel."""
        start = Start(
            config=self.settings.config,
            case_function=self.settings.case_function,
            address_space_limit=None if _can_watch_memory() else self.settings.memory_limit,
        )
        try:
            return encode_message(start)
        except (pickle.PicklingError, AttributeError, TypeError) as error:
            raise BatchError(
                f"case function {self.settings.case_function!r} cannot be sent to a worker "
                f"process: it must be a module-level function ({error})"
            ) from error

    def _spawn(self) -> subprocess.Popen[bytes]:
        """Return a new child process running :func:`lesioncurv.batch.child.serve`."""
        if self.settings.stderr_path is not None and self._stderr is None:
            self._stderr = open(self.settings.stderr_path, "ab")
        return subprocess.Popen(
            [sys.executable, "-c", _BOOTSTRAP.format(path=list(sys.path))],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            env=self._child_environment(),
            start_new_session=True,
            close_fds=True,
        )

    def _start_once(self) -> str:
        """Start one child; return "" when it is ready, else why it died."""
        self.kill()
        start_message = self._start_message()
        self._process = self._spawn()
        self._replies = MessageBuffer()
        try:
            self._send(start_message)
        except (BrokenPipeError, ConnectionResetError) as error:
            reason = self._death_reason(None)
            self.kill()
            return f"{reason}: {error}"
        reply = self._wait(time.monotonic() + _STARTUP_TIMEOUT, memory_limit=None)
        if isinstance(reply, Ready):
            return ""
        if isinstance(reply, StartFailed):
            self.kill()
            raise BatchError(f"batch worker process could not start: {reply.reason}")
        if reply is _Silence.PAST_DEADLINE:
            reason = "it did not answer in time"
        else:
            reason = self._death_reason(reply)
        self.kill()
        return reason

    @property
    def alive(self) -> bool:
        """Whether the child is running."""
        return self._process is not None and self._process.poll() is None

    @property
    def pid(self) -> int | None:
        """Process id of the current child, if any."""
        return self._process.pid if self._process is not None else None

    def kill(self) -> None:
        """Kill the child at once (if any) and reap it."""
        process, self._process = self._process, None
        if process is None:
            return
        with contextlib.suppress(ProcessLookupError):
            process.kill()
        for stream in (process.stdin, process.stdout):
            with contextlib.suppress(OSError):
                if stream is not None:
                    stream.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=10)

    def interrupt(self) -> None:
        """Kill the child and refuse further cases (safe while another thread runs a case).

        The case running now, and any later :meth:`run`, ends as
        :class:`~lesioncurv.batch.errors.CaseInterrupted`.
        """
        self._interrupted = True
        process = self._process
        if process is not None:
            with contextlib.suppress(ProcessLookupError):
                process.kill()

    def close(self) -> None:
        """Ask the child to exit (closing its input), then kill it if it lingers."""
        process = self._process
        if process is not None and process.poll() is None:
            with contextlib.suppress(OSError):
                assert process.stdin is not None
                process.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=2)
        self.kill()
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    # -- running a case ----------------------------------------------------
    def run(self, case: Case) -> CaseOutcome:
        """Return the outcome of one case, never raising for the case's own failures.

        Raises
        ------
        BatchError
            Only when a replacement child cannot be started at all.
        """
        if not self.alive and not self._interrupted:
            self.start()
        if self._interrupted:
            return CaseFailed(case.case_id, CaseInterrupted.by_batch(), 0.0)
        started = time.monotonic()
        try:
            self._send(encode_message(RunCase(case)))
        except OSError:
            reply: object = _Silence.PIPE_CLOSED
        else:
            reply = self._wait(self._deadline(started), memory_limit=self._watched_memory())
        elapsed = time.monotonic() - started
        if isinstance(reply, CaseDone | CaseFailed):
            if isinstance(reply, CaseFailed) and isinstance(reply.failure, CaseMemoryLimit):
                self.kill()  # a MemoryError may leave the child's heap in a poor state
            return reply
        failure = self._failure(reply)
        self.kill()
        return CaseFailed(case.case_id, failure, elapsed)

    def _deadline(self, started: float) -> float | None:
        """Return when a case started at ``started`` must have ended (None: no limit)."""
        timeout = self.settings.case_timeout
        return started + timeout if timeout else None

    def _watched_memory(self) -> int | None:
        """Return the resident bytes the parent enforces (None when the child limits itself)."""
        return self.settings.memory_limit if _can_watch_memory() else None

    def _failure(self, reply: object) -> CaseFailure:
        """Return why a case ended without the child's answer (before the child is killed)."""
        if reply is _Silence.PAST_DEADLINE:
            assert self.settings.case_timeout is not None
            return CaseTimeout.after(self.settings.case_timeout)
        if isinstance(reply, _OverMemory):
            assert self.settings.memory_limit is not None
            return CaseMemoryLimit.exceeded(self.settings.memory_limit, reply.resident)
        if self._interrupted:
            return CaseInterrupted.by_batch()
        return WorkerCrashed.died(self._death_reason(reply))

    def _death_reason(self, reply: object) -> str:
        """Return why the child is gone, from its exit status (``reply``: what it sent last)."""
        process = self._process
        if process is None:
            return "killed"
        try:
            code = process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            unexpected = None if reply is _Silence.PIPE_CLOSED else reply
            return f"its output ended unexpectedly ({unexpected!r})"
        if code < 0:
            return f"killed by {_signal_name(-code)}"
        return f"exit code {code}"

    # -- the pipes -----------------------------------------------------------
    def _send(self, message: bytes) -> None:
        """Write one encoded message to the child."""
        assert self._process is not None and self._process.stdin is not None
        self._process.stdin.write(message)
        self._process.stdin.flush()

    def _wait(self, deadline: float | None, *, memory_limit: int | None) -> object:
        """Return the child's next message, or a :class:`_Silence` or :class:`_OverMemory`
        if the deadline, the pipe's end or too much memory comes first."""
        process = self._process
        assert process is not None and process.stdout is not None
        descriptor = process.stdout.fileno()
        while (message := self._replies.take()) is None or isinstance(message, Compiling):
            if message is not None:
                announce_compiling()  # the child's warm-up compiles: say why the start is slow
                continue
            wait = _POLL_INTERVAL if memory_limit else 1.0
            if deadline is not None:
                wait = max(0.0, min(wait, deadline - time.monotonic()))
            readable, _, _ = select.select([descriptor], [], [], wait)
            if readable:
                chunk = os.read(descriptor, 1 << 20)
                if not chunk:
                    return _Silence.PIPE_CLOSED
                self._replies.feed(chunk)
            elif deadline is not None and time.monotonic() >= deadline:
                return _Silence.PAST_DEADLINE
            elif memory_limit and (resident := _resident_bytes(process.pid)) > memory_limit:
                return _OverMemory(resident)
        return message
