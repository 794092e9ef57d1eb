"""The descriptor stage's options, and which curvature methods they need from the engine.

:class:`DescriptorOptions` holds every rule on the descriptor keys of a
configuration (``methods``, ``percentiles``, ``spectrum``, ...): the
configuration file and the keyword arguments of
:func:`~lesioncurv.descriptors.curvature_descriptors` are checked by the same
code: the functions take either a :class:`DescriptorOptions` (``options=``)
or its fields as keywords (:class:`DescriptorKeywords`), which
:func:`descriptor_options` checks. :func:`engine_methods` says which
:func:`~lesioncurv.curvatures` methods produce the fields those descriptors
read.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np

from lesioncurv.curvature import METHODS as ENGINE_METHODS
from lesioncurv.descriptors.classes import DEFAULT_FLAT_TOLERANCE
from lesioncurv.descriptors.directions import DEFAULT_ALIGNMENT_ANGLE_DEGREES
from lesioncurv.descriptors.per_lesion import (
    DEFAULT_METHODS,
    DEFAULT_SPECTRUM_BINS,
    METHODS,
    QUANTITIES,
)
from lesioncurv.descriptors.spectrum import SpectrumBins
from lesioncurv.descriptors.statistics import DEFAULT_PERCENTILES, percentile_label
from lesioncurv.options import (
    Location,
    Options,
    custom,
    flag,
    number,
    parse_integer,
    parse_number,
    parse_sequence,
    shown,
)

__all__ = [
    "MAX_PERCENTILES",
    "MAX_SPECTRUM_BINS",
    "DescriptorKeywords",
    "DescriptorOptions",
    "descriptor_options",
    "engine_methods",
]

#: Most percentile levels: every integer level 0..100 fits; each adds columns
#: per method and quantity, so a stray 10⁵-long list cannot make a huge header.
MAX_PERCENTILES = 101
#: Most bins of one spectrum axis (one column each, per method).
MAX_SPECTRUM_BINS = 1000
_AXES = ("absolute", "normalised")


def _parse_methods(value: Any, at: Location) -> tuple[str, ...]:
    names = parse_sequence(
        value, at, lambda name, _: name, min_items=0, max_items=len(METHODS), single=True
    )
    unknown = [name for name in names if not isinstance(name, str) or name not in METHODS]
    if unknown:
        raise at.error(
            f"lists unknown curvature methods {shown(unknown)}; choose from {', '.join(METHODS)}"
        )
    if len(set(names)) != len(names):
        raise at.error(f"lists a method twice: {shown(list(names))}")
    return names


def _parse_percentiles(value: Any, at: Location) -> tuple[float, ...]:
    def level(entry: Any, where: Location) -> float:
        return parse_number(entry, where, minimum=0.0, maximum=100.0)

    levels = parse_sequence(value, at, level, min_items=0, max_items=MAX_PERCENTILES)
    labels = [percentile_label(q) for q in levels]
    if len(set(labels)) != len(labels):
        raise at.error(f"are repeated (columns {labels} clash): {shown(list(levels))}")
    if any(b <= a for a, b in itertools.pairwise(levels)):
        raise at.error(f"must increase; got {shown(list(levels))}")
    return levels


def _dump_percentiles(levels: tuple[float, ...]) -> list[float | int]:
    return [int(q) if float(q).is_integer() else q for q in levels]


def _parse_axis(value: Any, at: Location) -> tuple[float, ...]:
    """Return the edges of one spectrum axis: an edge list or ``{range: [low, high], bins: n}``."""
    if isinstance(value, Mapping):
        if set(value) != {"range", "bins"}:
            raise at.error(
                f"must be an edge list or {{range: [low, high], bins: n}}; got {shown(value)}"
            )
        where = at.key("range")
        low, high = parse_sequence(value["range"], where, parse_number, min_items=2, max_items=2)
        if not low < high:
            raise where.error(f"needs low < high; got {shown(value['range'])}")
        bins = parse_integer(value["bins"], at.key("bins"), minimum=1, maximum=MAX_SPECTRUM_BINS)
        return tuple(float(edge) for edge in np.linspace(low, high, bins + 1))
    # That the edges increase is SpectrumBins' rule (see _parse_bins).
    return parse_sequence(value, at, parse_number, min_items=2, max_items=MAX_SPECTRUM_BINS + 1)


def _parse_bins(value: Any, at: Location, quantity: str) -> SpectrumBins:
    if isinstance(value, SpectrumBins):
        bins = value  # its edges are checked already: only this module's rules remain
    elif isinstance(value, Mapping) and set(value) <= set(_AXES):
        edges = {axis: _parse_axis(value[axis], at.key(axis)) for axis in _AXES if axis in value}
        try:
            bins = SpectrumBins(**edges)
        except (TypeError, ValueError) as error:
            raise at.error(str(error)) from error
    else:
        raise at.error(f"must map 'absolute' and/or 'normalised' to edges; got {shown(value)}")
    for axis in _AXES:
        if len(getattr(bins, axis)) > MAX_SPECTRUM_BINS + 1:
            raise at.key(axis).error(f"must have at most {MAX_SPECTRUM_BINS} bins")
    if QUANTITIES[quantity].size_power == 0 and bins.normalised:
        raise at.key("normalised").error(
            f"is not allowed: {quantity} is dimensionless; give only 'absolute' edges"
        )
    return bins


def _parse_spectrum(value: Any, at: Location) -> dict[str, SpectrumBins]:
    if not isinstance(value, Mapping):
        raise at.error(f"must be a mapping of quantity to axes; got {shown(value)}")
    unknown = [quantity for quantity in value if quantity not in QUANTITIES]
    if unknown:
        raise at.error(
            f"has unknown quantities {shown(unknown)}; choose from {', '.join(QUANTITIES)}"
        )
    return {q: _parse_bins(value[q], at.key(q), q) for q in QUANTITIES if q in value}


def _dump_spectrum(spectrum: Mapping[str, SpectrumBins]) -> dict[str, dict[str, list[float]]]:
    return {
        quantity: {axis: list(getattr(bins, axis)) for axis in _AXES if getattr(bins, axis)}
        for quantity, bins in spectrum.items()
    }


@dataclass(frozen=True)
class DescriptorOptions(Options):
    """Which curvature descriptors a row holds and the constants they use."""

    methods: tuple[str, ...] = custom(
        DEFAULT_METHODS,
        f"curvature methods described, in column order (any of {', '.join(METHODS)}; [] for none)",
        _parse_methods,
    )
    percentiles: tuple[float, ...] = custom(
        DEFAULT_PERCENTILES,
        f"area-weighted percentile levels per quantity: up to {MAX_PERCENTILES} increasing "
        "values in [0, 100] ([] for none)",
        _parse_percentiles,
        _dump_percentiles,
    )
    spectrum: Mapping[str, SpectrumBins] = custom(
        DEFAULT_SPECTRUM_BINS,
        "fixed spectrum bin edges per quantity, so every row has the same columns: per axis an "
        f"increasing edge list or {{range: [low, high], bins: n}}, at most {MAX_SPECTRUM_BINS} "
        "bins; absolute axes in the quantity's unit (1/mm; kappa_G for G), normalised axes "
        "kappa·R_eq (1 on a sphere)",
        _parse_spectrum,
        _dump_spectrum,
    )
    flat_tolerance: float = number(
        DEFAULT_FLAT_TOLERANCE,
        "|kappa_G|·R_eq below this counts as flat, in [0, 10] (dimensionless, 1 on a sphere; "
        "0: only exact zeros are flat)",
        minimum=0.0,
        maximum=10.0,
    )
    directions: bool = flag(
        True,
        "report the slice-axis alignment of the principal direction (a voxel-anisotropy probe)",
    )
    alignment_angle_degrees: float = number(
        DEFAULT_ALIGNMENT_ANGLE_DEGREES,
        "a principal direction within this angle of the slice axis counts as aligned, in (0, 90]",
        above=0.0,
        maximum=90.0,
    )


class DescriptorKeywords(TypedDict, total=False):
    """The keyword form of :class:`DescriptorOptions` that the descriptor functions take
    (``spectrum`` is called ``spectrum_bins`` there); defaults and rules are the class's."""

    methods: Sequence[str]
    percentiles: Sequence[float]
    spectrum_bins: Mapping[str, object]
    flat_tolerance: float
    directions: bool
    alignment_angle_degrees: float


