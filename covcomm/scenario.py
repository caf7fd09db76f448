"""Scenarios: the one source of defaults, TOML load/dump, validation and the built-ins.

A :class:`Scenario` is a frozen, keyword-only dataclass with one section per TOML table
(``[arena]``, ``[motion]``, ...). Its defaults are the paper scenario
(``paper-slow``). A TOML file holds overrides of these defaults; unknown sections and keys are
errors that name the key and suggest the closest valid one. Every section validates itself at
construction and :class:`Scenario` checks the cross-section constraints (speed bound vs trust
region, control period vs physics timestep, start inside the safe set), so variants built with
:func:`dataclasses.replace` are validated too.

Each section is callable and builds its model object: ``scenario.arena()`` is an
:class:`~covcomm.arena.Arena`, ``scenario.density()`` a
:class:`~covcomm.density.GaussianMixture`, ``scenario.sensing()`` a
:class:`~covcomm.density.Sensing`, ``scenario.channel()`` a :class:`~covcomm.channel.Channel`,
``scenario.access_points()`` the (K, 2) AP positions.

Examples
--------
>>> s = load_scenario("paper-fast")
>>> s.motion.speed_mps, s.motion.trust_region_m
(0.5, 0.005)
>>> s2 = apply_overrides(s, ["robots.count=6", "motion.protect_neighbours=true"])
>>> s2.initial_positions().shape
(6, 2)
>>> from_dict(tomllib.loads(dump_toml(s2))) == s2
True
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
import os
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from covcomm.arena import Arena
from covcomm.channel import Channel
from covcomm.density import GaussianMixture, Sensing

__all__ = [
    "BUILTINS",
    "AccessPointsConfig",
    "ArenaConfig",
    "Builtin",
    "ChannelConfig",
    "DensityConfig",
    "MotionConfig",
    "PhysicsConfig",
    "RobotConfig",
    "RobotsConfig",
    "RoutingConfig",
    "RunConfig",
    "Scenario",
    "ScenarioError",
    "SensingConfig",
    "TraceConfig",
    "TrackingConfig",
    "apply_overrides",
    "builtin_scenario",
    "check_feasible_start",
    "check_speed_supported",
    "dump_toml",
    "from_dict",
    "load_scenario",
    "parse_override",
    "to_dict",
]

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


# --------------------------------------------------------------------------- value conversion


def _fmt(value: Any, limit: int = 160) -> str:
    """A value as the user would write it in TOML, shortened to ``limit`` characters."""
    if value is None:
        text = "unset"
    elif isinstance(value, bool | np.bool_):
        text = "true" if value else "false"
    elif isinstance(value, numbers.Integral):
        text = str(int(value))
    elif isinstance(value, numbers.Real):
        text = f"{float(value):.12g}"
    elif isinstance(value, str):
        text = json.dumps(value, ensure_ascii=False)
    elif isinstance(value, np.ndarray):
        text = _fmt(value.tolist(), limit=10**9)
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(_fmt(v, limit=10**9) for v in value) + "]"
    elif isinstance(value, Mapping):
        text = "{" + ", ".join(f"{k} = {_fmt(v, limit=10**9)}" for k, v in value.items()) + "}"
    else:
        text = repr(value)
    text = text.replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 5] + " ...]"


def _tname(value: Any) -> str:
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
    return ScenarioError(f"{path}={_fmt(value)} must be {expected}, got {_tname(value)}", path=path)


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _to_float(path: str, value: Any) -> float:
    if not _is_number(value):
        raise _type_error(path, value, "a number")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(f"{path}={_fmt(value)} must be finite", path=path)
    return x


def _to_int(path: str, value: Any) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool | np.bool_):
        raise _type_error(path, value, "an integer")
    return int(value)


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
}


def _field(default: Any, kind: str) -> Any:
    return field(default=default, metadata={"kind": kind})


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True, kw_only=True)
class _Section:
    """Base of the sections: converts every field by its kind, then validates ranges."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            convert = _CONVERTERS[f.metadata["kind"]]
            value = convert(self._path(f.name), getattr(self, f.name))
            object.__setattr__(self, f.name, value)
        self._validate()

    def _validate(self) -> None:
        """Range checks of the section; override."""

    def _path(self, name: str) -> str:
        return f"{self.SECTION}.{name}"

    def _require(self, name: str, ok: bool, problem: str) -> None:
        if not ok:
            path = self._path(name)
            raise ScenarioError(f"{path}={_fmt(getattr(self, name))} {problem}", path=path)

    def _positive(self, *names: str) -> None:
        for name in names:
            self._require(name, getattr(self, name) > 0, "must be > 0")

    def _nonnegative(self, *names: str) -> None:
        for name in names:
            self._require(name, getattr(self, name) >= 0, "must be >= 0")


def _wrap(path: str, build: Callable[[], Any]) -> Any:
    """Call a model constructor, turning its ValueError into a ScenarioError."""
    try:
        return build()
    except ValueError as e:
        raise ScenarioError(str(e).splitlines()[0], path=path) from None


