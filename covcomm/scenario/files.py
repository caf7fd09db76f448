"""Scenario files: :func:`load_scenario` (a built-in or a TOML file of overrides) and
:func:`dump_toml` (the fully resolved scenario, as written to a run directory).
"""

from __future__ import annotations

import json
import os
import re
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.scenario.builtin import BUILTINS, builtin_scenario
from covcomm.scenario.schema import _SECTIONS, _TOP_KEYS, Scenario, from_dict, to_dict
from covcomm.scenario.values import ScenarioError

__all__ = ["dump_toml", "load_scenario", "parse_toml"]


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest round-trip repr is valid TOML for finite floats
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _toml_entry(key: str, value: Any) -> list[str]:
    if isinstance(value, list) and value and isinstance(value[0], list):
        return [f"{key} = ["] + [f"  {_toml_value(v)}," for v in value] + ["]"]
    return [f"{key} = {_toml_value(value)}"]


def dump_toml(scenario: Scenario) -> str:
    """The fully resolved scenario as TOML: every key, ``tomllib`` reads it back equal.

    Unset optional keys (the default start) are written as comments with their derived values.
    """
    data = to_dict(scenario)
    lines = ["# covcomm scenario, fully resolved (every key; defaults included)"]
    for key in _TOP_KEYS:
        if key in data:
            lines += _toml_entry(key, data[key])
    for name, cls in _SECTIONS.items():
        lines += ["", f"[{name}]"]
        for f in fields(cls):
            if f.name in data[name]:
                lines += _toml_entry(f.name, data[name][f.name])
        if name == "robots":
            if scenario.robots.positions is None:
                derived = np.round(scenario.initial_positions(), 6).tolist()
                lines += [f"# positions unset: the {scenario.robots.layout} layout, i.e."]
                lines += ["# " + s for s in _toml_entry("positions", derived)]
            if scenario.robots.headings_rad is None:
                derived = np.round(scenario.initial_headings(), 6).tolist()
                lines += ["# headings_rad unset: pointing away from the nearest AP, i.e."]
                lines += ["# " + s for s in _toml_entry("headings_rad", derived)]
    return "\n".join(lines) + "\n"


def parse_toml(source: str, *, where: str) -> dict[str, Any]:
    """``tomllib.loads`` with every failure as one ScenarioError line naming ``where``.

    Besides invalid TOML this covers what tomllib raises other than TOMLDecodeError: arrays or
    tables nested too deeply for Python's recursion limit (RecursionError, from ~500
    levels) and integers beyond Python's digit limit for int() (ValueError, 4300 digits).
    """
    try:
        return tomllib.loads(source)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{where}: invalid TOML: {str(e).splitlines()[0]}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: invalid TOML: arrays or tables nested too deeply") from None
    except ValueError:  # int() refuses integers of more than 4300 digits
        raise ScenarioError(f"{where}: holds an integer of more than 4300 digits") from None


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """A built-in by name, or a TOML file of overrides of the defaults.

    A file without ``name`` is named after its stem. A string that is neither a built-in nor
    an existing file is reported as an unknown built-in, or as a missing file if it looks like
    a path (ends in ``.toml`` or contains a path separator).

    Raises
    ------
    ScenarioError
        Unknown built-in, missing or unreadable file, invalid TOML, or any bad value.
    """
    text = os.fspath(name_or_path)
    if isinstance(name_or_path, str) and text in BUILTINS:
        return builtin_scenario(text)
    path = Path(text)
    if not path.is_file():
        if path.is_dir():
            raise ScenarioError(f"scenario {text} is a directory, not a .toml file")
        if text.endswith(".toml") or os.sep in text or "/" in text:
            raise ScenarioError(f"scenario file not found: {text}")
        return builtin_scenario(text)
    try:
        source = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{text}: cannot read: {e}") from None
    data = parse_toml(source, where=text)
    if "name" not in data:
        data["name"] = re.sub(r"[^A-Za-z0-9._-]", "-", path.stem).lstrip("._-") or "scenario"
    return from_dict(data)
