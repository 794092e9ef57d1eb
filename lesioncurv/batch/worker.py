"""Isolated case execution: one long-lived child process per worker slot.

The parent side, :class:`CaseWorker`, starts a fresh Python interpreter
(``subprocess``, not ``multiprocessing``, so it also works inside daemonic Dask
worker processes), sends it the case function and configuration once, then one
case at a time over a pipe. While a case runs the parent watches three things:

- the result pipe: a framed pickle of a :class:`CaseResult` ends the case;
  end-of-file means the child died (segfault, ``os._exit``, OOM killer, a
  ``kill`` by hand) and the case becomes a ``WorkerCrashed`` error;
- the clock: past ``case_timeout`` the child is killed (``Timeout`` error);
- the child's resident set size (``/proc/<pid>/statm``, or psutil where
  there is no ``/proc`` and psutil is installed): above ``memory_limit`` the
  child is killed (``MemoryLimit`` error). Otherwise the child limits its own
  address space with ``RLIMIT_AS`` instead, and a ``MemoryError`` becomes the
  same error.

A killed or crashed child is replaced before the next case, so one bad case
costs one interpreter start (about a second) and never the batch. The child
ignores SIGINT and runs in its own session, so Ctrl-C reaches only the parent,
which decides what is written; a child whose parent disappears (SIGKILL)
notices within half a second and exits.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO, Any

from lesioncurv.batch.cases import Case
from lesioncurv.batch.errors import BatchError

__all__ = ["CaseResult", "CaseWorker", "WorkerSettings", "serve"]

_FRAME_HEADER = struct.Struct(">Q")
#: Seconds between checks of a running case's clock and memory.
_POLL_INTERVAL = 0.02
#: Seconds a new child may take to import the case function before we give up.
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


# The child is started with ``python -c`` and this bootstrap, so it finds the
# same modules as its parent (the parent's sys.path, e.g. pytest's test folder)
# whether or not lesioncurv is installed.
_BOOTSTRAP = (
    "import sys; sys.path[:0] = {path!r}; from lesioncurv.batch.worker import serve; serve()"
)


@dataclass(frozen=True)
class WorkerSettings:
    """What every case of a batch shares, sent to each child once.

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


@dataclass(frozen=True)
class CaseResult:
    """Outcome of one case.

    Attributes
    ----------
    case_id : str
    rows : list of dict or None
        The case function's rows when it succeeded.
    error : str or None
        ``"<Kind>: <message>"`` when it failed (exception type name, or one of
        ``WorkerCrashed``, ``Timeout``, ``MemoryLimit``).
    elapsed : float
        Seconds the case took, measured by the worker.
    detail : str or None
        Traceback of an unexpected exception (for the log file).
    """

    case_id: str
    rows: list[dict[str, Any]] | None
    error: str | None
    elapsed: float
    detail: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the case produced rows."""
        return self.error is None


def _format_bytes(count: float) -> str:
    """Return a byte count as MiB text for messages."""
    return f"{count / 2**20:.0f} MiB"


def _signal_name(number: int) -> str:
    """Return ``SIGSEGV``-style text for a signal number."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _frame(message: Any) -> bytes:
    """Return one message pickled, with its length in front."""
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return _FRAME_HEADER.pack(len(payload)) + payload


def _write_frame(stream: IO[bytes], message: Any) -> None:
    """Send one pickled message with its length in front."""
    stream.write(_frame(message))
    stream.flush()


def _read_frame(stream: IO[bytes]) -> Any:
    """Return the next message of a blocking stream, or None at end of file."""
    header = stream.read(_FRAME_HEADER.size)
    if len(header) < _FRAME_HEADER.size:
        return None
    (size,) = _FRAME_HEADER.unpack(header)
    payload = stream.read(size)
    if len(payload) < size:
        return None
    return pickle.loads(payload)


