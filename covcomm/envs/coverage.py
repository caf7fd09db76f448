"""The team as one Gymnasium environment: :class:`CoverageEnv`.

One step is one control period Δt of :class:`~covcomm.loop.Simulation`: the policy's velocity
command (after clipping and, optionally, the :class:`~covcomm.safety_filter.SafetyFilter`)
goes to ``sim.step(velocities)``; then the robots perceive the new positions
(:meth:`~covcomm.network.Network.perceive`: cells, coverage, one routing update from the
multipliers the agents carry, ∇c_i). The routing layer keeps running under any policy; only the
motion is the policy's.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from covcomm.envs.observation import LocalObservation
from covcomm.geometry import check_positions
from covcomm.loop import Converged, Simulation, StepRecord, build_network
from covcomm.motion import MotionPlan, MotionStatus
from covcomm.network import AgentState, ControlStep, Perception
from covcomm.safety_filter import FilterResult, SafetyFilter
from covcomm.scenario import Scenario, load_scenario

__all__ = ["INERTIAL_MARGIN_M", "RENDER_SIZE", "CoverageEnv", "Transition", "clip_velocities"]

_MOVED = int(MotionStatus.MOVED)

#: The filter's ``margin_m`` in a world with inertia: room for the residual tracking error of a
#: robot creeping at its boundary. Measured (guarded-fast, MuJoCo, 20 s of the random policy of
#: ``tests/envs/test_safety_filter.py``): with 0 the points came within 0.999997·2ρ; with 0.1 mm
#: they stayed ≥ 1.001·2ρ and never left their safe sets.
INERTIAL_MARGIN_M = 1e-4
#: (W, H) pixels of ``render()``'s frames unless ``render_size`` says otherwise.
RENDER_SIZE = (480, 480)


@dataclass(frozen=True, kw_only=True, eq=False, slots=True)
class Transition:
    """One step of :class:`CoverageEnv`: Gymnasium's five values, and what produced them.

    Attributes
    ----------
    observation, reward, terminated, truncated, info
        As :meth:`CoverageEnv.step` returns them.
    record : StepRecord
        The loop's record of the step; its ``control`` is what the environment's agents did
        (their perception at t_k, the step sent, the statuses: ``MOVED`` without filter).
    filtered : FilterResult or None
        The safety filter's result (None without filter).
    """

    observation: dict[str, np.ndarray]
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]
    record: StepRecord
    filtered: FilterResult | None


def _render_size(size: tuple[int, int]) -> tuple[int, int]:
    """``render_size`` checked as ``covcomm render --size`` checks it: even pixel counts in
    [16, 4096] (H.264 and the renderer's buffers)."""
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"render_size={size!r} must be (width, height) in pixels") from None
    for name, v in (("width", w), ("height", h)):
        if not 16 <= v <= 4096 or v % 2:
            raise ValueError(
                f"render_size={size!r}: {name} {v} must be an even number of pixels in [16, 4096]"
            )
    return w, h


