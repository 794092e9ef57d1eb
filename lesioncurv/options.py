"""Typed options: each rule declared once, beside the stage that obeys it.

A stage declares its options as a frozen dataclass deriving from
:class:`Options` whose fields are made by :func:`number`, :func:`integer`,
:func:`choice`, :func:`flag`, :func:`custom` or :func:`section`: the default,
the bounds or choices and a one-line doc (the comment ``lesioncurv config``
writes above the key). Every instance is valid, however it was made:

- ``SomeOptions(key=value)`` checks and normalises each field (an integral
  float becomes an int, a list a tuple);
- :meth:`Options.from_mapping` does the same for a mapping read from a file and
  names the source and the dotted key in its error
  (``my.yaml: 'surfaces.fine.options.sigma_mm' must be > 0; got -1``);
- :meth:`Options.to_mapping` gives the plain values back (what YAML and JSON
  hold), which ``from_mapping`` reads to an equal object.

A :func:`section` field nests another options class whose keys sit at the
same level as its parent's (the flat configuration format): the parent routes
them, and its ``to_mapping`` flattens them again.

This module is the bottom layer: it imports only :mod:`lesioncurv.errors`.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import reprlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Any, TypeVar

from lesioncurv.errors import ConfigError

__all__ = [
    "AUTO",
    "Location",
    "Options",
    "Rule",
    "check_keys",
    "choice",
    "custom",
    "flag",
    "integer",
    "number",
    "parse_choice",
    "parse_flag",
    "parse_integer",
    "parse_number",
    "parse_sequence",
    "section",
    "shown",
]

#: The value of a length that is derived from the voxel spacing ("auto").
AUTO = "auto"

_OptionsT = TypeVar("_OptionsT", bound="Options")


# Short reprs for messages: a 10⁶-item list or a YAML alias bomb (a few lines
# expanding to 10⁹ items) must not be printed, nor even formatted, in full.
_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxlist, _SHORT.maxtuple, _SHORT.maxdict = 3, 6, 6, 4
_SHORT.maxstring, _SHORT.maxother = 60, 60


def shown(value: object) -> str:
    """Return a short ``repr`` of ``value`` for a message (long containers elided with ...)."""
    return _SHORT.repr(value)


@dataclass(frozen=True)
class Location:
    """Where a value came from: the source (a file, ``<config dict>``) and its dotted key."""

    source: str
    path: str = ""

    def key(self, name: object) -> Location:
        """Return the location of key ``name`` inside this one."""
        return Location(self.source, f"{self.path}.{name}" if self.path else str(name))

    def item(self, index: int) -> Location:
        """Return the location of list item ``index`` inside this one."""
        return Location(self.source, f"{self.path}[{index}]")

    def error(self, problem: str) -> ConfigError:
        """Return the ConfigError saying ``problem`` about the value here."""
        key = f"'{self.path}' " if self.path else ""
        return ConfigError(f"{self.source}: {key}{problem}")


Parser = Callable[[Any, Location], Any]


def _plain(value: Any) -> Any:
    """Return a value as YAML/JSON holds it (tuples as lists)."""
    if isinstance(value, tuple):
        return [_plain(item) for item in value]
    if isinstance(value, Options):
        return value.to_mapping()
    return value


@dataclass(frozen=True)
class Rule:
    """How one option field is checked (``parse``), written back (``dump``) and explained (``doc``).

    ``parse(value, location)`` returns the normalised value or raises the
    ConfigError of ``location.error(...)``; it must accept its own output
    unchanged. ``section`` is the nested options class of a :func:`section`
    field (None otherwise).
    """

    doc: str
    parse: Parser
    dump: Callable[[Any], Any] = _plain
    section: type[Options] | None = None


# ----------------------------------------------------------------------------- value parsers


def parse_number(
    value: Any,
    at: Location,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    auto: bool = False,
) -> Any:
    """Return ``value`` as a float in ``[minimum, maximum]`` (and ``> above``), or ``"auto"``.

    ``"auto"`` is accepted only with ``auto=True``. Booleans, strings and
    non-finite numbers are rejected.
    """
    if auto and value == AUTO:
        return AUTO
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        kind = f"a number or '{AUTO}'" if auto else "a finite number"
        raise at.error(f"must be {kind}; got {shown(value)}")
    number = float(value)
    if above is not None and not number > above:
        raise at.error(f"must be > {above:g}; got {shown(value)}")
    if minimum is not None and not number >= minimum:
        raise at.error(f"must be ≥ {minimum:g}; got {shown(value)}")
    if maximum is not None and not number <= maximum:
        raise at.error(f"must be ≤ {maximum:g}; got {shown(value)}")
    return number


def parse_integer(
    value: Any, at: Location, *, minimum: int | None = None, maximum: int | None = None
) -> int:
    """Return ``value`` as an int in ``[minimum, maximum]`` (an integral float like 1e3 counts)."""
    if isinstance(value, bool) or not _is_integral(value):
        raise at.error(f"must be an integer; got {shown(value)}")
    if minimum is not None and value < minimum:
        raise at.error(f"must be ≥ {minimum}; got {shown(value)}")
    if maximum is not None and value > maximum:
        raise at.error(f"must be ≤ {maximum}; got {shown(value)}")
    return int(value)


def parse_choice(value: Any, at: Location, choices: Sequence[Any], *, refused: str = "") -> Any:
    """Return ``value`` if it is one of ``choices`` (strings, or integers: ``True`` is no ``1``).

    ``refused`` names what an unknown value is in the error (e.g. "an unknown
    surface mode": ``got 'sdf_gaus', an unknown surface mode (did you mean …)``).
    """
    candidate = value
    if not isinstance(value, bool | str) and _is_integral(value):
        candidate = int(value)  # 3.0 is the choice 3
    if not isinstance(value, bool) and isinstance(candidate, str | int) and candidate in choices:
        return candidate
    hint = ""
    if isinstance(value, str):
        close = difflib.get_close_matches(value, [str(c) for c in choices], n=1)
        if close and close[0] == value:
            # The text of a number choice, e.g. '2' from a YAML string or a CSV cell.
            hint = f" (did you mean the number {value}, without quotes?)"
        elif close:
            hint = f" (did you mean {close[0]!r}?)"
    listing = ", ".join(str(c) for c in choices)
    what = f", {refused}" if refused else ""
    raise at.error(f"must be one of {listing}; got {shown(value)}{what}{hint}")


def _is_integral(value: Any) -> bool:
    if isinstance(value, Integral):
        return True
    return isinstance(value, Real) and math.isfinite(value) and float(value).is_integer()


def parse_flag(value: Any, at: Location) -> bool:
    """Return ``value`` if it is ``True`` or ``False`` (not 0/1, not "yes")."""
    if not isinstance(value, bool):
        raise at.error(f"must be true or false; got {shown(value)}")
    return value


def parse_sequence(
    value: Any,
    at: Location,
    item: Parser,
    *,
    min_items: int = 1,
    max_items: int,
    single: bool = False,
) -> tuple[Any, ...]:
    """Return the items of a list (tuple, 1-D array) parsed by ``item``, as a tuple.

    Item ``i`` is parsed at ``at.item(i)``. The length is checked before any
    item is looked at, so a huge list fails at once. With ``single=True`` a
    lone value counts as a list of one.
    """
    if single and not _is_sequence(value):
        value = [value]
    if not _is_sequence(value):
        raise at.error(f"must be a list; got {shown(value)}")
    count = len(value)
    if not min_items <= count <= max_items:
        wanted = f"at most {max_items}" if count > max_items else f"at least {min_items}"
        raise at.error(f"must list {wanted} values; got {count}")
    return tuple(item(entry, at.item(index)) for index, entry in enumerate(value))


def _is_sequence(value: Any) -> bool:
    if isinstance(value, str | bytes | Mapping):
        return False
    return isinstance(value, Sequence) or getattr(value, "ndim", None) == 1


# ----------------------------------------------------------------------------- field makers


def _field(default: Any, rule: Rule) -> Any:
    metadata = {"option": rule}
    if isinstance(default, list | dict | set):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def number(
    default: float | str,
    doc: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    auto: bool = False,
) -> Any:
    """Return a float option field (see :func:`parse_number` for the bounds)."""

    def parse(value: Any, at: Location) -> Any:
        return parse_number(value, at, minimum=minimum, maximum=maximum, above=above, auto=auto)

    return _field(default, Rule(doc, parse))


def integer(default: int, doc: str, *, minimum: int, maximum: int) -> Any:
    """Return an int option field bounded to ``[minimum, maximum]``."""

    def parse(value: Any, at: Location) -> int:
        return parse_integer(value, at, minimum=minimum, maximum=maximum)

    return _field(default, Rule(doc, parse))


def choice(default: Any, choices: Sequence[Any], doc: str) -> Any:
    """Return an option field whose value is one of ``choices``."""
    fixed = tuple(choices)

    def parse(value: Any, at: Location) -> Any:
        return parse_choice(value, at, fixed)

    return _field(default, Rule(doc, parse))


def flag(default: bool, doc: str) -> Any:
    """Return a true/false option field."""
    return _field(default, Rule(doc, parse_flag))


def custom(default: Any, doc: str, parse: Parser, dump: Callable[[Any], Any] = _plain) -> Any:
    """Return an option field checked by ``parse`` and written back by ``dump``."""
    return _field(default, Rule(doc, parse, dump))


def section(options_class: type[Options], doc: str) -> Any:
    """Return a field holding a nested options class whose keys sit at the parent's level."""

    def parse(value: Any, at: Location) -> Options:
        if isinstance(value, options_class):
            return value
        return options_class.from_mapping(value, where=at.source, path=_parent(at.path))

    rule = Rule(doc, parse, section=options_class)
    return dataclasses.field(default_factory=options_class, metadata={"option": rule})


def _parent(path: str) -> str:
    return path.rpartition(".")[0]


# ----------------------------------------------------------------------------- the base class


class Options:
    """Base of the frozen option dataclasses: validated construction, mapping in and out.

    Subclasses are ``@dataclass(frozen=True)`` and make every field with one
    of this module's field makers.
    """

    def __post_init__(self) -> None:
        # Construction validates: every instance obeys its rules, however made.
        where = Location(f"<{type(self).__name__}>")
        for name, rule in _rules(type(self)).items():
            value = getattr(self, name)
            object.__setattr__(self, name, rule.parse(value, where.key(name)))

    @classmethod
    def option_keys(cls) -> dict[str, str]:
        """Return ``{key: doc}`` of every key of the mapping form, sections flattened, in order."""
        keys: dict[str, str] = {}
        for name, rule in _rules(cls).items():
            if rule.section is not None:
                keys.update(rule.section.option_keys())
            else:
                keys[name] = rule.doc
        return keys

    @classmethod
    def from_mapping(
        cls: type[_OptionsT],
        data: Mapping[str, Any] | Options | None = None,
        *,
        where: str = "<options>",
        path: str = "",
    ) -> _OptionsT:
        """Return the options a mapping gives (missing keys take their defaults).

        Parameters
        ----------
        data : mapping or None
            Keys of :meth:`option_keys`; an instance of ``cls`` is returned as is.
        where : str
            The source named in errors: a file name, ``<config dict>``, ...
        path : str
            The dotted key of ``data`` itself inside the source ("" at the top).

        Raises
        ------
        ConfigError
            ``data`` is not a mapping, has a key that is no option, or a value
            breaks its rule; the message names ``where`` and the dotted key.
        """
        if isinstance(data, cls):
            return data
        at = Location(where, path)
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise at.error(f"must be a mapping of option names to values; got {shown(data)}")
        check_keys(data, at, cls.option_keys())
        values: dict[str, Any] = {}
        for name, rule in _rules(cls).items():
            if rule.section is not None:
                own = rule.section.option_keys()
                values[name] = rule.section.from_mapping(
                    {key: data[key] for key in data if key in own}, where=where, path=path
                )
            elif name in data:
                values[name] = rule.parse(data[name], at.key(name))
        # cls(...) checks again; every parse accepts its own output, so it passes.
        return cls(**values)

    def to_mapping(self) -> dict[str, Any]:
        """Return the options as plain values (lists, dicts, str, numbers), sections flattened."""
        result: dict[str, Any] = {}
        for name, rule in _rules(type(self)).items():
            value = getattr(self, name)
            if rule.section is not None:
                result.update(value.to_mapping())
            else:
                result[name] = rule.dump(value)
        return result

    def option_value(self, key: str) -> Any:
        """Return the plain value of one key of :meth:`to_mapping` (KeyError if there is none)."""
        for name, rule in _rules(type(self)).items():
            if rule.section is not None:
                nested = getattr(self, name)
                if key in rule.section.option_keys():
                    return nested.option_value(key)
            elif name == key:
                return rule.dump(getattr(self, name))
        raise KeyError(key)

    def option_items(self) -> Iterator[tuple[str, str, Any]]:
        """Yield ``(key, doc, plain value)`` of every key of :meth:`to_mapping`, in order."""
        for name, rule in _rules(type(self)).items():
            value = getattr(self, name)
            if rule.section is not None:
                yield from value.option_items()
            else:
                yield name, rule.doc, rule.dump(value)


def _rules(cls: type) -> dict[str, Rule]:
    """Return ``{field name: Rule}`` of an options dataclass, in field order."""
    cached = cls.__dict__.get("_option_rules")
    if cached is None:
        cached = {f.name: f.metadata["option"] for f in dataclasses.fields(cls)}
        type.__setattr__(cls, "_option_rules", cached)
    return cached


def check_keys(
    data: Mapping[Any, Any], at: Location, allowed: Sequence[str] | Mapping[str, Any]
) -> None:
    """Raise the ConfigError naming the keys of ``data`` that are not in ``allowed``."""
    unknown = [key for key in data if key not in allowed]
    if unknown:
        raise _unknown_keys(at, unknown, list(allowed))


def _unknown_keys(at: Location, unknown: list[Any], allowed: list[str]) -> ConfigError:
    named = ", ".join(f"'{at.key(key).path}'" for key in unknown[:5])
    more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
    hint = ""
    if isinstance(unknown[0], str):
        close = difflib.get_close_matches(unknown[0], allowed, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
    plural = "s" if len(unknown) > 1 else ""
    listing = ", ".join(allowed) or "none"
    return ConfigError(
        f"{at.source}: no option{plural} {named}{more}{hint}; allowed here: {listing}"
    )