class CaseWorker:
    """A child interpreter that runs cases one at a time, replaced when it dies.

    Parameters
    ----------
    settings : WorkerSettings
        Shared by every case this worker runs.

    Notes
    -----
    Not thread-safe: one thread drives one worker.
    """

    def __init__(self, settings: WorkerSettings) -> None:
        self.settings = settings
        self._process: subprocess.Popen[bytes] | None = None
        self._buffer = bytearray()
        self._stderr: IO[bytes] | None = None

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
        again, up to :data:`_STARTUP_ATTEMPTS` times.

        Raises
        ------
        BatchError
            The child could not import the case function, the function cannot
            be sent to it, or it died on every attempt to start.
        """
        reason = ""
        for _ in range(_STARTUP_ATTEMPTS):
            reason = self._start_once()
            if not reason:
                return
        raise BatchError(
            f"batch worker process could not start ({reason}; {_STARTUP_ATTEMPTS} attempts)"
        )

    def _start_once(self) -> str:
        """Start one child; return "" when it is ready, else why it died."""
        self.kill()
        init = {
            "config": self.settings.config,
            "case_function": self.settings.case_function,
            "memory_limit": self.settings.memory_limit,
            "rlimit_fallback": not _can_watch_memory(),
        }
        try:
            init_frame = _frame(("init", init))
        except (pickle.PicklingError, AttributeError, TypeError) as error:
            raise BatchError(
                f"case function {self.settings.case_function!r} cannot be sent to a worker "
                f"process: it must be a module-level function ({error})"
            ) from error
        if self.settings.stderr_path is not None and self._stderr is None:
            self._stderr = open(self.settings.stderr_path, "ab")
        command = [sys.executable, "-c", _BOOTSTRAP.format(path=list(sys.path))]
        self._process = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            env=self._child_environment(),
            start_new_session=True,
            close_fds=True,
        )
        self._buffer.clear()
        try:
            assert self._process.stdin is not None
            self._process.stdin.write(init_frame)
            self._process.stdin.flush()
        except (BrokenPipeError, ConnectionResetError) as error:
            reason = self._death_reason(None)
            self.kill()
            return f"{reason}: {error}"
        reply = self._wait_for_message(time.monotonic() + _STARTUP_TIMEOUT, memory_limit=None)
        if isinstance(reply, tuple) and reply and reply[0] == "ready":
            return ""
        if isinstance(reply, tuple) and reply and reply[0] == "init-error":
            self.kill()
            raise BatchError(f"batch worker process could not start: {reply[1]}")
        reason = "it did not answer in time" if reply == ("timeout",) else self._death_reason(reply)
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
        """Kill the child without touching its pipes (safe while another thread runs a case)."""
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
    def run(self, case: Case) -> CaseResult:
        """Return the outcome of one case, never raising for the case's own failures.

        Raises
        ------
        BatchError
            Only when a replacement child cannot be started at all.
        """
        if not self.alive:
            self.start()
        process = self._process
        assert process is not None and process.stdin is not None
        started = time.monotonic()
        try:
            _write_frame(process.stdin, ("case", case))
        except (BrokenPipeError, OSError):
            return self._crash_result(case, started, None)
        deadline = started + self.settings.case_timeout if self.settings.case_timeout else None
        watch_memory = self.settings.memory_limit if _can_watch_memory() else None
        message = self._wait_for_message(deadline, memory_limit=watch_memory)
        elapsed = time.monotonic() - started
        if isinstance(message, CaseResult):
            if message.error is not None and message.error.startswith("MemoryLimit:"):
                self.kill()  # a MemoryError may leave the child's heap in a poor state
            return message
        if message == ("timeout",):
            self.kill()
            return CaseResult(
                case.case_id,
                None,
                f"Timeout: case exceeded the time limit of {self.settings.case_timeout:g} s "
                "(worker process killed)",
                elapsed,
            )
        if isinstance(message, tuple) and message and message[0] == "memory":
            self.kill()
            assert self.settings.memory_limit is not None
            return CaseResult(
                case.case_id,
                None,
                f"MemoryLimit: case exceeded the memory limit of "
                f"{_format_bytes(self.settings.memory_limit)} (worker resident memory reached "
                f"{_format_bytes(message[1])}; worker process killed)",
                elapsed,
            )
        return self._crash_result(case, started, message)

    def _crash_result(self, case: Case, started: float, message: Any) -> CaseResult:
        """Return the error result of a case whose child died under it."""
        reason = self._death_reason(message)
        self.kill()
        return CaseResult(
            case.case_id,
            None,
            f"WorkerCrashed: worker process died while running the case ({reason})",
            time.monotonic() - started,
        )

    def _death_reason(self, message: Any) -> str:
        """Return why the child is gone, from its exit status."""
        process = self._process
        if process is None:
            return "killed"
        try:
            code = process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            return f"its output ended unexpectedly ({message!r})"
        if code < 0:
            return f"killed by {_signal_name(-code)}"
        return f"exit code {code}"

    def _resident_bytes(self) -> int:
        """Return the child's resident set size in bytes (0 if unknown)."""
        if self._process is None:
            return 0
        if not _PROC_STATM_AVAILABLE:
            import psutil

            try:
                return int(psutil.Process(self._process.pid).memory_info().rss)
            except psutil.Error:
                return 0
        try:
            with open(f"/proc/{self._process.pid}/statm", "rb") as handle:
                fields = handle.read().split()
        except OSError:
            return 0
        return int(fields[1]) * os.sysconf("SC_PAGE_SIZE")

    def _wait_for_message(self, deadline: float | None, *, memory_limit: int | None) -> Any:
        """Return the child's next message, ``("timeout",)``, ``("memory", rss)`` or None (EOF)."""
        process = self._process
        assert process is not None and process.stdout is not None
        descriptor = process.stdout.fileno()
        while True:
            message = self._take_frame()
            if message is not None:
                return message
            wait = _POLL_INTERVAL if memory_limit else 1.0
            if deadline is not None:
                wait = max(0.0, min(wait, deadline - time.monotonic()))
            readable, _, _ = select.select([descriptor], [], [], wait)
            if readable:
                chunk = os.read(descriptor, 1 << 20)
                if not chunk:
                    return None
                self._buffer += chunk
                continue
            if deadline is not None and time.monotonic() >= deadline:
                return ("timeout",)
            if memory_limit:
                resident = self._resident_bytes()
                if resident > memory_limit:
                    return ("memory", resident)

    def _take_frame(self) -> Any:
        """Return a complete message from the read buffer, or None if none is complete."""
        if len(self._buffer) < _FRAME_HEADER.size:
            return None
        (size,) = _FRAME_HEADER.unpack_from(self._buffer)
        end = _FRAME_HEADER.size + size
        if len(self._buffer) < end:
            return None
        payload = bytes(self._buffer[_FRAME_HEADER.size : end])
        del self._buffer[:end]
        return pickle.loads(payload)


