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
from scipy.spatial import cKDTree

from covcomm import seeding
from covcomm.density import arena_fractions, phi_mass
from covcomm.scenario.comms import CommsConfig, FaultsConfig, TrafficConfig, check_comms
from covcomm.scenario.layouts import grid_start, random_start
from covcomm.scenario.presets import DEFAULT_PRESET
from covcomm.scenario.realism import ActuationConfig, LocalizationConfig, check_physics_steps
from covcomm.scenario.sections import (
    MAX_EXTENT_PER_MARGIN,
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
    VerdictConfig,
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

__all__ = [
    "MAX_NAME_LENGTH",
    "MAX_STEPS",
    "PHI_MASS_MAX",
    "PHI_MASS_MIN",
    "Scenario",
    "from_dict",
    "to_dict",
]


def _section(cls: type[_Section]) -> Any:
    return field(default_factory=cls, metadata={"section": cls})


_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
#: A registered controller name, or ``package.module:Class``.
_CONTROLLER_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*|[A-Za-z_][\w.]*:[A-Za-z_]\w*")
#: Longest scenario name: it heads the default run directory ``runs/<name>-<world>-<stamp>``,
#: and a file name component may have at most 255 bytes.
MAX_NAME_LENGTH = 128
#: Most control steps in one run (duration_s / control_period_s), and in the convergence
#: window.
MAX_STEPS = 10**9
#: Bounds of ∫_A φ (see :class:`~covcomm.scenario.DensityConfig`).
PHI_MASS_MIN, PHI_MASS_MAX = 1e-9, 1e100
#: When every component has less than this share of its mass in the arena, a too small
#: ∫_A φ is blamed on density.means (the density lies outside the arena), else on
#: density.scale.
_ARENA_SHARE_MIN = 1e-9


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A fully specified, validated scenario; the defaults are the paper scenario (paper-slow).

    Attributes
    ----------
    name : str
        Letters, digits, ``.``, ``_``, ``-``, at most 128 of them (it names the run
        directory). Default "paper-slow".
    seed : int
        >= 0. Every random draw takes its own named stream from it,
        ``covcomm.seeding.rng(seed, stream)`` (so adding a consumer never changes another's
        draws): robots.start_jitter_m, the [localization] and [actuation] noise and the
        per-robot ranges of [physics]. Default 0.
    controller : str
        The team's controller: a registered name (``covcomm.teams.controller_names()``:
        ``paper``, ``guarded``, ``lloyd``, ``lloyd-filtered``, ...) or ``module:Class``, a
        class of the user's imported by :func:`covcomm.teams.controller_class`. Checked when
        the run is built. Default "paper" (Algorithm 1 as the scenario configures it).
    world : str or None
        The world the scenario runs in when the command does not say (``covcomm run
        --world``, :func:`covcomm.run.run_scenario`): a registered world
        (``covcomm.sim.world_names()``), checked when the run is built. A run directory's
        scenario.toml records the world it ran in. Default unset (the command's default,
        mujoco).
    arena, density, sensing, channel, access_points, robots, routing, motion, robot,
    tracking, localization, actuation, physics, run, trace, comms, faults, traffic, verdict
        The sections, one per TOML table; see their classes.

    Raises
    ------
    ScenarioError
        At construction (also through :func:`dataclasses.replace`) for any bad value.
    """

    name: str = _field("paper-slow", "str")
    seed: int = _field(0, "int")
    controller: str = _field("paper", "str")
    world: str | None = _field(None, "str?")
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
    localization: LocalizationConfig = _section(LocalizationConfig)
    actuation: ActuationConfig = _section(ActuationConfig)
    physics: PhysicsConfig = _section(PhysicsConfig)
    run: RunConfig = _section(RunConfig)
    trace: TraceConfig = _section(TraceConfig)
    comms: CommsConfig = _section(CommsConfig)
    faults: FaultsConfig = _section(FaultsConfig)
    traffic: TrafficConfig = _section(TrafficConfig)
    verdict: VerdictConfig = _section(VerdictConfig)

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
        if len(self.name) > MAX_NAME_LENGTH:
            raise ScenarioError(
                f"name={_fmt(self.name, limit=40)} has {len(self.name)} characters, "
                f"at most {MAX_NAME_LENGTH} are allowed (it names the run directory)",
                path="name",
            )
        if self.seed < 0:
            raise ScenarioError(f"seed={self.seed} must be >= 0", path="seed")
        if not _CONTROLLER_RE.fullmatch(self.controller):
            raise ScenarioError(
                f"controller={_fmt(self.controller)} must be a registered name (letters, "
                "digits, '.', '_', '-') or module:Class",
                path="controller",
            )
        self._check_timing()
        self._check_margins()
        self._check_access_points()
        self._check_density_mass()
        self._check_start()
        check_comms(self)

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
        """Start of the controlled points, (N, 2) m: robots.positions or the default rings,
        each offset by the seeded start jitter (none when robots.start_jitter_m = 0)."""
        x = self._base_start()
        return x if self.robots.start_jitter_m == 0.0 else x + self._start_jitter()

    def initial_headings(self) -> np.ndarray:
        """Start headings, (N,) rad in (−π, π]; default pointing away from the nearest AP
        (of the jittered start)."""
        if self.robots.headings_rad is not None:
            return np.array(self.robots.headings_rad, dtype=float)
        x, ap = self.initial_positions(), self.access_points()
        if x.shape[0] * ap.shape[0] <= _DENSE_PAIRS:
            d = x[:, None, :] - ap[None, :, :]
            nearest = np.argmin(np.einsum("nki,nki->nk", d, d), axis=1)
        else:
            nearest = _nearest(ap, x)
        away = x - ap[nearest]
        return np.arctan2(away[:, 1], away[:, 0])

    def _base_start(self) -> np.ndarray:
        r = self.robots
        if r.positions is not None:
            return np.array(r.positions, dtype=float)
        cached = self.__dict__.get("_layout_start")
        if cached is not None:
            return cached.copy()
        if r.layout == "grid":
            x = grid_start(self)
        elif r.layout == "random":
            x = random_start(self)
        else:
            x = _ring_start(self.access_points(), r.count, r.ring_radius_m)
        x.flags.writeable = False
        object.__setattr__(self, "_layout_start", x)
        return x.copy()

    def _start_jitter(self) -> np.ndarray:
        """(N, 2) offsets uniform in the disc of robots.start_jitter_m (r = R sqrt(u))."""
        radius = self.robots.start_jitter_m
        u = seeding.rng(self.seed, "start_jitter").random((self.robots.count, 2))
        r = radius * np.sqrt(u[:, 0])
        angle = 2.0 * np.pi * u[:, 1]
        return np.column_stack([r * np.cos(angle), r * np.sin(angle)])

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
        steps = self.run.duration_s / m.control_period_s
        if steps < 1.0 - _TOL:
            raise ScenarioError(
                f"run.duration_s={_fmt(self.run.duration_s)} is shorter than one control "
                f"period, motion.control_period_s={_fmt(m.control_period_s)}: the run would "
                "have no step",
                path="run.duration_s",
            )
        check_physics_steps(self.actuation, self.physics.timestep_s)
        window = self.run.convergence_window_s / m.control_period_s
        if window > MAX_STEPS:
            raise ScenarioError(
                f"run.convergence_window_s={_fmt(self.run.convergence_window_s)} is "
                f"{window:.3g} control periods (motion.control_period_s="
                f"{_fmt(m.control_period_s)}); at most {MAX_STEPS:.0e}",
                path="run.convergence_window_s",
            )
        if steps > MAX_STEPS:
            raise ScenarioError(
                f"run.duration_s={_fmt(self.run.duration_s)} is {steps:.3g} control periods "
                f"(motion.control_period_s={_fmt(m.control_period_s)}); at most {MAX_STEPS:.0e}",
                path="run.duration_s",
            )

    def _check_margins(self) -> None:
        rho = self.motion.safety_margin_m
        extent = float(np.ptp(np.array(self.arena.vertices), axis=0).max())
        if extent > MAX_EXTENT_PER_MARGIN * rho:
            raise ScenarioError(
                f"arena.vertices span {extent:.4g} m, more than {MAX_EXTENT_PER_MARGIN:g} × "
                f"motion.safety_margin_m={_fmt(rho)} = {MAX_EXTENT_PER_MARGIN * rho:.4g} m: "
                "the Voronoi partition cannot resolve cells 2ρ wide in an arena that large",
                path="arena.vertices",
            )
        if self.robot.allow_unsafe_margin:
            return
        r, m = self.robot, self.motion
        need = r.body_radius_m + r.lookahead_m
        of = "" if r.preset == DEFAULT_PRESET else f" (robot.preset={_fmt(r.preset)})"
        if m.safety_margin_m < need * (1 - _TOL):
            raise ScenarioError(
                f"motion.safety_margin_m={_fmt(m.safety_margin_m)} is less than "
                f"robot.body_radius_m+robot.lookahead_m={_fmt(need)}{of} "
                "(set robot.allow_unsafe_margin=true to allow)",
                path="motion.safety_margin_m",
            )
        need_ap = need + self.access_points.radius_m
        if m.ap_keepout_m < need_ap * (1 - _TOL):
            raise ScenarioError(
                f"motion.ap_keepout_m={_fmt(m.ap_keepout_m)} is less than "
                f"access_points.radius_m+robot.body_radius_m+robot.lookahead_m={_fmt(need_ap)}"
                f"{of} (set robot.allow_unsafe_margin=true to allow)",
                path="motion.ap_keepout_m",
            )

    def _check_access_points(self) -> None:
        arena, ap = self.arena(), self.access_points()
        radius = self.access_points.radius_m
        inside = arena.wall_distance(ap)
        for k in np.flatnonzero(inside < radius):
            path = f"access_points.positions[{k}]"
            raise ScenarioError(
                f"{path}={_fmt(ap[k])} is not inside the arena by access_points.radius_m="
                f"{_fmt(radius)} (wall distance {inside[k]:.4g} m)",
                path=path,
            )
        close = _first_close_pair(ap, 2.0 * radius)
        if close is not None:
            a, b, d = close
            raise ScenarioError(
                f"access_points.positions[{a}]={_fmt(ap[a])} and access_points.positions[{b}]"
                f"={_fmt(ap[b])} are {d:.4g} m apart: the masts (access_points.radius_m="
                f"{_fmt(radius)}) {'coincide' if d == 0 else 'overlap'}",
                path=f"access_points.positions[{b}]",
            )

    def _check_density_mass(self) -> None:
        mass = phi_mass(self.arena(), self.density())
        if PHI_MASS_MIN <= mass <= PHI_MASS_MAX:
            return
        d = self.density
        fields_ = (
            f"density.scale={_fmt(d.scale)}, density.weights={_fmt(d.weights, 60)}, "
            f"density.means={_fmt(d.means, 60)}"
        )
        if mass > PHI_MASS_MAX:
            raise ScenarioError(
                f"the density's mass in the arena, ∫_A φ = {mass:.3g} ({fields_}), exceeds "
                f"{PHI_MASS_MAX:g}: rates are in units of a link's capacity (each robot sends "
                "at most Σ_j T_ij R_ij <= 1); lower density.scale",
                path="density.scale",
            )
        # Where does the mass go: outside the arena (means), or is it all tiny (scale)?
        share = arena_fractions(self.arena(), self.density())
        if share.max() < _ARENA_SHARE_MIN:
            raise ScenarioError(
                f"the density has (almost) no mass in the arena: ∫_A φ = {mass:.3g} "
                f"({fields_}); each component has less than {_ARENA_SHARE_MIN:g} of its mass "
                "inside arena.vertices",
                path="density.means",
            )
        raise ScenarioError(
            f"the density's mass in the arena, ∫_A φ = {mass:.3g} ({fields_}), is below "
            f"{PHI_MASS_MIN:g}: the rates would vanish in the routing solver's tolerance "
            "(1e-10, in units of a link's capacity); raise density.scale",
            path="density.scale",
        )

    def _check_start(self) -> None:
        """The start inside the arena by ρ, out of every AP keep-out, robots 2ρ apart.

        O(N log N) (k-d trees); the first offending robot (lowest index) is named.
        """
        x = self.initial_positions()
        problem = self._start_problem(x)
        if problem is None:
            return
        r = self.robots
        if r.positions is None and r.layout == "rings":
            suffix = (
                f" in the default start (robots.count={r.count}, "
                f"robots.ring_radius_m={_fmt(r.ring_radius_m)})"
            )
            path = "robots.ring_radius_m"
        elif r.positions is None:
            suffix = f" in robots.layout={_fmt(r.layout)}"
            path = "robots.layout"
        else:
            suffix, path = "", "robots.positions"
        if r.start_jitter_m > 0:
            if self._start_problem(self._base_start()) is None:
                path = "robots.start_jitter_m"
            suffix += (
                f" jittered by robots.start_jitter_m={_fmt(r.start_jitter_m)} (seed={self.seed})"
            )

        def robot(i: int) -> str:
            if r.positions is None:
                return f"robot {i}"
            return f"robots.positions[{i}]={_fmt(x[i])}"

        kind, i, j, value = problem
        rho = self.motion.safety_margin_m
        if kind == "wall":
            state = "is outside the arena" if value < 0 else f"is {value:.4g} m from a wall"
            message = (
                f"{robot(i)}{suffix} {state}; the start must be at least "
                f"motion.safety_margin_m={_fmt(rho)} inside"
            )
        elif kind == "ap":
            message = (
                f"{robot(i)}{suffix} is {value:.4g} m from access point {j}, inside "
                f"motion.ap_keepout_m={_fmt(self.motion.ap_keepout_m)}"
            )
        else:
            message = (
                f"{robot(i)} and {robot(j)}{suffix} are {value:.4g} m apart, less than "
                f"2*motion.safety_margin_m={_fmt(2 * rho)}"
            )
            if r.positions is None and r.layout == "rings":
                message += '; robots.layout="grid" or "random" fits larger teams'
        raise ScenarioError(message, path=path)

    def _start_problem(self, x: np.ndarray) -> tuple[str, int, int, float] | None:
        """The first violation of the start conditions: (kind, i, j, value), or None."""
        rho = self.motion.safety_margin_m
        wall = self.arena().wall_distance(x)
        bad = np.flatnonzero(~(wall >= rho * (1 - _TOL)))
        if bad.size:
            return "wall", int(bad[0]), -1, float(wall[bad[0]])
        ap = self.access_points()
        keep = self.motion.ap_keepout_m * (1 - _TOL)
        d, k = cKDTree(ap).query(x, distance_upper_bound=keep)
        inside = np.flatnonzero(d < keep)
        if inside.size:
            i = int(inside[0])
            # Lowest-index AP within the keep-out (the tree returns the nearest).
            dap = np.linalg.norm(ap - x[i], axis=1)
            k_first = int(np.flatnonzero(dap < keep)[0])
            return "ap", i, k_first, float(dap[k_first])
        close = _first_close_pair(x, 2 * rho * (1 - _TOL))
        if close is not None:
            return "pair", *close
        return None


def _first_close_pair(points: np.ndarray, below: float) -> tuple[int, int, float] | None:
    """The pair (i, j), i < j, closer than ``below`` with the lowest i, then lowest j, and
    its distance; None if there is none. O(P log P): nearest neighbours by a k-d tree."""
    if points.shape[0] < 2:
        return None
    tree = cKDTree(points)
    d, _ = tree.query(points, k=2)
    near = np.flatnonzero(d[:, 1] < below)
    if not near.size:
        return None
    # The lowest i whose partner j > i: every close pair appears at both ends, so the lowest
    # robot of all close pairs is near[0], and its partners include one j > near[0].
    i = int(near[0])
    js = np.array(sorted(tree.query_ball_point(points[i], np.nextafter(below, 0.0))), dtype=int)
    dist = np.linalg.norm(points[js] - points[i], axis=1)
    js, dist = js[(js > i) & (dist < below)], dist[(js > i) & (dist < below)]
    return i, int(js[0]), float(dist[0])


def _nearest(sites: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Index of the nearest site to each point, lowest index among equidistant ones."""
    k = min(2, sites.shape[0])
    d, idx = cKDTree(sites).query(points, k=k)
    if k == 1:
        return np.asarray(idx, dtype=np.intp)
    tie = d[:, 1] == d[:, 0]
    return np.where(tie, idx.min(axis=1), idx[:, 0]).astype(np.intp)


#: Above this many (robot, AP) pairs the start's nearest APs come from a k-d tree.
_DENSE_PAIRS = 1_000_000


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
    out: dict[str, Any] = {
        k: getattr(scenario, k) for k in _TOP_KEYS if getattr(scenario, k) is not None
    }
    for name in _SECTIONS:
        section = getattr(scenario, name)
        out[name] = {
            f.name: _plain(getattr(section, f.name))
            for f in fields(section)
            if getattr(section, f.name) is not None
        }
    return out