#: The :class:`DescriptorOptions` field of each keyword that is named differently.
_KEYWORD_FIELDS = {"spectrum_bins": "spectrum"}


def descriptor_options(
    options: DescriptorOptions | None, keywords: Mapping[str, Any], *, function: str
) -> DescriptorOptions:
    """Return the options of a descriptor function's call: ``options`` as given, or the
    keywords (:class:`DescriptorKeywords`, missing ones default) checked by the rules of
    :class:`DescriptorOptions`.

    Raises
    ------
    TypeError
        A keyword that is no option, or ``options`` and keywords together (as Python
        words it, naming ``function``).
    ConfigError
        A value the configuration refuses too (naming ``<descriptor options>`` and the key).
    """
    unknown = [name for name in keywords if name not in DescriptorKeywords.__annotations__]
    if unknown:
        raise TypeError(f"{function}() got an unexpected keyword argument {unknown[0]!r}")
    if options is None:
        values = {_KEYWORD_FIELDS.get(name, name): value for name, value in keywords.items()}
        return DescriptorOptions.from_mapping(values, where="<descriptor options>")
    if keywords:
        raise TypeError(
            f"{function}() takes options= or the option keywords, not both; got options= and "
            f"{', '.join(sorted(keywords))}"
        )
    if not isinstance(options, DescriptorOptions):
        raise TypeError(f"{function}() options= must be a DescriptorOptions; got {shown(options)}")
    return options


def _engine_method(field: str) -> str:
    """Return the engine method that outputs ``field`` (its names are ``<quantity>_<method>``)."""
    method = field.split("_", 1)[1]
    if method not in ENGINE_METHODS:
        raise AssertionError(f"descriptor field {field!r} has no engine method (a lesioncurv bug)")
    return method


def engine_methods(options: DescriptorOptions) -> list[str]:
    """Return the :func:`~lesioncurv.curvatures` methods whose fields the descriptors read.

    Each descriptor method's fields (its own H, G, k1, k2 and the G its k1, k2
    pair with: ``G_vertex`` for the mean-curvature methods, see
    :data:`~lesioncurv.descriptors.METHODS`) name the engine method; the
    slice-axis alignment needs ``principal_direction`` (method ``direction``).
    """
    wanted = set()
    for name in options.methods:
        method = METHODS[name]
        for field in (method.H, method.G, method.k1, method.k2, method.paired_G):
            if field is not None:
                wanted.add(_engine_method(field))
    if options.directions:
        wanted.add("direction")
    return sorted(wanted)
