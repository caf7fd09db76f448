"""The sweep file: parsing, validation, and the plan of runs it describes.

A sweep file (TOML) names a base scenario, the world, an optional duration, the seeds, a
``[grid]`` of scenario keys with lists of values (full product) and a ``[set]`` table applied to
every run::

    scenario = "paper-slow"        # built-in name or a path (relative to the sweep file)
    world = "kinematic"            # or "mujoco"
    duration_s = 5.0               # optional; else the scenario's run.duration_s
    seeds = 10                     # a count (seeds 0..9) or a list [3, 7]
    [grid]                         # full product of every listed key's values
    "motion.speed_mps" = [0.1, 0.3, 0.5]
    "routing.margin" = [0.0, 0.002]
    [set]                          # applied to every run
    "run.stop_when_converged" = false

Instead of ``scenario``, ``family = "teams"`` draws every seed's scenario from a scenario family
(:mod:`covcomm.scenario.families`); with parameters, as a table::

    [family]
    name = "teams"
    robots = [20, 30]

Keys in ``[grid]`` and ``[set]`` are the dotted scenario paths of ``covcomm run --set``, quoted
(``"motion.speed_mps"``) or as sub-tables (``[grid.motion]`` ``speed_mps = [...]``); values are
TOML values of the key's type. A run's scenario is: the base (a family's: its seed's draw), then
``[set]``, then
``duration_s`` (as ``run.duration_s``), then its grid point's values, then ``seed`` = its seed.
The same seed gives the same random draws (start jitter, noise, losses) at every grid point —
common random numbers, so that differences between grid points are not drowned in the spread
between seeds.

:func:`load_sweep` counts the runs first (at most :data:`MAX_RUNS`, grid points × seeds), then
checks everything before anything runs — unknown keys, wrong types, empty or
duplicated lists, and every run's scenario, built up front — and raises a one-line
:class:`SweepError` naming the file, the field and the value. A value that builds but makes the
run fail (an infeasible start, a solver failure) is a failed run, recorded with its error.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from covcomm.scenario import BUILTINS, Scenario, ScenarioError, apply_overrides, load_scenario
from covcomm.sweep.ids import canonical, key_labels, point_id, run_id, value_tokens

__all__ = [
    "MAX_RUNS",
    "WORLDS",
    "PlannedRun",
    "Sweep",
    "SweepError",
    "load_sweep",
    "parse_sweep",
    "toml_value",
]

WORLDS = ("kinematic", "mujoco")
#: The most runs (grid points × seeds) one sweep file may plan: each run's scenario is built
#: and checked before anything runs (a few ms each), and each run is a directory. Counted
#: before anything is built; split a larger study into several sweeps.
MAX_RUNS = 10_000
_KEYS = ("scenario", "family", "world", "duration_s", "seeds", "grid", "set")


class SweepError(ScenarioError):
    """Bad sweep input (the file, its values, the output directory): one line naming the field
    and value. A :class:`~covcomm.scenario.ScenarioError`, so the command line exits 2."""


@dataclass(frozen=True, kw_only=True)
class PlannedRun:
    """One run of a sweep.

    Attributes
    ----------
    id : str
        Run id (`covcomm.sweep.ids`): the run directory's name under ``runs/``.
    point : str
        Id of its grid point (``""`` without a grid).
    grid : tuple of (key, value)
        Its grid values, in grid-key order.
    seed : int
        Its seed (the scenario's ``seed``).
    scenario : Scenario
        Fully built and validated.
    """

    id: str
    point: str
    grid: tuple[tuple[str, Any], ...]
    seed: int
    scenario: Scenario


@dataclass(frozen=True, kw_only=True)
class Sweep:
    """A validated sweep file and its runs.

    Attributes
    ----------
    source : str
        Where it came from (the path as given), for messages.
    text : str
        The file's text, kept verbatim in the sweep directory.
    scenario : str
        The base scenario as written (built-in name or path), or ``family NAME``.
    world : "kinematic" or "mujoco"
    duration_s : float or None
        Simulated seconds of every run, s (None: the scenario's).
    seeds : tuple of int
    grid : tuple of (key, tuple of values)
        In file order.
    set : tuple of (key, value)
    runs : tuple of PlannedRun
        Grid points in product order (the last key varies fastest), and within each the seeds.
    """

    source: str
    text: str
    scenario: str
    world: str
    duration_s: float | None
    seeds: tuple[int, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    set: tuple[tuple[str, Any], ...]
    runs: tuple[PlannedRun, ...]

    @property
    def grid_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.grid)

    def describe(self) -> dict[str, Any]:
        """The sweep as plain JSON-able data (for ``plan.json`` and ``summary.json``)."""
        return {
            "source": self.source,
            "scenario": self.scenario,
            "world": self.world,
            "duration_s": self.duration_s,
            "seeds": list(self.seeds),
            "grid": {k: list(v) for k, v in self.grid},
            "set": dict(self.set),
        }


def toml_value(value: Any) -> str:
    """A TOML value's text (booleans, numbers, strings, lists, inline tables), for ``--set``.

    >>> toml_value([0.1, True, "fixed", float("inf")])
    '[0.1, true, "fixed", inf]'
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        out = value.replace("\\", "\\\\").replace('"', '\\"')
        for ch, esc in (("\n", "\\n"), ("\t", "\\t"), ("\r", "\\r")):
            out = out.replace(ch, esc)
        return f'"{out}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"{type(value).__name__} is not a scenario value")


def _sections() -> set[str]:
    from covcomm.scenario import to_dict

    return {k for k, v in to_dict(Scenario()).items() if isinstance(v, dict)}


def _show(value: Any) -> str:
    try:
        text = toml_value(value)
    except TypeError:
        text = str(value)
    return text if len(text) <= 80 else text[:75] + " ...]"


def _suggest(name: str, options: Any) -> str:
    close = difflib.get_close_matches(name, list(options), n=1)
    return f"; did you mean {close[0]}?" if close else ""


class _Parser:
    def __init__(self, source: str, base_dir: Path) -> None:
        self.source, self.base_dir = source, base_dir

    def error(self, message: str, path: str | None = None) -> SweepError:
        return SweepError(f"{self.source}: {' '.join(message.split())}", path=path)

    def table(self, data: Mapping[str, Any], name: str) -> dict[str, Any]:
        """``[grid]``/``[set]`` flattened to dotted keys (quoted or as sub-tables)."""
        if not isinstance(data, Mapping):
            raise self.error(f"{name}={_show(data)} must be a table", name)
        out: dict[str, Any] = {}
        for key, value in data.items():
            if isinstance(value, Mapping) and "." not in key:
                items = [(f"{key}.{k}", v) for k, v in value.items()]
            else:
                items = [(key, value)]
            for path, v in items:
                if isinstance(v, Mapping):
                    raise self.error(f"[{name}] {path} is a table; give section.key = value", path)
                if path in out:
                    raise self.error(f"[{name}] {path} is given twice", path)
                self.check_path(name, path)
                out[path] = v
        return out

    def check_path(self, name: str, path: str) -> None:
        from covcomm.scenario import parse_override

        if path == "seed":
            raise self.error(f"[{name}] seed: seeds are given by seeds = N or [..]", path)
        if path in _sections():
            raise self.error(
                f"[{name}] {path} names the section [{path}]; give {path}.key = value", path
            )
        try:
            parse_override(f"{path}=0")
        except ScenarioError as e:
            raise self.error(f"[{name}] {str(e).removeprefix('--set ')}", path) from None

    def seeds(self, value: Any) -> tuple[int, ...]:
        bad = self.error(
            f"seeds={_show(value)} must be a count >= 1 or a non-empty list of distinct "
            "integer seeds >= 0",
            "seeds",
        )
        if isinstance(value, int) and not isinstance(value, bool):
            if value < 1:
                raise bad
            return tuple(range(value))  # bounded: `count` is checked first
        if not isinstance(value, list) or not value:
            raise bad
        if any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in value):
            raise bad
        if len(set(value)) != len(value):
            raise bad
        return tuple(value)

    def grid(self, data: Any) -> tuple[tuple[str, tuple[Any, ...]], ...]:
        out = []
        for key, values in self.table(data, "grid").items():
            if not isinstance(values, list) or not values:
                raise self.error(
                    f"[grid] {key}={_show(values)} must be a non-empty list of values", key
                )
            seen: dict[str, Any] = {}
            for v in values:
                try:
                    text = canonical(_as_read(v))
                except TypeError:
                    raise self.error(
                        f"[grid] {key}: {_show(v)} is not a scenario value", key
                    ) from None
                if text in seen:
                    first = seen[text]
                    twice = (
                        f"{_show(v)} twice"
                        if canonical(first) == canonical(v)
                        else f"{_show(first)} and {_show(v)}, the same value"
                    )
                    raise self.error(f"[grid] {key} lists {twice}", key)
                seen[text] = v
            out.append((key, tuple(values)))
        return tuple(out)

    def family(self, ref: Any) -> tuple[str, dict[str, Any]]:
        """``family = "NAME"`` or ``[family]`` with ``name`` and the family's parameters."""
        from covcomm.scenario.families import family_names, family_params

        if isinstance(ref, Mapping):
            params = dict(ref)
            name = params.pop("name", None)
        else:
            name, params = ref, {}
        if not isinstance(name, str) or name not in family_names():
            raise self.error(
                f"family={_show(name)} must be a scenario family "
                f"({', '.join(family_names())}){_suggest(str(name), family_names())}",
                "family",
            )
        try:
            family_params(name, params)
        except ScenarioError as e:
            raise self.error(str(e), e.path) from None
        return name, params

    def base(self, ref: Any) -> Scenario:
        if not isinstance(ref, str) or not ref:
            raise self.error(
                f"scenario={_show(ref)} must be a built-in name or a .toml path", "scenario"
            )
        target: str | Path = ref
        if ref not in BUILTINS:
            path = self.base_dir / ref
            if path.is_file() or ref.endswith(".toml") or "/" in ref or os.sep in ref:
                target = path  # a file, relative to the sweep file
        try:
            return load_scenario(target)
        except ScenarioError as e:
            raise self.error(f"scenario={_show(ref)}: {e}", "scenario") from None


def _as_read(value: Any) -> Any:
    """``value`` as a scenario reads it: integers and floats alike as floats (``0`` and
    ``0.0`` are one value, a key's type coerces one into the other), nested lists and tables
    too; booleans and strings as they are."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list | tuple):
        return [_as_read(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _as_read(v) for k, v in value.items()}
    return value


def _seed_count(value: Any) -> int:
    """How many seeds ``seeds = value`` gives (checked in full by ``_Parser.seeds``)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return max(value, 0)
    return len(value) if isinstance(value, list) else 1


def _check_count(p: _Parser, grid: tuple[tuple[str, tuple[Any, ...]], ...], seeds: Any) -> None:
    """Refuse more than :data:`MAX_RUNS` runs, before any of them is built."""
    points = math.prod(len(vs) for _, vs in grid)
    seeds_n = _seed_count(seeds)
    n = points * seeds_n
    if n > MAX_RUNS:
        sizes = " × ".join(_digits(len(vs)) for _, vs in grid) or "1"
        raise p.error(
            f"{sizes} grid point{'s' if points != 1 else ''} × {_digits(seeds_n)} "
            f"seed{'s' if seeds_n != 1 else ''} = {_digits(n)} runs, more than the limit of "
            f"{_digits(MAX_RUNS)} runs per sweep file; split it into several sweeps",
            "seeds",
        )


def _digits(n: int) -> str:
    return f"{n:,}".replace(",", " ")


def parse_sweep(
    text: str,
    *,
    source: str = "<sweep>",
    base_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Sweep:
    """A sweep from the text of a sweep file (``base_dir``: where relative paths start).

    The number of runs is computed first and refused above :data:`MAX_RUNS`; then every grid
    point's scenario is built and checked, ``progress(done, total)`` told after each point.

    Raises
    ------
    SweepError
        Any bad key or value, too many runs, or a run whose scenario does not build.
    """
    p = _Parser(source, Path.cwd() if base_dir is None else base_dir)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise p.error(f"invalid TOML: {str(e).splitlines()[0]}") from None
    for key in data:
        if key not in _KEYS:
            raise p.error(f"unknown key {key}{_suggest(key, _KEYS)} (keys: {', '.join(_KEYS)})")
    if "scenario" in data and "family" in data:
        raise p.error("give scenario or family, not both", "family")
    if "scenario" not in data and "family" not in data:
        raise p.error("scenario is missing (or give family)", "scenario")
    if "world" not in data:
        raise p.error("world is missing", "world")
    world = data["world"]
    if world not in WORLDS:
        raise p.error(f"world={_show(world)} must be one of {', '.join(WORLDS)}", "world")
    duration = data.get("duration_s")
    if duration is not None and (
        isinstance(duration, bool)
        or not isinstance(duration, int | float)
        or not (math.isfinite(duration) and duration > 0)
    ):
        raise p.error(f"duration_s={_show(duration)} must be a positive number of seconds")
    grid = p.grid(data.get("grid", {}))
    _check_count(p, grid, data.get("seeds", 1))
    seeds = p.seeds(data.get("seeds", 1))
    settings = p.table(data.get("set", {}), "set")
    for key, _ in grid:
        if key in settings:
            raise p.error(f"{key} is in both [grid] and [set]", key)
        if key == "run.duration_s" and duration is not None:
            raise p.error("run.duration_s is in [grid] and given as duration_s", key)
    if "run.duration_s" in settings and duration is not None:
        raise p.error("run.duration_s is in [set] and given as duration_s", "run.duration_s")

    overrides = [f"{k}={toml_value(v)}" for k, v in settings.items()]
    if duration is not None:
        overrides.append(f"run.duration_s={toml_value(float(duration))}")

    def with_settings(base: Scenario) -> Scenario:
        try:
            return apply_overrides(base, overrides) if overrides else base
        except ScenarioError as e:
            where = "duration_s" if e.path == "run.duration_s" and duration is not None else "[set]"
            raise p.error(f"{where}: {e}", e.path) from None

    if "family" in data:
        name, params = p.family(data["family"])
        label = f"family {name}"

        def base_of(seed: int) -> Scenario:
            from covcomm.scenario.families import draw_family

            try:
                drawn = draw_family(name, seed, params)
            except ScenarioError as e:
                raise p.error(f"family {name!r}, seed={seed}: {e}", e.path) from None
            return with_settings(drawn)
    else:
        label = data["scenario"]
        fixed = with_settings(p.base(data["scenario"]))

        def base_of(seed: int) -> Scenario:  # noqa: ARG001 - one base for every seed
            return fixed

    runs = _plan(p, base_of, grid, seeds, progress)
    return Sweep(
        source=source,
        text=text,
        scenario=label,
        world=world,
        duration_s=None if duration is None else float(duration),
        seeds=seeds,
        grid=grid,
        set=tuple(settings.items()),
        runs=runs,
    )


def _plan(
    p: _Parser,
    base_of: Any,
    grid: tuple[tuple[str, tuple[Any, ...]], ...],
    seeds: tuple[int, ...],
    progress: Callable[[int, int], None] | None = None,
) -> tuple[PlannedRun, ...]:
    labels = key_labels(k for k, _ in grid)
    total = math.prod(len(vs) for _, vs in grid)
    tokens = {k: dict(zip(map(canonical, vs), value_tokens(vs), strict=True)) for k, vs in grid}
    runs: list[PlannedRun] = []
    ids: dict[str, str] = {}
    for done, values in enumerate(itertools.product(*(vs for _, vs in grid))):
        if progress is not None:
            progress(done, total)
        items = tuple((k, v) for (k, _), v in zip(grid, values, strict=True))
        point = point_id((labels[k], tokens[k][canonical(v)]) for k, v in items)
        for seed in seeds:
            base = base_of(seed)
            try:
                sc = (
                    apply_overrides(base, [f"{k}={toml_value(v)}" for k, v in items])
                    if items
                    else base
                )
            except ScenarioError as e:
                where = ", ".join(f"{k}={_show(v)}" for k, v in items)
                raise p.error(f"[grid] point {where}: {e}", e.path) from None
            try:
                run_sc = dataclasses.replace(sc, seed=seed)
            except ScenarioError as e:
                where = "".join(f"{k}={_show(v)}, " for k, v in items)
                raise p.error(f"run {where}seed={seed}: {e}", e.path) from None
            rid = run_id(point, seed)
            if rid in ids:  # pragma: no cover - value_tokens keeps ids distinct
                raise p.error(f"run id {rid} is not unique")
            ids[rid] = point
            runs.append(PlannedRun(id=rid, point=point, grid=items, seed=seed, scenario=run_sc))
    if progress is not None:
        progress(total, total)
    return tuple(runs)


def load_sweep(
    path: str | os.PathLike[str], *, progress: Callable[[int, int], None] | None = None
) -> Sweep:
    """Read and validate the sweep file at ``path`` (see the module docstring; ``progress``
    as for :func:`parse_sweep`).

    Raises
    ------
    SweepError
        Missing or unreadable file, invalid TOML, or any bad key or value.
    """
    source = os.fspath(path)
    p = Path(source)
    if not p.is_file():
        what = "is a directory, not a sweep file" if p.is_dir() else "not found"
        raise SweepError(f"sweep file {source} {what}", path=None)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SweepError(f"{source}: cannot read: {e}", path=None) from None
    return parse_sweep(text, source=source, base_dir=p.resolve().parent, progress=progress)