# -- the child's side ------------------------------------------------------
def _exit_when_orphaned(parent: int) -> None:
    """Exit the child once its parent is gone (e.g. SIGKILLed), so no work is left running."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(3)


def _load_case_function(function: Callable[..., Any] | None) -> Callable[..., Any]:
    """Return the case function, importing the default extractor when none was given."""
    if function is not None:
        return function
    from lesioncurv.rows import extract

    return extract


def _warm_up(config: Any) -> None:
    """Run the default extractor once on a tiny cube, so that loading compiled (numba)
    kernels is paid at worker start, not by the first case's time and timeout."""
    try:
        import numpy as np

        from lesioncurv.read import Mask
        from lesioncurv.rows import extract

        labels = np.zeros((7, 7, 7), dtype=np.uint8)
        labels[2:5, 2:5, 2:5] = 1
        extract(Mask(labels, np.eye(4), "<worker warm-up>"), config=config)
    except Exception as error:  # only an optimisation: the real cases will tell
        print(f"lesioncurv batch worker: warm-up failed ({error!r})", file=sys.stderr)


def _run_one(function: Callable[..., Any], config: Any, case: Case) -> CaseResult:
    """Return the result of calling the case function on one case, catching its failures."""
    from lesioncurv.errors import LesioncurvError

    started = time.perf_counter()
    try:
        rows = function(
            case.mask, label=case.label, config=config, image=case.image, case_id=case.case_id
        )
        rows = [dict(row) for row in rows]
        result = CaseResult(case.case_id, rows, None, time.perf_counter() - started)
        pickle.dumps(result)  # fail here, as this case's error, if a value cannot travel
        return result
    except LesioncurvError as error:
        message = f"{type(error).__name__}: {error}"
        return CaseResult(case.case_id, None, message, time.perf_counter() - started)
    except MemoryError as error:
        message = f"MemoryLimit: the case ran out of memory (MemoryError: {error})"
        return CaseResult(case.case_id, None, message, time.perf_counter() - started)
    except BaseException as error:  # a bug in a case must not end the worker
        return CaseResult(
            case.case_id,
            None,
            f"{type(error).__name__}: {error}",
            time.perf_counter() - started,
            traceback.format_exc(),
        )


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


def serve() -> None:
    """Run the child's loop: read the init message, then answer one case at a time."""
    # Our stdout is the result pipe: keep it on a private descriptor and send
    # whatever the case code prints to stderr instead.
    results = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    requests = os.fdopen(os.dup(0), "rb")
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_when_orphaned, args=(os.getppid(),), daemon=True).start()

    message = _read_frame(requests)
    if not (isinstance(message, tuple) and message[0] == "init"):
        return
    init = message[1]
    try:
        if init["memory_limit"] and init["rlimit_fallback"]:
            _limit_address_space(int(init["memory_limit"]))
        function = _load_case_function(init["case_function"])
    except BaseException as error:
        _write_frame(results, ("init-error", f"{type(error).__name__}: {error}"))
        return
    config = init["config"]
    if init["case_function"] is None:
        _warm_up(config)
    _write_frame(results, ("ready",))
    while True:
        message = _read_frame(requests)
        if message is None:
            return
        _, case = message
        _write_frame(results, _run_one(function, config, case))
