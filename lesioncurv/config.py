"""Extraction configuration: each stage's options composed, read from YAML/JSON/dicts, written back.

:func:`load_config` returns an :class:`ExtractionConfig`, a frozen object made
of the stages' own option classes — the surfaces (each mode's options class,
:data:`lesioncurv.surface.SURFACE_MODES`),
:class:`~lesioncurv.curvature.options.CurvatureOptions` and
:class:`~lesioncurv.descriptors.options.DescriptorOptions` — so every rule is
written once, beside the code that obeys it. The file format is flat
(``normals``, ``methods``, ``spectrum``, ... at the top level, see
:data:`DEFAULT_CONFIG`), and an ExtractionConfig is also a read-only mapping
over those keys with plain values (``config["surfaces"][0]["options"]``).

Errors are :class:`~lesioncurv.errors.ConfigError` naming the file (or
``<config dict>``) and the dotted key: ``my.yaml: 'surfaces.fine.options.sigma_mm'
must be > 0; got -1``. Files must be UTF-8; YAML duplicate keys, nesting deeper
than :data:`MAX_NESTING` and files over :data:`MAX_FILE_BYTES` are refused, and
YAML numbers such as ``1e6`` read as numbers (PyYAML alone reads them as text).
:func:`config_to_yaml` writes a configuration back with a comment per key and
every surface mode's options.
"""

from __future__ import annotations

import json
import os
import re
import textwrap
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from lesioncurv.curvature.options import CurvatureOptions
from lesioncurv.descriptors import METHODS
from lesioncurv.descriptors.options import DescriptorOptions
from lesioncurv.errors import ConfigError
from lesioncurv.options import (
    Location,
    Options,
    check_keys,
    choice,
    custom,
    integer,
    number,
    parse_choice,
    parse_integer,
    parse_sequence,
    section,
    shown,
)
from lesioncurv.read.validate import MAX_LABEL
from lesioncurv.surface import COMPONENT_RULES, DEFAULT_SURFACE_MODE, SURFACE_MODES, mode_options

__all__ = [
    "CURVATURE_METHODS",
    "DEFAULT_CONFIG",
    "DESCRIPTOR_SETS",
    "MAX_FILE_BYTES",
    "MAX_NESTING",
    "ExtractionConfig",
    "SurfaceSpec",
    "apply_settings",
    "config_to_yaml",
    "load_config",
]

#: Descriptor sets a row can hold (``descriptor_set``): every group, or the compact one.
DESCRIPTOR_SETS: tuple[str, ...] = ("full", "compact")

#: Curvature method families a row can describe (docs/methods.md; the
#: triangular family holds both the paper's H and G).
CURVATURE_METHODS: tuple[str, ...] = tuple(METHODS)

#: Most labels listed (more: use ``labels: null``, every label).
MAX_LABELS = 65536
#: Most surfaces per row (each adds ~800 columns and one meshing per lesion).
MAX_SURFACES = 16
#: Deepest nesting of a configuration file (the real format needs 5 levels).
MAX_NESTING = 20
#: Largest configuration file (a full one with explicit edges is ~100 kB).
MAX_FILE_BYTES = 4 * 1024 * 1024


@dataclass(frozen=True)
class SurfaceSpec:
    """One surface each row describes: column prefix, surface mode and that mode's options.

    Made (and checked) by :class:`ExtractionConfig`.
    """

    name: str
    mode: str
    options: Options

    def to_mapping(self) -> dict[str, Any]:
        """Return ``{"name", "mode", "options"}`` with the options as plain values."""
        return {"name": self.name, "mode": self.mode, "options": self.options.to_mapping()}


def _parse_label(value: Any, at: Location) -> int:
    return parse_integer(value, at, minimum=1, maximum=MAX_LABEL)


def _parse_labels(value: Any, at: Location) -> tuple[int, ...] | None:
    if value is None:
        return None
    labels = parse_sequence(value, at, _parse_label, max_items=MAX_LABELS, single=True)
    if len(set(labels)) != len(labels):
        twice = sorted({label for label in labels if labels.count(label) > 1})
        raise at.error(f"lists labels more than once (each would give duplicate rows): {twice}")
    return labels


def _dump_labels(labels: tuple[int, ...] | None) -> list[int] | None:
    return None if labels is None else list(labels)


