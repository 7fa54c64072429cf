"""Configs declared once: frozen dataclasses whose fields carry their ranges
(`In`, `Each`), validated on load by pydantic, with errors in one form:

    FILE: field 'hexacopter.mass_kg': must be in [0.1, 50], got -2

Why pydantic (over msgspec): its errors are structured (the field's location, the
kind of failure, the bound, the input), so each maps onto that message with the
field's own range; it validates the standard-library dataclasses the code already
uses, nested and with aliases; msgspec reports one error as a formatted string.

A field's range sits on the field:

    mass_kg: Annotated[float, In(0.1, 50.0)]
    inertia_kgm2: Annotated[Vec3, Each(1e-5, 10.0)]

Numbers are strict (a bool or a string is not a number), finite, and an int is a
float where a float is asked for. A check across fields raises `FieldProblem` in
the dataclass's `__post_init__`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args, get_origin

import annotated_types as at
from pydantic import AllowInfNan, ConfigDict, Strict, TypeAdapter, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import core_schema

from onboard.errors import ConfigError

__all__ = [
    "TABLE",
    "Each",
    "FieldProblem",
    "In",
    "Vec2",
    "Vec3",
    "Vec8",
    "as_table",
    "check",
    "expected",
    "field_name",
    "finite_number",
    "load",
    "read_toml",
    "validate",
]

T = TypeVar("T")

TABLE = ConfigDict(extra="forbid")  # every config dataclass: an unknown field is an error

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Vec8 = tuple[float, float, float, float, float, float, float, float]


@dataclass(frozen=True)
class In(at.GroupedMetadata):
    """A number in [lo, hi] (an int field: an integer in [lo, hi])."""

    lo: float
    hi: float

    def __iter__(self) -> Iterator[Any]:
        yield Strict()
        yield AllowInfNan(False)
        yield at.Ge(self.lo)
        yield at.Le(self.hi)


@dataclass(frozen=True)
class Each:
    """A fixed-length tuple of numbers, each in [lo, hi]."""

    lo: float
    hi: float

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> core_schema.CoreSchema:
        n = len(get_args(source))
        item = core_schema.float_schema(strict=True, allow_inf_nan=False, ge=self.lo, le=self.hi)
        return core_schema.tuple_schema([item] * n)


class FieldProblem(ValueError):
    """A check across fields failed: the field to name and what is wrong with it."""

    def __init__(self, field: str, what: str) -> None:
        super().__init__(what)
        self.field, self.what = field, what


# -- describing a field ---------------------------------------------------------------


def _unwrap(hint: Any) -> tuple[Any, list[Any]]:
    """The type under Annotated and the metadata on it."""
    meta: list[Any] = []
    while get_origin(hint) is Annotated:
        hint, *more = get_args(hint)
        meta = [*more, *meta]
    return hint, meta


def _key(name: str, hint: Any) -> str:
    """The name a file uses for a field: its alias when it has one."""
    _, meta = _unwrap(hint)
    return next((m.alias for m in meta if isinstance(m, FieldInfo) and m.alias), None) or name


def _hints(cls: type) -> dict[str, Any]:
    """A dataclass's fields by the name a file uses."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return {_key(name, hint): hint for name, hint in hints.items()}


