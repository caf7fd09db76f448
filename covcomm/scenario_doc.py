"""The scenario reference: a markdown table of every TOML key, generated from the dataclasses.

The scenario dataclasses of :mod:`covcomm.scenario` are the one source of defaults, and each
section class documents its keys in a numpy-style ``Attributes`` section (type spec, unit,
description). :func:`reference_markdown` turns the two into one table, in schema order (the
top-level keys, then the sections and their keys in declaration order), so the reference in
``docs/scenarios.md`` cannot drift from the code::

    python -m covcomm.scenario_doc                           # print the table
    python -m covcomm.scenario_doc --write docs/scenarios.md # replace its marked region

The region is everything between the lines ``<!-- scenario-reference:start -->`` and
``<!-- scenario-reference:end -->``.

Examples
--------
>>> table = reference_markdown()
>>> any(line.startswith("| `motion.speed_mps` | float | m/s | `0.1` |")
...     for line in table.splitlines())
True
>>> unit_from_suffix("control_period_s"), unit_from_suffix("speed_mps"), unit_from_suffix("count")
('s', 'm/s', '')
"""

from __future__ import annotations

import argparse
import inspect
import math
import re
import sys
from collections.abc import Iterator, Sequence
from dataclasses import MISSING, Field, dataclass, fields
from pathlib import Path
from typing import Any

from covcomm.scenario import Scenario

__all__ = [
    "END_MARKER",
    "START_MARKER",
    "KeyDoc",
    "attribute_docs",
    "format_toml",
    "main",
    "reference_markdown",
    "reference_rows",
    "replace_region",
    "unit_from_suffix",
]

START_MARKER = "<!-- scenario-reference:start -->"
END_MARKER = "<!-- scenario-reference:end -->"

#: Key-name suffix → unit (units live in key names). Longest suffix wins.
_SUFFIX_UNITS: dict[str, str] = {
    "_m": "m",
    "_m2": "m²",
    "_s": "s",
    "_mps": "m/s",
    "_mps2": "m/s²",
    "_rad": "rad",
    "_radps": "rad/s",
    "_hz": "Hz",
}

#: Field kind (``field.metadata["kind"]`` in covcomm.scenario) → TOML type, as a user writes it.
_KIND_TYPES: dict[str, str] = {
    "float": "float",
    "int": "integer",
    "bool": "boolean",
    "str": "string",
    "floats": "array of floats",
    "points": "array of [x, y]",
    "matrices": "array of [[a, b], [c, d]]",
    "floats?": "array of floats, optional",
    "points?": "array of [x, y], optional",
    "str?": "string, optional",
}

# A leading type token of a numpy-style type spec: a name, a {choice, ...} set, or a shape
# tuple with one level of nesting (``((x, y), ...)``, ``(M, 2, 2)``).
_TYPE_TOKEN = re.compile(r"^(?:float|int|bool|str|\{[^}]*\}|\((?:[^()]|\([^()]*\))*\))")
_SECTION_RULE = re.compile(r"^-{3,}$")
# "Default <value>[, <value>...] [(<remark>)]." in a description, the value a plain literal.
_LITERAL = r'(?:[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?|true|false|"[^"]*"|\((?:[^()]|\([^()]*\))*\))'
_DEFAULT_SENTENCE = re.compile(
    rf"\s*\bDefault:? (?P<values>{_LITERAL}(?:, {_LITERAL})*)(?: \((?P<remark>[^()]*)\))?\.(?=\s|$)"
)


@dataclass(frozen=True, kw_only=True)
class KeyDoc:
    """One row of the reference.

    Attributes
    ----------
    path : str
        ``section.key``, or ``key`` for a top-level key.
    type : str
        TOML type, e.g. ``"float"``, ``"array of [x, y], optional"``.
    unit : str
        From the docstring's type spec, else from the key's suffix; ``""`` when none.
    default : Any
        The dataclass default (None: unset, the key is derived).
    description : str
        The docstring's description, joined into one line, without its "Default <literal>."
        sentence (the default column shows the dataclass value).
    """

    path: str
    type: str
    unit: str
    default: Any
    description: str


def unit_from_suffix(name: str) -> str:
    """The unit a key's name carries in its suffix (``_m`` → m, ``_mps`` → m/s), else ``""``."""
    for suffix in sorted(_SUFFIX_UNITS, key=len, reverse=True):
        if name.endswith(suffix):
            return _SUFFIX_UNITS[suffix]
    return ""


def _unit_from_spec(spec: str) -> str:
    """The unit in a type spec: ``"float, m/s"`` → m/s, ``"(N,) rad or None"`` → rad."""
    rest = _TYPE_TOKEN.sub("", spec.strip(), count=1)
    rest = re.sub(r"\s+or None$", "", rest.strip())
    rest = re.sub(r"\s*\([^()]*\)$", "", rest)  # a trailing remark: "1/m² (a density ...)"
    return rest.strip(" ,")


def attribute_docs(cls: type) -> dict[str, tuple[str, str]]:
    """name → (type spec, one-line description) from the ``Attributes`` section of ``cls``.

    An entry ``a, b : float`` documents both ``a`` and ``b``. Entries without ``:`` (a list of
    names only) are kept with an empty type spec.
    """
    lines = (inspect.getdoc(cls) or "").splitlines()
    try:
        start = next(
            i
            for i in range(len(lines) - 1)
            if lines[i].strip() == "Attributes" and _SECTION_RULE.match(lines[i + 1].strip())
        )
    except StopIteration:
        return {}
    entries: list[tuple[list[str], str, list[str]]] = []
    for i in range(start + 2, len(lines)):
        line = lines[i]
        if i + 1 < len(lines) and _SECTION_RULE.match(lines[i + 1].strip()) and line.strip():
            break  # the next section (Raises, Examples, ...)
        if not line.strip():
            continue
        if not line.startswith((" ", "\t")):
            head, _, spec = line.partition(" : ")
            names = [n.strip() for n in head.split(",") if n.strip()]
            entries.append((names, spec.strip(), []))
        elif entries:
            entries[-1][2].append(line.strip())
    out: dict[str, tuple[str, str]] = {}
    for names, spec, text in entries:
        for name in names:
            out[name] = (spec, " ".join(text))
    return out