def _parse_surface(entry: Any, at: Location) -> SurfaceSpec:
    if isinstance(entry, SurfaceSpec):
        entry = {"name": entry.name, "mode": entry.mode, "options": entry.options}
    if isinstance(entry, str):
        entry = {"mode": entry}
    if not isinstance(entry, Mapping):
        raise at.error(
            f"must be a mode name or a mapping of name, mode, options; got {shown(entry)}"
        )
    check_keys(entry, at, ("name", "mode", "options"))
    mode = parse_choice(entry.get("mode"), at.key("mode"), tuple(SURFACE_MODES))
    name = entry.get("name", mode)
    if not isinstance(name, str) or not name.isidentifier() or len(name) > 64:
        raise at.key("name").error(
            f"must be an identifier-like name of at most 64 characters (it prefixes the "
            f"columns); got {shown(name)}"
        )
    options = mode_options(
        mode, entry.get("options"), where=at.source, path=f"surfaces.{name}.options"
    )
    return SurfaceSpec(name=name, mode=mode, options=options)


def _parse_surfaces(value: Any, at: Location) -> tuple[SurfaceSpec, ...]:
    surfaces = parse_sequence(value, at, _parse_surface, max_items=MAX_SURFACES, single=True)
    names = [surface.name for surface in surfaces]
    if len(set(names)) != len(names):
        raise at.error(f"names must be unique (they prefix the columns); got {names}")
    return surfaces


def _dump_surfaces(surfaces: tuple[SurfaceSpec, ...]) -> list[dict[str, Any]]:
    return [surface.to_mapping() for surface in surfaces]


_DEFAULT_SURFACES = (
    SurfaceSpec(
        name=DEFAULT_SURFACE_MODE,
        mode=DEFAULT_SURFACE_MODE,
        options=SURFACE_MODES[DEFAULT_SURFACE_MODE].options(),
    ),
)


@dataclass(frozen=True, eq=False)
class ExtractionConfig(Options, Mapping[str, Any]):
    """A complete, validated extraction configuration (see :func:`load_config`).

    Attributes are typed (``config.curvature.normals``, ``config.surfaces[0].options``);
    as a mapping it holds the flat keys of the file format with plain values
    (``config["normals"]``, ``dict(config)``). Two configurations are equal
    when their mappings are.
    """

    labels: tuple[int, ...] | None = custom(
        None,
        "labels to describe: null (every nonzero label of the mask), a label or a list of "
        "distinct labels in [1, 2^31]",
        _parse_labels,
        _dump_labels,
    )
    components: str = choice(
        "merge",
        COMPONENT_RULES,
        "merge: one row per label; split: one row per connected component of each label",
    )
    surfaces: tuple[SurfaceSpec, ...] = custom(
        _DEFAULT_SURFACES,
        f"the surfaces each row describes (1-{MAX_SURFACES}): name (the columns' prefix), mode "
        "and its options; more than one gives multi-scale rows",
        _parse_surfaces,
        _dump_surfaces,
    )
    min_voxels: int = integer(
        1,
        "smallest lesion (voxels) that gets features; a smaller one gives a row with status "
        "skipped that says why (PyRadiomics' minimumROISize)",
        minimum=1,
        maximum=MAX_LABEL,
    )
    max_labels: int = integer(
        100,
        "most distinct labels a mask may hold when every label is described; more is refused "
        "as probably an image, not a segmentation (0: no limit; listed labels are not checked)",
        minimum=0,
        maximum=MAX_LABEL,
    )
    geometry_tolerance: float = number(
        1e-3,
        "largest distance between the image's and the mask's grid corners, as a fraction of "
        "the smallest voxel spacing, before the image is refused (a relative spacing "
        "difference d moves an n-voxel axis's far corner by about n·d voxels)",
        minimum=0.0,
    )
    descriptor_set: str = choice(
        "full",
        DESCRIPTOR_SETS,
        "full: the compact_* group and every surface's full descriptor groups (~800 columns "
        "each); compact: the shape features and the compact_* group only (a few dozen "
        "size-normalised, reproducible columns, docs/features.md)",
    )
    spicule_surface: str = choice(
        "sdf",
        tuple(SURFACE_MODES),
        "surface mode (default options) of the compact group's spicule columns; sdf keeps "
        "thin protrusions and interpolates between slices without smoothing",
    )
    # section() returns a dataclasses.field with a default_factory (no shared default).
    curvature: CurvatureOptions = section(CurvatureOptions, "curvature options")  # noqa: RUF009
    descriptors: DescriptorOptions = section(DescriptorOptions, "descriptors")  # noqa: RUF009

    def __getitem__(self, key: str) -> Any:
        return self.option_value(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self.option_keys())

    def __len__(self) -> int:
        return len(self.option_keys())


#: The default configuration as plain values (what ``lesioncurv config`` prints).
DEFAULT_CONFIG: dict[str, Any] = dict(ExtractionConfig())


