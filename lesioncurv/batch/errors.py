"""Exception types of the batch runner (all are :class:`~lesioncurv.errors.LesioncurvError`)."""

from __future__ import annotations

from lesioncurv.errors import LesioncurvError

__all__ = ["BatchError", "CasesFileError", "OutputConflictError"]


class BatchError(LesioncurvError, ValueError):
    """A batch cannot run as asked (bad options, a worker that cannot start, ...)."""


class CasesFileError(BatchError):
    """A cases CSV is missing, unreadable, or lacks a needed column or value."""


class OutputConflictError(BatchError):
    """An existing output file cannot be resumed: other columns, config or version,
    a corrupt line, or another batch is writing to it."""