@dataclass(frozen=True, kw_only=True)
class ArenaConfig(_Section):
    """``[arena]`` — the convex polygon A. Calling it builds the :class:`Arena`.

    Attributes
    ----------
    vertices : ((x, y), ...), m
        Counter-clockwise, strictly convex, at least 3. Default: the square [0, 2]².
    """

    SECTION: ClassVar[str] = "arena"
    vertices: tuple[tuple[float, float], ...] = _field(
        ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)), "points"
    )

    def _validate(self) -> None:
        self()

    def __call__(self) -> Arena:
        """The :class:`~covcomm.arena.Arena` of these vertices."""
        return _wrap("arena.vertices", lambda: Arena(np.array(self.vertices, dtype=float)))


@dataclass(frozen=True, kw_only=True)
class DensityConfig(_Section):
    """``[density]`` — φ(q) = scale · Σ_m w_m g_m(q) (eq. 57). Calling it builds φ.

    Attributes
    ----------
    scale : float, 1/m² (a density per unit area)
        Overall factor, > 0. Default 1/|A| = 0.25, so ∫_A φ = 0.644 (the paper's 0.64).
    normalized : bool
        g_m the normal pdf (true) or the unnormalised kernel exp(-½dᵀΣ⁻¹d) (false, default).
    weights : (M,)
        w_m > 0. Default (0.5, 0.5).
    means : ((x, y), ...) m
        μ_m. Default ((2, 2), (0.1, 0.1)).
    covariances : (M, 2, 2) m²
        Σ_m, symmetric positive definite. Default diag(2, 2), diag(2, 9).
    """

    SECTION: ClassVar[str] = "density"
    scale: float = _field(0.25, "float")
    normalized: bool = _field(False, "bool")
    weights: tuple[float, ...] = _field((0.5, 0.5), "floats")
    means: tuple[tuple[float, float], ...] = _field(((2.0, 2.0), (0.1, 0.1)), "points")
    covariances: tuple[tuple[tuple[float, float], ...], ...] = _field(
        (((2.0, 0.0), (0.0, 2.0)), ((2.0, 0.0), (0.0, 9.0))), "matrices"
    )

    def _validate(self) -> None:
        self._positive("scale")
        self._require("weights", len(self.weights) > 0, "must not be empty")
        for m, w in enumerate(self.weights):
            if w <= 0:
                path = f"density.weights[{m}]"
                raise ScenarioError(f"{path}={_fmt(w)} must be > 0", path=path)
        for name in ("means", "covariances"):
            n = len(getattr(self, name))
            self._require(
                name,
                n == len(self.weights),
                f"has {n} entries, density.weights has {len(self.weights)}",
            )
        for m, c in enumerate(self.covariances):
            a = np.array(c)
            if not np.allclose(a, a.T) or np.any(np.linalg.eigvalsh(0.5 * (a + a.T)) <= 0):
                path = f"density.covariances[{m}]"
                raise ScenarioError(
                    f"{path}={_fmt(c)} must be symmetric positive definite", path=path
                )
        self()

    def __call__(self) -> GaussianMixture:
        """The :class:`~covcomm.density.GaussianMixture` φ."""
        return _wrap(
            "density",
            lambda: GaussianMixture(
                weights=np.array(self.weights),
                means=np.array(self.means),
                covariances=np.array(self.covariances),
                scale=self.scale,
                normalized=self.normalized,
            ),
        )


@dataclass(frozen=True, kw_only=True)
class SensingConfig(_Section):
    """``[sensing]`` — f(x, q) = exp(-‖q − x‖² / width²) (eq. 2). Calling it builds f.

    Attributes
    ----------
    width_m : float, m
        > 0. Default 1 (the paper).
    """

    SECTION: ClassVar[str] = "sensing"
    width_m: float = _field(1.0, "float")

    def _validate(self) -> None:
        self._positive("width_m")

    def __call__(self) -> Sensing:
        """The :class:`~covcomm.density.Sensing` function f."""
        return _wrap("sensing.width_m", lambda: Sensing(self.width_m))


@dataclass(frozen=True, kw_only=True)
class ChannelConfig(_Section):
    """``[channel]`` — link reliability R(d) (eq. 58). Calling it builds the :class:`Channel`.

    Attributes
    ----------
    inner_m : float, m
        l: R = 1 up to here, > 0. Default 0.3.
    outer_m : float, m
        u: R = 0 beyond, > inner_m. Default 0.6.
    """

    SECTION: ClassVar[str] = "channel"
    inner_m: float = _field(0.3, "float")
    outer_m: float = _field(0.6, "float")

    def _validate(self) -> None:
        self._positive("inner_m", "outer_m")
        self._require(
            "outer_m", self.outer_m > self.inner_m, f"must exceed channel.inner_m={self.inner_m}"
        )

    def __call__(self) -> Channel:
        """The :class:`~covcomm.channel.Channel` R(d)."""
        return _wrap("channel", lambda: Channel(self.inner_m, self.outer_m))