def _optional(base: Any) -> Any:
    """X for X | None."""
    if get_origin(base) in (typing.Union, types.UnionType):
        args = [a for a in get_args(base) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return base


def _hint_at(cls: type, loc: tuple[str | int, ...]) -> Any:
    """The annotation of the field at loc (None when loc names no declared field)."""
    hint: Any = cls
    for part in loc:
        base, _ = _unwrap(hint)
        base = _optional(base)
        if isinstance(part, int):
            args = get_args(base)
            if not args:
                return None
            hint = args[0] if get_origin(base) in (list, tuple) else None
            continue
        if not (isinstance(base, type) and dataclasses.is_dataclass(base)):
            return None
        hint = _hints(base).get(part)
        if hint is None:
            return None
    return hint


def _fmt(x: float) -> str:
    return f"{x:g}"


def _resolve(hint: Any) -> tuple[Any, list[Any]]:
    """The type and metadata of a field, through Annotated and X | None."""
    base, meta = _unwrap(hint)
    base, more = _unwrap(_optional(base))
    return base, [*meta, *more]


def describe(hint: Any, name: str) -> str:
    """What a field expects: 'a number in [0.1, 50]', 'one of a, b', 'a table [x]'..."""
    base, meta = _resolve(hint)
    for m in meta:
        if isinstance(m, In):
            if base is int:
                return f"an integer in [{int(m.lo)}, {int(m.hi)}]"
            return f"a number in [{_fmt(m.lo)}, {_fmt(m.hi)}]"
        if isinstance(m, Each):
            return f"a list of {len(get_args(base))} numbers in [{_fmt(m.lo)}, {_fmt(m.hi)}]"
    return _describe_type(base, meta, name)


_TYPE_NAMES = {str: "a string", bool: "true or false"}


def _describe_type(base: Any, meta: list[Any], name: str) -> str:
    if get_origin(base) is Literal:
        return "one of " + ", ".join(str(a) for a in get_args(base))
    if base in _TYPE_NAMES:
        return _TYPE_NAMES[base]
    if isinstance(base, type) and dataclasses.is_dataclass(base):
        return f"a table [{name}]"
    if get_origin(base) in (list, tuple):
        lo, hi = _length(meta)
        return f"{lo} to {hi} tables [[{name}]]"
    return "a value"


def _length(meta: list[Any]) -> tuple[int, int]:
    lo, hi = 0, 0
    for m in meta:
        if isinstance(m, FieldInfo):
            for c in m.metadata:
                if isinstance(c, at.MinLen):
                    lo = c.min_length
                if isinstance(c, at.MaxLen):
                    hi = c.max_length
        if isinstance(m, at.Len):
            lo, hi = m.min_length, m.max_length or 0
    return lo, hi


def expected(cls: type, field: str) -> str:
    """What a dataclass's field expects, as an error says it ('a number in [0, 1]')."""
    return describe(_hint_at(cls, (field,)), field)


def field_name(loc: tuple[str | int, ...]) -> str:
    """('grasp', 0, 'r_O_m', 2) -> 'grasp[0].r_O_m[2]'."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


# -- errors in the project's form -----------------------------------------------------


_UNKNOWN = "unknown field (check its spelling)"
_UNKNOWN_KINDS = ("extra_forbidden", "unexpected_keyword_argument")
_TABLE_KINDS = ("dataclass_type", "model_type", "dict_type", "model_attributes_type")
_TYPE_KINDS = ("float_type", "float_parsing", "finite_number", "int_type", "int_from_float",
               "bool_type", "string_type")  # fmt: skip
_RANGE_KINDS = ("greater_than_equal", "less_than_equal")
_LIST_KINDS = ("list_type", "tuple_type", "too_short", "too_long")


def _what(err: Mapping[str, Any], hint: Any, name: str) -> str:
    """The message for one pydantic error on the field `name` declared as `hint`."""
    kind, value = err["type"], err.get("input")
    base, meta = _resolve(hint) if hint is not None else (None, [])
    expect = describe(hint, name.split(".")[-1].split("[")[0]) if hint is not None else "a value"
    rng = next((m for m in meta if isinstance(m, In | Each)), None)
    if kind in _RANGE_KINDS and rng is not None:
        if base is int:
            return f"must be in [{int(rng.lo)}, {int(rng.hi)}], got {value}"
        return f"must be in [{_fmt(rng.lo)}, {_fmt(rng.hi)}], got {value:g}"
    if kind in _LIST_KINDS:
        return _bad_list(kind, value, isinstance(rng, Each), meta, expect, name)
    simple = {
        "missing": f"missing; expected {expect}",
        "literal_error": f"must be {expect}; got {value!r}",
        **dict.fromkeys(_UNKNOWN_KINDS, _UNKNOWN),
        **dict.fromkeys(_TABLE_KINDS, "must be a table"),
        **dict.fromkeys(_TYPE_KINDS, f"must be {expect}, got {value!r}"),
    }
    return simple.get(kind, str(err.get("msg", kind)))


def _bad_list(kind: str, value: Any, vector: bool, meta: list[Any], expect: str, name: str) -> str:
    if vector:
        return f"must be {expect}, got {value!r}"
    lo, hi = _length(meta)
    if kind in ("too_short", "too_long") and isinstance(value, list):
        return f"must have {lo} to {hi} entries, got {len(value)}"
    return f"must be an array of tables ([[{name}]])"


def _first_error(exc: ValidationError) -> dict[str, Any]:
    """The error to report: a field's own before an unknown field (as a reader that
    checks each table's fields, then what is left over)."""
    errs = list(exc.errors())
    own = [e for e in errs if e["type"] not in _UNKNOWN_KINDS]
    return dict((own or errs)[0])


def config_error(exc: ValidationError, cls: type, file: Path | str) -> ConfigError:
    """The ConfigError naming the file, the field and the allowed range."""
    err = _first_error(exc)
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, ConfigError):  # from a file this one names: as it was
        return cause
    loc: tuple[str | int, ...] = tuple(err["loc"])
    if isinstance(cause, FieldProblem):
        return ConfigError(f"{file}: field '{field_name((*loc, cause.field))}': {cause.what}")
    if err["type"] == "missing" and loc and isinstance(loc[-1], int):
        loc = loc[:-1]  # a tuple too short: the tuple's own error
        err["type"] = "too_short"
    hint = _hint_at(cls, loc)
    if hint is not None and isinstance(loc[-1], int) and err["type"] != "missing":
        parent = _hint_at(cls, loc[:-1])
        _, meta = _unwrap(parent)
        each = next((m for m in meta if isinstance(m, Each)), None)
        if each is not None:  # one element of a vector
            hint = Annotated[float, In(each.lo, each.hi)]
    elif hint is None and len(loc) > 1 and isinstance(loc[-1], int):
        hint = _hint_at(cls, loc[:-1])
        loc = loc[:-1]
    name = field_name(loc)
    return ConfigError(f"{file}: field '{name}': {_what(err, hint, name)}")