def clip_velocities(action: np.ndarray, speed_mps: float, n_robots: int) -> np.ndarray:
    """The command an action stands for: each row scaled down to ‖u_i‖ ≤ α, its direction
    kept (so it also lies in the action box ±α).

    Parameters
    ----------
    action : (N, 2) array, m/s
    speed_mps : α, m/s
    n_robots : N

    Returns
    -------
    (N, 2) float64 array, m/s (new)

    Examples
    --------
    >>> clip_velocities(np.array([[3.0, 4.0], [0.1, -0.2]]), 1.0, 2).round(3).tolist()
    [[0.6, 0.8], [0.1, -0.2]]
    """
    u = np.array(action, dtype=float)
    if u.shape != (n_robots, 2):
        raise ValueError(f"action must be ({n_robots}, 2), got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("action must be finite")
    norm = np.hypot(u[:, 0], u[:, 1])
    over = norm > speed_mps
    u[over] *= (speed_mps / norm[over])[:, None]
    return u


class CoverageEnv(gym.Env):
    """The coverage-and-routing team as one Gymnasium environment.

    Parameters
    ----------
    scenario : str, path or Scenario
        A built-in name, a TOML file (:func:`covcomm.load_scenario`) or a Scenario.
    world : str
        A registered world (:func:`covcomm.sim.world_names`): ``"mujoco"`` or ``"kinematic"``.
    safety_filter : bool
        Replace each command by the closest one the paper's QP admits
        (:class:`~covcomm.safety_filter.SafetyFilter`, with the world's braking distance).
    max_neighbours : int, optional
        Neighbour slots per robot in the observation (default N − 1: none dropped).
    normalize_reward : bool
        Divide ΔH by ∫_A φ (the bound of H), so an episode's return is the fraction of the
        bound gained; False: ΔH itself.
    render_mode : None or "rgb_array"
        ``"rgb_array"``: :meth:`render` returns the team seen from above as an (H, W, 3) uint8
        frame of ``render_size`` (the picture of ``covcomm render``: density, cells, safe
        cells, links, robots, the metrics above and the legend below the arena;
        :class:`covcomm.render.frame.FrameRenderer`; needs OpenGL, EGL by default).
    render_size : (int, int)
        (W, H) pixels of a rendered frame, even sides in [16, 4096]; default
        :data:`RENDER_SIZE`.

    Notes
    -----
    *Action*: ``Box(−α, α, (N, 2), float32)``, velocity commands in m/s held for Δt (eq. 26).
    The command sent is the action with each row scaled down to ‖u_i‖ ≤ α (direction kept).

    *Observation*: a ``Dict`` of float32 arrays, robot index first
    (:mod:`covcomm.envs.observation`).

    *Reward*: H(x(t_k + Δt)) − H(x(t_k)), divided by ∫_A φ unless ``normalize_reward=False``.

    *Termination*: :class:`~covcomm.loop.Converged` (``run.convergence_*``; only if
    ``run.stop_when_converged``), or a state outside the model's domain — a controlled point
    on or outside the arena's boundary (the kinematic world has no walls) or two points at one
    place, where the Voronoi partition is undefined. Then the reward is 0, the observation
    repeats the last valid one, and ``info["invalid_state"]`` says what happened.
    *Truncation*: after ``run.duration_s``, i.e. :attr:`max_steps` steps; ``env.spec``
    (from ``gymnasium.make``) carries it as ``max_episode_steps`` (the environment truncates
    itself, so ``make`` adds no ``TimeLimit`` unless given ``max_episode_steps``).

    *The first steps*: routes start from λ = 0, so T = 0 and every c_i = −r_i < 0. With the
    filter every robot stands still until the dual iteration has built routes, as in
    Algorithm 1 (guarded-fast: 6 steps, ``filter_status`` 0), and the reward is 0.

    *Seeding*: ``reset(seed=s)`` runs the scenario with ``seed = s`` (the start jitter and every
    other random draw follow it, as ``covcomm run --set seed=s``); ``reset()`` draws the next
    seed from :attr:`np_random`. :attr:`sim` is the episode's :class:`~covcomm.Simulation`
    (rebuilt when the episode's scenario differs from the last one's).

    *Info* after a step: ``t_s``, ``contacts`` (contact events during the step),
    ``min_point_separation_m``, ``min_body_gap_m`` (the world's report of the interval),
    ``coverage`` (H), ``coverage_fraction`` (H / ∫φ), ``velocities`` (the (N, 2) command sent),
    ``converged``; with the filter ``filter_status`` ((N,) :class:`~covcomm.motion.MotionStatus`
    codes) and ``filter_correction_mps`` ((N,) ‖sent − asked‖, the asked command already
    clipped).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        scenario: str | os.PathLike[str] | Scenario = "paper-fast",
        *,
        world: str = "mujoco",
        safety_filter: bool = False,
        max_neighbours: int | None = None,
        normalize_reward: bool = True,
        render_mode: str | None = None,
        render_size: tuple[int, int] = RENDER_SIZE,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode={render_mode!r} is not one of None, "
                + ", ".join(repr(m) for m in self.metadata["render_modes"])
            )
        self.render_mode = render_mode
        self.render_size = _render_size(render_size)
        self._frames: Any = None  # the FrameRenderer, made at the first render()
        self._spec: gym.envs.registration.EnvSpec | None = None
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.world_name = world
        self.safety_filter = bool(safety_filter)
        self.normalize_reward = bool(normalize_reward)
        s = self.scenario
        self.n_robots = s.n_robots
        self.speed_mps = float(s.motion.speed_mps)
        self.control_period_s = float(s.motion.control_period_s)
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.control_period_s}
        self.observer = LocalObservation(s, max_neighbours=max_neighbours)
        self.observation_space = self.observer.team_space()
        a = np.float32(self.speed_mps)
        self.action_space = spaces.Box(-a, a, shape=(self.n_robots, 2), dtype=np.float32)
        self.sim: Simulation = self._build(s)
        #: What the robots perceived at the current t_k (None before the first reset).
        self.perception: Perception | None = None
        self.max_steps = self.sim.steps_for(s.run.duration_s)
        self._state: AgentState | None = None
        self._obs: dict[str, np.ndarray] | None = None
        self._point_speed: np.ndarray | None = None
        self._ended = True

    # ------------------------------------------------------------------ building

    def _build(self, scenario: Scenario) -> Simulation:
        sim = Simulation.from_scenario(scenario, world=self.world_name)
        self.network = build_network(scenario)
        self.filter = None
        if self.safety_filter:
            decel = sim.world.braking_deceleration_mps2
            self.filter = SafetyFilter(
                self.network,
                control_period_s=self.control_period_s,
                braking_deceleration_mps2=decel,
                margin_m=0.0 if decel is None else INERTIAL_MARGIN_M,
            )
        self.convergence = Converged.from_scenario(scenario)
        return sim

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode at the scenario's start (seeded: see the class notes)."""
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**31))
        episode = dataclasses.replace(self.scenario, seed=int(seed))
        if episode != self.sim.scenario:
            self.sim = self._build(episode)
        x = self.sim.reset()
        self.convergence.start(self.sim)
        self._state = self.network.initial_state(self.n_robots)
        self._point_speed = None
        self._moving: np.ndarray | None = None
        self._closest_m = float("inf")
        self._separation_m: float | None = None
        self._max_violation = 0.0
        seen = self._perceive(x)
        if seen is None:
            raise ValueError(f"the start of scenario {episode.name!r} is not a valid state")
        self._max_violation = float(np.maximum(0.0, -seen.routing.c).max(initial=0.0))
        self._obs = self.observer.team(seen)
        self._ended = False
        h = seen.coverage.coverage
        info = {
            "t_s": 0.0,
            "coverage": float(h),
            "coverage_fraction": float(h / self.sim.phi_mass),
            "scenario_seed": int(seed),
        }
        return self._copy_obs(), info

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control period under the command ``action`` ((N, 2) m/s)."""
        t = self.transition(clip_velocities(action, self.speed_mps, self.n_robots))
        return t.observation, t.reward, t.terminated, t.truncated, t.info

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:
        """The spec ``gymnasium.make`` gave, with ``max_episode_steps`` = :attr:`max_steps`
        unless ``make`` was given one."""
        return self._spec

    @spec.setter
    def spec(self, value: gym.envs.registration.EnvSpec | None) -> None:
        if value is not None and value.max_episode_steps is None:
            value = dataclasses.replace(value, max_episode_steps=int(self.max_steps))
        self._spec = value

    def render(self) -> np.ndarray | None:
        """The team now, seen from above: an (H, W, 3) uint8 frame of :attr:`render_size`
        (``render_mode="rgb_array"``), else None.

        Raises
        ------
        RuntimeError
            Before the first :meth:`reset`.
        GLBackendError
            No OpenGL context (one line naming the backend and what to install).
        """
        if self.render_mode is None:
            return None
        if self.perception is None:
            raise RuntimeError("render() before reset(): nothing to draw yet")
        from covcomm.render.frame import FrameRenderer, Metrics

        scenario = self.sim.scenario
        if self._frames is None or self._frames.scenario is not scenario:
            self.close()
            w, h = self.render_size
            title = f"{scenario.name} ({self.world_name})"
            self._frames = FrameRenderer(scenario, width=w, height=h, title=title)
        snap = self.sim.world.snapshot()
        two_rho = 2.0 * float(scenario.motion.safety_margin_m)
        sep = self._separation_m
        if sep is None:  # at the start: the closest pair of points
            from covcomm.render.replay import closest_pairs

            sep = float(closest_pairs(snap.positions[None])[0])
        closest = min(self._closest_m, sep)
        violation = float(np.maximum(0.0, -self.perception.routing.c).max(initial=0.0))
        metrics = Metrics(
            t_s=float(snap.time_s),
            coverage_ratio=float(self.perception.coverage.coverage / self.sim.phi_mass),
            separation_ratio=sep / two_rho,
            min_separation_ratio=closest / two_rho,
            violation=violation,
            max_violation=max(self._max_violation, violation),
        )
        frame = self._frames.draw(
            snap.positions, snap.body_positions, snap.headings, self._moving, metrics
        )
        return frame.copy()

    def close(self) -> None:
        """Free the renderer's OpenGL context, if :meth:`render` made one."""
        if self._frames is not None:
            self._frames.close()
            self._frames = None

    # ------------------------------------------------------------------ the step

    @property
    def ended(self) -> bool:
        """The episode has ended (terminated or truncated) or never began."""
        return self._ended

    def transition(self, velocities: np.ndarray) -> Transition:
        """One control period under an already clipped (N, 2) command, m/s: filter it (if
        on), send it to ``sim.step``, perceive the result.

        Raises
        ------
        RuntimeError
            The episode has ended, or :meth:`reset` was never called.
        """
        if self._ended or self.perception is None:
            raise RuntimeError("the episode has ended (or never began): call reset()")
        before, dt = self.perception, self.control_period_s
        filtered = None
        u = velocities
        status = np.full(self.n_robots, _MOVED, dtype=np.int8)
        if self.filter is not None:
            filtered = self.filter(before, u, point_speed=self._point_speed)
            u, status = filtered.velocities, filtered.status
        # What the environment's agents did at t_k: their perception and the step sent (the
        # testbed's own computation, so the loop records it as the step's score).
        control = ControlStep.acting_on(
            before,
            plan=MotionPlan(steps=u * dt, status=status),
            targets=self.sim.world.positions() + u * dt,
            state=self._state,
        )
        record = self.sim.step(u, account=control)
        self.convergence.on_step(record)
        self._point_speed = record.world.point_speed
        self._moving = np.hypot(u[:, 0], u[:, 1]) > 0
        self._separation_m = float(record.world.min_point_separation_m)
        self._closest_m = min(self._closest_m, self._separation_m)
        if self.perception is not None:
            c = self.perception.routing.c
            self._max_violation = max(self._max_violation, float(np.maximum(0.0, -c).max()))

        seen = self._perceive(self.sim.world.positions())
        if seen is None:
            reward, terminated = 0.0, True
            h = before.coverage.coverage
        else:
            self._obs = self.observer.team(seen)
            h = seen.coverage.coverage
            reward = h - before.coverage.coverage
            if self.normalize_reward:
                reward /= self.sim.phi_mass
            terminated = self.convergence(record)
        truncated = not terminated and self.sim.k >= self.max_steps
        self._ended = terminated or truncated
        report = record.world
        info: dict[str, Any] = {
            "t_s": float(report.time_s),
            "contacts": len(report.contacts),
            "min_point_separation_m": float(report.min_point_separation_m),
            "min_body_gap_m": float(report.min_body_gap_m),
            "coverage": float(h),
            "coverage_fraction": float(h / self.sim.phi_mass),
            "velocities": record.velocities.copy(),
            "converged": self.convergence.converged_step is not None,
        }
        if filtered is not None:
            info["filter_status"] = filtered.status.copy()
            info["filter_correction_mps"] = filtered.correction_mps.copy()
        if seen is None:
            info["invalid_state"] = self._invalid
        return Transition(
            observation=self._copy_obs(),
            reward=float(reward),
            terminated=bool(terminated),
            truncated=bool(truncated),
            info=info,
            record=record,
            filtered=filtered,
        )

    def _perceive(self, x: np.ndarray) -> Perception | None:
        """Perceive at ``x`` and carry the multipliers on; None for an invalid state (the
        reason kept in ``_invalid``)."""
        self._invalid = ""
        try:
            check_positions(x, self.network.arena)
        except ValueError as e:
            self._invalid = str(e)
            return None
        seen = self.network.perceive(x, self._state)
        self._state = dataclasses.replace(self._state, multipliers=seen.routing.lam)
        self.perception = seen
        return seen

    def _copy_obs(self) -> dict[str, np.ndarray]:
        return {key: value.copy() for key, value in self._obs.items()}
