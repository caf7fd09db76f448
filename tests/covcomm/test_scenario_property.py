"""Property: whatever a user types, building a scenario ends in a Scenario or one ScenarioError.

Scenario data are generated from the schema (every section and key, each with values of its
own kind near and far from its default, of every other kind, NaN and ±inf, extremes, empty
and huge arrays, odd geometry, deep nesting, TOML dates) and given to `from_dict` (as parsed
data), `apply_overrides` (as ``--set`` strings) and `load_scenario` (as a TOML file). Any
other exception, or any warning, fails the test. Built scenarios are also dumped and read
back (equal), and their routing feasibility is checked the same way.
"""

from __future__ import annotations

import datetime
import json
import math
import warnings
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcomm.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    check_feasible_start,
    dump_toml,
    from_dict,
    load_scenario,
    parse_toml,
)
from covcomm.scenario.schema import _SECTIONS, _TOP_KEYS

# ------------------------------------------------------------------------------- strategies

EXTREMES = [0.0, -0.0, 5e-324, 1e-300, 1e-9, 1e9, 1e300, -1e300, 1.7e308, math.inf, -math.inf]
HUGE_INTS = [2**63 - 1, -(2**63), 2**63, 10**30, -(10**30)]

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(EXTREMES + [math.nan]),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.sampled_from(HUGE_INTS),
    st.booleans(),
    st.text(max_size=8),
    st.dates(),
    st.times(),
    st.datetimes(timezones=st.sampled_from([None, datetime.UTC])),
)


def _nested(depth: int) -> Any:
    value: Any = 1.0
    for _ in range(depth):
        value = [value]
    return value


wild = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.lists(st.lists(scalars, max_size=3), max_size=4),
    st.sampled_from([_nested(d) for d in (5, 40, 200)]),
    st.dictionaries(st.sampled_from(["a", "x", "speed_mps"]), scalars, max_size=2),
)


def _near(default: float) -> st.SearchStrategy[float]:
    base = default if default != 0.0 else 1e-3
    return st.builds(
        lambda k, sign: sign * base * 10.0**k,
        st.integers(min_value=-12, max_value=12),
        st.sampled_from([1.0, 1.0, 1.0, -1.0]),
    ) | st.just(default)


def _coordinate(scale: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=-scale, max_value=scale, allow_nan=False) | st.sampled_from(
        EXTREMES + [math.nan]
    )


def _points(default: Any) -> st.SearchStrategy[Any]:
    pairs = st.lists(st.tuples(_coordinate(3.0), _coordinate(3.0)).map(list), max_size=12)
    ring = st.builds(
        lambda m, r, cx, cy: [
            [cx + r * math.cos(2 * math.pi * k / m), cy + r * math.sin(2 * math.pi * k / m)]
            for k in range(m)
        ],
        st.integers(min_value=3, max_value=1200),
        st.floats(min_value=1e-3, max_value=1e7),
        _coordinate(1e7),
        _coordinate(1e7),
    )
    odd = st.sampled_from(
        [
            [],
            [[0, 0]],
            [[0, 0], [1, 1]],
            [[0, 0], [1, 0], [2, 0]],  # collinear
            [[0, 0], [0, 2], [2, 2], [2, 0]],  # clockwise
            [[0, 0], [2, 2], [2, 0], [0, 2]],  # self-intersecting
            [[0, 0], [2, 0], [0, 2], [2, 2], [1, 3]],
            [[0, 0], [1e-12, 0], [1e-12, 1e-12]],
            [[1, 1]] * 3,
            [[0.0, 0.0, 0.0]],
        ]
    )
    return st.one_of(st.just(default), pairs, ring, odd, wild)


def _matrices(default: Any) -> st.SearchStrategy[Any]:
    m2 = st.tuples(_coordinate(10.0), _coordinate(10.0), _coordinate(10.0), _coordinate(10.0))
    matrix = m2.map(lambda a: [[a[0], a[1]], [a[2], a[3]]])
    scaled = st.builds(
        lambda k, c: [[10.0**k, c * 10.0**k], [c * 10.0**k, 10.0**k]],
        st.integers(min_value=-320, max_value=320),
        st.floats(min_value=-1.5, max_value=1.5),
    )
    return st.one_of(st.just(default), st.lists(matrix | scaled, max_size=3), wild)


def _value(kind: str, default: Any) -> st.SearchStrategy[Any]:
    if kind == "float":  # an unset default (derived or optional): values near 1 cm
        return st.one_of(_near(0.01 if default is None else float(default)), wild)
    if kind == "int":
        return st.one_of(st.integers(min_value=-5, max_value=200), st.sampled_from(HUGE_INTS), wild)
    if kind == "bool":
        return st.one_of(st.booleans(), wild)
    if kind in ("str", "str?"):
        return st.one_of(st.just(default), st.text(max_size=300), wild)
    if kind in ("points", "points?"):
        return _points(default)
    if kind == "matrices":
        return _matrices(default)
    if kind in ("floats", "floats?"):
        return st.one_of(st.lists(_near(1.0), max_size=16), wild)
    raise AssertionError(kind)


