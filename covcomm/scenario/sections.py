"""Scenario sections: one frozen, keyword-only dataclass per TOML table.

Each section converts its fields by kind (see :mod:`covcomm.scenario.values`) and validates its
own ranges at construction; the checks across sections live in :class:`~covcomm.scenario.Scenario`.
Each section is callable and builds its model object where it has one: ``ArenaConfig()()`` is an
:class:`~covcomm.arena.Arena`, ``DensityConfig()()`` a :class:`~covcomm.density.GaussianMixture`.
The numpy-style ``Attributes`` sections of their docstrings are the scenario reference
(:mod:`covcomm.scenario_doc`).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from covcomm.arena import Arena
from covcomm.channel import Channel
from covcomm.density import GaussianMixture, Sensing
from covcomm.scenario.presets import DEFAULT_PRESET, preset
from covcomm.scenario.values import _CONVERTERS, ScenarioError, _field, _fmt, _suggest

__all__ = [
    "MAX_ARENA_VERTICES",
    "MAX_EXTENT_PER_MARGIN",
    "MAX_ROBOTS",
    "TIMESTEP_MAX_S",
    "TIMESTEP_MIN_S",
    "AccessPointsConfig",
    "ArenaConfig",
    "ChannelConfig",
    "DensityConfig",
    "MotionConfig",
    "PhysicsConfig",
    "RobotConfig",
    "RobotsConfig",
    "RoutingConfig",
    "RunConfig",
    "SensingConfig",
    "TraceConfig",
    "TrackingConfig",
    "VerdictConfig",
]


@dataclass(frozen=True, kw_only=True)
class _Section:
    """Base of the sections: converts every field by its kind, then validates ranges."""

    SECTION: ClassVar[str] = ""
    #: Fields whose default is None ("unset", documented as such): None is kept as it is,
    #: any other value is converted by the field's kind.
    UNSET_ALLOWED: ClassVar[frozenset[str]] = frozenset()

    def __post_init__(self) -> None:
        for f in fields(self):
            raw = getattr(self, f.name)
            if raw is None and f.name in self.UNSET_ALLOWED:
                continue
            convert = _CONVERTERS[f.metadata["kind"]]
            object.__setattr__(self, f.name, convert(self._path(f.name), raw))
        self._validate()

    def _validate(self) -> None:
        """Range checks of the section; override."""

    def _path(self, name: str) -> str:
        return f"{self.SECTION}.{name}"

    def _built(self, build: Callable[[], Any]) -> Any:
        """The section's model object, built on first use and kept (it is immutable, and
        the section is frozen, so it can never go stale)."""
        model = self.__dict__.get("_model")
        if model is None:
            model = build()
            object.__setattr__(self, "_model", model)
        return model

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
    """Call a model constructor, turning its ValueError into a ScenarioError (its path the
    field the message starts with, when it names one of the section)."""
    try:
        return build()
    except ValueError as e:
        message = str(e).splitlines()[0]
        named = re.match(r"([a-z_]+\.[a-z_]+)\b", message)
        if named and named[1].startswith(path.split(".")[0] + "."):
            path = named[1]
        raise ScenarioError(message, path=path) from None


#: Most vertices of arena.vertices. The Voronoi partition costs O(M log M) per control step
#: for an M-gon (a 1000-vertex circle: 10–19 ms per control step for the paper's 14 robots,
#: the square 0.85 ms), and the MuJoCo world builds one wall per edge; a 1000-gon
#: approximates a circle of radius 100 m to within 0.5 mm.
MAX_ARENA_VERTICES = 1000
#: Largest arena extent (max of its x and y spans) in units of motion.safety_margin_m: the
#: partition's tolerances are relative to the arena's extent, and robots are only 2ρ apart.
#: Measured (paper ring start in a corner of an L × L square, cell areas against an
#: independent half-plane clipping): relative error 2.5e-12 at L/ρ = 1e5, 8.9e-12 at 2e5,
#: 8.5e-11 at 7.5e5; wrong cells at 1.25e6; the partition check fails at 1.25e7.
MAX_EXTENT_PER_MARGIN = 2e5


@dataclass(frozen=True, kw_only=True)
class ArenaConfig(_Section):
    """``[arena]`` — the convex polygon A. Calling it builds the :class:`Arena`.

    Attributes
    ----------
    vertices : ((x, y), ...), m
        Counter-clockwise, strictly convex, 3 to 1000 of them, every coordinate within
        ±1e6 m, spanning at most 2e5 × motion.safety_margin_m. Default: the square [0, 2]².
    """

    SECTION: ClassVar[str] = "arena"
    vertices: tuple[tuple[float, float], ...] = _field(
        ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)), "points"
    )

    def _validate(self) -> None:
        n = len(self.vertices)
        if n > MAX_ARENA_VERTICES:
            raise ScenarioError(
                f"arena.vertices has {n} vertices, at most {MAX_ARENA_VERTICES} are allowed",
                path="arena.vertices",
            )
        self()

    def __call__(self) -> Arena:
        """The :class:`~covcomm.arena.Arena` of these vertices (immutable; built once)."""
        return self._built(
            lambda: _wrap("arena.vertices", lambda: Arena(np.array(self.vertices, dtype=float)))
        )


#: Bounds of the eigenvalues of every density covariance, m²: standard deviations from 1 µm
#: (narrower is a point mass at any robot's scale) to 1e15 m (a flat density; the coverage
#: integrals stay finite and warning-free within this range).
_COV_MIN, _COV_MAX = 1e-12, 1e30


@dataclass(frozen=True, kw_only=True)
class DensityConfig(_Section):
    """``[density]`` — φ(q) = scale · Σ_m w_m g_m(q) (eq. 57). Calling it builds φ.

    The scenario requires 1e-9 <= ∫_A φ <= 1e100 (computed to full precision by
    :func:`covcomm.density.phi_mass`). Rates are in units of a link's capacity (a link with
    R = 1 carries 1): below 1e-9 every rate is within the routing solver's absolute tolerance
    (1e-10), so feasibility would be decided by round-off; above 1e100 no team could route it.

    Attributes
    ----------
    scale : float, 1/m² (a density per unit area)
        Overall factor, > 0, with 1e-9 <= ∫_A φ <= 1e100. Default 1/|A| = 0.25, so
        ∫_A φ = 0.644 (the paper's 0.64).
    normalized : bool
        g_m the normal pdf (true) or the unnormalised kernel exp(-½dᵀΣ⁻¹d) (false, default).
    weights : (M,)
        w_m > 0. Default (0.5, 0.5).
    means : ((x, y), ...) m
        μ_m. Default ((2, 2), (0.1, 0.1)).
    covariances : (M, 2, 2) m²
        Σ_m, symmetric positive definite, eigenvalues in [1e-12, 1e30] m². Default diag(2, 2),
        diag(2, 9).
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
            path = f"density.covariances[{m}]"
            with np.errstate(all="ignore"):
                symmetric = np.allclose(a, a.T)
                eig = np.linalg.eigvalsh(0.5 * a + 0.5 * a.T) if symmetric else None
            if eig is None or not np.all(np.isfinite(eig)) or eig[0] <= 0:
                raise ScenarioError(
                    f"{path}={_fmt(c)} must be symmetric positive definite", path=path
                )
            if not (_COV_MIN <= eig[0] and eig[1] <= _COV_MAX):
                raise ScenarioError(
                    f"{path}={_fmt(c)} has eigenvalues {eig[0]:.3g}, {eig[1]:.3g} m²; they must "
                    f"lie in [{_COV_MIN:g}, {_COV_MAX:g}] m² (standard deviations from 1 µm "
                    "to 1e15 m)",
                    path=path,
                )
        self()

    def __call__(self) -> GaussianMixture:
        """The :class:`~covcomm.density.GaussianMixture` φ (immutable; built once)."""
        return self._built(
            lambda: _wrap(
                "density",
                lambda: GaussianMixture(
                    weights=np.array(self.weights),
                    means=np.array(self.means),
                    covariances=np.array(self.covariances),
                    scale=self.scale,
                    normalized=self.normalized,
                ),
            )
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
        N, 1 <= N <= 100000 (the largest team the start checks and a control step are sized
        for; N = 10 000 is benchmarked). Default 14.
    ring_radius_m : float, m
        Radius of the default start rings, > 0. Default 0.2.
    positions : ((x, y), ...) m or None
        Start of the controlled points, N of them. None (default): robots split evenly among
        the APs (the first N mod K APs get one more), each group evenly spaced on a ring of
        ring_radius_m around its AP, robot 0 of each ring on the +x side.
    headings_rad : (N,) rad or None
        Start headings. None (default): pointing away from the (jittered) start's nearest AP
        (outward on the rings).
    layout : {"rings", "grid", "random"}
        The start when positions is unset (:mod:`covcomm.scenario.layouts`): "rings"
        (default, the paper's start, see positions), "grid" (the square lattice of
        spacing_m grown outward from the APs) or "random" (robots added one by one within
        radio range of an AP or a robot placed before, seeded by seed). Each is inside the arena
        by ρ, outside the AP keep-outs, spacing_m apart and one relay network rooted at the
        APs; a team that does not fit is refused naming the constraint.
    spacing_m : float, m
        Smallest distance between two robots of the grid and random layouts, between
        2 motion.safety_margin_m and channel.inner_m; unset (default): 2.25 ρ.
    start_jitter_m : float, m
        >= 0. Every start position (the default rings or positions) is offset by a random
        vector uniform in the disc of this radius, drawn from the named stream
        ``covcomm.seeding.rng(seed, "start_jitter")``; the start checks validate the jittered
        start. 0 (default): nothing is drawn and the start is exactly as given.
    """

    SECTION: ClassVar[str] = "robots"
    UNSET_ALLOWED: ClassVar[frozenset[str]] = frozenset({"spacing_m"})
    count: int = _field(14, "int")
    ring_radius_m: float = _field(0.2, "float")
    positions: tuple[tuple[float, float], ...] | None = _field(None, "points?")
    headings_rad: tuple[float, ...] | None = _field(None, "floats?")
    start_jitter_m: float = _field(0.0, "float")
    layout: str = _field("rings", "str")
    spacing_m: float | None = _field(None, "float")

    def _validate(self) -> None:
        if self.layout not in _LAYOUTS:
            hint = _suggest(self.layout, _LAYOUTS)
            self._require("layout", False, f"must be one of {', '.join(_LAYOUTS)}{hint}")
        if self.spacing_m is not None:
            self._positive("spacing_m")
        self._require("count", self.count >= 1, "must be >= 1")
        self._require("count", self.count <= MAX_ROBOTS, f"must be <= {MAX_ROBOTS}")
        self._positive("ring_radius_m")
        self._nonnegative("start_jitter_m")
        for name in ("positions", "headings_rad"):
            value = getattr(self, name)
            if value is not None:
                self._require(
                    name,
                    len(value) == self.count,
                    f"has {len(value)} entries, robots.count={self.count}",
                )


_LAYOUTS = ("rings", "grid", "random")

#: Upper bound of robots.count.
MAX_ROBOTS = 100_000

_STEP_RULES = ("fixed", "scaled")


_WEIGHT_MIN, _WEIGHT_MAX = 1e-6, 1e6
_MAX_ITERATIONS = 10_000


@dataclass(frozen=True, kw_only=True)
class RoutingConfig(_Section):
    """``[routing]`` — the primal–dual routing iteration (eq. 15–18).

    Attributes
    ----------
    weight : float
        w of the routing cost −w T_ij², 1e-6 <= w <= 1e6 (the routes do not depend on w, only
        the multipliers λ scale with it; outside this range their arithmetic loses
        precision). Default 1.
    step_rule : {"fixed", "scaled"}
        Dual step ``λ_i ← max(0, λ_i − ε c_i)`` (fixed, the paper) or
        ``λ_i ← max(0, λ_i − η c_i / h_i)`` (scaled, h_i a local curvature bound). Default "scaled".
    step_size : float
        ε (fixed) or η (scaled), > 0. Default 1.
    iterations_per_step : int
        Primal–dual iterations per control step, 1 to 10000 (converging from scratch on a
        static network took at most 2 206 iterations in the measurements of SPEC §2; more
        per control step only costs time). Default 1.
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
        self._require(
            "weight",
            _WEIGHT_MIN <= self.weight <= _WEIGHT_MAX,
            f"must be in [{_WEIGHT_MIN:g}, {_WEIGHT_MAX:g}]",
        )
        if self.step_rule not in _STEP_RULES:
            hint = _suggest(self.step_rule, _STEP_RULES)
            self._require("step_rule", False, f"must be one of {', '.join(_STEP_RULES)}{hint}")
        self._require("iterations_per_step", self.iterations_per_step >= 1, "must be >= 1")
        self._require(
            "iterations_per_step",
            self.iterations_per_step <= _MAX_ITERATIONS,
            f"must be <= {_MAX_ITERATIONS}",
        )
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
        σ <= α·Δt. Unset (default): α·Δt, the paper's choice in both of its runs (1e-3 for the
        defaults); so a new motion.speed_mps or control_period_s, in a file or with ``--set``,
        brings σ along unless σ is given too.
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
        Enlarge the margins by the braking distance v²/2a (v the point speed at t_k, a the
        world's braking deceleration). Default false.
    braking_friction_limited : bool
        The braking deceleration of braking_margin is a = min(torque limit, μ g × the tyres'
        share of the weight) with the smallest μ of physics.friction or its range, not the
        torque limit alone (MuJoCo). Default false.
    latency_margin : bool
        Enlarge the margins by τ·v, the distance covered before a command takes effect
        (τ = actuation.latency_s, v the larger of the point speed at t_k and the speeds of the
        commands still in flight; with braking_margin the braking distance uses that v too).
        Default false.
    localization_margin_sigmas : float
        k >= 0: enlarge the margins by k·localization.noise_std_m. Default 0.
    predict_latency : bool
        Plan from the positions predicted for the moment the command takes effect: each
        robot adds to its measured position the steps of its own commands still in flight
        over actuation.latency_s (neighbours receive the prediction). Default false.
    resume_threshold : float
        Hysteresis: a stationary robot resumes moving only when c_i >= this, >= 0. Default 0.
    move_tolerance : float
        Algorithm 1's move test is c_i >= −this, >= 0 (the robot's own row then only lets it
        keep or raise c_i): a robot whose saturated link holds c_i within the dual iteration's
        residual of 0 from below is not frozen by that residual. Default 0 (the paper's test).
    hessian_min, hessian_max : float
        Eigenvalue clamp of the damped BFGS model of −∇²H, 0 < min <= max. Default 1e-2, 1e2.
    """

    SECTION: ClassVar[str] = "motion"
    speed_mps: float = _field(0.1, "float")
    control_period_s: float = _field(0.01, "float")
    trust_region_m: float = _field(None, "float")
    safety_margin_m: float = _field(0.08, "float")
    protect_neighbours: bool = _field(False, "bool")
    ap_keepout_m: float = _field(0.105, "float")
    recovery: bool = _field(False, "bool")
    braking_margin: bool = _field(False, "bool")
    braking_friction_limited: bool = _field(False, "bool")
    latency_margin: bool = _field(False, "bool")
    localization_margin_sigmas: float = _field(0.0, "float")
    predict_latency: bool = _field(False, "bool")
    resume_threshold: float = _field(0.0, "float")
    move_tolerance: float = _field(0.0, "float")
    hessian_min: float = _field(1e-2, "float")
    hessian_max: float = _field(1e2, "float")

    def __post_init__(self) -> None:
        a, dt = self.speed_mps, self.control_period_s
        numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (a, dt))
        if self.trust_region_m is None and numbers:
            object.__setattr__(self, "trust_region_m", float(a) * float(dt))
        super().__post_init__()

    def _validate(self) -> None:
        self._positive(
            "speed_mps", "control_period_s", "trust_region_m", "safety_margin_m", "hessian_min"
        )
        self._nonnegative(
            "ap_keepout_m", "resume_threshold", "move_tolerance", "localization_margin_sigmas"
        )
        self._require(
            "hessian_max",
            self.hessian_max >= self.hessian_min,
            f"must be >= motion.hessian_min={_fmt(self.hessian_min)}",
        )


@dataclass(frozen=True, kw_only=True)
class RobotConfig(_Section):
    """``[robot]`` — the robot model and the body geometry the controller must know.

    Attributes
    ----------
    preset : {"epuck-fast", "epuck", "gritsbot", "gternal"}
        The robot (its MJCF file in models/, parameters and sources in models/README.md):
        "epuck-fast" a hypothetical e-puck-sized robot with 40 rad/s motors, so that the
        paper's α = 0.5 is reachable; "epuck" the real e-puck 2 (6.28 rad/s: 0.0966 m/s in
        every direction with d = 0.03); "gritsbot" the Robotarium's GRITSbot X (0.2 m/s,
        d = 0.05, body radius 0.055, so it needs motion.safety_margin_m >= 0.105); "gternal"
        the Robotarium's GTernal (its simulator V2: the same with a 0.11 m base). The MuJoCo
        world rejects a motion.speed_mps above what the preset reaches in every direction.
        Changing the preset with ``--set`` also changes lookahead_m and body_radius_m unless
        they are set too. Default "epuck-fast".
    lookahead_m : float, m
        d of the near-identity mapping p = c + d(cosθ, sinθ), > 0. Unset (default): the
        preset's (0.03 for the e-pucks, 0.05 for the GRITSbot).
    body_radius_m : float, m
        Chassis radius, > 0; the MuJoCo world requires the preset's. Unset (default): the
        preset's (0.035 epuck-fast, 0.037 epuck, 0.055 gritsbot and gternal).
    allow_unsafe_margin : bool
        Accept ρ < body radius + look-ahead (and an AP keep-out below AP radius + body radius
        + look-ahead), which voids the collision guarantee for bodies. Default false.
    """

    SECTION: ClassVar[str] = "robot"
    preset: str = _field(DEFAULT_PRESET, "str")
    lookahead_m: float = _field(None, "float")
    body_radius_m: float = _field(None, "float")
    allow_unsafe_margin: bool = _field(False, "bool")

    def __post_init__(self) -> None:
        if isinstance(self.preset, str):
            model = preset(self.preset)
            for name in ("lookahead_m", "body_radius_m"):
                if getattr(self, name) is None:
                    object.__setattr__(self, name, getattr(model, name))
        super().__post_init__()

    def _validate(self) -> None:
        preset(self.preset)
        self._positive("lookahead_m", "body_radius_m")


@dataclass(frozen=True, kw_only=True)
class TrackingConfig(_Section):
    """``[tracking]`` — the low-level tracking controller.

    Attributes
    ----------
    feedback_gain : float, 1/s
        K of the reference feedback u + K (x_target − p), >= 0. Default 0 (pure feed-forward).
    predict_heading : bool
        The MuJoCo tracker adds to the heading it sees the turn that the wheel commands in
        flight will make over actuation.latency_s, so its wheel command fits the heading at
        the moment the command takes effect. Default false.
    """

    SECTION: ClassVar[str] = "tracking"
    feedback_gain: float = _field(0.0, "float")
    predict_heading: bool = _field(False, "bool")

    def _validate(self) -> None:
        self._nonnegative("feedback_gain")


#: Range of physics.timestep_s. Measured in the MuJoCo world (guarded-fast, 5 s,
#: control period 0.01 s unless larger than h): wall time per simulated second 0.3 s at
#: h = 0.002, 1.8 s at 1e-4 (the cost grows as 1/h, for no physics the motors need: they
#: settle in ~0.08 s); the largest point speed 1.06 α at h = 0.002, 1.09 α at 0.01,
#: 1.12 α at 0.02 and 1.28 α at 0.05 — beyond 0.01 s the contacts and actuators are no
#: longer resolved.
TIMESTEP_MIN_S, TIMESTEP_MAX_S = 1e-4, 0.01
#: Range of physics.friction (μ): below 0.05 a robot cannot brake at all on the scale of a
#: safety margin (0.5 m/s stops in 0.25 m), above 2 is no floor a robot drives on.
_FRICTION_MIN, _FRICTION_MAX = 0.05, 2.0
_FRICTION_BOUNDS = f"must be in [{_FRICTION_MIN:g}, {_FRICTION_MAX:g}]"


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig(_Section):
    """``[physics]`` — the MuJoCo world.

    Attributes
    ----------
    timestep_s : float, s
        Physics step h, 1e-4 <= h <= 0.01 (finer costs minutes per simulated second, coarser
        no longer resolves the contacts: the speed bound is overshot by 12 % at 0.02);
        motion.control_period_s must be an integer multiple. Default 0.002.
    friction : float
        μ, tyre–floor sliding friction of every robot, 0.05 <= μ <= 2 (MuJoCo). Default 1.
    friction_range : (lo, hi), or None
        Per-robot μ_i uniform in [lo, hi], 0.05 <= lo <= hi <= 2, replacing friction (stream
        ``"physics_randomization"``). Default unset.
    mass_scale_range : (lo, hi), or None
        Per-robot factor on the chassis mass, uniform in [lo, hi], 0.5 <= lo <= hi <= 2.
        Default unset.
    caster_friction_range : (lo, hi), or None
        Per-robot sliding friction of both casters, uniform in [lo, hi], 0 <= lo <= hi <= 1
        (the casters then drag like skids). Unset (default): frictionless casters.
    """

    SECTION: ClassVar[str] = "physics"
    timestep_s: float = _field(0.002, "float")
    friction: float = _field(1.0, "float")
    friction_range: tuple[float, ...] | None = _field(None, "floats?")
    mass_scale_range: tuple[float, ...] | None = _field(None, "floats?")
    caster_friction_range: tuple[float, ...] | None = _field(None, "floats?")

    def _validate(self) -> None:
        self._positive("timestep_s")
        self._require(
            "timestep_s",
            TIMESTEP_MIN_S * (1 - 1e-9) <= self.timestep_s <= TIMESTEP_MAX_S * (1 + 1e-9),
            f"must be in [{TIMESTEP_MIN_S:g}, {TIMESTEP_MAX_S:g}] s",
        )
        self._require("friction", _FRICTION_MIN <= self.friction <= _FRICTION_MAX, _FRICTION_BOUNDS)
        self._range("friction_range", _FRICTION_MIN, _FRICTION_MAX)
        self._range("mass_scale_range", 0.5, 2.0)
        self._range("caster_friction_range", 0.0, 1.0)

    def _range(self, name: str, low: float, high: float) -> None:
        value = getattr(self, name)
        if value is None:
            return
        self._require(
            name,
            len(value) == 2 and low <= value[0] <= value[1] <= high,
            f"must be [lo, hi] with {low:g} <= lo <= hi <= {high:g}",
        )

    @property
    def randomized(self) -> bool:
        """True if any per-robot range is set."""
        ranges = (self.friction_range, self.mass_scale_range, self.caster_friction_range)
        return any(r is not None for r in ranges)


@dataclass(frozen=True, kw_only=True)
class RunConfig(_Section):
    """``[run]`` — how long and when to stop.

    Attributes
    ----------
    duration_s : float, s
        Simulated time: at least one control period (motion.control_period_s) and at most
        1e9 of them. Default 60.
    stop_when_converged : bool
        Stop early once converged. Default true.
    convergence_step_m : float, m
        Converged when every robot is feasible (c_i >= 0) and its last QP step is below this,
        > 0. Default 1e-5.
    convergence_window_s : float, s
        ... for this long, > 0 and at most 1e9 control periods (it may exceed duration_s: a
        shorter run then never stops early). Default 1.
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


@dataclass(frozen=True, kw_only=True)
class VerdictConfig(_Section):
    """``[verdict]`` — how a run's summary judges the paper's guarantees.

    Attributes
    ----------
    transient_s : float, s
        The start transient: routing starts from λ = 0, so T = 0 and every c_i = −r_i until
        the dual iteration has built routes. The communication verdict reads the violation
        max_i max(0, −c_i) from here on, >= 0. Default 1.
    violation_fraction : float
        Bounded violation: after the transient, max_i max(0, −c_i) stays within this fraction
        of ∫_A φ / N (the mean rate of a team that covers everything), > 0. Default 0.1.
    """

    SECTION: ClassVar[str] = "verdict"
    transient_s: float = _field(1.0, "float")
    violation_fraction: float = _field(0.1, "float")

    def _validate(self) -> None:
        self._nonnegative("transient_s")
        self._positive("violation_fraction")
        self._require("transient_s", self.transient_s <= 1e9, "must be <= 1e9")
