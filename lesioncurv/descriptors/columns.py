"""The record of one output column: name, unit and meaning.

Every descriptor group declares its :class:`Column` values beside the code that
computes them (:mod:`lesioncurv.descriptors.per_lesion` for the curvature
descriptors, :mod:`lesioncurv.descriptors.shape` for the shape features), so
the CSV header, ``docs/features.md`` and the values come from one definition.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Column"]


class Column(NamedTuple):
    """Name, unit and meaning of one output column."""

    name: str
    unit: str
    meaning: str
