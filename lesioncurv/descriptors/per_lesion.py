"""All curvature descriptors of one lesion as one flat row with stable columns.

The curvature engine returns per-vertex arrays (``H_triangular``,
``G_vertex``, ...). This module turns them into a ``dict[str, float]`` whose
keys depend only on the configuration (methods, percentiles, spectrum bins,
prefix), never on the data, so every lesion of a cohort has the same columns.
:func:`curvature_descriptor_names` lists them without computing anything, and
:func:`describe_curvature_columns` adds the unit and meaning of each. All three
walk the same descriptor groups, each of which declares its columns beside the
code that computes their values, so names and values cannot disagree.

Column scheme (``{p}`` the prefix, ``{m}`` a method, ``{q}`` a quantity):

- ``{p}n_vertices``, ``{p}vertex_area_total`` (mm², the surface's area),
  ``{p}gauss_bonnet_2pi_chi`` (2πχ, beside every ``{m}_G_integral``); the R_eq
  used for the ``norm`` columns is the caller's ``r_eq`` (a row's ``shape_r_eq``);
- per method and quantity: ``{p}{m}_{q}_{mean,sd,skewness,kurtosis,p05,…}``,
  the size-normalised ``{p}{m}_{q}_norm_{mean,sd,p05,…}`` (×R_eq, ×R_eq² for
  G; skewness and kurtosis are scale-free so they have no ``norm`` twin; the
  shape index is dimensionless and has none at all) and
  ``{p}{m}_{q}_n_nonfinite``;
- per method: integrals ``{m}_H_integral`` (mm), ``{m}_H_integral_norm``
  (÷R_eq), ``{m}_H_abs_integral``, ``{m}_H_abs_integral_norm``,
  ``{m}_G_integral``, ``{m}_intrinsic_curvature_index``,
  ``{m}_bending_energy``, ``{m}_folding_index``;
- per method: ``{m}_class_{cup,…,cap}_fraction`` (shape index) and
  ``{m}_class_{elliptic,hyperbolic,flat}_fraction`` (sign of G);
- per method and configured quantity: spectra
  ``{m}_{q}_spectrum_abs_{under,000,…,over}`` and ``…_spectrum_norm_…``
  (for the shape index ``{m}_shape_index_spectrum_…``, without ``under`` and
  ``over`` when its bins span its whole range [−1, 1]: they could only be 0);
- ``{p}principal_direction_slice_mean_abs_cos``,
  ``{p}principal_direction_slice_aligned_fraction``,
  ``{p}principal_direction_n_invalid``;
- last, ``{p}n_nan_descriptors``: how many values of this row are NaN.

Methods and their quantities (the engine's field names in brackets):

- ``triangular`` — H, G, kappa_G, k1, k2, shape_index, curvedness
  (``H_triangular``, ``G_triangular``, ``k1_triangular``, ``k2_triangular``);
- ``laplace_beltrami``, ``concentrated``, ``barycentric`` — H, k1, k2,
  shape_index, curvedness (``H_<method>``, ``k1_<method>``, ``k2_<method>``;
  their k1, k2 pair the method's H with ``G_vertex``). Their G would be
  ``G_vertex``, reported once under ``vertex``;
- ``vertex`` — G, kappa_G (``G_vertex``).

When ``k1_<method>``/``k2_<method>`` are absent they are derived from the
method's H and G with :func:`lesioncurv.curvature.derived.principal_curvatures`.

Bad values
----------
Non-finite per-vertex values are excluded and counted in
``{m}_{q}_n_nonfinite`` (see :mod:`lesioncurv.descriptors.statistics`); an
empty mesh or zero total area gives NaN statistics with ``n_vertices`` or
``vertex_area_total`` showing why; ``norm`` columns are NaN exactly when
``r_eq`` (``shape_r_eq``) is not a positive finite number. A NaN is thus
always explained by a count beside it, and ``n_nan_descriptors`` totals them.
Arrays of the wrong shape raise :class:`lesioncurv.errors.MeshError`; a
configuration naming an unknown method or quantity, or fields missing for a
selected method, raises :class:`lesioncurv.errors.ConfigError`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from itertools import chain
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lesioncurv.curvature.derived import (
    curvedness,
    kappa_gaussian,
    principal_curvatures,
    shape_index,
)
from lesioncurv.descriptors.classes import (
    GAUSSIAN_SIGN_CLASSES,
    SHAPE_INDEX_CLASSES,
    gaussian_sign_fractions,
    shape_index_fractions,
)
from lesioncurv.descriptors.columns import Column
from lesioncurv.descriptors.directions import (
    slice_axis_alignment,
)
from lesioncurv.descriptors.integrals import (
    bending_energy,
    folding_index,
    gaussian_curvature_integral,
    intrinsic_curvature_index,
    mean_curvature_integral,
)
from lesioncurv.descriptors.spectrum import (
    SpectrumBins,
    area_histogram,
    bin_intervals,
    bin_labels,
)
from lesioncurv.descriptors.statistics import (
    area_weighted_statistics,
    percentile_label,
)
from lesioncurv.errors import ConfigError, MeshError

if TYPE_CHECKING:
    from typing_extensions import Unpack

    from lesioncurv.descriptors.options import DescriptorKeywords, DescriptorOptions

__all__ = [
    "DEFAULT_METHODS",
    "DEFAULT_SPECTRUM_BINS",
    "METHODS",
    "QUANTITIES",
    "Column",
    "CurvatureMethod",
    "Quantity",
    "curvature_descriptor_names",
    "curvature_descriptors",
    "describe_curvature_columns",
]


class Quantity(NamedTuple):
    """A per-vertex curvature quantity: unit, power of R_eq that normalises it, meaning.

    ``bounds`` is the range every value lies in when the quantity is bounded
    (the shape index: [−1, 1]); a spectrum spanning it has no under/overflow.
    """

    name: str
    unit: str
    size_power: int
    meaning: str
    bounds: tuple[float, float] | None = None


#: Every quantity a method can report, in column order.
QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity("H", "1/mm", 1, "mean curvature (sphere: +1/R)"),
        Quantity("G", "1/mm²", 2, "Gaussian curvature (sphere: +1/R²)"),
        Quantity("kappa_G", "1/mm", 1, "sign(G)·sqrt(|G|), Gaussian curvature on a 1/mm scale"),
        Quantity("k1", "1/mm", 1, "larger principal curvature"),
        Quantity("k2", "1/mm", 1, "smaller principal curvature"),
        Quantity(
            "shape_index",
            "1",
            0,
            "Koenderink's shape index (2/π)·atan((k1+k2)/(k1−k2))",
            bounds=(-1.0, 1.0),
        ),
        Quantity("curvedness", "1/mm", 1, "Koenderink's curvedness sqrt((k1²+k2²)/2)"),
    )
}


@dataclass(frozen=True)
class CurvatureMethod:
    """Which engine fields one method reads.

    Attributes
    ----------
    name : str
        Column prefix of the method.
    H, G : str or None
        Field of the method's own mean / Gaussian curvature (None: it has none).
    k1, k2 : str or None
        Fields of its principal curvatures (derived from ``H`` and
        ``paired_G`` when absent from the fields).
    paired_G : str or None
        Gaussian curvature paired with ``H`` for k1, k2 (the method's own G
        when it has one).
    description : str
        One line for the documentation.
    """

    name: str
    H: str | None
    G: str | None
    k1: str | None
    k2: str | None
    paired_G: str | None
    description: str

    @property
    def quantities(self) -> tuple[str, ...]:
        """Quantities reported for this method, in column order."""
        has_k = self.k1 is not None
        wanted = {
            "H": self.H is not None,
            "G": self.G is not None,
            "kappa_G": self.G is not None,
            "k1": has_k,
            "k2": has_k,
            "shape_index": has_k,
            "curvedness": has_k,
        }
        return tuple(q for q in QUANTITIES if wanted[q])


def _mean_method(name: str, title: str) -> CurvatureMethod:
    return CurvatureMethod(
        name=name,
        H=f"H_{name}",
        G=None,
        k1=f"k1_{name}",
        k2=f"k2_{name}",
        paired_G="G_vertex",
        description=f"{title} mean curvature; k1, k2 pair it with the vertex (angle-deficit) G",
    )


#: The curvature methods, keyed by column prefix.
METHODS: dict[str, CurvatureMethod] = {
    "triangular": CurvatureMethod(
        name="triangular",
        H="H_triangular",
        G="G_triangular",
        k1="k1_triangular",
        k2="k2_triangular",
        paired_G="G_triangular",
        description="triangular curvature of Nevalainen et al. 2017 (mean and Gaussian)",
    ),
    "laplace_beltrami": _mean_method("laplace_beltrami", "Laplace–Beltrami (Meyer et al. 2003)"),
    "concentrated": _mean_method("concentrated", "concentrated (dihedral-angle)"),
    "barycentric": _mean_method("barycentric", "barycentric (Theisel et al. 2004)"),
    "vertex": CurvatureMethod(
        name="vertex",
        H=None,
        G="G_vertex",
        k1=None,
        k2=None,
        paired_G="G_vertex",
        description="vertex (angle-deficit) Gaussian curvature",
    ),
}

#: Methods reported by default, in column order.
DEFAULT_METHODS: tuple[str, ...] = tuple(METHODS)


def _edges(start: float, stop: float, count: int) -> tuple[float, ...]:
    return tuple(round(float(x), 10) for x in np.linspace(start, stop, count))


#: Default spectra: H and kappa_G on [−1, 1]/mm in steps of 0.1 and on
#: [−5, 5]·(1/R_eq) in steps of 0.5; the shape index on [−1, 1] in steps of 1/8.
DEFAULT_SPECTRUM_BINS: dict[str, SpectrumBins] = {
    "H": SpectrumBins(absolute=_edges(-1.0, 1.0, 21), normalised=_edges(-5.0, 5.0, 21)),
    "kappa_G": SpectrumBins(absolute=_edges(-1.0, 1.0, 21), normalised=_edges(-5.0, 5.0, 21)),
    "shape_index": SpectrumBins(absolute=_edges(-1.0, 1.0, 17)),
}


class _Plan(NamedTuple):
    """What one walk describes: the checked options and the prefix of its column names."""

    options: DescriptorOptions
    prefix: str


def _plan(
    options: DescriptorOptions | None, prefix: str, keywords: Mapping[str, Any], function: str
) -> _Plan:
    # The rules live in DescriptorOptions, shared with the configuration file
    # (imported here: that module reads this one's METHODS and QUANTITIES).
    from lesioncurv.descriptors.options import descriptor_options

    return _Plan(descriptor_options(options, keywords, function=function), str(prefix))


# ---------------------------------------------------------------------------
# Per-vertex quantities of one method
# ---------------------------------------------------------------------------


def _field(fields: Mapping[str, np.ndarray], key: str, n: int, method: str) -> np.ndarray:
    if key not in fields:
        raise ConfigError(
            f"method {method!r} needs the per-vertex field {key!r}, which the curvature "
            f"fields do not hold (they hold {sorted(fields)})"
        )
    array = np.asarray(fields[key], dtype=np.float64)
    if array.shape != (n,):
        raise MeshError(f"<array>: field {key!r} has shape {array.shape}, expected ({n},)")
    return array


#: Dimensionless curvature (kappa·R_eq, G·R_eq²) below which a value is zero.
#: Flat terraces of raw marching-cubes meshes give ±1e-18-sized rounding noise
#: where the exact value is 0; left alone, its sign scatters percentiles and
#: the shape index (undefined at a planar point) between ±1.
NUMERICAL_ZERO = 1e-9


def _snap_to_zero(values: np.ndarray, r_eq: float, size_power: int) -> np.ndarray:
    if not (np.isfinite(r_eq) and r_eq > 0.0):
        return values
    threshold = NUMERICAL_ZERO / r_eq**size_power
    return np.where(np.abs(values) < threshold, 0.0, values)


def _method_quantities(
    method: CurvatureMethod, fields: Mapping[str, np.ndarray], n: int, r_eq: float
) -> dict[str, np.ndarray]:
    values: dict[str, np.ndarray] = {}
    with np.errstate(invalid="ignore", over="ignore"):
        if method.H is not None:
            values["H"] = _snap_to_zero(_field(fields, method.H, n, method.name), r_eq, 1)
        if method.G is not None:
            values["G"] = _snap_to_zero(_field(fields, method.G, n, method.name), r_eq, 2)
            values["kappa_G"] = kappa_gaussian(values["G"])
        if method.k1 is not None and method.k2 is not None:
            if method.k1 in fields and method.k2 in fields:
                k1 = _snap_to_zero(_field(fields, method.k1, n, method.name), r_eq, 1)
                k2 = _snap_to_zero(_field(fields, method.k2, n, method.name), r_eq, 1)
            else:
                paired = values["G"] if method.G is not None else None
                if paired is None:
                    assert method.paired_G is not None
                    paired = _snap_to_zero(_field(fields, method.paired_G, n, method.name), r_eq, 2)
                k1, k2 = principal_curvatures(values["H"], paired)
            values["k1"], values["k2"] = k1, k2
            # Ordered so the index stays in [−1, 1] whatever the caller's fields (the
            # engine's k1 ≥ k2 already): the shape-index spectrum needs no under/overflow.
            values["shape_index"] = shape_index(np.maximum(k1, k2), np.minimum(k1, k2))
            values["curvedness"] = curvedness(k1, k2)
    return values


# ---------------------------------------------------------------------------
# The row: one walk over the descriptor groups. Each group yields its columns
# and, when given a lesion, each column's value beside it; without a lesion it
# computes nothing and the values are None. The column list and the values are
# thus the same walk and cannot disagree.
# ---------------------------------------------------------------------------

#: One column of the row and its value (None when only the columns are wanted).
_Entry = tuple[Column, float | None]


class _Lesion(NamedTuple):
    """What the values of the walk are computed from."""

    fields: Mapping[str, np.ndarray]
    area: np.ndarray
    r_eq: float
    euler_characteristic: int
    slice_axis: np.ndarray | None
    #: Per-vertex quantities of the method being walked (none outside a method).
    quantities: Mapping[str, np.ndarray] = MappingProxyType({})

    @property
    def size_ok(self) -> bool:
        """Whether R_eq is a positive finite number (else the ``norm`` columns are NaN)."""
        return bool(np.isfinite(self.r_eq) and self.r_eq > 0.0)

    def norm_factor(self, quantity: Quantity) -> float:
        """Return ``R_eq ** size_power`` of the quantity, NaN when R_eq is not usable."""
        return self.r_eq**quantity.size_power if self.size_ok else np.nan


def _pick(
    values: Mapping[str, float] | None, key: str, factor: float | None = None
) -> float | None:
    """Return ``values[key]`` (times ``factor``), or None when there are no values."""
    if values is None:
        return None
    return values[key] if factor is None else values[key] * factor


_MOMENT_MEANINGS = {
    "mean": "area-weighted mean",
    "sd": "area-weighted standard deviation (population)",
    "skewness": "area-weighted skewness m3/m2^1.5 (0 for a point mass)",
    "kurtosis": "area-weighted EXCESS kurtosis m4/m2² − 3 (0 for a normal or a point mass)",
}
_SCALE_FREE_MOMENTS = ("skewness", "kurtosis")


def _norm_factor_text(quantity: Quantity) -> str:
    return "× R_eq²" if quantity.size_power == 2 else "× R_eq"


def _moments(
    stem: str, quantity: Quantity, what: str, stats: Mapping[str, float] | None
) -> Iterator[_Entry]:
    for key, meaning in _MOMENT_MEANINGS.items():
        unit = "1" if key in _SCALE_FREE_MOMENTS else quantity.unit
        yield Column(f"{stem}_{key}", unit, f"{meaning} of {what}"), _pick(stats, key)


def _percentiles(
    stem: str,
    unit: str,
    what: str,
    levels: Sequence[float],
    stats: Mapping[str, float] | None,
    factor: float | None = None,
) -> Iterator[_Entry]:
    for level in levels:
        label = percentile_label(level)
        meaning = f"area-weighted {level:g}th percentile of {what}"
        yield Column(f"{stem}_{label}", unit, meaning), _pick(stats, label, factor)


def _normalised_twins(
    stem: str,
    quantity: Quantity,
    method: CurvatureMethod,
    levels: Sequence[float],
    stats: Mapping[str, float] | None,
    factor: float | None,
) -> Iterator[_Entry]:
    # mean, sd and percentiles scale with a positive factor (no re-sorting needed);
    # skewness and kurtosis are scale-free, and a dimensionless quantity has no twin.
    if not quantity.size_power:
        return
    what = f"{quantity.name} {_norm_factor_text(quantity)}, {method.name}"
    for key in ("mean", "sd"):
        meaning = f"{_MOMENT_MEANINGS[key]} of {what}"
        yield Column(f"{stem}_norm_{key}", "1", meaning), _pick(stats, key, factor)
    yield from _percentiles(f"{stem}_norm", "1", what, levels, stats, factor)


def _quantity_statistics(
    method: CurvatureMethod, name: str, o: _Plan, lesion: _Lesion | None
) -> Iterator[_Entry]:
    quantity = QUANTITIES[name]
    stem = f"{o.prefix}{method.name}_{name}"
    what = f"{quantity.meaning}, {method.name}"
    stats, factor = None, None
    if lesion is not None:
        stats = area_weighted_statistics(
            lesion.quantities[name], lesion.area, percentiles=o.options.percentiles
        )
        factor = lesion.norm_factor(quantity)
    yield from _moments(stem, quantity, what, stats)
    yield from _percentiles(stem, quantity.unit, what, o.options.percentiles, stats)
    yield from _normalised_twins(stem, quantity, method, o.options.percentiles, stats, factor)
    excluded = f"vertices whose {name} ({method.name}) or area is NaN/inf, excluded"
    yield Column(f"{stem}_n_nonfinite", "1", excluded), _pick(stats, "n_nonfinite")


def _integral(
    lesion: _Lesion | None, integrand: Callable[..., float], *quantities: str
) -> float | None:
    if lesion is None:
        return None
    return integrand(*(lesion.quantities[name] for name in quantities), lesion.area)


def _per_radius(value: float | None, lesion: _Lesion | None) -> float | None:
    if value is None or lesion is None:
        return None
    return value / lesion.r_eq if lesion.size_ok else np.nan


def _mean_curvature_integrals(p: str, m: str, lesion: _Lesion | None) -> Iterator[_Entry]:
    signed = _integral(lesion, mean_curvature_integral, "H")
    unsigned = _integral(lesion, partial(mean_curvature_integral, absolute=True), "H")
    yield Column(f"{p}H_integral", "mm", f"∫H dA, {m} (sphere: 4πR)"), signed
    yield (
        Column(f"{p}H_integral_norm", "1", f"∫H dA / R_eq, {m} (sphere: 4π)"),
        _per_radius(signed, lesion),
    )
    yield Column(f"{p}H_abs_integral", "mm", f"∫|H| dA, {m}"), unsigned
    yield (
        Column(f"{p}H_abs_integral_norm", "1", f"∫|H| dA / R_eq, {m}"),
        _per_radius(unsigned, lesion),
    )


def _integrals(method: CurvatureMethod, o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    p, m = f"{o.prefix}{method.name}_", method.name
    if method.H is not None:
        yield from _mean_curvature_integrals(p, m, lesion)
    if method.G is not None:
        yield (
            Column(f"{p}G_integral", "1", f"∫G dA, {m} (Gauss–Bonnet: gauss_bonnet_2pi_chi)"),
            _integral(lesion, gaussian_curvature_integral, "G"),
        )
        yield (
            Column(
                f"{p}intrinsic_curvature_index",
                "1",
                f"Σ_(G>0) A·G / 4π, {m} (FreeSurfer ICI; sphere: 1)",
            ),
            _integral(lesion, intrinsic_curvature_index, "G"),
        )
    if method.k1 is not None:
        yield (
            Column(f"{p}bending_energy", "1", f"∫(k1² + k2²) dA, {m} (sphere: 8π)"),
            _integral(lesion, bending_energy, "k1", "k2"),
        )
        yield (
            Column(
                f"{p}folding_index",
                "1",
                f"Σ A·|k_major|(|k_major| − |k_minor|) / 4π, {m} (FreeSurfer FI; sphere: 0)",
            ),
            _integral(lesion, folding_index, "k1", "k2"),
        )


#: Bounds of the shape-index classes as the column meanings write them.
_SHAPE_INDEX_BOUND_TEXT = ("−1", "−5/8", "−3/8", "−1/8", "1/8", "3/8", "5/8", "1")


def _shape_classes(method: CurvatureMethod, o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    if method.k1 is None:
        return
    fractions = None
    if lesion is not None:
        fractions = shape_index_fractions(lesion.quantities["shape_index"], lesion.area)
    bounds = _SHAPE_INDEX_BOUND_TEXT
    for i, name in enumerate(SHAPE_INDEX_CLASSES):
        left = "[" if i < 3 or name == "saddle" else "("
        right = ")" if i < 3 else "]"
        interval = f"{left}{bounds[i]}, {bounds[i + 1]}{right}"
        yield (
            Column(
                f"{o.prefix}{method.name}_class_{name}_fraction",
                "1",
                f"area fraction with shape index in {interval} ({name}), {method.name}",
            ),
            _pick(fractions, name),
        )


def _sign_classes(method: CurvatureMethod, o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    if method.G is None:
        return
    fractions = None
    if lesion is not None:
        fractions = gaussian_sign_fractions(
            lesion.quantities["kappa_G"],
            lesion.area,
            r_eq=lesion.r_eq,
            tolerance=o.options.flat_tolerance,
        )
    tol = f"{o.options.flat_tolerance:g}"
    sign_meaning = {
        "elliptic": f"kappa_G·R_eq ≥ {tol}",
        "hyperbolic": f"kappa_G·R_eq ≤ −{tol}",
        "flat": f"|kappa_G|·R_eq < {tol}",
    }
    for name in GAUSSIAN_SIGN_CLASSES:
        yield (
            Column(
                f"{o.prefix}{method.name}_class_{name}_fraction",
                "1",
                f"area fraction with {sign_meaning[name]} ({name}), {method.name}",
            ),
            _pick(fractions, name),
        )


def _spectrum_axes(quantity: Quantity, bins: SpectrumBins) -> list[tuple[str, tuple[float, ...]]]:
    if quantity.size_power == 0:
        return [("", bins.absolute)] if bins.absolute else []
    axes = []
    if bins.absolute:
        axes.append(("abs_", bins.absolute))
    if bins.normalised:
        axes.append(("norm_", bins.normalised))
    return axes


def _spectrum_mass(
    lesion: _Lesion, quantity: Quantity, axis: str, edges: tuple[float, ...]
) -> list[float]:
    values = lesion.quantities[quantity.name]
    if axis == "norm_":
        if not lesion.size_ok:
            return [np.nan] * (len(edges) + 1)
        values = values * lesion.norm_factor(quantity)
    return area_histogram(values, lesion.area, edges=edges).tolist()


def _spectrum(
    stem: str,
    method: CurvatureMethod,
    quantity: Quantity,
    axis: str,
    edges: tuple[float, ...],
    lesion: _Lesion | None,
) -> Iterator[_Entry]:
    if axis == "norm_":
        axis_text = f"{quantity.name} {_norm_factor_text(quantity)}"
    elif quantity.unit != "1":
        axis_text = f"{quantity.name} in {quantity.unit}"
    else:
        axis_text = quantity.name
    mass = None if lesion is None else _spectrum_mass(lesion, quantity, axis, edges)
    labelled = list(enumerate(zip(bin_labels(edges), bin_intervals(edges), strict=True)))
    bounds = quantity.bounds if axis != "norm_" else None
    if bounds is not None and edges[0] <= bounds[0] and edges[-1] >= bounds[1]:
        labelled = labelled[1:-1]  # no value can fall under or over the bins: always 0
    for i, (label, interval) in labelled:
        yield (
            Column(
                f"{stem}{axis}{label}",
                "1",
                f"area fraction with {axis_text}: {interval}, {method.name}",
            ),
            None if mass is None else mass[i],
        )


def _spectra(method: CurvatureMethod, o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    for name in method.quantities:
        if name not in o.options.spectrum:
            continue
        quantity = QUANTITIES[name]
        stem = f"{o.prefix}{method.name}_{name}_spectrum_"
        for axis, edges in _spectrum_axes(quantity, o.options.spectrum[name]):
            yield from _spectrum(stem, method, quantity, axis, edges, lesion)


def _header(o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    p = o.prefix
    yield (
        Column(f"{p}n_vertices", "1", "number of mesh vertices given to the descriptors"),
        None if lesion is None else float(lesion.area.shape[0]),
    )
    yield (
        Column(f"{p}vertex_area_total", "mm²", "sum of the per-vertex areas (the weights)"),
        None if lesion is None else float(np.sum(lesion.area[np.isfinite(lesion.area)])),
    )
    yield (
        Column(
            f"{p}gauss_bonnet_2pi_chi",
            "1",
            "2π·χ of the mesh, what every ∫G dA should equal on a closed surface",
        ),
        None if lesion is None else 2.0 * np.pi * float(lesion.euler_characteristic),
    )


def _alignment(o: _Plan, lesion: _Lesion) -> dict[str, float]:
    if lesion.slice_axis is None:
        raise ConfigError(
            "directions=True needs slice_axis (the lesion's k-axis direction in world "
            "coordinates); pass directions=False to leave the alignment columns out"
        )
    if "principal_direction" not in lesion.fields:
        raise ConfigError(
            "directions=True needs the per-vertex field 'principal_direction', which the "
            f"curvature fields do not hold (they hold {sorted(lesion.fields)})"
        )
    directions = np.zeros((0, 3))
    if lesion.area.shape[0]:
        directions = np.asarray(lesion.fields["principal_direction"], dtype=np.float64)
        directions = directions.reshape(-1, 3)
    return slice_axis_alignment(
        directions,
        lesion.area,
        slice_axis=np.asarray(lesion.slice_axis, dtype=np.float64),
        angle_degrees=o.options.alignment_angle_degrees,
    )


def _directions(o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    if not o.options.directions:
        return
    p, angle = o.prefix, o.options.alignment_angle_degrees
    alignment = None if lesion is None else _alignment(o, lesion)
    yield (
        Column(
            f"{p}principal_direction_slice_mean_abs_cos",
            "1",
            "area-weighted mean |v·e_slice| of the principal direction v "
            "(isotropic: 0.5; terraces: → 1)",
        ),
        _pick(alignment, "mean_abs_cos"),
    )
    yield (
        Column(
            f"{p}principal_direction_slice_aligned_fraction",
            "1",
            f"area fraction whose principal direction is within {angle:g}° of the slice axis "
            "(isotropic: 1 − cos angle)",
        ),
        _pick(alignment, "aligned_fraction"),
    )
    yield (
        Column(
            f"{p}principal_direction_n_invalid",
            "1",
            "vertices whose principal direction is zero or non-finite, excluded",
        ),
        _pick(alignment, "n_invalid"),
    )


def _method(method: CurvatureMethod, o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    if lesion is not None:
        n = lesion.area.shape[0]
        quantities = _method_quantities(method, lesion.fields, n, lesion.r_eq)
        lesion = lesion._replace(quantities=quantities)
    for name in method.quantities:
        yield from _quantity_statistics(method, name, o, lesion)
    yield from _integrals(method, o, lesion)
    yield from _shape_classes(method, o, lesion)
    yield from _sign_classes(method, o, lesion)
    yield from _spectra(method, o, lesion)


def _walk(o: _Plan, lesion: _Lesion | None) -> Iterator[_Entry]:
    """Yield every column of the row in order, with its float value when given a lesion."""
    groups = chain(
        _header(o, lesion),
        *(_method(METHODS[name], o, lesion) for name in o.options.methods),
        _directions(o, lesion),
    )
    n_nan = 0
    for column, value in groups:
        if value is not None:
            value = float(value)
            n_nan += math.isnan(value)
        yield column, value
    yield (
        Column(f"{o.prefix}n_nan_descriptors", "1", "number of NaN values in the other columns"),
        None if lesion is None else float(n_nan),
    )


# ---------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------


def describe_curvature_columns(
    *,
    options: DescriptorOptions | None = None,
    prefix: str = "",
    **keywords: Unpack[DescriptorKeywords],
) -> list[Column]:
    """Return ``(name, unit, meaning)`` of every column of :func:`curvature_descriptors`.

    Takes the same options (``options=`` or the keywords) and ``prefix`` as
    :func:`curvature_descriptors`; computes nothing.
    """
    plan = _plan(options, prefix, keywords, "describe_curvature_columns")
    return [column for column, _ in _walk(plan, None)]


def curvature_descriptor_names(
    *,
    options: DescriptorOptions | None = None,
    prefix: str = "",
    **keywords: Unpack[DescriptorKeywords],
) -> list[str]:
    """Return the ordered column names of :func:`curvature_descriptors` for a configuration.

    For the CSV header and ``docs/features.md``; computes nothing. The names
    depend only on the options and ``prefix``, which are those of
    :func:`curvature_descriptors` (without the data).
    """
    plan = _plan(options, prefix, keywords, "curvature_descriptor_names")
    return [column.name for column, _ in _walk(plan, None)]


def curvature_descriptors(
    fields: Mapping[str, np.ndarray],
    vertex_area: np.ndarray,
    *,
    r_eq: float,
    euler_characteristic: int,
    slice_axis: np.ndarray | None = None,
    options: DescriptorOptions | None = None,
    prefix: str = "",
    **keywords: Unpack[DescriptorKeywords],
) -> dict[str, float]:
    """Return every curvature descriptor of one lesion as a flat, ordered dict of floats.

    Parameters
    ----------
    fields : mapping of str to ndarray
        Per-vertex arrays from the curvature engine (``H_triangular``,
        ``G_vertex``, ``principal_direction``, ...; see the module docstring
        for which method reads which). Extra keys are ignored.
    vertex_area : ndarray, shape (n,)
        Per-vertex area weights in mm² (``A_p/3``).
    r_eq : float, keyword-only
        Equivalent-sphere radius (mm) for the size-normalised columns, the
        shape-feature ``r_eq``.
    euler_characteristic : int, keyword-only
        χ of the mesh; ``2πχ`` is reported beside the ∫G dA columns.
    slice_axis : ndarray, shape (3,), optional, keyword-only
        World direction of the lesion's slice (k) axis, e.g.
        :func:`lesioncurv.descriptors.slice_axis_from_affine` of
        ``Surface.region_affine``. Required when ``directions`` is true.
    options : DescriptorOptions, optional, keyword-only
        Every option below at once (e.g. a configuration's ``descriptors``);
        not together with them.
    methods : sequence of str, keyword-only
        Subset of :data:`METHODS`, in column order (default
        :data:`DEFAULT_METHODS`).
    percentiles : sequence of float, keyword-only
        Percentile levels in [0, 100].
    spectrum_bins : mapping, keyword-only
        Quantity name → :class:`SpectrumBins` (or a mapping with
        ``absolute``/``normalised`` edge lists).
    flat_tolerance : float, keyword-only
        ``|kappa_G|·R_eq`` below which a point is flat.
    directions : bool, keyword-only
        Report the slice-axis alignment of ``fields["principal_direction"]``.
    alignment_angle_degrees : float, keyword-only
        Angle to the slice axis under which a direction counts as aligned.
    prefix : str, keyword-only
        Prepended to every column name.

    Returns
    -------
    dict
        Keys exactly :func:`curvature_descriptor_names` of the same
        configuration, in that order; values are floats (counts too).

    Notes
    -----
    The options' defaults and rules are those of :class:`DescriptorOptions`,
    the configuration's; :class:`DescriptorKeywords` is their keyword form.
    """
    o = _plan(options, prefix, keywords, "curvature_descriptors")
    area = np.asarray(vertex_area, dtype=np.float64)
    if area.ndim != 1:
        raise MeshError(f"<array>: vertex_area must be 1-D, got shape {area.shape}")
    lesion = _Lesion(
        fields=fields,
        area=area,
        r_eq=float(r_eq),
        euler_characteristic=euler_characteristic,
        slice_axis=slice_axis,
    )
    row: dict[str, float] = {}
    for column, value in _walk(o, lesion):
        assert value is not None  # the walk computes every value when given a lesion
        row[column.name] = value
    return row
