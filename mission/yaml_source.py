"""YAML documents with line numbers, and a small reader that validates them key by key.

Every error is a :class:`FileError` whose message is one line:
``FILE:LINE: key.path: what was expected``. The mission and scenario parsers are built on
:class:`Section`, so both report errors the same way.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml
from aeromanip.controller.params import ParameterError
from aeromanip.mission.errors import UserError

T = TypeVar("T")
P = TypeVar("P")
KeyPath = tuple[str | int, ...]


class FileError(UserError):
    """A user error in an input file: one line naming the file, the line and the key path."""

    def __init__(self, path: str, line: int | None, key_path: KeyPath, message: str) -> None:
        self.path = path
        self.line = line
        self.key_path = key_path
        self.message = message
        where = f"{path}:{line}" if line is not None else path
        key = format_key_path(key_path)
        super().__init__(f"{where}: {key + ': ' if key else ''}{message}")


def format_key_path(key_path: KeyPath) -> str:
    out = ""
    for k in key_path:
        if isinstance(k, int):
            out += f"[{k}]"
        else:
            name = str(k)
            if not name.isprintable():  # a key with a newline must not break the one-line message
                name = repr(name)
            out += ("." if out else "") + name
    return out


class _LineLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys."""


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

# YAML 1.1 (PyYAML) reads ``1e-3`` and ``1.5e3`` as strings: its floats need a dot and a signed
# exponent. Read them as floats, as YAML 1.2 does, so that ``physics_step: 1e-3`` is a number.
_LineLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _collect_lines(
    node: yaml.Node, path: KeyPath, lines: dict[KeyPath, int], seen: set[int] | None = None
) -> None:
    lines[path] = node.start_mark.line + 1
    # An alias shares its anchor's node (possibly cyclically): descend into each node once only.
    seen = set() if seen is None else seen
    if id(node) in seen:
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode):
                here = path + (k.value,)
                lines[here] = k.start_mark.line + 1
                _collect_lines(v, here, lines, seen)
                lines[here] = k.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _collect_lines(v, path + (i,), lines, seen)


@dataclass(frozen=True)
class Document:
    """A parsed YAML document: its data, the file name for messages, the source text and the
    line of every key path."""

    path: str
    text: str
    data: Any
    lines: dict[KeyPath, int]

    def line(self, key_path: KeyPath) -> int | None:
        while key_path not in self.lines and key_path:
            key_path = key_path[:-1]
        return self.lines.get(key_path)

    def error(self, key_path: KeyPath, message: str) -> FileError:
        return FileError(self.path, self.line(key_path), key_path, message)

    def root(self) -> Section:
        if not isinstance(self.data, dict):
            raise FileError(self.path, 1, (), f"expected a mapping at the top level, got {_kind(self.data)}")
        return Section(self, (), self.data)


