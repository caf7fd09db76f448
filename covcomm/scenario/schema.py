"""The :class:`Scenario`: the sections together, the checks across them, and plain data.

:func:`from_dict` builds a Scenario from nested overrides of the defaults (parsed TOML) and
rejects unknown sections and keys, suggesting the closest valid one; :func:`to_dict` is its
inverse.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from covcomm.scenario.sections import (
    AccessPointsConfig,
    ArenaConfig,
    ChannelConfig,
    DensityConfig,
    MotionConfig,
    PhysicsConfig,
    RobotConfig,
    RobotsConfig,
    RoutingConfig,
    RunConfig,
    SensingConfig,
    TraceConfig,
    TrackingConfig,
    _Section,
)
from covcomm.scenario.values import (
    _CONVERTERS,
    _TOL,
    ScenarioError,
    _field,
    _fmt,
    _tname,
    _type_error,
)

__all__ = ["Scenario", "from_dict", "to_dict"]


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


# --------------------------------------------------------------------------- plain data

_SECTIONS: dict[str, type[_Section]] = {
    f.name: f.metadata["section"] for f in fields(Scenario) if "section" in f.metadata
}
_TOP_KEYS = tuple(f.name for f in fields(Scenario) if "section" not in f.metadata)
_ALL_PATHS = tuple(_TOP_KEYS) + tuple(
    f"{s}.{f.name}" for s, cls in _SECTIONS.items() for f in fields(cls)
)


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
