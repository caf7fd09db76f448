"""Scenario values: :class:`ScenarioError` and the conversion of TOML values by field kind.

Every field of a section carries a kind (``field.metadata["kind"]``: ``"float"``, ``"points?"``,
...). Its converter checks the type, turns lists into tuples and raises a one-line
:class:`ScenarioError` that names the field path and shows the value as the user would write it
in TOML.
"""

from __future__ import annotations

import datetime
import difflib
import json
import math
import numbers
from collections.abc import Callable, Iterable, Mapping
from dataclasses import field
from typing import Any

import numpy as np

__all__ = ["ScenarioError"]

_TOL = 1e-9  # relative tolerance of the cross-section inequality checks


class ScenarioError(ValueError):
    """Bad scenario input. The message is one line naming the field path and its value.

    Attributes
    ----------
    path : str or None
        Dotted field path (``"motion.speed_mps"``), when one field is to blame.
    """

    def __init__(self, message: str, *, path: str | None = None) -> None:
        super().__init__(message)
        self.path = path


#: Nested arrays and tables deeper than this are shown as ``[...]`` in messages.
_FMT_DEPTH = 6
#: Integers with more digits than this are shown by their digit count.
_FMT_DIGITS = 40


def _fmt_float(x: float, typed: bool) -> str:
    """A float with 12 significant digits; ``typed``: always recognisably a float (``14.0``)."""
    text = f"{x:.12g}"
    return text + ".0" if typed and not any(c in text for c in ".ein") else text


def _fmt_int(x: int) -> str:
    if abs(x) < 10**_FMT_DIGITS:
        return str(x)
    return f"{'-' if x < 0 else ''}<an integer of {int(math.log10(abs(x))) + 1} digits>"


def _fmt_at(value: Any, depth: int, typed: bool = False) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return _fmt_int(int(value))
    if isinstance(value, numbers.Real):
        return _fmt_float(float(value), typed)
    if isinstance(value, str):
        return json.dumps(value if len(value) <= 200 else value[:200] + "...", ensure_ascii=False)
    if isinstance(value, datetime.date | datetime.time):  # TOML dates and times
        return value.isoformat()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple | Mapping):
        if depth >= _FMT_DEPTH:
            return "{...}" if isinstance(value, Mapping) else "[...]"
        if isinstance(value, Mapping):
            items = (f"{k} = {_fmt_at(v, depth + 1, typed)}" for k, v in list(value.items())[:50])
            return "{" + ", ".join(items) + "}"
        return "[" + ", ".join(_fmt_at(v, depth + 1, typed) for v in list(value)[:50]) + "]"
    return repr(value)


def _fmt(value: Any, limit: int = 160, *, typed: bool = False) -> str:
    """A value as the user would write it in TOML, shortened to ``limit`` characters.

    TOML dates and times in their TOML form (``1979-05-27``); arrays nested deeper than six
    levels show as ``[...]``. With ``typed`` (for type errors) floats always read as floats
    (``14.0``, not ``14``).
    """
    text = _fmt_at(value, 0, typed).replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 5] + " ...]"


def _tname(value: Any) -> str:
    """The TOML type name of a value (``"float"``, ``"local date"``, ...)."""
    if isinstance(value, datetime.datetime):
        return "offset date-time" if value.tzinfo is not None else "local date-time"
    if isinstance(value, datetime.date):
        return "local date"
    if isinstance(value, datetime.time):
        return "local time"
    if isinstance(value, bool | np.bool_):
        return "boolean"
    if isinstance(value, numbers.Integral):
        return "integer"
    if isinstance(value, numbers.Real):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list | tuple | np.ndarray):
        return "list"
    if isinstance(value, Mapping):
        return "table"
    return type(value).__name__


def _type_error(path: str, value: Any, expected: str) -> ScenarioError:
    return ScenarioError(
        f"{path}={_fmt(value, typed=True)} must be {expected}, got {_tname(value)}", path=path
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _to_float(path: str, value: Any) -> float:
    if not _is_number(value):
        raise _type_error(path, value, "a number")
    try:
        x = float(value)
    except OverflowError:  # an integer beyond the float range
        x = math.inf
    if not math.isfinite(x):
        raise ScenarioError(f"{path}={_fmt(value)} must be finite", path=path)
    return x


#: TOML integers are 64-bit signed.
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


def _to_int(path: str, value: Any) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
        raise _type_error(path, value, "an integer")
    x = int(value)
    if not _INT_MIN <= x <= _INT_MAX:
        raise ScenarioError(f"{path}={_fmt(x)} does not fit a 64-bit integer (TOML)", path=path)
    return x


def _to_bool(path: str, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise _type_error(path, value, "true or false")
    return bool(value)


def _to_str(path: str, value: Any) -> str:
    if not isinstance(value, str):
        raise _type_error(path, value, "a string")
    return value


def _as_list(path: str, value: Any, expected: str) -> list[Any]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple):
        raise _type_error(path, value, expected)
    return list(value)


def _to_floats(path: str, value: Any) -> tuple[float, ...]:
    items = _as_list(path, value, "a list of numbers")
    return tuple(_to_float(f"{path}[{i}]", v) for i, v in enumerate(items))


def _to_points(path: str, value: Any) -> tuple[tuple[float, float], ...]:
    items = _as_list(path, value, "a list of [x, y] pairs")
    out = []
    for i, p in enumerate(items):
        pair = _to_floats(f"{path}[{i}]", _as_list(f"{path}[{i}]", p, "an [x, y] pair"))
        if len(pair) != 2:
            raise ScenarioError(
                f"{path}[{i}]={_fmt(p)} must be an [x, y] pair, got {len(pair)} numbers",
                path=path,
            )
        out.append((pair[0], pair[1]))
    return tuple(out)


def _to_matrices(path: str, value: Any) -> tuple[tuple[tuple[float, float], ...], ...]:
    items = _as_list(path, value, "a list of 2x2 matrices [[a, b], [c, d]]")
    out = []
    for i, m in enumerate(items):
        rows = _to_points(f"{path}[{i}]", m)
        if len(rows) != 2:
            raise ScenarioError(
                f"{path}[{i}]={_fmt(m)} must be a 2x2 matrix [[a, b], [c, d]]", path=path
            )
        out.append(rows)
    return tuple(out)


def _optional(convert: Callable[[str, Any], Any]) -> Callable[[str, Any], Any]:
    return lambda path, value: None if value is None else convert(path, value)


_CONVERTERS: dict[str, Callable[[str, Any], Any]] = {
    "float": _to_float,
    "int": _to_int,
    "bool": _to_bool,
    "str": _to_str,
    "floats": _to_floats,
    "points": _to_points,
    "matrices": _to_matrices,
    "floats?": _optional(_to_floats),
    "points?": _optional(_to_points),
    "str?": _optional(_to_str),
}


def _field(default: Any, kind: str) -> Any:
    return field(default=default, metadata={"kind": kind})


def _suggest(word: str, options: Iterable[str]) -> str:
    match = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {match[0]}?" if match else ""