# ----------------------------------------------------------------------------- reading files


class _FileProblem(yaml.YAMLError):
    """A YAML document the configuration refuses (duplicate key, too deep); message as given."""


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and deep nesting and reads ``1e6`` as a float."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        # PyYAML composes nested nodes recursively: stop long before Python's limit.
        self._depth += 1
        try:
            if self._depth > MAX_NESTING:
                line = self.peek_event().start_mark.line + 1
                raise _FileProblem(f"nesting deeper than {MAX_NESTING} levels (line {line})")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag.endswith(":merge"):
                    continue
                key = self.construct_object(key_node)
                line = key_node.start_mark.line + 1
                if key in first_line:
                    raise _FileProblem(
                        f"duplicate key {key!r} on line {line} (first on line {first_line[key]})"
                    )
                first_line[key] = line
        return super().construct_mapping(node, deep=deep)


# YAML 1.2 floats: PyYAML (YAML 1.1) wants a dot and a signed exponent, so
# `1e6` or `1.5e3` would be strings. Integers stay integers.
_FLOAT = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)[eE][-+]?[0-9]+
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.VERBOSE,
)
_FLOAT_TAG = "tag:yaml.org,2002:float"
_StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != _FLOAT_TAG]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver(_FLOAT_TAG, _FLOAT, list("-+0123456789."))


def _load_yaml(text: str, where: str) -> Any:
    loader = _StrictLoader(text)
    try:
        return loader.get_single_data()
    except _FileProblem as error:
        raise ConfigError(f"{where}: {error}") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"{where}: not valid YAML ({error})") from error
    finally:
        loader.dispose()


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise _FileProblem(f"duplicate key {key!r} in one JSON object")
        result[key] = value
    return result


def _check_nesting(value: Any, where: str, depth: int = 1) -> None:
    """Raise a ConfigError if lists/objects nest deeper than MAX_NESTING (JSON is a tree)."""
    if depth > MAX_NESTING:
        raise ConfigError(f"{where}: nesting deeper than {MAX_NESTING} levels")
    children = (
        value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
    )
    for child in children:
        _check_nesting(child, where, depth + 1)


def _load_json(text: str, where: str) -> Any:
    try:
        data = json.loads(text, object_pairs_hook=_unique_pairs)
    except _FileProblem as error:
        raise ConfigError(f"{where}: {error}") from None
    except json.JSONDecodeError as error:
        raise ConfigError(f"{where}: not valid JSON ({error})") from error
    except RecursionError:
        raise ConfigError(f"{where}: nesting deeper than {MAX_NESTING} levels") from None
    _check_nesting(data, where)
    return data