@dataclass(frozen=True, kw_only=True)
class AccessPointsConfig(_Section):
    """``[access_points]`` — the K fixed sinks. Calling it gives their (K, 2) positions, m.

    Attributes
    ----------
    positions : ((x, y), ...), m
        At least one, inside the arena by radius_m. Default ((0.6, 1.0), (1.4, 1.0)).
    radius_m : float, m
        Radius of the AP mast (a physical obstacle), > 0. Default 0.03.
    """

    SECTION: ClassVar[str] = "access_points"
    positions: tuple[tuple[float, float], ...] = _field(((0.6, 1.0), (1.4, 1.0)), "points")
    radius_m: float = _field(0.03, "float")

    def _validate(self) -> None:
        self._require("positions", len(self.positions) > 0, "must hold at least one AP")
        self._positive("radius_m")

    def __call__(self) -> np.ndarray:
        """AP positions, (K, 2) m."""
        return np.array(self.positions, dtype=float).reshape(-1, 2)


@dataclass(frozen=True, kw_only=True)
class RobotsConfig(_Section):
    """``[robots]`` — the team and its start.

    Attributes
    ----------
    count : int
        N >= 1. Default 14.
    ring_radius_m : float, m
        Radius of the default start rings, > 0. Default 0.2.
    positions : ((x, y), ...) m or None
        Start of the controlled points, N of them. None (default): robots split evenly among
        the APs (the first N mod K APs get one more), each group evenly spaced on a ring of
        ring_radius_m around its AP, robot 0 of each ring on the +x side.
    headings_rad : (N,) rad or None
        Start headings. None (default): pointing away from the nearest AP (outward on the rings).
    """

    SECTION: ClassVar[str] = "robots"
    count: int = _field(14, "int")
    ring_radius_m: float = _field(0.2, "float")
    positions: tuple[tuple[float, float], ...] | None = _field(None, "points?")
    headings_rad: tuple[float, ...] | None = _field(None, "floats?")

    def _validate(self) -> None:
        self._require("count", self.count >= 1, "must be >= 1")
        self._positive("ring_radius_m")
        for name in ("positions", "headings_rad"):
            value = getattr(self, name)
            if value is not None:
                self._require(
                    name,
                    len(value) == self.count,
                    f"has {len(value)} entries, robots.count={self.count}",
                )


_STEP_RULES = ("fixed", "scaled")


@dataclass(frozen=True, kw_only=True)
class RoutingConfig(_Section):
    """``[routing]`` — the primal–dual routing iteration (eq. 15–18).

    Attributes
    ----------
    weight : float
        w of the routing cost −w T_ij², > 0. Default 1.
    step_rule : {"fixed", "scaled"}
        Dual step ``λ_i ← max(0, λ_i − ε c_i)`` (fixed, the paper) or
        ``λ_i ← max(0, λ_i − η c_i / h_i)`` (scaled, h_i a local curvature bound). Default "scaled".
    step_size : float
        ε (fixed) or η (scaled), > 0. Default 1.
    iterations_per_step : int
        Primal–dual iterations per control step, >= 1. Default 1.
    margin : float, same unit as r_i
        m >= 0: the dual works on c_i − m. Default 0 (the paper).
    """

    SECTION: ClassVar[str] = "routing"
    weight: float = _field(1.0, "float")
    step_rule: str = _field("scaled", "str")
    step_size: float = _field(1.0, "float")
    iterations_per_step: int = _field(1, "int")
    margin: float = _field(0.0, "float")

    def _validate(self) -> None:
        self._positive("weight", "step_size")
        if self.step_rule not in _STEP_RULES:
            hint = _suggest(self.step_rule, _STEP_RULES)
            self._require("step_rule", False, f"must be one of {', '.join(_STEP_RULES)}{hint}")
        self._require("iterations_per_step", self.iterations_per_step >= 1, "must be >= 1")
        self._nonnegative("margin")


@dataclass(frozen=True, kw_only=True)
class MotionConfig(_Section):
    """``[motion]`` — the local motion QP (eq. 22–26) and the testbed's remedies.

    Attributes
    ----------
    speed_mps : float, m/s
        α, the speed bound (eq. 25), > 0. Default 0.1 (the paper's slow run).
    control_period_s : float, s
        Δt, an integer multiple of physics.timestep_s. Default 0.01.
    trust_region_m : float, m
        σ <= α·Δt. Default 1e-3.
    safety_margin_m : float, m
        ρ, cell edges moved inward by it (eq. 20), > 0 and >= robot body radius + look-ahead.
        Default 0.08.
    protect_neighbours : bool
        Keep the linearised constraints of communication neighbours too. Default false.
    ap_keepout_m : float, m
        The controlled point keeps out of this radius around each AP, >= AP radius + body
        radius + look-ahead. Default 0.105.
    recovery : bool
        Step back into the safe set when found outside it. Default false.
    braking_margin : bool
        Enlarge the margins by the braking distance v²/2a. Default false.
    resume_threshold : float
        Hysteresis: a stationary robot resumes moving only when c_i >= this, >= 0. Default 0.
    hessian_min, hessian_max : float
        Eigenvalue clamp of the damped BFGS model of −∇²H, 0 < min <= max. Default 1e-2, 1e2.
    """

    SECTION: ClassVar[str] = "motion"
    speed_mps: float = _field(0.1, "float")
    control_period_s: float = _field(0.01, "float")
    trust_region_m: float = _field(1e-3, "float")
    safety_margin_m: float = _field(0.08, "float")
    protect_neighbours: bool = _field(False, "bool")
    ap_keepout_m: float = _field(0.105, "float")
    recovery: bool = _field(False, "bool")
    braking_margin: bool = _field(False, "bool")
    resume_threshold: float = _field(0.0, "float")
    hessian_min: float = _field(1e-2, "float")
    hessian_max: float = _field(1e2, "float")

    def _validate(self) -> None:
        self._positive(
            "speed_mps", "control_period_s", "trust_region_m", "safety_margin_m", "hessian_min"
        )
        self._nonnegative("ap_keepout_m", "resume_threshold")
        self._require(
            "hessian_max",
            self.hessian_max >= self.hessian_min,
            f"must be >= motion.hessian_min={_fmt(self.hessian_min)}",
        )