def _without_default(description: str) -> str:
    """The description without its "Default <literal>." sentence (the table has a column for
    it, taken from the dataclass); a remark on the default is kept: "Default 0 (pure
    feed-forward)." → "Default: pure feed-forward."  Prose defaults ("Default: the square")
    are kept as written.
    """

    def keep_remark(m: re.Match[str]) -> str:
        return f" Default: {m['remark']}." if m["remark"] else ""

    return _DEFAULT_SENTENCE.sub(keep_remark, description).strip()


def _key_doc(path: str, f: Field[Any], docs: dict[str, tuple[str, str]], owner: type) -> KeyDoc:
    if f.name not in docs:
        raise ValueError(
            f"{path} is not documented in the Attributes section of {owner.__name__}; "
            "document it there (type spec, unit, description)"
        )
    spec, description = docs[f.name]
    kind = f.metadata.get("kind")
    if kind not in _KIND_TYPES:
        raise ValueError(f"{path}: unknown field kind {kind!r} (known: {', '.join(_KIND_TYPES)})")
    type_name = _KIND_TYPES[kind]
    if kind == "str" and spec.startswith("{"):
        type_name = f"string, one of {spec.strip('{}')}"
    documented, by_suffix = _unit_from_spec(spec), unit_from_suffix(f.name)
    if documented and by_suffix and documented != by_suffix:
        raise ValueError(
            f"{path}: the docstring says unit {documented!r}, the key's suffix says {by_suffix!r}"
        )
    if f.default is not MISSING:
        default = f.default
    elif f.default_factory is not MISSING:
        default = f.default_factory()
    else:
        raise ValueError(f"{path} has no default")
    return KeyDoc(
        path=path,
        type=type_name,
        unit=documented or by_suffix,
        default=default,
        description=_without_default(description),
    )


def reference_rows() -> Iterator[KeyDoc]:
    """Every scenario key in schema order: top-level keys, then each section's keys."""
    top = [f for f in fields(Scenario) if "section" not in f.metadata]
    top_docs = attribute_docs(Scenario)
    for f in top:
        yield _key_doc(f.name, f, top_docs, Scenario)
    for s in fields(Scenario):
        if "section" not in s.metadata:
            continue
        cls = s.metadata["section"]
        docs = attribute_docs(cls)
        for f in fields(cls):
            yield _key_doc(f"{s.name}.{f.name}", f, docs, cls)


def format_toml(value: Any) -> str:
    """A default as a TOML value (``tomllib`` reads it back equal, with the same types).

    >>> format_toml(((0.0, 0.5), (2.0, 1e-5))), format_toml(True), format_toml("scaled")
    ('[[0.0, 0.5], [2.0, 1e-5]]', 'true', '"scaled"')
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"default {value} has no TOML literal this table supports")
        return re.sub(r"e([+-]?)0*(\d)", r"e\1\2", repr(value))  # 1e-05 → 1e-5
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(format_toml(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def reference_markdown() -> str:
    """The scenario reference as a markdown table, one row per key, ending in a newline."""
    rows = ["| key | type | unit | default | description |", "|---|---|---|---|---|"]
    for row in reference_rows():
        default = "unset" if row.default is None else f"`{format_toml(row.default)}`"
        cells = (f"`{row.path}`", row.type, row.unit or "—", default, row.description)
        rows.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(rows) + "\n"


def replace_region(text: str, body: str) -> str:
    """``text`` with the lines between the two markers replaced by ``body``.

    Raises
    ------
    ValueError
        A marker missing, duplicated, not on a line of its own, or out of order.
    """
    lines = text.splitlines(keepends=True)
    found = {}
    for marker in (START_MARKER, END_MARKER):
        at = [i for i, line in enumerate(lines) if line.strip() == marker]
        if len(at) != 1:
            raise ValueError(f"expected the line {marker} exactly once, found it {len(at)} times")
        found[marker] = at[0]
    start, end = found[START_MARKER], found[END_MARKER]
    if end < start:
        raise ValueError(f"{END_MARKER} comes before {START_MARKER}")
    if body and not body.endswith("\n"):
        body += "\n"
    head = "".join(lines[: start + 1])
    if not head.endswith("\n"):
        head += "\n"
    return head + body + "".join(lines[end:])


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m covcomm.scenario_doc [--write FILE]``; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m covcomm.scenario_doc",
        description="Print the scenario reference table, or write it into a file's marked region.",
    )
    parser.add_argument(
        "--write",
        type=Path,
        metavar="FILE",
        help=f"replace the lines between {START_MARKER} and {END_MARKER} in FILE",
    )
    args = parser.parse_args(argv)
    table = reference_markdown()
    if args.write is None:
        sys.stdout.write(table)
        return 0
    try:
        text = args.write.read_text(encoding="utf-8")
        new = replace_region(text, table)
    except (OSError, ValueError) as e:
        print(f"error: {args.write}: {e}", file=sys.stderr)
        return 2
    if new != text:
        args.write.write_text(new, encoding="utf-8")
    print(f"{args.write}: scenario reference {'updated' if new != text else 'up to date'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