def _read_config_file(path: Path) -> Any:
    """Return the data of a YAML or JSON configuration file (None for an empty one)."""
    where = str(path)
    try:
        with path.open("rb") as stream:
            raw = stream.read(MAX_FILE_BYTES + 1)
    except OSError as error:
        raise ConfigError(f"{where}: cannot read configuration file ({error.strerror})") from error
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(
            f"{where}: larger than {MAX_FILE_BYTES // 1024**2} MiB; not a configuration file"
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{where}: not UTF-8 text (byte {raw[error.start]:#04x} at offset {error.start})"
        ) from None
    if path.suffix.lower() == ".json":
        return _load_json(text, where)
    return _load_yaml(text, where)


def load_config(
    config: str | Path | Mapping[str, Any] | ExtractionConfig | None = None,
) -> ExtractionConfig:
    """Return a complete, validated configuration.

    Parameters
    ----------
    config : str, Path, mapping, ExtractionConfig or None
        ``None`` gives the defaults; a mapping of the flat keys (see
        :data:`DEFAULT_CONFIG`) is validated, missing keys taking their
        defaults; a path names a YAML (``.yaml``/``.yml``) or JSON (``.json``)
        file holding such a mapping; an ExtractionConfig is returned as is.

    Returns
    -------
    ExtractionConfig
        Typed attributes, and a read-only mapping over the flat keys.

    Raises
    ------
    ConfigError
        ``config`` of another type, unknown keys, bad values, or an
        unreadable, non-UTF-8, malformed, too deep or too large file, or
        duplicate keys in it; the message names the file (or ``<config dict>``)
        and the dotted key.
    """
    if config is None:
        return ExtractionConfig()
    if isinstance(config, ExtractionConfig):
        return config
    if isinstance(config, Mapping):
        return ExtractionConfig.from_mapping(config, where="<config dict>")
    if not isinstance(config, str | os.PathLike):
        raise ConfigError(
            f"<config>: 'config' must be a mapping, the path of a YAML or JSON file, an "
            f"ExtractionConfig or None; got {shown(config)} ({type(config).__name__})"
        )
    path = Path(config)
    data = _read_config_file(path)
    return ExtractionConfig.from_mapping({} if data is None else data, where=str(path))


def apply_settings(
    config: str | Path | Mapping[str, Any] | ExtractionConfig | None, settings: Sequence[str]
) -> ExtractionConfig:
    """Return a configuration with ``KEY=VALUE`` settings applied over it (the CLI's ``-s``).

    Each value is read as YAML (``-s min_voxels=10``, ``-s normals=angle``,
    ``-s "percentiles=[5, 50, 95]"``, ``-s geometry_tolerance=1e-2``); keys are
    the flat keys of the file format, a later setting of a key wins.

    Raises
    ------
    ConfigError
        A setting without ``=``, an unknown key or a bad value; the message
        names the setting.
    """
    values: dict[str, Any] = {}
    for text in settings:
        key, equals, value = text.partition("=")
        key = key.strip()
        if not equals or not key:
            raise ConfigError(f"-s {text!r}: a setting is KEY=VALUE, e.g. -s min_voxels=10")
        values[key] = _load_yaml(value, f"-s {key}")
    base = load_config(config)
    where = "settings " + " ".join(f"-s {text}" for text in settings)
    return ExtractionConfig.from_mapping({**dict(base), **values}, where=where)


# ----------------------------------------------------------------------------- writing YAML

_WIDTH = 96


def _comment(text: str, indent: str = "", lead: str = "") -> list[str]:
    """Return ``text`` as ``#`` comment lines of at most _WIDTH characters."""
    return textwrap.wrap(
        text,
        _WIDTH,
        initial_indent=f"{indent}# {lead}",
        subsequent_indent=f"{indent}# {lead}    ",
        break_on_hyphens=False,
    )


def _yaml_lines(key: str, value: Any, indent: str = "") -> list[str]:
    """Return ``key: value`` as YAML lines; lists of numbers stay on one (wrapped) line."""
    scalar = not isinstance(value, list | dict)
    text = yaml.safe_dump(
        {key: value},
        sort_keys=False,
        default_flow_style=False if scalar else None,
        allow_unicode=True,
        width=_WIDTH,
    )
    return [indent + line for line in text.splitlines()]


def _surface_lines(surface: SurfaceSpec) -> list[str]:
    lines = [f"- {_yaml_lines('name', surface.name)[0]}", *_yaml_lines("mode", surface.mode, "  ")]
    items = list(surface.options.option_items())
    if items:
        lines.append("  options:")
        for key, doc, value in items:
            lines += _comment(doc, "    ") + _yaml_lines(key, value, "    ")
    return lines


def _mode_catalogue() -> list[str]:
    """Return comment lines listing every surface mode, its options, their defaults and docs."""
    lines = _comment(
        "Surface modes for `surfaces` (options left out take the defaults shown here):"
    )
    keys = {name: mode.options.option_keys() for name, mode in SURFACE_MODES.items()}
    for name, mode in SURFACE_MODES.items():
        # A mode whose options include another's lists only its own.
        bases = [
            other
            for other in keys
            if other != name and keys[other] and keys[other].keys() < keys[name].keys()
        ]
        base = max(bases, key=lambda other: len(keys[other]), default=None)
        own = [
            item
            for item in mode.options().option_items()
            if base is None or item[0] not in keys[base]
        ]
        extra = f" Options: those of {base} and" if base else " Options:" if own else " No options."
        lines += _comment(f"{name}: {mode.summary}.{extra}", lead="  ")
        for key, doc, value in own:
            lines += _comment(f"{_yaml_lines(key, value)[0]} — {doc}", lead="      ")
    return lines


def config_to_yaml(config: Mapping[str, Any] | None = None) -> str:
    """Return a configuration as commented YAML that :func:`load_config` reads back equal.

    Every key is written with a comment line (its documentation), each surface
    with all its options, and a comment block lists every surface mode with
    its options and their defaults.
    """
    chosen = load_config(config)
    lines = _comment(
        "lesioncurv extraction configuration (`lesioncurv config`). Every key is optional: "
        "a key left out takes the value shown here."
    )
    for key, doc, value in chosen.option_items():
        lines += ["", *_comment(doc)]
        if key == "surfaces":
            lines.append("surfaces:")
            for surface in chosen.surfaces:
                lines += _surface_lines(surface)
            lines += _mode_catalogue()
        else:
            lines += _yaml_lines(key, value)
    return "\n".join(lines) + "\n"