@dataclass(frozen=True, kw_only=True)
class RobotConfig(_Section):
    """``[robot]`` — body geometry the controller must know.

    Attributes
    ----------
    lookahead_m : float, m
        d of the near-identity mapping p = c + d(cosθ, sinθ), > 0. Default 0.03.
    body_radius_m : float, m
        Chassis radius, > 0. Default 0.035 (e-puck).
    allow_unsafe_margin : bool
        Accept ρ < body radius + look-ahead (and an AP keep-out below AP radius + body radius
        + look-ahead), which voids the collision guarantee for bodies. Default false.
    """

    SECTION: ClassVar[str] = "robot"
    lookahead_m: float = _field(0.03, "float")
    body_radius_m: float = _field(0.035, "float")
    allow_unsafe_margin: bool = _field(False, "bool")

    def _validate(self) -> None:
        self._positive("lookahead_m", "body_radius_m")


@dataclass(frozen=True, kw_only=True)
class TrackingConfig(_Section):
    """``[tracking]`` — the low-level tracking controller.

    Attributes
    ----------
    feedback_gain : float, 1/s
        K of the reference feedback u + K (x_target − p), >= 0. Default 0 (pure feed-forward).
    """

    SECTION: ClassVar[str] = "tracking"
    feedback_gain: float = _field(0.0, "float")

    def _validate(self) -> None:
        self._nonnegative("feedback_gain")


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig(_Section):
    """``[physics]`` — the MuJoCo world.

    Attributes
    ----------
    timestep_s : float, s
        Physics step h, > 0; motion.control_period_s must be an integer multiple. Default 0.002.
    """

    SECTION: ClassVar[str] = "physics"
    timestep_s: float = _field(0.002, "float")

    def _validate(self) -> None:
        self._positive("timestep_s")


@dataclass(frozen=True, kw_only=True)
class RunConfig(_Section):
    """``[run]`` — how long and when to stop.

    Attributes
    ----------
    duration_s : float, s
        Simulated time, > 0. Default 60.
    stop_when_converged : bool
        Stop early once converged. Default true.
    convergence_step_m : float, m
        Converged when every robot is feasible (c_i >= 0) and its last QP step is below this,
        > 0. Default 1e-5.
    convergence_window_s : float, s
        ... for this long, > 0. Default 1.
    """

    SECTION: ClassVar[str] = "run"
    duration_s: float = _field(60.0, "float")
    stop_when_converged: bool = _field(True, "bool")
    convergence_step_m: float = _field(1e-5, "float")
    convergence_window_s: float = _field(1.0, "float")

    def _validate(self) -> None:
        self._positive("duration_s", "convergence_step_m", "convergence_window_s")


@dataclass(frozen=True, kw_only=True)
class TraceConfig(_Section):
    """``[trace]`` — rerun logging.

    Attributes
    ----------
    stride : int
        Log every stride-th control step, >= 1. Default 1.
    enabled : bool
        Write trace.rrd at all. Default true.
    """

    SECTION: ClassVar[str] = "trace"
    stride: int = _field(1, "int")
    enabled: bool = _field(True, "bool")

    def _validate(self) -> None:
        self._require("stride", self.stride >= 1, "must be >= 1")


def _section(cls: type[_Section]) -> Any:
    return field(default_factory=cls, metadata={"section": cls})