_ADAPTERS: dict[type, TypeAdapter[Any]] = {}


def _adapter(cls: type) -> TypeAdapter[Any]:
    """pydantic's validator of a config dataclass, built once (it costs milliseconds)."""
    adapter = _ADAPTERS.get(cls)
    if adapter is None:
        adapter = _ADAPTERS[cls] = TypeAdapter(cls)
    return adapter


def validate(cls: type[T], data: Any, file: Path | str) -> T:
    """data (a parsed TOML table) as cls, or a ConfigError in the project's form."""
    if not isinstance(data, dict):
        raise ConfigError(f"{file}: must be a table")
    try:
        return typing.cast(T, _adapter(cls).validate_python(data))
    except ValidationError as exc:
        raise config_error(exc, cls, file) from None


def as_table(obj: Any) -> dict[str, Any]:
    """A config dataclass as the TOML table it is read from (aliases, no None), for
    tomli-w: a file the bench writes is the typed config serialised."""
    out: dict[str, Any] = {}
    init = {f.name for f in dataclasses.fields(obj) if f.init}
    for name, hint in typing.get_type_hints(type(obj), include_extras=True).items():
        value = getattr(obj, name)
        if name not in init or value is None:
            continue
        key = _key(name, hint)
        if dataclasses.is_dataclass(value):
            out[key] = as_table(value)
        elif isinstance(value, tuple | list):
            out[key] = [as_table(v) if dataclasses.is_dataclass(v) else v for v in value]
        else:
            out[key] = value
    return out


def read_toml(path: Path) -> dict[str, Any]:
    """A TOML file's contents; a missing or malformed file is a ConfigError."""
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text ({exc.reason})") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: a directory, not a file") from None


def load(cls: type[T], path: Path) -> T:
    """A TOML file as cls (ConfigError: missing, not TOML, or invalid)."""
    return validate(cls, read_toml(path), path)


def check(obj: Any, name: str) -> None:
    """Validate a dataclass built in code against its declared ranges (ValueError
    "NAME.FIELD = VALUE: must be in [lo, hi]")."""
    cls = type(obj)
    try:
        _adapter(cls).validate_python(as_table(obj))
    except ValidationError as exc:
        err = _first_error(exc)
        loc = tuple(err["loc"])
        hint = _hint_at(cls, loc)
        _, meta = _resolve(hint) if hint is not None else (None, [])
        rng = next((m for m in meta if isinstance(m, In)), None)
        bound = f"[{rng.lo}, {rng.hi}]" if rng is not None else "range"
        what = f"{name}.{field_name(loc)} = {err.get('input')}: must be in {bound}"
        raise ValueError(what) from None


def finite_number(text: str, where: str) -> float:
    """A command-line number (ConfigError "WHERE: 'TEXT' is not a finite number")."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigError(f"{where}: {text!r} is not a finite number")
    return value
