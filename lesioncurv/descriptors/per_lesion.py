"""All curvature descriptors of one lesion as one flat row with stable columns.

The curvature engine returns per-vertex arrays (``H_triangular``,
``G_vertex``, ...). This module turns them into a ``dict[str, float]`` whose
keys depend only on the configuration (methods, percentiles, spectrum bins,
prefix), never on the data, so every lesion of a cohort has the same columns.
:func:`curvature_descriptor_names` lists them without computing anything, and
:func:`describe_curvature_columns` adds the unit and meaning of each.

Column scheme (``{p}`` the prefix, ``{m}`` a method, ``{q}`` a quantity):

- ``{p}n_vertices``, ``{p}vertex_area_total`` (mm²), ``{p}normalisation_radius``
  (the R_eq used, mm), ``{p}gauss_bonnet_2pi_chi`` (2πχ, beside every
  ``{m}_G_integral``);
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
  (for the shape index ``{m}_shape_index_spectrum_…``);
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
``normalisation_radius`` is not a positive finite number. A NaN is thus
always explained by a count beside it, and ``n_nan_descriptors`` totals them.
Arrays of the wrong shape raise :class:`lesioncurv.errors.MeshError`; a
configuration naming an unknown method or quantity, or fields missing for a
selected method, raises :class:`lesioncurv.errors.ConfigError`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lesioncurv.curvature.derived import (
    curvedness,
    kappa_gaussian,
    principal_curvatures,
    shape_index,
)
from lesioncurv.descriptors.classes import (
    DEFAULT_FLAT_TOLERANCE,
    GAUSSIAN_SIGN_CLASSES,
    SHAPE_INDEX_CLASSES,
    gaussian_sign_fractions,
    shape_index_fractions,
)
from lesioncurv.descriptors.directions import (
    DEFAULT_ALIGNMENT_ANGLE_DEGREES,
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
    DEFAULT_PERCENTILES,
    area_weighted_statistics,
    percentile_label,
)
from lesioncurv.errors import ConfigError, MeshError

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
    """A per-vertex curvature quantity: unit, power of R_eq that normalises it, meaning."""

    name: str
    unit: str
    size_power: int
    meaning: str


#: Every quantity a method can report, in column order.
QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity("H", "1/mm", 1, "mean curvature (sphere: +1/R)"),
        Quantity("G", "1/mm²", 2, "Gaussian curvature (sphere: +1/R²)"),
        Quantity("kappa_G", "1/mm", 1, "sign(G)·sqrt(|G|), Gaussian curvature on a 1/mm scale"),
        Quantity("k1", "1/mm", 1, "larger principal curvature"),
        Quantity("k2", "1/mm", 1, "smaller principal curvature"),
        Quantity("shape_index", "1", 0, "Koenderink's shape index (2/π)·atan((k1+k2)/(k1−k2))"),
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


class Column(NamedTuple):
    """Name, unit and meaning of one descriptor column."""

    name: str
    unit: str
    meaning: str


@dataclass(frozen=True)
class _Options:
    methods: tuple[str, ...]
    percentiles: tuple[float, ...]
    spectrum_bins: dict[str, SpectrumBins]
    flat_tolerance: float
    directions: bool
    alignment_angle_degrees: float
    prefix: str


def _as_bins(quantity: str, bins: object) -> SpectrumBins:
    if isinstance(bins, SpectrumBins):
        result = bins
    elif isinstance(bins, Mapping):
        unknown = set(bins) - {"absolute", "normalised"}
        if unknown:
            raise ConfigError(
                f"spectrum_bins[{quantity!r}]: unknown keys {sorted(unknown)}; "
                "expected 'absolute' and/or 'normalised'"
            )
        try:
            result = SpectrumBins(
                absolute=tuple(bins.get("absolute", ())),
                normalised=tuple(bins.get("normalised", ())),
            )
        except (TypeError, ValueError) as error:
            raise ConfigError(f"spectrum_bins[{quantity!r}]: {error}") from error
    else:
        raise ConfigError(
            f"spectrum_bins[{quantity!r}] must be SpectrumBins or a mapping, got {bins!r}"
        )
    if QUANTITIES[quantity].size_power == 0 and result.normalised:
        raise ConfigError(
            f"spectrum_bins[{quantity!r}]: {quantity} is dimensionless; give only 'absolute' edges"
        )
    return result


def _options(
    *,
    methods: Sequence[str],
    percentiles: Sequence[float],
    spectrum_bins: Mapping[str, object],
    flat_tolerance: float,
    directions: bool,
    alignment_angle_degrees: float,
    prefix: str,
) -> _Options:
    if isinstance(methods, str):
        raise ConfigError(f"methods must be a sequence of names, got the string {methods!r}")
    chosen = tuple(methods)
    unknown = [m for m in chosen if m not in METHODS]
    if unknown:
        raise ConfigError(f"unknown curvature methods {unknown}; known: {list(METHODS)}")
    if len(set(chosen)) != len(chosen):
        raise ConfigError(f"methods are repeated: {list(chosen)}")
    try:
        levels = tuple(float(q) for q in percentiles)
        labels = [percentile_label(q) for q in levels]
    except (TypeError, ValueError) as error:
        raise ConfigError(f"percentiles: {error}") from error
    if len(set(labels)) != len(labels):
        raise ConfigError(f"percentiles are repeated: {list(levels)}")
    unknown_q = [q for q in spectrum_bins if q not in QUANTITIES]
    if unknown_q:
        raise ConfigError(
            f"spectrum_bins: unknown quantities {unknown_q}; known: {list(QUANTITIES)}"
        )
    bins = {q: _as_bins(q, spectrum_bins[q]) for q in QUANTITIES if q in spectrum_bins}
    if not (np.isfinite(flat_tolerance) and flat_tolerance >= 0.0):
        raise ConfigError(f"flat_tolerance must be a non-negative number, got {flat_tolerance!r}")
    if not 0.0 <= alignment_angle_degrees <= 90.0:
        raise ConfigError(
            f"alignment_angle_degrees must lie in [0, 90], got {alignment_angle_degrees!r}"
        )
    return _Options(
        methods=chosen,
        percentiles=levels,
        spectrum_bins=bins,
        flat_tolerance=float(flat_tolerance),
        directions=bool(directions),
        alignment_angle_degrees=float(alignment_angle_degrees),
        prefix=str(prefix),
    )


# ---------------------------------------------------------------------------
# Column plan (names, units, meanings) — shared by the names and the values.
# ---------------------------------------------------------------------------

_MOMENT_MEANINGS = {
    "mean": "area-weighted mean",
    "sd": "area-weighted standard deviation (population)",
    "skewness": "area-weighted skewness m3/m2^1.5 (0 for a point mass)",
    "kurtosis": "area-weighted EXCESS kurtosis m4/m2² − 3 (0 for a normal or a point mass)",
}


def _norm_factor_text(quantity: Quantity) -> str:
    return "× R_eq²" if quantity.size_power == 2 else "× R_eq"


def _spectrum_axes(quantity: Quantity, bins: SpectrumBins) -> list[tuple[str, tuple[float, ...]]]:
    if quantity.size_power == 0:
        return [("", bins.absolute)] if bins.absolute else []
    axes = []
    if bins.absolute:
        axes.append(("abs_", bins.absolute))
    if bins.normalised:
        axes.append(("norm_", bins.normalised))
    return axes


def _method_columns(method: CurvatureMethod, o: _Options) -> list[Column]:
    p = o.prefix + method.name + "_"
    cols: list[Column] = []
    for qname in method.quantities:
        q = QUANTITIES[qname]
        what = f"{q.meaning}, {method.name}"
        for key in ("mean", "sd", "skewness", "kurtosis"):
            cols.append(
                Column(
                    f"{p}{qname}_{key}",
                    "1" if key in ("skewness", "kurtosis") else q.unit,
                    f"{_MOMENT_MEANINGS[key]} of {what}",
                )
            )
        for level in o.percentiles:
            cols.append(
                Column(
                    f"{p}{qname}_{percentile_label(level)}",
                    q.unit,
                    f"area-weighted {level:g}th percentile of {what}",
                )
            )
        if q.size_power:
            factor = _norm_factor_text(q)
            for key in ("mean", "sd"):
                cols.append(
                    Column(
                        f"{p}{qname}_norm_{key}",
                        "1",
                        f"{_MOMENT_MEANINGS[key]} of {qname} {factor}, {method.name}",
                    )
                )
            for level in o.percentiles:
                cols.append(
                    Column(
                        f"{p}{qname}_norm_{percentile_label(level)}",
                        "1",
                        f"area-weighted {level:g}th percentile of {qname} {factor}, {method.name}",
                    )
                )
        cols.append(
            Column(
                f"{p}{qname}_n_nonfinite",
                "1",
                f"vertices whose {qname} ({method.name}) or area is NaN/inf, excluded",
            )
        )
    if method.H is not None:
        cols += [
            Column(f"{p}H_integral", "mm", f"∫H dA, {method.name} (sphere: 4πR)"),
            Column(f"{p}H_integral_norm", "1", f"∫H dA / R_eq, {method.name} (sphere: 4π)"),
            Column(f"{p}H_abs_integral", "mm", f"∫|H| dA, {method.name}"),
            Column(f"{p}H_abs_integral_norm", "1", f"∫|H| dA / R_eq, {method.name}"),
        ]
    if method.G is not None:
        cols += [
            Column(
                f"{p}G_integral", "1", f"∫G dA, {method.name} (Gauss–Bonnet: gauss_bonnet_2pi_chi)"
            ),
            Column(
                f"{p}intrinsic_curvature_index",
                "1",
                f"Σ_(G>0) A·G / 4π, {method.name} (FreeSurfer ICI; sphere: 1)",
            ),
        ]
    if method.k1 is not None:
        cols += [
            Column(f"{p}bending_energy", "1", f"∫(k1² + k2²) dA, {method.name} (sphere: 8π)"),
            Column(
                f"{p}folding_index",
                "1",
                f"Σ A·|k_major|(|k_major| − |k_minor|) / 4π, {method.name} "
                "(FreeSurfer FI; sphere: 0)",
            ),
        ]
        bounds = ["−1", "−5/8", "−3/8", "−1/8", "1/8", "3/8", "5/8", "1"]
        for i, name in enumerate(SHAPE_INDEX_CLASSES):
            left = "[" if i < 3 or name == "saddle" else "("
            right = ")" if i < 3 else "]"
            cols.append(
                Column(
                    f"{p}class_{name}_fraction",
                    "1",
                    f"area fraction with shape index in {left}{bounds[i]}, "
                    f"{bounds[i + 1]}{right} ({name}), {method.name}",
                )
            )
    if method.G is not None:
        tol = f"{o.flat_tolerance:g}"
        sign_meaning = {
            "elliptic": f"kappa_G·R_eq ≥ {tol}",
            "hyperbolic": f"kappa_G·R_eq ≤ −{tol}",
            "flat": f"|kappa_G|·R_eq < {tol}",
        }
        for name in GAUSSIAN_SIGN_CLASSES:
            cols.append(
                Column(
                    f"{p}class_{name}_fraction",
                    "1",
                    f"area fraction with {sign_meaning[name]} ({name}), {method.name}",
                )
            )
    for qname in method.quantities:
        if qname not in o.spectrum_bins:
            continue
        q = QUANTITIES[qname]
        for axis, edges in _spectrum_axes(q, o.spectrum_bins[qname]):
            if axis == "norm_":
                axis_text = f"{qname} {_norm_factor_text(q)}"
            else:
                axis_text = f"{qname} in {q.unit}" if q.unit != "1" else qname
            for label, interval in zip(bin_labels(edges), bin_intervals(edges), strict=True):
                cols.append(
                    Column(
                        f"{p}{qname}_spectrum_{axis}{label}",
                        "1",
                        f"area fraction with {axis_text}: {interval}, {method.name}",
                    )
                )
    return cols


def _plan(o: _Options) -> list[Column]:
    p = o.prefix
    cols = [
        Column(f"{p}n_vertices", "1", "number of mesh vertices given to the descriptors"),
        Column(f"{p}vertex_area_total", "mm²", "sum of the per-vertex areas (the weights)"),
        Column(
            f"{p}normalisation_radius",
            "mm",
            "R_eq used for the size-normalised (norm) columns; NaN/≤0 makes them NaN",
        ),
        Column(
            f"{p}gauss_bonnet_2pi_chi",
            "1",
            "2π·χ of the mesh, what every ∫G dA should equal on a closed surface",
        ),
    ]
    for name in o.methods:
        cols += _method_columns(METHODS[name], o)
    if o.directions:
        angle = f"{o.alignment_angle_degrees:g}"
        cols += [
            Column(
                f"{p}principal_direction_slice_mean_abs_cos",
                "1",
                "area-weighted mean |v·e_slice| of the principal direction v "
                "(isotropic: 0.5; terraces: → 1)",
            ),
            Column(
                f"{p}principal_direction_slice_aligned_fraction",
                "1",
                f"area fraction whose principal direction is within {angle}° of the slice axis "
                "(isotropic: 1 − cos angle)",
            ),
            Column(
                f"{p}principal_direction_n_invalid",
                "1",
                "vertices whose principal direction is zero or non-finite, excluded",
            ),
        ]
    cols.append(Column(f"{p}n_nan_descriptors", "1", "number of NaN values in the other columns"))
    return cols


def describe_curvature_columns(
    *,
    methods: Sequence[str] = DEFAULT_METHODS,
    percentiles: Sequence[float] = DEFAULT_PERCENTILES,
    spectrum_bins: Mapping[str, object] = DEFAULT_SPECTRUM_BINS,
    flat_tolerance: float = DEFAULT_FLAT_TOLERANCE,
    directions: bool = True,
    alignment_angle_degrees: float = DEFAULT_ALIGNMENT_ANGLE_DEGREES,
    prefix: str = "",
) -> list[Column]:
    """Return ``(name, unit, meaning)`` of every column of :func:`curvature_descriptors`.

    Takes the same configuration keywords as :func:`curvature_descriptors`;
    computes nothing.
    """
    return _plan(
        _options(
            methods=methods,
            percentiles=percentiles,
            spectrum_bins=spectrum_bins,
            flat_tolerance=flat_tolerance,
            directions=directions,
            alignment_angle_degrees=alignment_angle_degrees,
            prefix=prefix,
        )
    )


def curvature_descriptor_names(
    *,
    methods: Sequence[str] = DEFAULT_METHODS,
    percentiles: Sequence[float] = DEFAULT_PERCENTILES,
    spectrum_bins: Mapping[str, object] = DEFAULT_SPECTRUM_BINS,
    flat_tolerance: float = DEFAULT_FLAT_TOLERANCE,
    directions: bool = True,
    alignment_angle_degrees: float = DEFAULT_ALIGNMENT_ANGLE_DEGREES,
    prefix: str = "",
) -> list[str]:
    """Return the ordered column names of :func:`curvature_descriptors` for a configuration.

    For the CSV header and ``docs/features.md``; computes nothing. The names
    depend only on the arguments, which are those of
    :func:`curvature_descriptors` (without the data).
    """
    return [
        column.name
        for column in describe_curvature_columns(
            methods=methods,
            percentiles=percentiles,
            spectrum_bins=spectrum_bins,
            flat_tolerance=flat_tolerance,
            directions=directions,
            alignment_angle_degrees=alignment_angle_degrees,
            prefix=prefix,
        )
    ]


# ---------------------------------------------------------------------------
# Values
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
            values["shape_index"] = shape_index(k1, k2)
            values["curvedness"] = curvedness(k1, k2)
    return values


def _method_values(
    method: CurvatureMethod,
    quantities: dict[str, np.ndarray],
    area: np.ndarray,
    r_eq: float,
    o: _Options,
) -> dict[str, float]:
    p = o.prefix + method.name + "_"
    out: dict[str, float] = {}
    size_ok = bool(np.isfinite(r_eq) and r_eq > 0.0)
    for qname in method.quantities:
        q = QUANTITIES[qname]
        stats = area_weighted_statistics(quantities[qname], area, percentiles=o.percentiles)
        for key, value in stats.items():
            if key != "n_valid":
                out[f"{p}{qname}_{key}"] = value
        if q.size_power:
            # mean, sd and percentiles scale with a positive factor; no re-sorting needed.
            factor = r_eq**q.size_power if size_ok else np.nan
            for key in ["mean", "sd", *(percentile_label(level) for level in o.percentiles)]:
                out[f"{p}{qname}_norm_{key}"] = stats[key] * factor
    if method.H is not None:
        H = quantities["H"]
        for suffix, absolute in (("H_integral", False), ("H_abs_integral", True)):
            value = mean_curvature_integral(H, area, absolute=absolute)
            out[f"{p}{suffix}"] = value
            out[f"{p}{suffix}_norm"] = value / r_eq if size_ok else np.nan
    if method.G is not None:
        out[f"{p}G_integral"] = gaussian_curvature_integral(quantities["G"], area)
        out[f"{p}intrinsic_curvature_index"] = intrinsic_curvature_index(quantities["G"], area)
    if method.k1 is not None:
        k1, k2 = quantities["k1"], quantities["k2"]
        out[f"{p}bending_energy"] = bending_energy(k1, k2, area)
        out[f"{p}folding_index"] = folding_index(k1, k2, area)
        for name, value in shape_index_fractions(quantities["shape_index"], area).items():
            out[f"{p}class_{name}_fraction"] = value
    if method.G is not None:
        fractions = gaussian_sign_fractions(
            quantities["kappa_G"], area, r_eq=r_eq, tolerance=o.flat_tolerance
        )
        for name, value in fractions.items():
            out[f"{p}class_{name}_fraction"] = value
    for qname in method.quantities:
        if qname not in o.spectrum_bins:
            continue
        q = QUANTITIES[qname]
        for axis, edges in _spectrum_axes(q, o.spectrum_bins[qname]):
            if axis == "norm_":
                if size_ok:
                    scaled = quantities[qname] * r_eq**q.size_power
                    mass = area_histogram(scaled, area, edges=edges)
                else:
                    mass = np.full(len(edges) + 1, np.nan)
            else:
                mass = area_histogram(quantities[qname], area, edges=edges)
            for label, value in zip(bin_labels(edges), mass.tolist(), strict=True):
                out[f"{p}{qname}_spectrum_{axis}{label}"] = value
    return out


def curvature_descriptors(
    fields: Mapping[str, np.ndarray],
    vertex_area: np.ndarray,
    *,
    r_eq: float,
    euler_characteristic: int,
    slice_axis: np.ndarray | None = None,
    methods: Sequence[str] = DEFAULT_METHODS,
    percentiles: Sequence[float] = DEFAULT_PERCENTILES,
    spectrum_bins: Mapping[str, object] = DEFAULT_SPECTRUM_BINS,
    flat_tolerance: float = DEFAULT_FLAT_TOLERANCE,
    directions: bool = True,
    alignment_angle_degrees: float = DEFAULT_ALIGNMENT_ANGLE_DEGREES,
    prefix: str = "",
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
    methods : sequence of str, keyword-only
        Subset of :data:`METHODS`, in column order.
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
    """
    o = _options(
        methods=methods,
        percentiles=percentiles,
        spectrum_bins=spectrum_bins,
        flat_tolerance=flat_tolerance,
        directions=directions,
        alignment_angle_degrees=alignment_angle_degrees,
        prefix=prefix,
    )
    area = np.asarray(vertex_area, dtype=np.float64)
    if area.ndim != 1:
        raise MeshError(f"<array>: vertex_area must be 1-D, got shape {area.shape}")
    n = area.shape[0]
    r = float(r_eq)
    p = o.prefix
    values: dict[str, float] = {
        f"{p}n_vertices": float(n),
        f"{p}vertex_area_total": float(np.sum(area[np.isfinite(area)])),
        f"{p}normalisation_radius": r,
        f"{p}gauss_bonnet_2pi_chi": 2.0 * np.pi * float(euler_characteristic),
    }
    for name in o.methods:
        method = METHODS[name]
        quantities = _method_quantities(method, fields, n, r)
        values.update(_method_values(method, quantities, area, r, o))
    if o.directions:
        if slice_axis is None:
            raise ConfigError(
                "directions=True needs slice_axis (the lesion's k-axis direction in world "
                "coordinates); pass directions=False to leave the alignment columns out"
            )
        if "principal_direction" not in fields:
            raise ConfigError(
                "directions=True needs the per-vertex field 'principal_direction', which the "
                f"curvature fields do not hold (they hold {sorted(fields)})"
            )
        alignment = slice_axis_alignment(
            np.asarray(fields["principal_direction"], dtype=np.float64).reshape(-1, 3)
            if n
            else np.zeros((0, 3)),
            area,
            slice_axis=np.asarray(slice_axis, dtype=np.float64),
            angle_degrees=o.alignment_angle_degrees,
        )
        values[f"{p}principal_direction_slice_mean_abs_cos"] = alignment["mean_abs_cos"]
        values[f"{p}principal_direction_slice_aligned_fraction"] = alignment["aligned_fraction"]
        values[f"{p}principal_direction_n_invalid"] = alignment["n_invalid"]
    names = [column.name for column in _plan(o)]
    row = {name: float(values[name]) for name in names[:-1]}
    row[names[-1]] = float(sum(1 for v in row.values() if np.isnan(v)))
    if len(row) != len(values) + 1:
        raise AssertionError("descriptor columns and values disagree (a lesioncurv bug)")
    return row