_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A fully specified, validated scenario; the defaults are the paper scenario (paper-slow).

    Attributes
    ----------
    name : str
        Letters, digits, ``.``, ``_``, ``-`` (it names the run directory). Default "paper-slow".
    seed : int
        >= 0, for ``np.random.default_rng(SeedSequence(seed))``. Default 0.
    arena, density, sensing, channel, access_points, robots, routing, motion, robot,
    tracking, physics, run, trace
        The sections, one per TOML table; see their classes.

    Raises
    ------
    ScenarioError
        At construction (also through :func:`dataclasses.replace`) for any bad value.
    """

    name: str = _field("paper-slow", "str")
    seed: int = _field(0, "int")
    arena: ArenaConfig = _section(ArenaConfig)
    density: DensityConfig = _section(DensityConfig)
    sensing: SensingConfig = _section(SensingConfig)
    channel: ChannelConfig = _section(ChannelConfig)
    access_points: AccessPointsConfig = _section(AccessPointsConfig)
    robots: RobotsConfig = _section(RobotsConfig)
    routing: RoutingConfig = _section(RoutingConfig)
    motion: MotionConfig = _section(MotionConfig)
    robot: RobotConfig = _section(RobotConfig)
    tracking: TrackingConfig = _section(TrackingConfig)
    physics: PhysicsConfig = _section(PhysicsConfig)
    run: RunConfig = _section(RunConfig)
    trace: TraceConfig = _section(TraceConfig)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if "section" in f.metadata:
                if not isinstance(value, f.metadata["section"]):
                    raise _type_error(f.name, value, f"a {f.metadata['section'].__name__}")
            else:
                object.__setattr__(self, f.name, _CONVERTERS[f.metadata["kind"]](f.name, value))
        if not _NAME_RE.fullmatch(self.name):
            raise ScenarioError(
                f"name={_fmt(self.name)} must be letters, digits, '.', '_' or '-'", path="name"
            )
        if self.seed < 0:
            raise ScenarioError(f"seed={self.seed} must be >= 0", path="seed")
        self._check_timing()
        self._check_margins()
        self._check_access_points()
        self._check_start()

    # -- builders ---------------------------------------------------------------------------

    @property
    def n_robots(self) -> int:
        """N."""
        return self.robots.count

    @property
    def n_access_points(self) -> int:
        """K."""
        return len(self.access_points.positions)

    @property
    def physics_steps_per_control(self) -> int:
        """Δt / h, an integer (checked at construction)."""
        return round(self.motion.control_period_s / self.physics.timestep_s)

    def initial_positions(self) -> np.ndarray:
        """Start of the controlled points, (N, 2) m (robots.positions or the default rings)."""
        if self.robots.positions is not None:
            return np.array(self.robots.positions, dtype=float)
        return _ring_start(self.access_points(), self.robots.count, self.robots.ring_radius_m)

    def initial_headings(self) -> np.ndarray:
        """Start headings, (N,) rad in (−π, π]; default pointing away from the nearest AP."""
        if self.robots.headings_rad is not None:
            return np.array(self.robots.headings_rad, dtype=float)
        x, ap = self.initial_positions(), self.access_points()
        d = x[:, None, :] - ap[None, :, :]
        nearest = np.argmin(np.einsum("nki,nki->nk", d, d), axis=1)
        away = d[np.arange(len(x)), nearest]
        return np.arctan2(away[:, 1], away[:, 0])

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (lists, no tuples; unset keys omitted), TOML-ready."""
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """See :func:`from_dict`."""
        return from_dict(data)

    # -- cross-section checks ---------------------------------------------------------------

    def _check_timing(self) -> None:
        m = self.motion
        bound = m.speed_mps * m.control_period_s
        if m.trust_region_m > bound * (1 + _TOL):
            raise ScenarioError(
                f"motion.trust_region_m={_fmt(m.trust_region_m)} exceeds "
                f"motion.speed_mps*motion.control_period_s={_fmt(bound)}",
                path="motion.trust_region_m",
            )
        ratio = m.control_period_s / self.physics.timestep_s
        if round(ratio) < 1 or abs(ratio - round(ratio)) > _TOL * max(ratio, 1.0):
            raise ScenarioError(
                f"motion.control_period_s={_fmt(m.control_period_s)} is not an integer "
                f"multiple of physics.timestep_s={_fmt(self.physics.timestep_s)}",
                path="motion.control_period_s",
            )

    def _check_margins(self) -> None:
        if self.robot.allow_unsafe_margin:
            return
        r, m = self.robot, self.motion
        need = r.body_radius_m + r.lookahead_m
        if m.safety_margin_m < need * (1 - _TOL):
            raise ScenarioError(
                f"motion.safety_margin_m={_fmt(m.safety_margin_m)} is less than "
                f"robot.body_radius_m+robot.lookahead_m={_fmt(need)} "
                "(set robot.allow_unsafe_margin=true to allow)",
                path="motion.safety_margin_m",
            )
        need_ap = need + self.access_points.radius_m
        if m.ap_keepout_m < need_ap * (1 - _TOL):
            raise ScenarioError(
                f"motion.ap_keepout_m={_fmt(m.ap_keepout_m)} is less than "
                f"access_points.radius_m+robot.body_radius_m+robot.lookahead_m={_fmt(need_ap)} "
                "(set robot.allow_unsafe_margin=true to allow)",
                path="motion.ap_keepout_m",
            )

    def _check_access_points(self) -> None:
        arena, ap = self.arena(), self.access_points()
        inside = arena.wall_distance(ap)
        for k in np.flatnonzero(inside < self.access_points.radius_m):
            path = f"access_points.positions[{k}]"
            raise ScenarioError(
                f"{path}={_fmt(ap[k])} is not inside the arena by access_points.radius_m="
                f"{_fmt(self.access_points.radius_m)} (wall distance {inside[k]:.4g} m)",
                path=path,
            )

    def _check_start(self) -> None:
        x = self.initial_positions()
        rho = self.motion.safety_margin_m
        if self.robots.positions is None:
            r = self.robots
            suffix = (
                f" in the default start (robots.count={r.count}, "
                f"robots.ring_radius_m={_fmt(r.ring_radius_m)})"
            )
            path = "robots.ring_radius_m"

            def robot(i: int) -> str:
                return f"robot {i}"
        else:
            suffix, path = "", "robots.positions"

            def robot(i: int) -> str:
                return f"robots.positions[{i}]={_fmt(x[i])}"

        wall = self.arena().wall_distance(x)
        for i in np.flatnonzero(wall < rho * (1 - _TOL)):
            state = "is outside the arena" if wall[i] < 0 else f"is {wall[i]:.4g} m from a wall"
            raise ScenarioError(
                f"{robot(i)}{suffix} {state}; the start must be at least "
                f"motion.safety_margin_m={_fmt(rho)} inside",
                path=path,
            )
        ap = self.access_points()
        dap = np.linalg.norm(x[:, None, :] - ap[None, :, :], axis=-1)
        keep = self.motion.ap_keepout_m
        for i, k in np.argwhere(dap < keep * (1 - _TOL)):
            raise ScenarioError(
                f"{robot(i)}{suffix} is {dap[i, k]:.4g} m from access point {k}, inside "
                f"motion.ap_keepout_m={_fmt(keep)}",
                path=path,
            )
        d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
        d[np.diag_indices_from(d)] = np.inf
        close = np.argwhere(np.triu(d < 2 * rho * (1 - _TOL)))
        if close.size:
            i, j = close[0]
            raise ScenarioError(
                f"{robot(i)} and {robot(j)}{suffix} are {d[i, j]:.4g} m apart, less than "
                f"2*motion.safety_margin_m={_fmt(2 * rho)}",
                path=path,
            )


