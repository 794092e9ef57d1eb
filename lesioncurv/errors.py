"""Exception types raised by lesioncurv.

Every error a user can trigger with bad input is one of these, so scripts and
the batch runner can tell "this case is bad" (an error row) from a bug.
Each subclasses the built-in type a caller would naturally catch
(``ValueError`` or ``OSError``), and every message names the offending file or
object and the problem.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "LabelError",
    "LesioncurvError",
    "MaskDimensionError",
    "MaskError",
    "MaskFileError",
    "MaskGeometryError",
    "MaskValueError",
    "MeshError",
    "OutputError",
]


class LesioncurvError(Exception):
    """Base class of every error lesioncurv raises on purpose."""


class MaskError(LesioncurvError, ValueError):
    """A mask was read but its content cannot be used."""


class MaskFileError(LesioncurvError, OSError):
    """A mask file is missing, unreadable, of an unknown format or corrupt."""


class MaskDimensionError(MaskError):
    """A mask is not three-dimensional (2D, 4D, or a vector image)."""


class MaskValueError(MaskError):
    """A mask holds values that are not integer labels (fractions, NaN, ...)."""


class MaskGeometryError(MaskError):
    """Spacing or affine is unusable (NaN, zero, negative, singular), or the
    image and mask grids disagree."""


class LabelError(MaskError):
    """A requested label is absent from the mask, or the mask is empty."""


class MeshError(LesioncurvError, ValueError):
    """A triangle mesh is malformed (shape, dtype, index range, non-finite)."""


class ConfigError(LesioncurvError, ValueError):
    """A configuration has unknown keys or bad values."""


class OutputError(LesioncurvError, OSError):
    """An output file (mesh, report, configuration) cannot be written; the message
    names the file and why (a missing folder, no permission, a full disk)."""


def output_error(path: object, what: str, error: OSError) -> OutputError:
    """Return the :class:`OutputError` of a failed write of ``what`` to ``path``."""
    reason = error.strerror or str(error)
    if isinstance(error, FileNotFoundError):
        reason = "its folder does not exist"
    elif isinstance(error, IsADirectoryError):
        reason = "it is a folder"
    return OutputError(f"{path}: cannot write the {what} ({reason})")
