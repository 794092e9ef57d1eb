"""Exception types of the batch runner (all are :class:`~lesioncurv.errors.LesioncurvError`).

Two families:

- :class:`BatchError` and its subclasses stop a whole batch (bad options, an
  output that cannot be resumed, a worker that cannot start); they are raised.
- :class:`CaseFailure` and its subclasses say why *one* case has no rows. They
  are values, not raised across processes: a worker sends one back inside a
  :class:`~lesioncurv.batch.protocol.CaseFailed` message, and the runner writes
  it as an error row whose ``error`` cell is ``"<kind>: <message>"``
  (:func:`lesioncurv.batch.csvio.error_cell`). Each kind builds its own message
  here, so the text of every error row comes from this module.
"""

from __future__ import annotations

from typing import Any

from lesioncurv.errors import LesioncurvError

__all__ = [
    "BatchError",
    "BatchInterrupted",
    "CaseFailure",
    "CaseInterrupted",
    "CaseMemoryLimit",
    "CaseRaised",
    "CaseTimeout",
    "CasesFileError",
    "OutputConflictError",
    "WorkerCrashed",
]


class BatchError(LesioncurvError, ValueError):
    """A batch cannot run as asked (bad options, a worker that cannot start, ...)."""


class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a batch; the finished cases are on disk and the
    interruption was logged (``lesioncurv.batch``), so a caller need not say it again."""


class CasesFileError(BatchError):
    """A cases CSV is missing, unreadable, or lacks a needed column or value."""


class OutputConflictError(BatchError):
    """An existing output file cannot be resumed: other columns, config or version,
    a corrupt line, or another batch is writing to it."""


def _mebibytes(count: float) -> str:
    """Return a byte count as MiB text for messages."""
    return f"{count / 2**20:.0f} MiB"


class CaseFailure(LesioncurvError):
    """Why one case produced no rows; ``kind`` names the failure in the output.

    Attributes
    ----------
    kind : str
        The ``<kind>`` of the error cell (``"Timeout"``, ``"MemoryLimit"``, ...).
    message : str
        What happened, for the error cell (``str(failure)`` is the same text).
    detail : str or None
        Traceback of an unexpected exception, for the log file only.
    """

    kind: str = "CaseFailure"
    detail: str | None = None

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class CaseRaised(CaseFailure):
    """The case function raised; the kind is the exception's type name.

    A :class:`~lesioncurv.errors.LesioncurvError` means bad input; any other
    type is a bug and keeps its traceback in ``detail``.
    """

    def __init__(self, kind: str, message: str, *, detail: str | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.detail = detail

    def __reduce__(self) -> tuple[Any, ...]:
        # Exception pickling would call cls(message) and lose the kind.
        return (type(self), (self.kind, self.message), {"detail": self.detail})

    @classmethod
    def from_exception(cls, error: BaseException, *, detail: str | None = None) -> CaseRaised:
        """Return the failure that stands for ``error`` (``"<TypeName>: <message>"``)."""
        return cls(type(error).__name__, str(error), detail=detail)


class WorkerCrashed(CaseFailure):
    """The process running the case died (segfault, ``os._exit``, OOM killer, a lost Dask task)."""

    kind = "WorkerCrashed"

    @classmethod
    def died(cls, reason: str) -> WorkerCrashed:
        """Return the failure of a case whose worker process died (``reason``: exit status)."""
        return cls(f"worker process died while running the case ({reason})")

    @classmethod
    def task_lost(cls, error: BaseException) -> WorkerCrashed:
        """Return the failure of a case whose Dask task was lost with its workers."""
        message = f"the Dask task was lost ({type(error).__name__}: {error})"
        return cls(message.replace("\n", " "))


class CaseTimeout(CaseFailure):
    """The case ran past the batch's ``case_timeout`` and its worker was killed."""

    kind = "Timeout"

    @classmethod
    def after(cls, seconds: float) -> CaseTimeout:
        """Return the failure of a case that exceeded a time limit of ``seconds``."""
        return cls(f"case exceeded the time limit of {seconds:g} s (worker process killed)")


class CaseMemoryLimit(CaseFailure):
    """The case needed more memory than the batch's ``memory_limit``."""

    kind = "MemoryLimit"

    @classmethod
    def exceeded(cls, limit: int, resident: int) -> CaseMemoryLimit:
        """Return the failure of a case whose worker was killed at ``resident`` bytes."""
        return cls(
            f"case exceeded the memory limit of {_mebibytes(limit)} (worker resident memory "
            f"reached {_mebibytes(resident)}; worker process killed)"
        )

    @classmethod
    def out_of_memory(cls, error: MemoryError) -> CaseMemoryLimit:
        """Return the failure of a case that hit its address-space limit (``MemoryError``)."""
        return cls(f"the case ran out of memory (MemoryError: {error})")


class CaseInterrupted(CaseFailure):
    """The batch was stopped (Ctrl-C, SIGTERM, a cancelled task) while the case ran.

    Never written to the output: an interrupted case simply runs again on resume.
    """

    kind = "Interrupted"

    @classmethod
    def by_batch(cls) -> CaseInterrupted:
        """Return the failure of a case whose worker the stopping batch killed."""
        return cls("the batch was interrupted (worker process killed)")