def _default(f: Any) -> Any:
    return f.default if f.default is not MISSING else f.default_factory()


def _section(cls: type) -> st.SearchStrategy[dict[str, Any]]:
    keys = {f.name: _value(f.metadata["kind"], _default(f)) for f in fields(cls)}
    return st.fixed_dictionaries({}, optional=keys)


def _top() -> dict[str, st.SearchStrategy[Any]]:
    kinds = {f.name: f for f in fields(Scenario) if "section" not in f.metadata}
    return {k: _value(kinds[k].metadata["kind"], _default(kinds[k])) for k in _TOP_KEYS}


scenario_data = st.fixed_dictionaries(
    {}, optional={**_top(), **{name: _section(cls) for name, cls in _SECTIONS.items()}}
)
#: A few inputs also carry something the schema does not know, or a section of the wrong type.
stray = st.sampled_from(
    [{}, {}, {}, {"motoin": {"speed_mps": 1.0}}, {"motion": 3}, {"speed_mps": 1.0}, {"x": [[]]}]
)


# ------------------------------------------------------------------------------- TOML text


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def _writable(data: dict[str, Any]) -> dict[str, Any]:
    """The data without None values (unset optional keys), which TOML cannot spell."""
    out = {}
    for k, v in data.items():
        if isinstance(v, dict):
            out[k] = {kk: vv for kk, vv in v.items() if vv is not None}
        elif v is not None:
            out[k] = v
    return out


def _toml_document(data: dict[str, Any]) -> str:
    data = _writable(data)
    top = [f"{json.dumps(k)} = {_toml(v)}" for k, v in data.items() if not isinstance(v, dict)]
    tables = []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append(f"[{json.dumps(k)}]")
            tables += [f"{json.dumps(kk)} = {_toml(vv)}" for kk, vv in v.items()]
    return "\n".join(top + tables) + "\n"


def _overrides(data: dict[str, Any]) -> list[str]:
    data = _writable(data)
    out = []
    for k, v in data.items():
        if isinstance(v, dict):
            out += [f"{k}.{kk}={_toml(vv)}" for kk, vv in v.items()]
        else:
            out.append(f"{k}={_toml(v)}")
    return out


# ------------------------------------------------------------------------------- the property


def _check(build: Any) -> None:
    """``build()`` gives a Scenario or raises one ScenarioError line, and emits no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            s = build()
        except ScenarioError as e:
            assert "\n" not in str(e) and str(e)
            return
        assert isinstance(s, Scenario)
        assert from_dict(parse_toml(dump_toml(s), where="dump")) == s
        x = s.initial_positions()
        assert x.shape == (s.n_robots, 2) and s.initial_headings().shape == (s.n_robots,)
        if s.n_robots <= 300 and len(s.arena.vertices) <= 200:
            try:
                check_feasible_start(s)
            except ScenarioError as e:
                assert "\n" not in str(e)


PROPERTY = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@PROPERTY
@given(scenario_data, stray)
def test_from_dict_builds_or_raises_scenario_error(data: dict, extra: dict) -> None:
    _check(lambda: from_dict({**data, **extra}))


@PROPERTY
@given(scenario_data, stray)
def test_apply_overrides_builds_or_raises_scenario_error(data: dict, extra: dict) -> None:
    _check(lambda: apply_overrides(Scenario(), _overrides({**data, **extra})))


@pytest.fixture(scope="module")
def toml_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("toml")


@PROPERTY
@given(scenario_data, stray)
def test_load_scenario_builds_or_raises_scenario_error(
    toml_dir: Path, data: dict, extra: dict
) -> None:
    f = toml_dir / "generated.toml"
    f.write_text(_toml_document({**data, **extra}), encoding="utf-8")
    _check(lambda: load_scenario(f))


@pytest.mark.parametrize(
    "overrides",
    [
        ["arena.vertices=" + "[" * 450 + "]" * 450],
        ["robots.count=" + "9" * 5000],
        ["density.covariances=[[[1e308, 0], [0, 1e308]], [[1e-308, 0], [0, 1e-308]]]"],
        ["density.weights=[1e308, 1e308]", "density.scale=1e308"],
        ["robots.positions=[]"],
        ["access_points.positions=" + str([[0.5 + 1e-3 * i, 1.0] for i in range(1000)])],
    ],
)
def test_extreme_inputs(overrides: list[str]) -> None:
    _check(lambda: apply_overrides(Scenario(), overrides))