def parse_text(text: str, path: str) -> Document:
    """Parse YAML ``text``; syntax errors become a one-line :class:`FileError`."""
    try:
        node = yaml.compose(text, Loader=_LineLoader)
        data = yaml.load(text, Loader=_LineLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = (exc.problem or exc.context or "invalid YAML").strip()
        raise FileError(path, line, (), f"invalid YAML: {problem}") from None
    except yaml.reader.ReaderError as exc:  # a control character: no mark, but a position
        line = text.count("\n", 0, exc.position) + 1
        raise FileError(path, line, (), f"invalid YAML: {str(exc).splitlines()[0]}") from None
    except yaml.YAMLError as exc:
        raise FileError(path, None, (), f"invalid YAML: {str(exc).splitlines()[0]}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        # raised by PyYAML's constructors: an impossible date, an unhashable (list) key, ...
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise FileError(path, None, (), f"invalid YAML: {first}") from None
    lines: dict[KeyPath, int] = {}
    if node is not None:
        _collect_lines(node, (), lines)
    return Document(path, text, data, lines)


def load_file(path: str | Path) -> Document:
    """Read and parse a YAML file; an unreadable file becomes a :class:`FileError`."""
    p = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileError(p, None, (), "no such file") from None
    except IsADirectoryError:
        raise FileError(p, None, (), "is a directory, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FileError(p, None, (), f"cannot read: {exc}") from None
    return parse_text(text, p)


def shipped_names(folder: Path) -> list[str]:
    """The names (file stems) of the YAML files shipped in ``folder``, sorted."""
    return sorted(p.stem for p in folder.glob("*.yaml"))


def shipped_or_path(name_or_path: str | Path, folder: Path, what: str) -> Path:
    """``name_or_path`` as a file path when it ends in .yaml/.yml or exists, else the YAML file of
    that name shipped in ``folder``; a :class:`FileError` naming the shipped ``what``s otherwise."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    shipped = folder / f"{name_or_path}.yaml"
    if shipped.exists():
        return shipped
    names = ", ".join(shipped_names(folder))
    raise FileError(str(name_or_path), None, (), f"no such file, and not a shipped {what} ({names})")


def _is_finite_number(value: Any) -> bool:
    """A finite int or float (not a bool, not an integer too large for a float)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, (int, float)):
        return f"a number ({_short(value)})"
    if isinstance(value, str):
        return f"a string ({_short(value)})"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return type(value).__name__


_MISSING = object()

KeyKind = Literal["number", "integer", "string", "boolean", "vec3", "unit_vec3"]


@dataclass(frozen=True)
class KeySpec:
    """How a file key is read and checked: its kind, range, whether null is allowed, its unit
    (for messages) and, for strings, the allowed values."""

    kind: KeyKind
    positive: bool = False
    non_negative: bool = False
    allow_none: bool = False
    unit: str = ""
    choices: tuple[str, ...] | None = None


def key(kind: KeyKind, default: Any = MISSING, **options: Any) -> Any:
    """A dataclass field that is also a file key: ``quad_mass: float = key("number",
    positive=True, unit="kg")``. The field's name is the key, its default the key's default (no
    default: the key is required); :meth:`Section.read` reads every such field of a class."""
    return field(default=default, metadata={"key": KeySpec(kind, **options)})


def file_keys(cls: type, exclude: Sequence[str] = ()) -> tuple[str, ...]:
    """The keys of the file section that dataclass ``cls`` models: its field names, in order,
    but ``exclude`` (a model's field is the file key of the same name)."""
    return tuple(f.name for f in fields(cls) if f.name not in exclude)


class Section:
    """A mapping in a document, read key by key. Each getter validates and records the key;
    :meth:`finish` refuses any key that was not read."""

    def __init__(self, doc: Document, key_path: KeyPath, data: dict[Any, Any]) -> None:
        self.doc = doc
        self.key_path = key_path
        self.data = data
        self._used: set[Any] = set()

    def error(self, key: str | int | None, message: str) -> FileError:
        path = self.key_path if key is None else (*self.key_path, key)
        return self.doc.error(path, message)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self._used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.error(None, f"missing required key '{key}'")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        non_negative: bool = False,
        integer: bool = False,
        allow_none: bool = False,
        unit: str = "",
    ) -> Any:
        value = self.raw(key, default)
        if value is None and allow_none:
            return None
        what = "an integer" if integer else "a number"
        if positive:
            what = "a positive " + what.split(" ", 1)[1]
        elif non_negative:
            what += " >= 0"
        if unit:
            what += f" [{unit}]"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected {what}, got {_kind(value)}")
        if not _is_finite_number(value) or (integer and int(value) != value):
            raise self.error(key, f"expected {what}, got {_short(value)}")
        if positive and value <= 0:
            raise self.error(key, f"expected {what}, got {_short(value)}")
        if non_negative and value < 0:
            raise self.error(key, f"expected {what}, got {_short(value)}")
        return int(value) if integer else float(value)

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_kind(value)}")
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value:
            expected = f"one of {', '.join(choices)}" if choices else "a non-empty string"
            raise self.error(key, f"expected {expected}, got {_kind(value)}")
        if choices is not None and value not in choices:
            raise self.error(key, f"expected one of {', '.join(choices)}, got {_short(value)}")
        return value

    def vec3(self, key: str, default: Any = _MISSING, *, unit_vector: bool = False) -> tuple[float, float, float]:
        value = self.raw(key, default)
        return self.as_vec3(key, value, unit_vector=unit_vector)

    def as_vec3(self, key: str | int, value: Any, *, unit_vector: bool = False) -> tuple[float, float, float]:
        what = "a unit vector [x, y, z]" if unit_vector else "a list of 3 numbers [x, y, z]"
        if (
            not isinstance(value, (list, tuple))
            or len(value) != 3
            or not all(_is_finite_number(v) for v in value)
        ):
            got = _kind(value) if not isinstance(value, list) else _short(value)
            raise self.error(key, f"expected {what}, got {got}")
        v = (float(value[0]), float(value[1]), float(value[2]))
        if unit_vector and abs(math.hypot(*v) - 1.0) > 1e-6:  # hypot: no overflow for huge components
            raise self.error(key, f"expected a unit vector (norm 1), got {list(value)}")
        return v

    def section(self, key: str, default: Any = _MISSING) -> Section:
        value = self.raw(key, {} if default is _MISSING else default)
        if key not in self.data and default is _MISSING:
            raise self.error(None, f"missing required key '{key}'")
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise self.error(key, f"expected a mapping, got {_kind(value)}")
        return Section(self.doc, (*self.key_path, key), value)

    def items(self, key: str, default: Any = _MISSING) -> Iterator[tuple[int, Any]]:
        value = self.raw(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"expected a list, got {_kind(value)}")
        yield from enumerate(value)

    def mappings(self, key: str, default: Any = _MISSING) -> Iterator[tuple[int, Section]]:
        """The items of the list at ``key``, each a mapping read as a :class:`Section` whose key
        path is ``key[i]``."""
        for i, value in self.items(key, default):
            if not isinstance(value, dict):
                raise self.doc.error((*self.key_path, key, i), f"expected a mapping, got {_kind(value)}")
            yield i, Section(self.doc, (*self.key_path, key, i), value)

    def subsection(self, key: str | int, value: Any) -> Section:
        """A mapping found inside a list item or a union-typed value."""
        if not isinstance(value, dict):
            raise self.error(key, f"expected a mapping, got {_kind(value)}")
        return Section(self.doc, (*self.key_path, key), value)

    def apply(self, key: str, fn: Callable[[], T]) -> T:
        """Run ``fn`` and turn a ValueError it raises into an error at ``key``."""
        try:
            return fn()
        except ValueError as exc:
            raise self.error(key, str(exc)) from None

    def read(self, cls: type, skip: Sequence[str] = ()) -> dict[str, Any]:
        """Read every file key of dataclass ``cls`` (:func:`key` fields) but ``skip``, checked as
        its :class:`KeySpec` says; returns {field name: value} for the constructor."""
        out: dict[str, Any] = {}
        for f in fields(cls):
            spec = f.metadata.get("key")
            if spec is None or f.name in skip:
                continue
            default = _MISSING if f.default is MISSING else f.default
            out[f.name] = self.read_key(f.name, spec, default)
        return out

    def read_key(self, name: str, spec: KeySpec, default: Any = _MISSING) -> Any:
        """Read key ``name`` as ``spec`` says."""
        if spec.kind in ("number", "integer"):
            return self.number(name, default, positive=spec.positive, non_negative=spec.non_negative,
                               integer=spec.kind == "integer", allow_none=spec.allow_none, unit=spec.unit)
        if spec.kind == "string":
            return self.string(name, default, choices=spec.choices)
        if spec.kind == "boolean":
            return self.boolean(name, default)
        vec_default = list(default) if isinstance(default, tuple) else default
        return self.vec3(name, vec_default, unit_vector=spec.kind == "unit_vec3")

    def read_param_values(self, cls: type) -> dict[str, Any]:
        """The keys given for the fields of one of the controller's parameter dataclasses (every
        field has a default: e.g. VehicleParams, Gains), each read as the type of its default (a
        string, a positive integer or a number); unknown keys are refused."""
        self.only(file_keys(cls))
        values: dict[str, Any] = {}
        for f in fields(cls):
            if not self.has(f.name):
                continue
            if isinstance(f.default, str):
                values[f.name] = self.string(f.name)
            elif isinstance(f.default, int) and not isinstance(f.default, bool):
                values[f.name] = self.number(f.name, positive=True, integer=True)
            else:
                values[f.name] = self.number(f.name)
        return values

    def read_params(self, cls: type[P]) -> P:
        """The parameter dataclass ``cls`` from the keys given (:meth:`read_param_values`); the
        class's own checks (ParameterError) are raised at the offending key."""
        values = self.read_param_values(cls)
        try:
            return cls(**values)
        except ParameterError as exc:
            raise self.error(exc.name, exc.message) from None

    def build(self, key: str, builder: Callable[[Any], T], default: Any = _MISSING) -> T:
        """``builder(value)`` of the raw value at ``key``; a ParameterError it raises, naming a
        dotted key inside the value (``motors.time_constant_up``), is reported at that key."""
        value = self.raw(key, default)
        try:
            return builder(value)
        except ParameterError as exc:
            inner = tuple(p for p in exc.name.split(".") if p) if exc.name != key else ()
            raise self.doc.error((*self.key_path, key, *inner), exc.message) from None

    def only(self, known: Sequence[str]) -> None:
        """Refuse, before reading anything, a key that is not in ``known`` (so a typo is reported
        as a typo, with the closest known key, rather than as the missing key it was meant to be)."""
        for k in self.data:
            if k in known:
                continue
            name = k if isinstance(k, str) else str(k)
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.7)
            hint = f"did you mean '{close[0]}'?" if close else f"expected one of: {', '.join(known)}"
            raise self.error(name, f"unknown key ({hint})")

    def finish(self) -> None:
        for key in self.data:
            if key not in self._used:
                known = sorted(str(k) for k in self._used)
                hint = f" (known keys: {', '.join(known)})" if known else ""
                raise self.error(key if isinstance(key, str) else str(key), f"unknown key{hint}")
