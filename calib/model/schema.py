"""One validator for a TOML table of typed keys with defaults: a run spec's sections, a campaign's stage tables and
the plain keys of a campaign's [loop] are each a table of Fields, checked by validate_table.

Pure (the standard library and calib.errors): every error is a SpecError of one line naming the key, what it must be,
what it got and, where the default makes one, an example. A field whose default is REQUIRED must be given. Checks
across keys stay with the callers.
"""
from __future__ import annotations

import copy
import difflib
import json
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any, NamedTuple, cast

from ..errors import SpecError


class _Required:
    """The type of REQUIRED: a default meaning "no default, the key must be given"."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()  # Field(REQUIRED, kind, description): a missing key is a SpecError


class Field(NamedTuple):
    """One key of a table: its default, its kind (a key of KINDS) and a one-line description. A tuple, so that
    field[0] is the default, field[1] the kind and field[2] the description."""

    default: Any
    kind: str
    description: str


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)  # a bool is never a number


def _whole(v: Any) -> bool:
    return _number(v) and math.isfinite(v) and v == int(v)  # 2.0 is whole too (factor values are floats)


def _positive_whole(v: Any) -> bool:
    return _whole(v) and v >= 1


# kind -> (what a value must be, in the error's words; accepts(value); the value as stored)
#   real: a finite number, stored as a float; pos (> 0), nonneg (>= 0), ratio (a critical damping ratio, >= 0) and
#   frac (0..1) the same with a range; number: a finite number kept as written (an integer stays an integer).
#   int (any sign), int0 (>= 0), int+ (>= 1): a whole number, stored as an int.
#   str, bool: exactly that TOML type. list, table: any TOML array / table (the caller checks its items).
#   ints: a list of positive whole numbers, names: a list of strings, each stored as a tuple.
KINDS: dict[str, tuple[str, Callable[[Any], bool], Callable[[Any], Any]]] = {
    **{k: ("a number", _number, float) for k in ("real", "pos", "nonneg", "ratio", "frac")},
    "number": ("a number", _number, lambda v: v),
    "int": ("a whole number", _whole, int),
    "int0": ("a whole number >= 0", lambda v: _whole(v) and v >= 0, int),
    "int+": ("a positive integer", _positive_whole, int),
    "str": ("a string", lambda v: isinstance(v, str), lambda v: v),
    "bool": ("true or false", lambda v: isinstance(v, bool), lambda v: v),
    "list": ("a list", lambda v: isinstance(v, list), lambda v: v),
    "table": ("a table", lambda v: isinstance(v, Mapping), lambda v: v),
    "ints": ("a list of positive integers", lambda v: isinstance(v, list) and all(map(_positive_whole, v)),
             lambda v: tuple(int(s) for s in v)),
    "names": ("a list of names", lambda v: isinstance(v, list) and all(isinstance(s, str) for s in v), tuple),
}
# range of the number kinds: (holds(x), what x must be and the fix)
_RANGES: dict[str, tuple[Callable[[float], bool], str]] = {
    "pos": (lambda x: x > 0, "> 0, got {!r}: give a positive value"),
    "nonneg": (lambda x: x >= 0, ">= 0, got {!r}"),
    "ratio": (lambda x: x >= 0, ">= 0, got {!r}"),
    "frac": (lambda x: 0 <= x <= 1, "between 0 and 1, got {!r}"),
}


def _example(value: Any) -> str | None:
    """``value`` as a TOML value for an error's example, or None if it makes no example (None, REQUIRED, empty, a
    table)."""
    if value is None or value is REQUIRED or isinstance(value, Mapping) or (
            isinstance(value, (str, list, tuple)) and not value):
        return None
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        items = [_example(v) for v in value]
        return None if None in items else "[" + ", ".join(cast("list[str]", items)) + "]"  # no None: checked
    return repr(value)


def check_value(field: Field, key: str, value: Any, name: str) -> Any:
    """``value`` of key ``key`` checked against its field and stored as its kind says; ``name`` names the key in
    the error (e.g. ``c.toml: [ccd].alpha_out``)."""
    if field.kind not in KINDS:
        raise ValueError(f"{key}: unknown field kind {field.kind!r}; known: {', '.join(KINDS)}")
    what, accepts, stored = KINDS[field.kind]
    if not accepts(value):
        ex = _example(field.default)
        fix = f"; give {what}, e.g. {key} = {ex}" if ex else ""
        raise SpecError(f"{name} must be {what}, got {value!r}{fix}")
    value = stored(value)
    if what == "a number":
        if not math.isfinite(value):
            raise SpecError(f"{name} must be finite, got {value!r}")
        holds, rule = _RANGES.get(field.kind, (None, ""))
        if holds is not None and not holds(value):
            raise SpecError(f"{name} must be {rule.format(value)}")
    return value


def _unknown(key: str, known: list[str], where: str, section: str | None) -> SpecError:
    near = difflib.get_close_matches(str(key), known, n=1)
    if section is None:
        hint = f"did you mean {near[0]!r}? " if near else ""
        return SpecError(f"{where}: unknown key {key!r}; {hint}known: {', '.join(known)}")
    hint = f"did you mean [{section}].{near[0]}? " if near else ""
    return SpecError(f"{where}unknown key [{section}].{key}; {hint}known keys in [{section}]: {', '.join(known)}")


def _missing(key: str, field: Field, where: str, section: str | None) -> SpecError:
    if section is None:
        return SpecError(f"{where}: missing key {key!r} ({field.description})")
    return SpecError(f"{where}missing key [{section}].{key} ({field.description})")


def validate_table(table: Any, fields: Mapping[str, Field], where: str = "", section: str | None = None, *,
                   more_known: Iterable[str] = (), fill_defaults: bool = False) -> dict[str, Any]:
    """The keys of one TOML table, each checked against its Field and stored as its kind says; an unknown key, a
    value of the wrong kind or out of its range is a SpecError (the first, in the table's order), and then a missing
    REQUIRED field (the first, in the fields' order).

    ``where`` starts every message. With ``section`` (a top-level table, ``where`` the file, e.g. "c.toml: ") a key
    is named ``c.toml: [section].key``; without, ``where`` names the table itself (e.g. "c.toml: [loop]") and a key
    is ``c.toml: [loop].key``. ``more_known``: keys of the table checked elsewhere (its sub-tables): not unknown,
    and listed among the known keys. Returns the keys given, in the table's order, or with ``fill_defaults`` every
    field, in the fields' order (a copy of its default where not given).
    """
    loc = where if section is None else f"{where}[{section}]"
    if not isinstance(table, Mapping):
        raise SpecError(f"{loc} must be a table")
    others = tuple(more_known)
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key in fields:
            out[key] = check_value(fields[key], key, value, f"{loc}.{key}")
        elif key not in others:
            raise _unknown(key, [*fields, *others], where, section)
    for key, f in fields.items():
        if f.default is REQUIRED and key not in out:
            raise _missing(key, f, where, section)
    if fill_defaults:
        return {k: out[k] if k in out else copy.deepcopy(f.default) for k, f in fields.items()}
    return out


__all__ = ["KINDS", "REQUIRED", "Field", "check_value", "validate_table"]
