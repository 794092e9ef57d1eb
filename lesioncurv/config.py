"""Extraction configuration: defaults, loading from YAML/JSON/dict, validation.

A configuration is a plain nested ``dict`` (so it prints as YAML and travels to
worker processes unchanged). :func:`load_config` merges the user's keys over
:data:`DEFAULT_CONFIG` and rejects unknown keys and bad values with a
:class:`~lesioncurv.errors.ConfigError` that names them by their dotted path
(``spectrum.bins``) and the file they came from.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lesioncurv.descriptors import (
    DEFAULT_ALIGNMENT_ANGLE_DEGREES,
    DEFAULT_FLAT_TOLERANCE,
    DEFAULT_SPECTRUM_BINS,
    METHODS,
    QUANTITIES,
    SpectrumBins,
)
from lesioncurv.errors import ConfigError
from lesioncurv.surface import DEFAULT_SURFACE_MODE, SURFACE_MODES

__all__ = [
    "CURVATURE_METHODS",
    "DEFAULT_CONFIG",
    "config_to_yaml",
    "load_config",
]

#: Curvature method families a row can describe (SPEC.md, "The six curvature
#: methods"; the triangular family holds both the paper's H and G).
CURVATURE_METHODS: tuple[str, ...] = tuple(METHODS)
NORMAL_OPTIONS = ("tip", "angle", "area", "max")
WEIGHTING_OPTIONS = ("paper", "area")
COMPONENT_OPTIONS = ("merge", "split")

DEFAULT_CONFIG: dict[str, Any] = {
    # None: every nonzero label of the mask, each its own lesion (or lesions).
    "labels": None,
    # "merge": one row per label; "split": one row per connected component.
    "components": "merge",
    # One entry per surface the row describes; more than one gives multi-scale
    # rows whose descriptor columns are prefixed by each surface's name.
    "surfaces": [{"name": DEFAULT_SURFACE_MODE, "mode": DEFAULT_SURFACE_MODE}],
    "normals": "tip",
    # "area" (φ'·A_t) wins the anisotropic-phantom benchmark and the irregular-mesh
    # torus experiment, and classifies as well as "paper" (docs/surfaces.md, "The default").
    "weighting": "area",
    "normal_iterations": 1,
    "methods": list(CURVATURE_METHODS),
    "percentiles": [5, 25, 50, 75, 95],
    # Fixed bin edges per quantity, so every row has the same columns. Each axis
    # is either an explicit increasing edge list or {range: [low, high], bins: n}.
    # Absolute axes are in the quantity's unit (1/mm; kappa_G for G), normalised
    # axes are kappa·R_eq (dimensionless, 1 on a sphere).
    "spectrum": {
        quantity: {
            axis: [float(edge) for edge in getattr(bins, axis)]
            for axis in ("absolute", "normalised")
            if getattr(bins, axis)
        }
        for quantity, bins in DEFAULT_SPECTRUM_BINS.items()
    },
    # |kappa_G|·R_eq below this counts as flat (dimensionless).
    "flat_tolerance": DEFAULT_FLAT_TOLERANCE,
    # Slice-axis alignment of the principal direction, a voxel-anisotropy probe.
    "directions": True,
    "alignment_angle_degrees": DEFAULT_ALIGNMENT_ANGLE_DEGREES,
}


def _fail(where: str, key: str, problem: str) -> ConfigError:
    return ConfigError(f"{where}: '{key}' {problem}")


def _check_choice(value: Any, choices: tuple[str, ...], where: str, key: str) -> str:
    if not isinstance(value, str) or value not in choices:
        raise _fail(where, key, f"must be one of {', '.join(choices)}; got {value!r}")
    return value


def _check_int(value: Any, where: str, key: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _fail(where, key, f"must be an integer ≥ {minimum}; got {value!r}")
    return value


def _check_number(value: Any, where: str, key: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(where, key, f"must be a finite number; got {value!r}")
    if positive and value <= 0:
        raise _fail(where, key, f"must be > 0; got {value!r}")
    return float(value)


def _check_range(value: Any, where: str, key: str) -> list[float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise _fail(where, key, f"must be a list [low, high]; got {value!r}")
    low = _check_number(value[0], where, key)
    high = _check_number(value[1], where, key)
    if not low < high:
        raise _fail(where, key, f"needs low < high; got {value!r}")
    return [low, high]


def _check_labels(value: Any, where: str) -> list[int] | None:
    if value is None:
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list | tuple) or not value:
        raise _fail(
            where, "labels", f"must be null, an integer or a list of integers; got {value!r}"
        )
    return [_check_int(v, where, "labels", minimum=1) for v in value]


def _check_methods(value: Any, where: str) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list | tuple) or not value:
        raise _fail(where, "methods", f"must be a non-empty list; got {value!r}")
    methods = [_check_choice(v, CURVATURE_METHODS, where, "methods") for v in value]
    if len(set(methods)) != len(methods):
        raise _fail(where, "methods", f"lists a method twice: {methods!r}")
    return methods


def _check_percentiles(value: Any, where: str) -> list[float]:
    if not isinstance(value, list | tuple) or not value:
        raise _fail(where, "percentiles", f"must be a non-empty list; got {value!r}")
    result = [_check_number(v, where, "percentiles") for v in value]
    if any(not 0 <= p <= 100 for p in result) or sorted(set(result)) != result:
        raise _fail(where, "percentiles", f"must be increasing values in [0, 100]; got {value!r}")
    return [int(p) if float(p).is_integer() else p for p in result]


def _check_surfaces(value: Any, where: str) -> list[dict[str, Any]]:
    if isinstance(value, str | Mapping):
        value = [value]
    if not isinstance(value, list | tuple) or not value:
        raise _fail(where, "surfaces", f"must be a non-empty list; got {value!r}")
    surfaces: list[dict[str, Any]] = []
    for entry in value:
        if isinstance(entry, str):
            entry = {"mode": entry}
        if not isinstance(entry, Mapping):
            raise _fail(
                where, "surfaces", f"entries must be a mode name or a mapping; got {entry!r}"
            )
        unknown = sorted(set(entry) - {"name", "mode", "options"})
        if unknown:
            raise _fail(where, "surfaces", f"entry has unknown keys {unknown}")
        mode = _check_choice(entry.get("mode"), tuple(SURFACE_MODES), where, "surfaces.mode")
        name = entry.get("name", mode)
        if not isinstance(name, str) or not name.isidentifier():
            raise _fail(where, "surfaces.name", f"must be an identifier-like name; got {name!r}")
        options = entry.get("options", {})
        if not isinstance(options, Mapping):
            raise _fail(where, "surfaces.options", f"must be a mapping; got {options!r}")
        # Checked here, not at extraction, so a typo fails the run at once
        # instead of turning every case of a batch into an error row.
        allowed = SURFACE_MODES[mode].defaults
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise _fail(
                where,
                f"surfaces.{name}.options",
                f"has unknown keys {unknown}; mode {mode!r} takes {sorted(allowed)}",
            )
        checked = {
            key: _check_number(value, where, f"surfaces.{name}.options.{key}")
            for key, value in options.items()
        }
        surfaces.append({"name": name, "mode": mode, "options": checked})
    names = [s["name"] for s in surfaces]
    if len(set(names)) != len(names):
        raise _fail(where, "surfaces", f"names must be unique; got {names}")
    return surfaces


def _check_bool(value: Any, where: str, key: str) -> bool:
    if not isinstance(value, bool):
        raise _fail(where, key, f"must be true or false; got {value!r}")
    return value


def _check_axis(value: Any, where: str, key: str) -> list[float]:
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - {"range", "bins"})
        if unknown or "range" not in value or "bins" not in value:
            raise _fail(
                where,
                key,
                f"must be an edge list or {{range: [low, high], bins: n}}; got {value!r}",
            )
        low, high = _check_range(value["range"], where, f"{key}.range")
        bins = _check_int(value["bins"], where, f"{key}.bins", minimum=1)
        return [float(edge) for edge in np.linspace(low, high, bins + 1)]
    if not isinstance(value, list | tuple) or len(value) < 2:
        raise _fail(where, key, f"must be an edge list of at least two numbers; got {value!r}")
    # SpectrumBins checks that the edges increase (see _check_spectrum).
    return [_check_number(edge, where, key) for edge in value]


def _check_spectrum(value: Any, where: str) -> dict[str, dict[str, list[float]]]:
    if not isinstance(value, Mapping):
        raise _fail(where, "spectrum", f"must be a mapping of quantity to axes; got {value!r}")
    spectrum: dict[str, dict[str, list[float]]] = {}
    for quantity, axes in value.items():
        key = f"spectrum.{quantity}"
        if quantity not in QUANTITIES:
            raise _fail(where, key, f"is not a quantity; choose from {sorted(QUANTITIES)}")
        if not isinstance(axes, Mapping) or not set(axes) <= {"absolute", "normalised"}:
            raise _fail(
                where, key, f"must map 'absolute' and/or 'normalised' to edges; got {axes!r}"
            )
        spectrum[quantity] = {
            axis: _check_axis(axes[axis], where, f"{key}.{axis}") for axis in axes
        }
        try:
            SpectrumBins(**{axis: tuple(edges) for axis, edges in spectrum[quantity].items()})
        except (ValueError, TypeError) as error:
            raise _fail(where, key, str(error)) from error
    return spectrum


def _validate(raw: Mapping[str, Any], where: str) -> dict[str, Any]:
    unknown = sorted(set(raw) - set(DEFAULT_CONFIG))
    if unknown:
        raise ConfigError(
            f"{where}: unknown keys {unknown}; allowed keys are {sorted(DEFAULT_CONFIG)}"
        )
    merged = {**copy.deepcopy(DEFAULT_CONFIG), **copy.deepcopy(dict(raw))}
    checks: dict[str, Callable[[], Any]] = {
        "labels": lambda: _check_labels(merged["labels"], where),
        "components": lambda: _check_choice(
            merged["components"], COMPONENT_OPTIONS, where, "components"
        ),
        "surfaces": lambda: _check_surfaces(merged["surfaces"], where),
        "normals": lambda: _check_choice(merged["normals"], NORMAL_OPTIONS, where, "normals"),
        "weighting": lambda: _check_choice(
            merged["weighting"], WEIGHTING_OPTIONS, where, "weighting"
        ),
        "normal_iterations": lambda: _check_int(
            merged["normal_iterations"], where, "normal_iterations", minimum=0
        ),
        "methods": lambda: _check_methods(merged["methods"], where),
        "percentiles": lambda: _check_percentiles(merged["percentiles"], where),
        "spectrum": lambda: _check_spectrum(merged["spectrum"], where),
        "flat_tolerance": lambda: _check_number(
            merged["flat_tolerance"], where, "flat_tolerance", positive=True
        ),
        "directions": lambda: _check_bool(merged["directions"], where, "directions"),
        "alignment_angle_degrees": lambda: _check_number(
            merged["alignment_angle_degrees"], where, "alignment_angle_degrees", positive=True
        ),
    }
    return {key: checks[key]() for key in DEFAULT_CONFIG}


def load_config(config: str | Path | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Return a complete, validated configuration dict.

    Parameters
    ----------
    config : str, Path, mapping or None
        ``None`` gives the defaults; a mapping is validated and merged over the
        defaults; a path names a YAML (``.yaml``/``.yml``) or JSON (``.json``)
        file holding such a mapping.

    Raises
    ------
    ConfigError
        Unknown keys, bad values, or an unreadable file; the message names the
        file (or ``<config dict>``) and the key.
    """
    if config is None:
        return _validate({}, "<default config>")
    if isinstance(config, Mapping):
        return _validate(config, "<config dict>")
    path = Path(config)
    where = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"{where}: cannot read configuration file ({error.strerror})") from error
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            data = yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as error:
        raise ConfigError(f"{where}: not valid YAML/JSON ({error})") from error
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: the configuration must be a mapping of keys to values")
    return _validate(data, where)


def config_to_yaml(config: Mapping[str, Any]) -> str:
    """Return a configuration as YAML text (the format :func:`load_config` reads)."""
    return yaml.safe_dump(dict(config), sort_keys=False, default_flow_style=None)