def _ring_start(access_points: np.ndarray, count: int, radius_m: float) -> np.ndarray:
    """Default start: ``count`` robots split evenly among the APs on rings, (N, 2) m."""
    k = len(access_points)
    sizes = [count // k + (1 if a < count % k else 0) for a in range(k)]
    out = []
    for a, n in enumerate(sizes):
        angle = 2.0 * np.pi * np.arange(n) / max(n, 1)
        out.append(access_points[a] + radius_m * np.column_stack([np.cos(angle), np.sin(angle)]))
    return np.concatenate(out, axis=0)


# --------------------------------------------------------------------------- dict / TOML

_SECTIONS: dict[str, type[_Section]] = {
    f.name: f.metadata["section"] for f in fields(Scenario) if "section" in f.metadata
}
_TOP_KEYS = tuple(f.name for f in fields(Scenario) if "section" not in f.metadata)
_ALL_PATHS = tuple(_TOP_KEYS) + tuple(
    f"{s}.{f.name}" for s, cls in _SECTIONS.items() for f in fields(cls)
)


def _suggest(word: str, options: Iterable[str]) -> str:
    match = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f"; did you mean {match[0]}?" if match else ""


def _unknown_key(section: str | None, key: str) -> ScenarioError:
    path = f"{section}.{key}" if section else key
    elsewhere = [p for p in _ALL_PATHS if p.rsplit(".", 1)[-1] == key]
    if elsewhere:  # right key, wrong section
        hint = f"; did you mean {elsewhere[0]}?"
    else:
        local = [f.name for f in fields(_SECTIONS[section])] if section else list(_TOP_KEYS)
        match = difflib.get_close_matches(key, local, n=1, cutoff=0.6)
        if match:
            hint = f"; did you mean {section + '.' if section else ''}{match[0]}?"
        else:
            by_key = {p.rsplit(".", 1)[-1]: p for p in _ALL_PATHS}
            match = difflib.get_close_matches(key, list(by_key), n=1, cutoff=0.75)
            hint = f"; did you mean {by_key[match[0]]}?" if match else ""
    return ScenarioError(f"unknown key {path}{hint}", path=path)


def _unknown_section(name: str) -> ScenarioError:
    match = difflib.get_close_matches(name, list(_SECTIONS), n=1, cutoff=0.6)
    hint = f"; did you mean [{match[0]}]?" if match else ""
    return ScenarioError(
        f"unknown section [{name}]{hint} (sections: {', '.join(_SECTIONS)})", path=name
    )


def from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a Scenario from nested overrides of the defaults (parsed TOML).

    Parameters
    ----------
    data : mapping
        ``{"name": ..., "seed": ..., "<section>": {"<key>": value}}``; every key optional.
        If ``robots.positions`` is given without ``robots.count``, the count is its length.

    Raises
    ------
    ScenarioError
        Unknown section or key (with the closest valid one), wrong type, bad value.
    """
    if not isinstance(data, Mapping):
        raise _type_error("scenario", data, "a table")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in _SECTIONS:
            if not isinstance(value, Mapping):
                raise ScenarioError(
                    f"{key}={_fmt(value)} must be a table [{key}], got {_tname(value)}", path=key
                )
            cls = _SECTIONS[key]
            names = {f.name for f in fields(cls)}
            for k in value:
                if k not in names:
                    raise _unknown_key(key, k)
            sub = dict(value)
            if key == "robots" and "positions" in sub and "count" not in sub:
                if isinstance(sub["positions"], list | tuple):
                    sub["count"] = len(sub["positions"])
            kwargs[key] = cls(**sub)
        elif key in _TOP_KEYS:
            kwargs[key] = value
        elif isinstance(value, Mapping):
            raise _unknown_section(key)
        else:
            raise _unknown_key(None, key)
    return Scenario(**kwargs)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as nested plain data (lists; unset optional keys omitted)."""
    out: dict[str, Any] = {k: getattr(scenario, k) for k in _TOP_KEYS}
    for name in _SECTIONS:
        section = getattr(scenario, name)
        out[name] = {
            f.name: _plain(getattr(section, f.name))
            for f in fields(section)
            if getattr(section, f.name) is not None
        }
    return out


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
        lines += _toml_entry(key, data[key])
    for name, cls in _SECTIONS.items():
        lines += ["", f"[{name}]"]
        for f in fields(cls):
            if f.name in data[name]:
                lines += _toml_entry(f.name, data[name][f.name])
        if name == "robots":
            if scenario.robots.positions is None:
                derived = np.round(scenario.initial_positions(), 6).tolist()
                lines += ["# positions unset: default start on rings of ring_radius_m, i.e."]
                lines += ["# " + s for s in _toml_entry("positions", derived)]
            if scenario.robots.headings_rad is None:
                derived = np.round(scenario.initial_headings(), 6).tolist()
                lines += ["# headings_rad unset: pointing away from the nearest AP, i.e."]
                lines += ["# " + s for s in _toml_entry("headings_rad", derived)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``"section.key=value"`` into the dotted path and the value parsed as TOML.

    A value that is not valid TOML is taken as a bare string (so ``routing.step_rule=fixed``
    works); the field's type check then rejects it where a number or list was expected.

    Raises
    ------
    ScenarioError
        No ``=``, or a path that is not ``key`` or ``section.key`` of the schema.
    """
    if "=" not in text:
        raise ScenarioError(f"--set {text!r} must be section.key=value", path=None)
    path, raw = (s.strip() for s in text.split("=", 1))
    parts = path.split(".")
    if not path or len(parts) > 2 or not all(parts):
        raise ScenarioError(f"--set {text!r} must be section.key=value", path=path or None)
    if len(parts) == 1:
        if parts[0] in _SECTIONS:
            raise ScenarioError(
                f"--set {text!r} names the section [{parts[0]}]; set one key, "
                f"e.g. {parts[0]}.{fields(_SECTIONS[parts[0]])[0].name}=...",
                path=path,
            )
        if parts[0] not in _TOP_KEYS:
            raise _unknown_key(None, parts[0])
    else:
        if parts[0] not in _SECTIONS:
            raise _unknown_section(parts[0])
        if parts[1] not in {f.name for f in fields(_SECTIONS[parts[0]])}:
            raise _unknown_key(parts[0], parts[1])
    try:
        parsed = tomllib.loads(f"v = {raw}")
        value = parsed["v"] if list(parsed) == ["v"] else raw
    except tomllib.TOMLDecodeError:
        value = raw
    return path, value


def _set_path(data: dict[str, Any], path: str, value: Any) -> None:
    if "." in path:
        section, key = path.split(".", 1)
        data.setdefault(section, {})[key] = value
    else:
        data[path] = value


def apply_overrides(scenario: Scenario, overrides: Iterable[str]) -> Scenario:
    """A new scenario with ``"section.key=value"`` overrides applied left to right.

    Later overrides win; the result is validated once, after all of them, so a pair such as
    ``motion.speed_mps=1`` and ``motion.trust_region_m=0.01`` may be given in either order.
    Setting ``robots.positions`` without ``robots.count`` sets the count to its length.
    """
    data = to_dict(scenario)
    touched = set()
    for text in overrides:
        path, value = parse_override(text)
        _set_path(data, path, value)
        touched.add(path)
    positions = data["robots"].get("positions")
    if "robots.positions" in touched and "robots.count" not in touched:
        if isinstance(positions, list | tuple):
            data["robots"]["count"] = len(positions)
    return from_dict(data)


# --------------------------------------------------------------------------- built-ins


@dataclass(frozen=True, kw_only=True)
class Builtin:
    """A built-in scenario: overrides of the defaults (dotted paths) and a one-line summary."""

    description: str
    overrides: Mapping[str, Any]


_FAITHFUL = {
    "routing.margin": 0.0,
    "routing.iterations_per_step": 1,
    "motion.protect_neighbours": False,
    "motion.recovery": False,
    "motion.braking_margin": False,
}

#: The remedies of the guarded-* scenarios (beyond the paper), chosen by measurement in the
#: kinematic world (30 s runs, max violation after the first step at which all robots were
#: feasible):
#: margin 0.002 with 1 primal–dual iteration per step gave 6.7e-3 (slow) / 1.9e-2 (fast) —
#: the dual iteration lags the moving network; 3 iterations 7.7e-4 / 5.8e-3; 5 iterations
#: 7.3e-4 / 2.0e-3 and convergence in 9.4 s / 3.3 s; margin 0.005 or 0.01 did not help.
_GUARDED = {
    "routing.margin": 0.002,
    "routing.iterations_per_step": 5,
    "motion.protect_neighbours": True,
    "motion.recovery": True,
    "motion.braking_margin": True,
    "motion.resume_threshold": 0.0,
}

#: The built-ins, the one place their values live.
BUILTINS: dict[str, Builtin] = {
    "paper-slow": Builtin(
        description="the paper's slow run: alpha=0.1 m/s, sigma=1 mm, 60 s; faithful",
        overrides={"motion.speed_mps": 0.1, "motion.trust_region_m": 1e-3, **_FAITHFUL},
    ),
    "paper-fast": Builtin(
        description="the paper's fast run: alpha=0.5 m/s, sigma=5 mm, 30 s; faithful",
        overrides={
            "motion.speed_mps": 0.5,
            "motion.trust_region_m": 5e-3,
            "run.duration_s": 30.0,
            **_FAITHFUL,
        },
    ),
    "guarded-slow": Builtin(
        description="paper-slow + routing margin, 5 dual iterations/step, neighbour protection, "
        "recovery, braking margin",
        overrides={"motion.speed_mps": 0.1, "motion.trust_region_m": 1e-3, **_GUARDED},
    ),
    "guarded-fast": Builtin(
        description="paper-fast + routing margin, 5 dual iterations/step, neighbour protection, "
        "recovery, braking margin",
        overrides={
            "motion.speed_mps": 0.5,
            "motion.trust_region_m": 5e-3,
            "run.duration_s": 30.0,
            **_GUARDED,
        },
    ),
}


def builtin_scenario(name: str) -> Scenario:
    """The built-in scenario ``name`` (see :data:`BUILTINS`).

    Raises
    ------
    ScenarioError
        Unknown name, with the closest built-in.
    """
    if name not in BUILTINS:
        raise ScenarioError(
            f"unknown scenario {name!r}{_suggest(name, BUILTINS)} "
            f"(built-ins: {', '.join(BUILTINS)}; or a .toml path)",
            path=None,
        )
    data: dict[str, Any] = {"name": name}
    for path, value in BUILTINS[name].overrides.items():
        _set_path(data, path, value)
    return from_dict(data)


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
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{text}: invalid TOML: {str(e).splitlines()[0]}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{text}: cannot read: {e}") from None
    if "name" not in data:
        data["name"] = re.sub(r"[^A-Za-z0-9._-]", "-", path.stem).lstrip("._-") or "scenario"
    return from_dict(data)


# --------------------------------------------------------------------------- hooks


def check_speed_supported(
    scenario: Scenario, *, wheel_radius_m: float, wheel_speed_max_radps: float, axle_m: float
) -> float:
    """Check that α can be tracked in any direction by the look-ahead mapping.

    The wheels reach ``r ω_max / sqrt(1 + (b / 2d)²)`` in every direction (r wheel radius,
    b axle, d look-ahead). The MuJoCo world calls this with the values read from its model.

    Returns
    -------
    float
        That speed, m/s.

    Raises
    ------
    ScenarioError
        motion.speed_mps above it.
    """
    d = scenario.robot.lookahead_m
    v_max = wheel_radius_m * wheel_speed_max_radps / math.sqrt(1.0 + (axle_m / (2.0 * d)) ** 2)
    if scenario.motion.speed_mps > v_max * (1 + _TOL):
        raise ScenarioError(
            f"motion.speed_mps={_fmt(scenario.motion.speed_mps)} exceeds the speed the wheels "
            f"support in every direction, {v_max:.4g} m/s (wheel radius {wheel_radius_m} m, "
            f"max {wheel_speed_max_radps} rad/s, axle {axle_m} m, robot.lookahead_m={d})",
            path="motion.speed_mps",
        )
    return v_max


def check_feasible_start(scenario: Scenario) -> None:
    """Check that the start admits routes with every c_i >= 0 (the paper's assumption, §2).

    Solves the centralised routing QP of problem (10) at ``scenario.initial_positions()``
    (`covcomm.routing.solve_reference`). The run module calls it before it creates the run
    directory.

    Raises
    ------
    ScenarioError
        Naming the robots that cannot route their rates.
    """
    from covcomm.channel import links
    from covcomm.coverage import evaluate
    from covcomm.geometry import voronoi
    from covcomm.routing import ReferenceStatus, solve_reference

    x = scenario.initial_positions()
    cov = evaluate(voronoi(x, scenario.arena()), scenario.density(), scenario.sensing())
    lk = links(x, scenario.access_points(), scenario.channel())
    ref = solve_reference(lk, cov.rates, weight=scenario.routing.weight)
    if ref.status is not ReferenceStatus.OPTIMAL:
        path = (
            "robots.positions"
            if scenario.robots.positions is not None
            else ("robots.ring_radius_m")
        )
        robots = list(ref.unroutable) or list(ref.unreachable)
        raise ScenarioError(
            f"{path}: the start is not routing-feasible (problem 10 has no routes with every "
            f"c_i >= 0); robots {robots} cannot route their rates to an access point",
            path=path,
        )
